"""The evaluation's ground truth and topology terms against analytic references.

References: the converged 1D Timoshenko free-free beam (``tests/builder/analytic.py``),
the exact inertia of a box, the genus of closed surfaces of known topology.
"""

import os

import numpy as np
import pytest
import trimesh

from bench.eval_gt_check import beam_case, beam_errors
from bench.eval_topology import genus, topology
from bench.ground_truth import GTCache, GTSettings, exact_mass, ground_truth, level_key, mesh_digest
from builder.materials import STEEL
from tests.conftest import rotation_from_quaternion

BEAM_LEVELS = (0.06, 0.045, 0.035)
BEAM_REL_TOL = 0.01
"""P2 on these meshes: within 0.2 % of Timoshenko (measured); 1 % is the evaluation's convergence tolerance."""
BEAM_AGREEMENT = {10: 0.02, 20: 0.01}
"""Bound on the relative disagreement of the last two levels (the evaluation's tolerance is 1 %)."""
INERTIA_REL_TOL = 1e-12


def test_settings_refuse_the_builders_resolution():
    with pytest.raises(ValueError, match="finer than the builder"):
        GTSettings(levels=(0.1, 0.05))
    with pytest.raises(ValueError, match="finer than the builder"):
        GTSettings(levels=(0.05, 0.04), builder_edge_length_fac=0.04)
    with pytest.raises(ValueError, match="decrease"):
        GTSettings(levels=(0.05, 0.07))
    with pytest.raises(ValueError, match="at least 2"):
        GTSettings(levels=(0.05,))


def test_exact_inertia_of_a_posed_box():
    a, b, c = 2.0, 0.6, 0.3
    R = rotation_from_quaternion((0.3, -0.5, 0.2, 0.7))
    shift = np.array([3.0, -1.0, 2.0])
    m = trimesh.creation.box((a, b, c))
    v = np.asarray(m.vertices) @ R.T + shift
    got = exact_mass(v, m.faces, STEEL.density)
    mass = STEEL.density * a * b * c
    ref = R @ np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12.0 @ R.T
    assert got["mass"] == pytest.approx(mass, rel=INERTIA_REL_TOL)
    np.testing.assert_allclose(got["center"], shift, atol=1e-12)
    assert np.linalg.norm(got["inertia"] - ref) / np.linalg.norm(ref) < INERTIA_REL_TOL


@pytest.mark.parametrize("slenderness", [10, 20])
def test_beam_ground_truth_converges_to_timoshenko(slenderness, tmp_path):
    v, f, ref = beam_case(slenderness)
    g = ground_truth("beam", v, f, GTSettings(levels=BEAM_LEVELS), GTCache(str(tmp_path)))
    assert g.ok, g.reason
    # The torsion mode (5th) converges slowest: measured 0.4-1.0 % between the last two levels at
    # L/h = 10 (fTetWild is not reproducible), 0.3-0.5 % at L/h = 20.
    assert g.disagreement < BEAM_AGREEMENT[slenderness], g.reason
    assert all(r["fac"] < 0.1 for r in g.levels)
    err = beam_errors(g.freqs, ref)
    assert np.all(np.abs(err) < BEAM_REL_TOL), err


def test_p1_on_the_same_meshes_is_not_converged_to_timoshenko(tmp_path):
    """The reference can fail: linear tets on these meshes lock in bending (tens of percent high)."""
    v, f, ref = beam_case(10)
    g = ground_truth("beam", v, f, GTSettings(levels=BEAM_LEVELS, order=1), GTCache(str(tmp_path)))
    assert np.all(beam_errors(g.freqs, ref) > 5 * BEAM_REL_TOL)


def test_unconverged_is_reported_after_one_refinement(tmp_path):
    v, f, _ = beam_case(20)
    g = ground_truth("beam", v, f, GTSettings(levels=BEAM_LEVELS, tol=1e-9), GTCache(str(tmp_path)))
    assert g.ok and not g.converged
    assert "unconverged" in g.reason
    assert [r["fac"] for r in g.levels] == list(BEAM_LEVELS)


def test_cache_resumes_at_the_first_missing_level(tmp_path):
    v, f, _ = beam_case(20)
    settings = GTSettings(levels=BEAM_LEVELS)
    cache = GTCache(str(tmp_path))
    first = ground_truth("beam", v, f, settings, cache)
    assert first.seconds > 0
    again = ground_truth("beam", v, f, settings, cache)
    assert again.seconds == 0.0
    np.testing.assert_array_equal(again.freqs, first.freqs)
    finest = level_key(mesh_digest(v, f), settings, first.levels[-1]["fac"])
    os.remove(os.path.join(str(tmp_path), finest[:2], finest + ".json"))
    resumed = ground_truth("beam", v, f, settings, cache)
    assert 0 < resumed.seconds
    assert resumed.levels[0] == first.levels[0]  # the coarse level came from the cache


def test_genus_and_convexity():
    sphere = trimesh.creation.icosphere(2)
    torus = trimesh.creation.torus(1.0, 0.3)
    assert topology(sphere.vertices, sphere.faces) == {"genus": 0, "convexity": pytest.approx(1.0), "convex": True}
    t = topology(torus.vertices, torus.faces)
    assert t["genus"] == 1 and not t["convex"]
    # Two disjoint tori: chi = 0 over 2 components -> total genus 2.
    v2 = np.vstack([torus.vertices, torus.vertices + 5.0])
    f2 = np.vstack([torus.faces, torus.faces + len(torus.vertices)])
    assert genus(v2, f2) == 2
    # Duplicated vertices (an STL-like triangle soup) are merged first.
    soup = sphere.vertices[sphere.faces].reshape(-1, 3)
    assert genus(soup, np.arange(len(soup)).reshape(-1, 3)) == 0
    with pytest.raises(ValueError, match="closed"):
        genus(sphere.vertices, sphere.faces[1:])
