"""End to end: ``shapedb build --preset tiny`` into a temporary directory, then verify and inspect."""

import json
import subprocess
import sys

import pytest

SHAPEDB = [sys.executable, "-m", "shapedb.cli"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("tiny") / "db")
    proc = subprocess.run(SHAPEDB + ["build", "--preset", "tiny", "--out", out, "--workers", "2", "--no-progress"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


def test_report_printed(tiny):
    _, stdout = tiny
    assert "database 'tiny'" in stdout and "tetrahedralize" in stdout and "checksum sha256:" in stdout


def test_verify_sound(tiny):
    proc = subprocess.run(SHAPEDB + ["verify", tiny[0]], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "sound" in proc.stdout


def test_inspect_json(tiny):
    from builder.shapes import FAMILIES, task_count

    proc = subprocess.run(SHAPEDB + ["inspect", tiny[0], "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s["complete"] is True and s["tasks"] == task_count("tiny")
    assert s["counts"]["meta"] + s["counts"]["failures"] == s["tasks"]
    assert s["counts"]["meta"] == s["counts"]["descriptors"] == s["counts"]["payloads"] == s["entries"]
    assert set(s["families"]) == {f.name for f in FAMILIES}
    assert 0 < s["bytes"]["descriptors_ram_total"] < s["bytes"]["payloads_on_disk"]
    assert s["columns"]["stored"] and s["columns"]["current"]  # written at the build's end
    assert s["report"]["timings"]["tetrahedralize"]["n"] == s["entries"]


def test_inspect_text(tiny):
    proc = subprocess.run(SHAPEDB + ["inspect", tiny[0]], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "descriptors need" in proc.stdout and "payloads stay on disk" in proc.stdout


def test_rerun_of_a_complete_build_does_nothing(tiny):
    proc = subprocess.run(SHAPEDB + ["build", "--preset", "tiny", "--out", tiny[0], "--no-progress"],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "nothing to do" in proc.stderr


def test_other_options_refuse_to_resume(tiny):
    proc = subprocess.run(SHAPEDB + ["build", "--preset", "tiny", "--out", tiny[0], "--modes", "4", "--no-progress"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "build_mismatch" in proc.stderr and "other options" in proc.stderr and "Traceback" not in proc.stderr


def test_unknown_preset_is_a_clear_error(tmp_path):
    proc = subprocess.run(SHAPEDB + ["build", "--preset", "huge", "--out", str(tmp_path / "x")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "unknown preset" in proc.stderr and "Traceback" not in proc.stderr
