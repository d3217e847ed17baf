"""The progress record of a build (store/progress.py, ``build(progress_file=...)``): one record per
finished task, counts that end equal to the manifest's, ``failed`` with the reason when the build
is refused; and the record's reader refuses what is not a record.
"""

import json
import os

import pytest

import builder.runner
from builder.runner import build
from store.errors import BuildMismatchError
from store.progress import FIELDS, new_progress, read_progress, write_progress

LIMIT = 2


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A 2-task build with its record and every record it wrote: (out, record path, records, manifest)."""
    base = tmp_path_factory.mktemp("progress")
    out, record = base / "db", base / "progress.json"
    written = []

    def spy(path, rec):
        written.append(dict(rec))
        real(path, rec)

    real = builder.runner.write_progress
    builder.runner.write_progress = spy
    try:
        manifest = build("tiny", str(out), workers=1, limit=LIMIT, progress=False, progress_file=str(record))
    finally:
        builder.runner.write_progress = real
    return out, record, written, manifest


def test_one_record_per_task_then_built(built):
    out, record, written, manifest = built
    states = [r["state"] for r in written]
    assert states == ["building"] * (LIMIT + 1) + ["built"]
    assert [r["done"] for r in written[:-1]] == list(range(LIMIT + 1))
    assert all(r["total"] == LIMIT for r in written)
    final = read_progress(record)
    assert final["state"] == "built" and final["error"] is None
    assert final["done"] == final["total"] == manifest["entries"] + manifest["failures"] == LIMIT
    assert final["failed"] == manifest["failures"]
    assert final["path"] == os.path.realpath(out) and final["pid"] == os.getpid() and final["preset"] == "tiny"
    assert final["started"] <= final["updated"]


def test_rerun_of_a_complete_build_says_built(built, tmp_path):
    out, _, _, manifest = built
    record = tmp_path / "again.json"
    build("tiny", str(out), workers=1, limit=LIMIT, progress=False, progress_file=str(record))
    again = read_progress(record)
    assert again["state"] == "built"
    assert again["done"] == manifest["entries"] + manifest["failures"] and again["failed"] == manifest["failures"]


def test_refused_resume_is_recorded_as_failed(built, tmp_path):
    out = built[0]
    record = tmp_path / "refused.json"
    with pytest.raises(BuildMismatchError):
        build("tiny", str(out), workers=1, limit=LIMIT - 1, progress=False, progress_file=str(record))
    refused = read_progress(record)
    assert refused["state"] == "failed" and refused["error"].startswith("BuildMismatchError: ")


def test_launcher_start_time_is_kept(tmp_path):
    """A ``starting`` record of the same database (shapedb serve --build) keeps its ``started``."""
    out, record = tmp_path / "db", tmp_path / "progress.json"
    start = new_progress("starting", "tiny", out)
    start["started"] = 1000.0
    write_progress(record, start)
    build("tiny", str(out), workers=1, limit=1, progress=False, progress_file=str(record))
    assert read_progress(record)["started"] == 1000.0


@pytest.mark.parametrize("body", [b"", b"not json", b"[1, 2]", b'{"state": "cooking"}',
                                  b'{"state": "building", "done": "3"}', b'{"state": "building", "done": true}',
                                  b'{"state": "building", "total": 1.5}'])
def test_reader_refuses_what_is_not_a_record(tmp_path, body):
    path = tmp_path / "p.json"
    path.write_bytes(body)
    assert read_progress(path) is None


def test_reader_missing_file_and_partial_record(tmp_path):
    assert read_progress(tmp_path / "absent.json") is None
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"state": "starting"}))
    assert read_progress(path) == {**dict.fromkeys(FIELDS), "state": "starting"}


def test_writer_refuses_bad_records_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "p.json"
    with pytest.raises(ValueError, match="state"):
        new_progress("cooking", "tiny", tmp_path)
    rec = new_progress("building", "tiny", tmp_path, total=3)
    with pytest.raises(ValueError, match="fields"):
        write_progress(path, {k: v for k, v in rec.items() if k != "done"})
    with pytest.raises(ValueError, match="state"):
        write_progress(path, {**rec, "state": "cooking"})
    write_progress(path, rec)
    assert read_progress(path)["total"] == 3
    assert os.listdir(tmp_path) == ["p.json"]
