"""Physics adapted to the query frame agrees with physics computed on the query itself."""

from dataclasses import replace

import msgpack
import numpy as np
import pytest
import trimesh

from shapedb.errors import WireError
from shapedb.geometry import describe, prepare_solid
from shapedb.link import SurfaceLink, link_points
from shapedb.payload import PAYLOAD_FORMAT, Physics, decode_physics, encode_physics
from shapedb.radiation import physics_moments
from tests.conftest import rotation_from_quaternion


def _normalized_box_physics():
    """A box in its normalized frame, with a fan tetrahedralization and a synthetic mode."""
    m = trimesh.creation.box((2.0, 1.0, 0.5))
    d = describe(m.vertices, m.faces, kind="moment")
    T = d.frames[0].T
    v = m.vertices @ T[:3, :3].T + T[:3, 3]
    solid = prepare_solid(v, m.faces)
    tv = np.vstack([solid.vertices, [0.0, 0.0, 0.0]])
    tets = np.c_[np.full(len(solid.faces), len(solid.vertices)), solid.faces].astype(np.int32)
    shapes = np.zeros((1, len(tv), 3), dtype=np.float32)
    shapes[0, :, 0] = 1.0 / np.sqrt(7850.0)  # a unit-mass-normalized x translation of a 1 m^3 steel body
    ph = Physics(entry_id=1, surface_vertices=solid.vertices, surface_faces=solid.faces.astype(np.int32),
                   tet_vertices=tv, tets=tets, volume=1.0, center=np.zeros(3), inertia=solid.mass.inertia,
                   frequencies_hz=np.array([100.0]), eigenvalues=np.array([(2 * np.pi * 100.0) ** 2]),
                   mode_shapes=shapes, material={"name": "steel", "young": 2e11, "poisson": 0.3, "density": 7850.0},
                   pieces=[(solid.vertices, solid.faces.astype(np.int32))],
                   primitives=[{"type": "box", "center": np.zeros(3), "rotation": np.eye(3),
                                "half_extents": np.array([1.0, 0.5, 0.25]) / 1.0}],
                   collision_method="hull", surface_inertia=solid.mass.inertia)
    index, weights, _ = link_points(ph.surface_vertices, ph.tet_vertices, ph.tets)
    link = SurfaceLink(index, weights.astype(np.float32).astype(np.float64))
    return replace(ph, surface_link=link, radiation_moments=physics_moments(ph, link=link))


@pytest.mark.parametrize("scale", [0.1, 1.0, 7.5])
def test_query_frame_matches_direct_computation(scale):
    ph = _normalized_box_physics()
    R = rotation_from_quaternion([0.2, 0.7, -0.1, 0.4])
    shift = np.array([1.0, -2.0, 3.0])
    m = trimesh.creation.box((2.0, 1.0, 0.5))
    qv = (m.vertices @ R.T) * scale + shift
    q = describe(qv, m.faces, kind="moment")
    out = ph.in_query_frame(q.frames[0].T, density=2000.0)
    direct = prepare_solid(qv, m.faces).mass
    assert out.volume == pytest.approx(direct.volume, rel=1e-9)
    assert np.allclose(out.center, direct.center, atol=1e-9 * scale)
    assert np.allclose(out.inertia, 2000.0 * direct.inertia, rtol=0, atol=1e-9 * np.abs(2000 * direct.inertia).max())
    assert out.mass == pytest.approx(2000.0 * direct.volume, rel=1e-9)
    # Frequencies: 1/L at fixed material, sqrt(rho_db/rho) for the other density.
    L = direct.volume ** (1 / 3)
    assert out.frequencies_hz[0] == pytest.approx(100.0 / L * np.sqrt(7850.0 / 2000.0), rel=1e-12)
    # Mass normalization holds in the query frame: lumped check on the uniform translation mode.
    phi = out.mode_shapes[0].astype(np.float64)
    assert float(phi[0] @ phi[0]) * out.mass == pytest.approx(1.0, rel=1e-6)
    # Collision piece lands on the query's surface.
    assert np.allclose(np.sort(out.pieces[0][0], axis=0), np.sort(qv, axis=0), atol=1e-9 * scale)
    assert out.primitives[0]["half_extents"] == pytest.approx(np.array([1.0, 0.5, 0.25]) * L)


def test_encode_decode_round_trip():
    ph = _normalized_box_physics()
    back = decode_physics(msgpack.packb(encode_physics(ph), use_bin_type=True))
    assert np.array_equal(back.tets, ph.tets) and np.array_equal(back.inertia, ph.inertia)
    assert back.primitives[0]["type"] == "box"
    assert np.array_equal(back.surface_link.tets, ph.surface_link.tets)
    assert np.array_equal(back.surface_link.weights, ph.surface_link.weights)  # float32-exact
    for field in ("flux", "first", "square", "center", "radius"):
        assert np.array_equal(getattr(back.radiation_moments, field), getattr(ph.radiation_moments, field))


@pytest.mark.parametrize("version,lacks", [(1, "linear tetrahedra"), (2, "no radiation data"), (99, "unknown"),
                                           (None, "no format")])
def test_an_other_payload_format_is_refused_by_name(version, lacks):
    tree = msgpack.unpackb(msgpack.packb(encode_physics(_normalized_box_physics())))
    if version is None:
        del tree["format"]
    else:
        tree["format"] = version
    with pytest.raises(WireError, match=f"payload format {version!r} \\(.*{lacks}.*format {PAYLOAD_FORMAT}.*rebuild"):
        decode_physics(msgpack.packb(tree))


@pytest.mark.parametrize("field,value", [
    ("tets", {"dtype": "<i4", "shape": [1], "data": bytes(4)}),           # not one per surface vertex
    ("weights", {"dtype": "<f8", "shape": [1, 4], "data": bytes(32)}),   # wrong dtype
    ("range", None),                                                       # a tet index out of range
])
def test_a_malformed_surface_link_is_a_wire_error(field, value):
    tree = msgpack.unpackb(msgpack.packb(encode_physics(_normalized_box_physics())))
    link = tree["modes"]["sound"]["link"]
    if field == "range":
        tets = np.frombuffer(link["tets"]["data"], "<i4").copy()
        tets[0] = 10**6
        link["tets"]["data"] = tets.tobytes()
    else:
        link[field] = value
    with pytest.raises(WireError, match="modes.sound.link"):
        decode_physics(tree)


def test_link_reproduces_points_inside():
    ph = _normalized_box_physics()
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.3, 0.3, size=(50, 3)) * [1.5, 0.7, 0.3]
    idx, w, inside = link_points(pts, ph.tet_vertices, ph.tets)
    assert inside.all() and np.allclose(w.sum(axis=1), 1.0) and (w >= 0).all()
    rebuilt = np.einsum("sk,skd->sd", w, ph.tet_vertices[ph.tets[idx]])
    assert np.allclose(rebuilt, pts, atol=1e-12)


def test_link_outside_point_goes_to_nearest_tet():
    ph = _normalized_box_physics()
    far = np.array([[10.0, 0.0, 0.0]])
    idx, w, inside = link_points(far, ph.tet_vertices, ph.tets)
    assert not inside[0]
    p = w[0] @ ph.tet_vertices[ph.tets[idx[0]]]
    assert p[0] == pytest.approx(ph.tet_vertices[:, 0].max())  # on the box's far face
