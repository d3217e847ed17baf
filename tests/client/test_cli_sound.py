"""``shapedb sound MESH --out hit.wav`` against a live server on the tiny database."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import wave
from pathlib import Path

import numpy as np
import pytest

from shapedb.materials import material_by_name
from tests.liveserver import REPO, Server
from tests.tinydb import tiny_db_path

MESH = REPO / "tests" / "fixtures" / "meshes" / "bunny.obj"
RATE = 22050


@pytest.fixture(scope="module")
def server():
    db = Path(tiny_db_path())
    with Server(db, db_root=db.parent, token=None) as srv:
        yield srv


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "shapedb.cli", "sound", *args], capture_output=True, text=True,
                          timeout=120, env=env, cwd=str(REPO))


def read_wav(path: Path) -> tuple[np.ndarray, int, int, int]:
    """(samples (n,) float64 in [-1, 1], rate, channels, bytes per sample)."""
    with wave.open(str(path), "rb") as w:
        frames = w.readframes(w.getnframes())
        return (np.frombuffer(frames, "<i2").astype(np.float64) / 32768.0, w.getframerate(), w.getnchannels(),
                w.getsampwidth())


def spectral_peaks(x: np.ndarray, rate: int, count: int) -> np.ndarray:
    """Frequencies (Hz) of the ``count`` largest local maxima of the magnitude spectrum."""
    mag = np.abs(np.fft.rfft(x))
    local = np.flatnonzero((mag[1:-1] > mag[:-2]) & (mag[1:-1] >= mag[2:])) + 1
    top = local[np.argsort(mag[local])[::-1][:count]]
    return top * rate / len(x)


@pytest.mark.parametrize("material", ["glass", "wood"])
def test_one_hit_is_a_wav_ringing_at_the_modes(server, tmp_path, material):
    out = tmp_path / f"{material}.wav"
    res = run_cli(str(MESH), "--material", material, "--out", str(out), "--url", server.url, "--duration", "1.0",
                  "--rate", str(RATE), "--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    x, rate, channels, width = read_wav(out)
    assert (rate, channels, width, len(x)) == (RATE, 1, 2, RATE) and info["samples"] == RATE
    assert np.max(np.abs(x)) == pytest.approx(10 ** (-1 / 20), abs=2 / 32768)  # normalized to -1 dBFS
    freqs = np.asarray(info["frequencies_hz"])
    assert len(freqs) >= 1 and info["peak_pa"] > 0
    bin_hz = rate / len(x)
    # The strongest peaks are modes. A damped mode's line has a half-power half-width of zeta f, and its
    # neighbours' tails can move the maximum anywhere inside it (wood near 1.5 kHz: about 20 Hz).
    half_width = material_by_name(material).damping_ratio(2 * np.pi * freqs) * freqs
    for peak in spectral_peaks(x, rate, 3):
        assert np.any(np.abs(freqs - peak) <= half_width + 2 * bin_hz), (peak, freqs[:8], half_width[:8])
    if shutil.which("sox") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("sox is not installed")
        return
    soxi = subprocess.run(["sox", "--i", str(out)], capture_output=True, text=True, timeout=30)
    assert soxi.returncode == 0, soxi.stderr
    assert f"Sample Rate    : {RATE}" in soxi.stdout and "Channels       : 1" in soxi.stdout
    assert "16-bit" in soxi.stdout and f"= {RATE} samples" in soxi.stdout


def test_given_point_impulse_and_listener(server, tmp_path):
    out = tmp_path / "given.wav"
    res = run_cli(str(MESH), "--out", str(out), "--url", server.url, "--duration", "0.5", "--rate", str(RATE),
                  "--point", "0", "0", "0", "--impulse", "0", "0", "-0.5", "--listener", "0", "0", "10",
                  "--modes", "6", "--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["point"] == [0, 0, 0] and info["impulse"] == [0, 0, -0.5] and info["listener"] == [0, 0, 10]
    assert len(info["frequencies_hz"]) <= 6 and read_wav(out)[0].shape == (RATE // 2,)


@pytest.mark.parametrize("args,code", [(("--material", "unobtainium"), "unknown_material"),
                                       (("--duration", "-1"), "invalid_sound_input"),
                                       (("--listener", "0", "0", "0"), "invalid_sound_input")])
def test_bad_input_is_a_typed_error(server, tmp_path, args, code):
    res = run_cli(str(MESH), "--out", str(tmp_path / "x.wav"), "--url", server.url, *args)
    assert res.returncode == 2 and f"[{code}]" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
