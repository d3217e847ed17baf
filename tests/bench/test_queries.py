"""The evaluation's query sets: real fixtures are closed meshes of the stated genus; held-out fragments."""

import numpy as np
import pytest

from bench.eval_topology import topology
from bench.queries import FRAGMENT_SEED_LIMIT, fracture_solids, fragment_queries, real_mesh_names, real_queries
from builder.shapes import FRAGMENT_PLANS, FRAGMENT_SOLIDS, fracture_solid

REAL_GENUS = {"bunny": 0, "kuka_finger_base": 0, "wsg50_guide": 2, "xarm6_base": 6, "xarm6_link6": 0}
"""From tests/fixtures/meshes/LICENSE.md."""


def test_real_fixtures_are_closed_with_the_stated_genus():
    names = real_mesh_names()
    qs = real_queries(len(names), seed=0)
    assert sorted(q.kind for q in qs) == sorted(REAL_GENUS)
    for q in qs:
        assert topology(q.vertices, q.faces)["genus"] == REAL_GENUS[q.kind], q.kind


def test_sdk_descriptor_genus_agrees_with_the_evaluations():
    from shapedb.geometry import describe

    for q in real_queries(len(real_mesh_names()), seed=0):
        d = describe(q.vertices, q.faces)
        if getattr(d, "genus", None) is None:
            pytest.skip("this SDK's descriptor carries no genus")
        assert d.genus == REAL_GENUS[q.kind] == topology(q.vertices, q.faces)["genus"], q.kind


def test_fragment_queries_are_not_database_fragments():
    # Other slabs and beams than the fragment families break (the ball is the same unit ball) ...
    ext = {k: np.ptp(v, axis=0) for k, (v, _) in fracture_solids().items()}
    for kind in FRAGMENT_SOLIDS:
        if kind != "ball":
            assert not np.allclose(np.ptp(fracture_solid(kind)[0], axis=0), ext[kind]), kind
    # ... and every fracture with other seeds: the presets' are >= 1000, the queries' seed * 10 + solid index.
    assert all(plan[2] >= FRAGMENT_SEED_LIMIT for plans in FRAGMENT_PLANS.values() for plan in plans)
    with pytest.raises(ValueError, match="seed"):
        fragment_queries(1, seed=FRAGMENT_SEED_LIMIT // 10)
    qs = fragment_queries(6, seed=0)
    assert len({q.qid for q in qs}) == 6
    for q in qs:
        t = topology(q.vertices, q.faces)
        assert t["convex"] and t["genus"] == 0
