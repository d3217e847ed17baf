"""Smoke test of bench/fragment_coverage.py at tiny sizes: invariants of the measurement, not its figures.

The medians of a few-entry database say nothing about coverage, and the median
need not grow with N (another nearest entry can fit worse), so neither is
asserted. What must hold: IoUs lie in [0, 1]; the oracle is at least the
served answer (its pair is refined too); the served answer is the similarity's
or the stretch's as the guards say; the nearest distance cannot grow with N
(the databases are nested); a database holding the queries themselves answers
each with itself (distance 0, IoU 1); and the power-law fit recovers an exact
power law.
"""

import math

import numpy as np
import pytest

from bench import fragment_coverage as fc
from bench.queries import fragment_queries
from builder.shapes import FRAGMENT_PLANS
from shapedb.adapt import MAX_DISTANCE, MAX_LOG_STRETCH

SIZES = (4, 12)
N_QUERIES = 3
IOU_N, COARSE_N = 24, 8
SELF_IOU_MIN = 0.99
"""A query against its own copy: same vertices in the same frame, so the parity grid counts agree exactly."""


@pytest.fixture(scope="module")
def result():
    return fc.run(SIZES, N_QUERIES, seed=0, iou_n=IOU_N, coarse_n=COARSE_N)


def test_rows_cover_every_size_and_query(result):
    assert [r["size"] for r in result["rows"]] == list(SIZES)
    assert all(r["queries"] == N_QUERIES for r in result["rows"])
    assert len(result["per_query"]) == N_QUERIES
    assert all(len(recs) == len(SIZES) for recs in result["per_query"])


def test_ious_in_unit_interval_and_oracle_bounds_the_answer(result):
    for recs in result["per_query"]:
        for r in recs:
            for key in ("served", "similarity", "stretched", "oracle"):
                assert 0.0 <= r[key] <= 1.0, (key, r)
            assert r["oracle"] >= r["served"] - 1e-12, r
            assert r["oracle"] >= r["similarity"] - 1e-12, r
            if not r["too_large"]:
                assert r["oracle"] >= r["stretched"] - 1e-12, r


def test_guards_decide_the_served_mapping(result):
    for recs in result["per_query"]:
        for r in recs:
            assert r["too_far"] == (r["distance"] > MAX_DISTANCE[fc.KIND])
            assert r["too_large"] == (r["stretch"] > MAX_LOG_STRETCH)
            if r["too_far"] or r["too_large"]:
                assert not r["applied"]
            assert r["served"] == (r["stretched"] if r["applied"] else r["similarity"])


def test_nested_databases_never_lose_the_nearest(result):
    for recs in result["per_query"]:
        d = [r["distance"] for r in recs]
        assert all(b <= a for a, b in zip(d, d[1:])), d


def test_summary_matches_the_per_query_records(result):
    for k, row in enumerate(result["rows"]):
        served = [recs[k]["served"] for recs in result["per_query"]]
        assert row["served_median"] == pytest.approx(float(np.median(served)))
        assert row["served_p10"] <= row["served_median"] <= row["served_p90"]
        assert row["oracle_median"] >= row["served_median"] - 1e-12
        assert 0.0 <= row["too_far"] <= 1.0 and 0.0 <= row["applied"] <= 1.0


def test_a_database_of_the_queries_answers_each_with_itself():
    qs = fragment_queries(N_QUERIES, seed=0)
    entries = fc.describe_entries([(q.qid, q.vertices, q.faces) for q in qs])
    for q in qs:
        rec = fc.query_coverage(q, entries, [len(entries)], iou_n=IOU_N, coarse_n=COARSE_N)[0]
        assert rec["entry"] == q.qid
        assert rec["distance"] == pytest.approx(0.0, abs=1e-12)
        assert rec["served"] >= SELF_IOU_MIN and rec["oracle"] >= SELF_IOU_MIN


def test_pool_uses_the_fragment_generators_with_unique_cells():
    pool = fc.fragment_pool(30)
    assert len(pool) == 30
    assert len({name for name, _, _ in pool}) == 30
    assert {name.split("-")[0] for name, _, _ in pool} <= set(fc.FRAGMENT_SOLIDS)
    assert all(int(name.split("seed")[1].split("-")[0]) >= fc.SEED_BASE for name, _, _ in pool)
    with pytest.raises(ValueError, match="n_cells"):
        fc.fragment_pool(0)


def test_fit_recovers_an_exact_power_law():
    sizes = [60, 200, 600, 2000]
    b, c = 0.05, 0.4
    medians = [1.0 - c * n ** -b for n in sizes]
    fit = fc.fit_size(sizes, medians, target=0.85)
    assert fit["b"] == pytest.approx(b, rel=1e-9) and fit["c"] == pytest.approx(c, rel=1e-9)
    assert fit["n_target"] == pytest.approx((c / 0.15) ** (1 / b), rel=1e-6)
    assert fit["reached"] is None
    assert fc.fit_size(sizes, [0.9, 0.9, 0.8, 0.8])["reached"] == 60
    assert math.isinf(fc.fit_size(sizes, [0.8, 0.7, 0.7, 0.6])["n_target"])


def test_plan_parsing():
    assert fc.parse_plan("4:0, 32:1") == ((4, 0), (32, 1))
    assert set(fc.default_plan()) == {(n, impact) for _, n, _, impact, _ in FRAGMENT_PLANS["demo"]}
    for bad in ("4", "4:2", "x:1", "0:1"):
        with pytest.raises(ValueError, match="cells:impact"):
            fc.parse_plan(bad)


def test_pool_queries_are_other_fractures_than_the_databases():
    qs = fc.pool_queries(4)
    assert len({q.qid for q in qs}) == 4
    seeds = [int(q.params["cell"].split("seed")[1].split("-")[0]) for q in qs]
    assert all(s >= fc.POOL_QUERY_SEED_BASE for s in seeds)
    db_names = {name for name, _, _ in fc.fragment_pool(200)}
    assert not db_names & {q.params["cell"] for q in qs}
    res = fc.run((4,), 2, iou_n=IOU_N, coarse_n=COARSE_N, query_source="pool")
    assert all(0.0 <= r["served"] <= r["oracle"] <= 1.0 for recs in res["per_query"] for r in recs)
    with pytest.raises(ValueError, match="query_source"):
        fc.run((4,), 1, query_source="cad")
