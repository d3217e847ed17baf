"""The affine adaptation's topology guard through the service and the SDK client, on a real server.

References: the query's genus from its own descriptor (``shapedb.geometry.describe``), the entry's
from the genus of its stored surface (``shapedb.adapt.entry_genus`` of the raw payload), and the
adaptation the SDK computes itself from the same answer (one implementation, used by both).
"""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
import trimesh
from support import post_msgpack

from service.indexes import build_indexes
from shapedb import Client
from shapedb.adapt import entry_genus
from shapedb.geometry import describe
from shapedb.payload import decode_physics
from shapedb.wire import decode_array
from store import DatabaseReader
from tests.conftest import reference_shapes
from tests.tinydb import tiny_db_path


def shapes():
    """Named (vertices, faces): the reference shapes (genus 0, the torus 1) and a thick torus."""
    out = dict(reference_shapes())
    thick = trimesh.creation.torus(1.0, 0.6)
    out["thick_torus"] = (thick.vertices, thick.faces)
    return out


@pytest.mark.parametrize("name", sorted(shapes()))
def test_the_service_declines_a_stretch_across_genera(server, name):
    v, f = shapes()[name]
    genus = describe(v, f).genus
    with Client(server.url) as c:
        res = c.match(v, f)
    assert res.query_genus == genus
    ad = res.physics_in_query_frame().adaptation
    own = entry_genus(res.physics)
    guarded = not (ad.too_large or ad.too_far)
    assert ad.topology_mismatch == (guarded and own != genus)
    if ad.topology_mismatch:
        assert not ad.applied


def test_client_and_service_adapt_alike(server, http):
    """The server's frame=query adaptation (the query's genus from the mesh it describes) equals the
    SDK's own from the same answer (the genus from the descriptor the client computed)."""
    stretched = 0
    for name, (v, f) in sorted(shapes().items()):
        with Client(server.url) as c:
            res = c.match(v, f)
        r = post_msgpack(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "frame": "query"})
        assert r.status_code == 200, r.content[:200]
        physics = msgpack.unpackb(r.content)["physics"]
        served = physics["adaptation"]
        mine = res.physics_in_query_frame()
        own = mine.adaptation.as_dict()
        assert set(served) == set(own), name
        for key, value in own.items():
            assert served[key] == (pytest.approx(value, rel=1e-9) if isinstance(value, list) else value), (name, key)
        # The served physics carries the radiation moments, a stretched answer's computed for it
        # (up to each mode's sign, which is arbitrary).
        moments = mine.with_radiation_moments().radiation_moments
        sound = physics["modes"]["sound"]
        for key in ("flux", "square"):
            want = np.abs(getattr(moments, key))
            np.testing.assert_allclose(np.abs(decode_array(sound[key], key)), want, rtol=0,
                                       atol=1e-9 * want.max(), err_msg=f"{name} {key}")
        stretched += served["applied"]
    assert stretched >= 2


def test_the_index_holds_each_entrys_surface_genus():
    """The genus the service's index holds per row (and hands to the topology guard) is the genus of
    the entry's stored surface (shapedb.adapt.entry_genus of its payload)."""
    reader = DatabaseReader(tiny_db_path())
    try:
        indexes = build_indexes(reader)
        own = {}
        for vi in indexes.values():
            for row, eid in enumerate(vi.row_ids.tolist()):
                if eid not in own:
                    own[eid] = entry_genus(decode_physics(reader.payload_bytes(eid)))
                assert vi.genus_of(row) == own[eid], (vi.variant, eid)
        assert {1, 0} <= set(own.values())  # the tiny database holds a torus
        assert len({id(vi.genus) for vi in indexes.values()}) == 1  # one array for the variants
    finally:
        reader.close()


def test_a_mesh_the_server_describes_has_no_client_genus(server):
    v, f = reference_shapes()["torus"]
    with Client(server.url) as c:
        res = c.match(v, f, local=False)
    assert res.query_genus is None
    assert not res.physics_in_query_frame().adaptation.topology_mismatch
    assert entry_genus(decode_physics(res.physics_blob)) is not None
