"""Meshes at the edges of float64 through the service and the SDK's adaptation, on a real uvicorn server.

Outside ``[EXTENT_MIN, COORD_MAX]`` the service answers the SDK's typed 422
(``non_finite``, ``degenerate_mesh``) for a mesh body in JSON or msgpack, and
``Client.match`` raises the typed error locally. Inside, near both ends, the
answer and the adaptation (``query_moments``, ``physics_in_query_frame``) run
without a numpy warning, and match the unit-size query scaled analytically:
the same entry and distance, volume ``s^3``, inertia ``s^5``; the adapted
physics (within float32's range for its mode shapes, see below): mass
``s^3``, frequencies ``1/s``, mode shapes ``s^-3/2`` times the unit query's.
"""

from __future__ import annotations

import warnings

import msgpack
import numpy as np
import pytest

from shapedb import Client
from shapedb.errors import DegenerateMeshError, NonFiniteError, RequestRejectedError
from shapedb.geometry.tolerances import COORD_MAX, EXTENT_MIN
from shapedb.wire import encode_array
from tests.conftest import reference_shapes

MSGPACK = "application/msgpack"
REL = 1e-9


@pytest.mark.parametrize("s,code", [(1e300, "non_finite"), (10 * COORD_MAX, "non_finite"),
                                    (1e-300, "degenerate_mesh"), (EXTENT_MIN / 10, "degenerate_mesh")])
def test_mesh_bodies_out_of_range_get_a_typed_422(http, s, code):
    v, f = reference_shapes()["fragment"]
    r = http.post("/v1/match", json={"mesh": {"vertices": (v * s).tolist(), "faces": f.tolist()}},
                  headers={"Accept": "application/json"})
    assert r.status_code == 422 and r.json()["error"]["code"] == code, r.text
    body = msgpack.packb({"mesh": {"vertices": encode_array(v * s), "faces": encode_array(f)}}, use_bin_type=True)
    r = http.post("/v1/match", content=body, headers={"Content-Type": MSGPACK, "Accept": MSGPACK})
    assert r.status_code == 422 and msgpack.unpackb(r.content)["error"]["code"] == code


@pytest.mark.parametrize("local", [True, False])
def test_client_match_out_of_range_raises_the_typed_error(server, local):
    v, f = reference_shapes()["fragment"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Client(server.url) as c:
            if local:
                with pytest.raises(NonFiniteError):
                    c.match(v * 1e300, f)
                with pytest.raises(DegenerateMeshError):
                    c.match(v * 1e-300, f)
            else:  # the server describes it: its typed 422 names the code
                for s, code in ((1e300, "non_finite"), (1e-300, "degenerate_mesh")):
                    with pytest.raises(RequestRejectedError) as info:
                        c.match(v * s, f, local=False)
                    assert (info.value.status, info.value.code) == (422, code)


@pytest.mark.parametrize("s", [COORD_MAX / 10, 1e-30, EXTENT_MIN * 10])
def test_answer_near_the_ends_scales_analytically(server, s):
    v, f = reference_shapes()["l_shape"]
    v = v - v.mean(axis=0)  # coordinates of the size s, whatever s
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Client(server.url) as c:
            ref = c.match(v, f)
            res = c.match(v * s, f)
        moments = res.query_moments
    assert (res.entry_id, res.frame) == (ref.entry_id, ref.frame)
    assert res.distance == pytest.approx(ref.distance, rel=1e-9, abs=1e-12)
    assert res.scale == pytest.approx(ref.scale * s, rel=REL)
    assert res.query_mass.volume == pytest.approx(ref.query_mass.volume * s**3, rel=REL)
    np.testing.assert_allclose(res.query_mass.inertia / s**5, ref.query_mass.inertia, rtol=REL,
                               atol=REL * np.abs(ref.query_mass.inertia).max())
    np.testing.assert_allclose(moments, ref.query_moments, rtol=1e-9)


#: Mass-normalized mode shapes scale as (rho L^3)^(-1/2) and are float32 in the payload: at
#: 2500 kg/m^3 they stay normal float32 numbers for L within about 1e-26..1e24.
@pytest.mark.parametrize("s", [1e20, 1e-20])
@pytest.mark.parametrize("adapt", ["affine", "similarity"])
def test_adaptation_scales_analytically(server, s, adapt):
    v, f = reference_shapes()["l_shape"]
    v = v - v.mean(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with Client(server.url) as c:
            ref = c.match(v, f).physics_in_query_frame(density=2500.0, adapt=adapt)
            ph = c.match(v * s, f).physics_in_query_frame(density=2500.0, adapt=adapt)
    assert ph.mass == pytest.approx(ref.mass * s**3, rel=1e-9)
    np.testing.assert_allclose(ph.frequencies_hz * s, ref.frequencies_hz, rtol=1e-9)
    np.testing.assert_allclose(ph.tet_vertices / s, ref.tet_vertices, rtol=1e-9,
                               atol=1e-9 * np.abs(ref.tet_vertices).max())
    np.testing.assert_allclose(ph.mode_shapes * np.float32(s**1.5), ref.mode_shapes, rtol=1e-5,
                               atol=1e-5 * np.abs(ref.mode_shapes).max())
