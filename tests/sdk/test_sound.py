"""shapedb.sound on a tiny-database entry: spectra, decay rates, superposition, WAV files."""

import math
import os
import shutil
import subprocess
import wave

import numpy as np
import pytest

from shapedb.materials import DampedMaterial, material_by_name
from shapedb.payload import decode_physics
from shapedb.radiation import SoundInputError
from shapedb.sound import (
    modal_impulses,
    physics_material,
    render,
    render_reference,
    sound_model,
    synthesize,
    write_wav,
)
from store.reader import DatabaseReader
from tests.tinydb import tiny_db_path

FS = 44100
LISTENER = np.array([0.4, -0.3, 3.0])


@pytest.fixture(scope="module")
def physics():
    """The first box entry of the tiny database whose 16 modes are 8 Hz apart or more (normalized
    frame, steel): its spectral peaks are resolved by a 1 s FFT."""
    reader = DatabaseReader(tiny_db_path())
    try:
        for entry_id, _ in reader.iter_descriptors():
            if reader.meta(entry_id).get("family") == "box":
                ph = decode_physics(reader.payload_bytes(entry_id))
                if np.min(np.diff(ph.frequencies_hz)) >= 8.0:
                    return ph
    finally:
        reader.close()
    raise AssertionError("the tiny database has no box entry with separated modes")


@pytest.fixture(scope="module")
def steel(physics):
    return sound_model(physics, LISTENER, "steel")


def hit(physics, model, seed=0):
    """One impact on a surface vertex, with its modal impulses."""
    rng = np.random.default_rng(seed)
    point = physics.surface_vertices[rng.integers(len(physics.surface_vertices))][None]
    impulse = rng.normal(size=(1, 3))
    return point, impulse, modal_impulses(model, point, impulse)


def test_frequencies_and_shapes_follow_the_material(physics):
    glass = sound_model(physics, LISTENER, "glass")
    built = physics_material(physics)
    g = material_by_name("glass")
    ratio = math.sqrt((g.young / g.density) / (built.young / built.density))
    np.testing.assert_allclose(glass.frequencies_hz, physics.frequencies_hz * ratio, rtol=1e-14)
    np.testing.assert_allclose(glass.mode_shapes, physics.mode_shapes * math.sqrt(built.density / g.density),
                               rtol=1e-6)
    np.testing.assert_allclose(glass.decay, g.alpha / 2 + g.beta * glass.omega**2 / 2, rtol=1e-14)


def test_modal_impulse_at_a_tet_vertex_is_the_mode_shape_there(steel):
    v = 7
    j = np.array([[0.3, -1.0, 2.0]])
    b = modal_impulses(steel, steel.tet_vertices[v][None], j)
    np.testing.assert_allclose(b[0], steel.mode_shapes[:, v] @ j[0], rtol=1e-9, atol=1e-12)


def test_spectral_peaks_lie_at_the_modal_frequencies(physics, steel):
    point, impulse, b = hit(physics, steel)
    y = render(steel, [0.0], b, 1.0, FS)
    spectrum = np.abs(np.fft.rfft(y * np.hanning(len(y))))
    freqs = np.fft.rfftfreq(len(y), 1 / FS)
    bin_hz = freqs[1]
    fd = steel.omega_d / (2 * np.pi)
    amp = np.abs(b[0] / steel.omega_d * steel.transfer)
    gaps = np.array([np.min(np.abs(np.delete(fd, m) - fd[m])) for m in range(len(fd))])
    strong = np.flatnonzero((amp > 0.02 * amp.max()) & (gaps > 6 * bin_hz))
    assert len(strong) >= 3
    for m in strong:
        window = (freqs > fd[m] - 3 * bin_hz) & (freqs < fd[m] + 3 * bin_hz)
        peak = freqs[window][np.argmax(spectrum[window])]
        assert abs(peak - fd[m]) <= bin_hz
    # and every strong spectral peak is a mode
    local = np.flatnonzero((spectrum[1:-1] > spectrum[:-2]) & (spectrum[1:-1] > spectrum[2:])) + 1
    for i in local[spectrum[local] > 0.1 * spectrum.max()]:
        assert np.min(np.abs(fd - freqs[i])) <= bin_hz


@pytest.mark.parametrize("name", ["steel", "wood"])
def test_each_mode_decays_at_its_damping_rate(physics, name):
    """The RMS over windows of whole periods of one mode's sound decays as exp(-sigma t), sigma =
    alpha / 2 + beta omega^2 / 2 (a log-linear fit over the windows above 1e-4 of the first; a window's
    RMS of a damped sinusoid is exp(-sigma t) times a constant). Not the analytic signal's envelope: a
    mode whose sound starts with a jump gets a slowly falling Hilbert-transform tail that flattens it."""
    model = sound_model(physics, LISTENER, name)
    n = int(FS * 0.5)
    t = np.arange(n) / FS
    for m in range(0, len(model.omega), 3):
        kick = np.zeros((1, len(model.omega)))
        kick[0, m] = 1.0
        y = render(model, [0.0], kick, n / FS, FS)
        period = 2 * np.pi / model.omega_d[m]
        width = max(1, int(np.ceil(0.01 / period))) * period  # whole periods, at least 10 ms
        starts = np.arange(0.02, 0.45 - width, width)
        centres, rms = [], []
        for a in starts:
            w = (t >= a) & (t < a + width)
            centres.append(float(np.mean(t[w])))
            rms.append(float(np.sqrt(np.mean(y[w] ** 2))))
        rms = np.asarray(rms)
        keep = rms > 1e-4 * rms[0]
        assert keep.sum() >= 4, (m, keep.sum())
        slope = np.polyfit(np.asarray(centres)[keep], np.log(rms[keep]), 1)[0]
        mat = material_by_name(name)
        expected = mat.alpha / 2 + mat.beta * model.omega[m] ** 2 / 2
        assert -slope == pytest.approx(expected, rel=0.02, abs=0.05), (m, model.omega[m] / (2 * np.pi))


def test_render_equals_the_direct_reference(physics, steel):
    rng = np.random.default_rng(11)
    idx = rng.integers(len(physics.surface_vertices), size=50)
    points = physics.surface_vertices[idx]
    impulses = rng.normal(size=(50, 3))
    times = rng.uniform(0, 0.3, 50)
    times[:3] = [0.0, 0.1, 0.1 + 0.2 / FS]  # at t = 0, and two in the same sample
    times[3] = 0.5  # after the end: silent
    b = modal_impulses(steel, points, impulses)
    fast = render(steel, times, b, 0.3, FS)
    ref = render_reference(steel, times, b, 0.3, FS)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    assert len(fast) == round(0.3 * FS) and fast.dtype == np.float64


def test_impacts_superpose(physics, steel):
    rng = np.random.default_rng(4)
    points = physics.surface_vertices[rng.integers(len(physics.surface_vertices), size=6)]
    impulses = rng.normal(size=(6, 3))
    times = rng.uniform(0, 0.1, 6)
    both = synthesize(steel, points, impulses, times, 0.2)
    parts = synthesize(steel, points[:3], impulses[:3], times[:3], 0.2) + \
        synthesize(steel, points[3:], impulses[3:], times[3:], 0.2)
    np.testing.assert_allclose(both, parts, atol=1e-10 * np.max(np.abs(both)))
    np.testing.assert_allclose(synthesize(steel, points, 2 * impulses, times, 0.2), 2 * both,
                               atol=1e-10 * np.max(np.abs(both)))


def test_a_later_impact_is_the_earlier_one_delayed(physics, steel):
    point, impulse, b = hit(physics, steel, seed=2)
    d = 1000
    early = render(steel, [0.0], b, 0.1, FS)
    late = render(steel, [d / FS], b, 0.1, FS)
    np.testing.assert_allclose(late[d:], early[:-d], atol=1e-10 * np.max(np.abs(early)))
    assert np.all(late[:d] == 0)


def test_modes_above_nyquist_are_left_out(physics, steel):
    point, impulse, b = hit(physics, steel)
    fs = int(2 * steel.frequencies_hz.min() * 0.9)  # every mode above the Nyquist frequency
    assert np.all(render(steel, [0.0], b, 0.05, fs) == 0)


def test_overdamped_modes_do_not_ring(physics):
    soggy = DampedMaterial("soggy", 2e11, 0.3, 7850.0, alpha=1e5, beta=0.0)
    model = sound_model(physics, LISTENER, soggy)
    assert not model.rings.any()
    point, impulse, b = hit(physics, model)
    assert np.all(render(model, [0.0], b, 0.01, FS) == 0)


def read_wav(path):
    with wave.open(str(path), "rb") as w:
        return (w.getnchannels(), w.getsampwidth(), w.getframerate(),
                np.frombuffer(w.readframes(w.getnframes()), dtype="<i2"))


@pytest.mark.parametrize("rate,duration", [(44100, 1.0), (22050, 0.37)])
def test_wav_files_are_valid(tmp_path, physics, steel, rate, duration):
    point, impulse, b = hit(physics, steel)
    y = render(steel, [0.01], b, duration, rate)
    path = tmp_path / "hit.wav"
    scale = write_wav(path, y, rate)
    channels, width, fr, pcm = read_wav(path)
    assert (channels, width, fr, len(pcm)) == (1, 2, rate, round(duration * rate))
    assert np.max(np.abs(pcm)) == round(32767 * 10 ** (-1 / 20))
    np.testing.assert_allclose(pcm, np.rint(y * scale), atol=0)
    if shutil.which("sox") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("sox is not installed (bash tests/install-test-tools.sh sox) and CI is true")
        pytest.skip("sox is not installed (bash tests/install-test-tools.sh sox): the WAV is not checked by sox")
    info = {flag: subprocess.run(["sox", "--i", flag, str(path)], capture_output=True, text=True, check=True)
            .stdout.strip() for flag in ("-r", "-c", "-b", "-s", "-D", "-e")}
    assert info["-r"] == str(rate) and info["-c"] == "1" and info["-b"] == "16"
    assert int(info["-s"]) == round(duration * rate)
    assert float(info["-D"]) == pytest.approx(round(duration * rate) / rate, abs=1e-3)
    assert "Signed Integer PCM" in info["-e"]


def test_silence_writes_zeros(tmp_path):
    assert write_wav(tmp_path / "s.wav", np.zeros(100), 8000) == 0.0
    assert np.all(read_wav(tmp_path / "s.wav")[3] == 0)


@pytest.mark.parametrize("change", [
    {"times": [-0.1]},
    {"times": [np.nan]},
    {"points": [[np.inf, 0, 0]]},
    {"points": [[0.0, 0.0]]},
    {"impulses": [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]},
    {"impulses": [["a", "b", "c"]]},
    {"duration": 0.0},
    {"duration": -1.0},
    {"duration": 1e-9},
    {"sample_rate": 44100.5},
    {"sample_rate": 0},
    {"sample_rate": True},
])
def test_bad_synthesis_input_is_typed(steel, change):
    args = {"points": [[0.0, 0.0, 0.0]], "impulses": [[1.0, 0.0, 0.0]], "times": [0.0],
            "duration": 0.1, "sample_rate": FS} | change
    with pytest.raises(SoundInputError) as exc:
        synthesize(steel, **args)
    assert exc.value.code == "invalid_sound_input"


def test_bad_model_input_is_typed(physics):
    with pytest.raises(SoundInputError):
        sound_model(physics, [0.0, 0.0, 0.01], "steel")  # inside the body
    with pytest.raises(SoundInputError):
        sound_model(physics, LISTENER, "steel", n_modes=0)
    with pytest.raises(ValueError):
        sound_model(physics, LISTENER, "unobtainium")
    with pytest.raises(SoundInputError):
        write_wav("/tmp/never.wav", np.ones(10), 44100, peak_dbfs=3.0)
