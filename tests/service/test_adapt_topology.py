"""The affine adaptation's topology guard through the service and the SDK client, on a real server.

References: the query's genus from its own descriptor (``shapedb.geometry.describe``), the entry's
from the genus of its stored surface (``shapedb.adapt.entry_genus`` of the raw payload), and the
adaptation the SDK computes itself from the same answer (one implementation, used by both).
"""

from __future__ import annotations

import msgpack
import pytest
import trimesh
from support import post_msgpack

from shapedb import Client
from shapedb.adapt import entry_genus
from shapedb.geometry import describe
from shapedb.payload import decode_physics
from tests.conftest import reference_shapes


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
    for name, (v, f) in sorted(shapes().items()):
        with Client(server.url) as c:
            res = c.match(v, f)
        r = post_msgpack(http, {"mesh": {"vertices": v.tolist(), "faces": f.tolist()}, "frame": "query"})
        assert r.status_code == 200, r.content[:200]
        served = msgpack.unpackb(r.content)["physics"]["adaptation"]
        own = res.physics_in_query_frame().adaptation.as_dict()
        assert set(served) == set(own), name
        for key, value in own.items():
            assert served[key] == (pytest.approx(value, rel=1e-9) if isinstance(value, list) else value), (name, key)


def test_a_mesh_the_server_describes_has_no_client_genus(server):
    v, f = reference_shapes()["torus"]
    with Client(server.url) as c:
        res = c.match(v, f, local=False)
    assert res.query_genus is None
    assert not res.physics_in_query_frame().adaptation.topology_mismatch
    assert entry_genus(decode_physics(res.physics_blob)) is not None
