"""GET /v1/entries/{id}/sound on a real uvicorn server (the tiny database).

The reference for the pitch is independent of the synthesis: the entry's stored frequencies
(unit volume, build material) scaled by 1/size and by sqrt((E/rho) / (E_build/rho_build)) for
the requested material; the WAV's strongest spectral peak must lie within one FFT bin of one
of them.
"""

from __future__ import annotations

import io
import wave

import numpy as np
import pytest
from support import Server, make_root

from shapedb.materials import MATERIALS
from shapedb.payload import decode_physics
from store import DatabaseReader


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root, db = make_root(tmp_path_factory.mktemp("sound"))
    r = DatabaseReader(str(db))
    ids = [i for i, _ in r.iter_descriptors()]
    r.close()
    with Server(db, root) as s:
        yield s, db, ids


def stored_physics(db, entry_id):
    r = DatabaseReader(str(db))
    try:
        return decode_physics(r.payload_bytes(entry_id))
    finally:
        r.close()


def read_wav(body: bytes):
    with wave.open(io.BytesIO(body), "rb") as w:
        assert (w.getnchannels(), w.getsampwidth()) == (1, 2)
        return w.getframerate(), np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float64)


@pytest.mark.parametrize("material,size", [("glass", 0.1), ("steel", 0.05), ("wood", 0.3)])
def test_sound_is_a_wav_at_the_entrys_scaled_frequencies(served, material, size):
    server, db, ids = served
    entry_id = ids[len(ids) // 3]
    duration, rate = 0.5, 44100
    with server.client() as http:
        r = http.get(f"/v1/entries/{entry_id}/sound",
                     params={"material": material, "size": size, "duration": duration, "rate": rate})
    assert r.status_code == 200 and r.headers["content-type"] == "audio/wav"
    fs, x = read_wav(r.content)
    assert fs == rate and len(x) == round(duration * rate) and np.max(np.abs(x)) > 1000
    ph = stored_physics(db, entry_id)
    built, mat = ph.material, MATERIALS[material]
    factor = np.sqrt((mat.young / mat.density) / (built["young"] / built["density"])) / size
    expected = ph.frequencies_hz * factor
    expected = expected[expected < rate / 2]
    assert len(expected) > 0
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    freqs = np.fft.rfftfreq(len(x), 1.0 / rate)
    peak = freqs[int(np.argmax(spectrum))]
    assert np.min(np.abs(expected - peak)) <= freqs[1], (peak, expected[:6])


def test_sound_refusals(served):
    server, _, ids = served
    with server.client() as http:
        unknown = http.get(f"/v1/entries/{ids[0]}/sound", params={"material": "cheese"})
        assert unknown.status_code == 422 and unknown.json()["error"]["code"] == "unknown_material"
        long = http.get(f"/v1/entries/{ids[0]}/sound", params={"duration": 60, "rate": 192000})
        assert long.status_code == 422 and long.json()["error"]["code"] == "invalid_request"
        assert "over the limit" in long.json()["error"]["message"]
        for params in ({"size": 0}, {"size": -1}, {"rate": 100}, {"duration": "x"}):
            bad = http.get(f"/v1/entries/{ids[0]}/sound", params=params)
            assert bad.status_code == 422, params
        missing = http.get(f"/v1/entries/{max(ids) + 1000}/sound")
        assert missing.status_code == 404
