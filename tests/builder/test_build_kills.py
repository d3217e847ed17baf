"""A few ``kill -9`` at random moments of a build, each followed by a resume, end in what an uninterrupted
build holds: the same entry and failure ids, byte-identical descriptor records, the same names and families
(bench/bench_build_kills.py says why exactly these, and runs the 20-kill version)."""

import random

from bench.bench_build_kills import build_command, comparable, differences, kill_and_resume
from builder.runner import build
from store.verify import verify_database

LIMIT = 6
KILLS = 3


def test_kills_then_resume_match_an_uninterrupted_build(tmp_path):
    ref, out = str(tmp_path / "reference"), str(tmp_path / "killed")
    build("tiny", ref, workers=2, limit=LIMIT, progress=False)
    landed, before, code = kill_and_resume(build_command("tiny", out, LIMIT, 2), out, LIMIT, KILLS, 0.5,
                                           random.Random(18))
    assert code == 0
    assert landed >= 2, f"only {landed} kills landed before the build finished ({before})"
    assert verify_database(out) == []
    a, b = comparable(ref), comparable(out)
    assert a["entries"] | a["failures"] == set(range(LIMIT))
    assert differences(a, b) == []


def test_differences_sees_a_changed_descriptor():
    a = {"entries": {0, 1}, "failures": set(), "descriptors": {0: b"x", 1: b"y"},
         "names": {0: ("a", "f"), 1: ("b", "f")}}
    b = dict(a, descriptors={0: b"x", 1: b"z"}, entries={0, 1, 2})
    assert differences(a, a) == []
    found = differences(a, b)
    assert any("entries" in d and "[2]" in d for d in found)
    assert any("descriptors differ for ids [1]" in d for d in found)
