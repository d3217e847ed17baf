"""A short soak (bench/bench_soak.py's functions): ``shapedb serve --workers 2`` under mixed load
with hot swaps between the tiny database and a 3-shape build of its preset.

Two phases on one server. ``mixed`` (12 s): every kind of the soak's default mix, mesh files
included. ``steady`` (8,000 answers, at most 90 s): the same without mesh files, as fast as
the server answers; a mesh file's describe moves a worker's RSS by about 5 MB either way
(allocator high-water marks), more than the bound below allows, so the memory is judged
where that noise is absent. Swaps every 12 s run through both. The server runs with
``MALLOC_ARENA_MAX=2``: glibc otherwise gives threadpool threads arenas of their own (up to
16 on 2 cores), each keeping its high-water mark, and a rise in concurrency (``steady`` is
unbounded) adds a few MB of warm-up that is not a leak; a leak grows the same either way.

Asserts: no 5xx and no unexpected answer of any kind, no connection error, every fault of the
catalogue answered with its status and error code, every swap answered 200 and seen on both
workers, no worker restarted, one ``data.mdb`` mapped per worker at the end (every swapped-out
environment closed), no growth of open file descriptors, and in ``steady`` each worker's
anonymous RSS, fitted against time after a 3 s warm-up, growing by less than 1.5 MB plus
0.25 MB per 1000 requests that worker answered: a leak of 1 MB per 1000 requests exceeds it
once a worker answers 2,000 requests in the window (here 3,000 to 5,500 each; measured growth
-0.7 to +0.9 MB over three runs).
The bounds are limits of the code's behaviour, not timings.
"""

from __future__ import annotations

import pytest

from bench import bench_soak

ANON_FIXED_KB = 1536
"""Growth every worker may show whatever its request count (KB)."""

ANON_PER_1000_KB = 256
"""Growth allowed per 1000 requests a worker answered (KB)."""

CHEAP = {k: (0 if k.startswith("mesh") else w) for k, w in bench_soak.WEIGHTS.items()}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    cfg = bench_soak.Config(
        phases=(bench_soak.Phase("mixed", 12.0, dict(bench_soak.WEIGHTS), rate=300.0, warmup=12.0),
                bench_soak.Phase("steady", 90.0, CHEAP, rate=0.0, max_requests=8_000, warmup=3.0)),
        connections=8, swap_every=12.0, sample_every=1.0, limit=3, server_env={"MALLOC_ARENA_MAX": "2"})
    rep = bench_soak.run_soak(cfg, tmp_path_factory.mktemp("soak"))
    print(bench_soak.format_report(rep))
    return rep


def test_no_5xx_and_no_unexpected_answer(report):
    assert report.unexpected_5xx == 0, report.server_log
    assert dict(report.stats.unexpected) == {}
    assert report.server_log.count("Traceback") == 0, report.server_log


def test_every_kind_ran(report):
    assert {k for k, w in bench_soak.WEIGHTS.items() if w} <= set(report.stats.latency)
    assert report.stats.etag["304"] > 0  # the ETags were honoured


def test_no_connection_error(report):
    assert dict(report.stats.connection_errors) == {}


def test_every_bad_body_got_its_typed_4xx(report):
    assert dict(report.stats.bad_wrong) == {}
    assert report.bad_missing == []


def test_every_swap_completed_on_both_workers(report):
    assert len(report.swaps) >= 1
    for swap in report.swaps:
        assert swap.status == 200, swap
        assert set(swap.workers_switched) == report.workers and swap.switch_seconds is not None, swap
    assert len(report.workers) == 2 and report.workers_at_end == report.workers  # no worker restarted
    versions = {d.version for d in report.databases}
    assert set(report.stats.versions) == versions  # answers came from both databases


def test_swapped_out_databases_are_closed_and_no_fd_leak(report):
    first = {m.pid: m for m in report.memory if m.role == "worker" and m.phase == "mixed"}  # before any load
    last = {m.pid: m for m in report.memory if m.role == "worker" and m.phase == "steady"}  # after the load
    assert set(first) == set(last) == report.workers
    for pid, m in last.items():
        assert m.mdb_maps_last == 1, m
        assert m.fds_last <= first[pid].fds_first + 1, (first[pid], m)


def test_worker_memory_stays_bounded(report):
    workers = [m for m in report.memory if m.role == "worker" and m.phase == "steady"]
    assert len(workers) == 2
    for m in workers:
        assert m.window_requests is not None and m.window_requests > 0, m
        bound = ANON_FIXED_KB + ANON_PER_1000_KB * m.window_requests / 1000
        assert m.anon_fit_growth_kb < bound, (m, bound)
