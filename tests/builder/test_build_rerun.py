"""A build re-run on a complete database: it writes nothing and reports the stored manifest.

Reference: the manifest the store's reader finds on disk (and the one the first
build returned), not what the re-run printed.
"""

import os

from builder.report import format_report
from builder.runner import build
from store import DatabaseReader

LIMIT = 2


def test_rerun_returns_the_stored_manifest(tmp_path):
    out = str(tmp_path / "db")
    first = build("tiny", out, workers=1, limit=LIMIT, progress=False)
    assert first["complete"] and first["entries"] + first["failures"] == LIMIT
    data = os.path.join(out, "data.mdb")
    before = (os.path.getsize(data), os.stat(data).st_mtime_ns)
    said = []
    again = build("tiny", out, workers=1, limit=LIMIT, progress=False, log=said.append)
    reader = DatabaseReader(out)
    try:
        stored = reader.manifest
    finally:
        reader.close()
    assert again == stored == first
    assert again["complete"] and again["entries"] == first["entries"] > 0
    assert again["checksum"] == first["checksum"] and again["report"] == first["report"]
    assert format_report(again) == format_report(first)
    assert any("nothing to do" in m for m in said)
    assert (os.path.getsize(data), os.stat(data).st_mtime_ns) == before  # nothing written
