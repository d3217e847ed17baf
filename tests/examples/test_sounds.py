"""examples/sounds.py and ``examples/fracture.py --sound``, briefly, against ``shapedb serve`` on tiny.

Checked: the files exist and are mono 16-bit WAVs of the asked duration; a hit's spectrum has a
local maximum within one FFT bin of its lowest ringing mode's damped frequency; the fracture's sound
has the break at t = 0 and later impacts (landings), and its loudest spectral peaks are fragments'
modes.
"""

from __future__ import annotations

import os
import sys
import wave
from pathlib import Path

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, REPO)

from examples import fracture, sounds  # noqa: E402

RATE = 22050


@pytest.fixture(scope="module")
def server():
    from tests.liveserver import Server
    from tests.tinydb import tiny_db_path

    db = Path(tiny_db_path())
    with Server(db, db_root=db.parent, token=None) as srv:
        yield srv.url


def read_wav(path):
    """(samples (n,) float64, rate, channels, bytes per sample) of a 16-bit WAV."""
    with wave.open(str(path), "rb") as w:
        x = np.frombuffer(w.readframes(w.getnframes()), "<i2").astype(np.float64) / 32768.0
        return x, w.getframerate(), w.getnchannels(), w.getsampwidth()


def magnitude(x):
    return np.abs(np.fft.rfft(x))


@pytest.fixture(scope="module")
def sounds_run(server, tmp_path_factory):
    out = tmp_path_factory.mktemp("sounds")
    return sounds.run(server, str(out), duration=0.5, rate=RATE, materials=["steel", "wood", "glass"],
                      only=["bar", "rod"], quiet=True)


def test_one_wav_per_shape_and_material(sounds_run):
    assert set(sounds_run["shapes"]) == {"bar", "rod"}
    for shape in sounds_run["shapes"].values():
        assert set(shape["materials"]) == {"steel", "wood", "glass"} and os.path.isfile(shape["spectrogram"])
        for row in shape["materials"].values():
            x, rate, channels, width = read_wav(row["wav"])
            assert (rate, channels, width, len(x)) == (RATE, 1, 2, RATE // 2)
            assert np.max(np.abs(x)) > 0.5


def test_spectral_peak_at_the_lowest_mode(sounds_run):
    """A local maximum within one bin of the lowest mode, or within its half-power half-width
    sigma / (2 pi) when that is wider (wood: about 6 bins; a steep neighbour's skirt can move the top
    of so broad a line). Modes closer to the lowest than 3 bins are not resolved by a window of
    len(x) / RATE seconds (a pair of bending modes split by the tets' asymmetry): the window then
    spans the cluster."""
    from shapedb.materials import MATERIALS

    for shape in sounds_run["shapes"].values():
        for name, row in shape["materials"].items():
            x = read_wav(row["wav"])[0]
            mag = magnitude(x)
            f = np.sort(np.asarray(row["frequencies_hz"], dtype=np.float64))
            f0 = f[0]
            bin_hz = RATE / len(x)
            sigma = float(MATERIALS[name].decay_rate(2 * np.pi * f0))
            w = max(1, int(np.ceil(sigma / (2 * np.pi) / bin_hz)))
            cluster = f[f - f0 < 3 * bin_hz]
            lo = int(round(f0 / bin_hz)) - w
            hi = int(round(cluster[-1] / bin_hz)) + w
            i = lo + int(np.argmax(mag[lo:hi + 1]))
            assert mag[i] >= mag[i - 1] and mag[i] >= mag[i + 1], (f0, w, cluster, row["wav"])
            assert mag[i] >= 1e-3 * mag.max()  # and heard (within 60 dB of the loudest)
            if name in ("steel", "glass"):
                assert w == 1  # lightly damped: within one bin


def test_materials_order_the_pitch(sounds_run):
    """Same shape: the lowest mode scales as sqrt(E / rho) between materials (same entry, same nu)."""
    from shapedb.materials import MATERIALS

    for shape in sounds_run["shapes"].values():
        f = {m: row["frequencies_hz"][0] for m, row in shape["materials"].items()}
        speed = {m: np.sqrt(MATERIALS[m].specific_modulus) for m in f}
        assert f["wood"] / f["steel"] == pytest.approx(speed["wood"] / speed["steel"], rel=1e-3)  # damping shifts


def test_fracture_sound(server, tmp_path):
    wav = tmp_path / "fracture.wav"
    rep = fracture.run(server, str(tmp_path), n_fragments=6, steps=240, seed=2, frames=1, size=(96, 72),
                       quiet=True, sound=str(wav))
    x, rate, channels, width = read_wav(wav)
    assert (channels, width) == (1, 2) and rate == rep.sound_rate
    assert len(x) == round((240 * fracture.DT + fracture.SOUND_TAIL) * rate)
    assert os.path.isfile(rep.sound_spectrogram)
    times = np.array([t for t, _, _ in rep.sound_impacts])
    assert np.sum(times == 0.0) == 6  # the break strikes every fragment
    later = times[times > 0.0]
    assert len(later) >= 6  # landings and collisions
    # Sound after the break's ringing: some later impact is heard as an onset, louder in the 20 ms
    # after it than in the 20 ms before (which of them depends on the fragments' modes: the
    # database's tets are not bit-reproducible).
    onsets = []
    for t in np.unique(later):
        i = int(t * rate)
        before = np.sqrt(np.mean(x[max(0, i - rate // 50):i] ** 2))
        after = np.sqrt(np.mean(x[i:i + rate // 50] ** 2))
        onsets.append(after / max(before, 1e-300))
    assert max(onsets) > 1.0, onsets
    # The loudest peaks are modes of the fragments (damped frequencies, within two bins).
    modes = np.concatenate([np.asarray(f) for f in rep.sound_frequencies])
    mag = magnitude(x)
    local = np.flatnonzero((mag[1:-1] > mag[:-2]) & (mag[1:-1] >= mag[2:])) + 1
    for k in local[np.argsort(mag[local])[::-1][:5]]:
        assert np.min(np.abs(modes - k * rate / len(x))) <= 2 * rate / len(x)
