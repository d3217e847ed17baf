"""The two example scenarios, run briefly against a real ``shapedb serve`` on the tiny database.

Physical sanity, with the tolerances and where they come from:

* Mass: the fragments' masses (rho x each fragment's own volume, from the
  answer's ``query_mass``) add up to rho x the plate's volume. Only rounding
  separates them (measured 1e-15 relative); asserted at 1e-6. The adapted
  payload's mass rho L^3 (L = ``MatchResult.scale``) is the same to rounding.
* Inertia: the simulated centre of mass and inertia tensor are the
  fragment's own (``query_mass``), so they equal trimesh's mass properties
  of the fragment's mesh (an independent integration) to rounding: measured
  at most 4.7e-15 relative to the largest moment (centre: 9e-16 of L, mass:
  5e-16) over 240 fragments (6 seeds x 6/8/10/16 fragments); asserted at
  1e-9. For comparison, the adapted entry's own tet inertia would be off by
  7.8 % at the median fragment (p90 63 %), the similarity-mapped entry's by
  26 % (p90 63 %). PyBullet carries that mass and
  tensor to 1e-6 (it keeps the inertial frame in float32).
* Collision pieces: the adapted entry's convex pieces in the fragment's
  frame. Every genus-0 family of the presets is convex and the adaptation
  keeps the volume, so the convex hull of the pieces has the fragment's
  volume: measured within 4.7e-15 relative over the same 240 fragments;
  asserted at 1e-9. Its IoU with the fragment (both convex, exact half-space
  intersection) measures how alike the shapes are on the tiny database (4
  values per ratio axis): min 0.42, median 0.68, p90 0.83 (similarity only:
  median 0.63; 138 of the 240 stretches were applied, 102 were beyond the
  adaptation's guard, a factor 1.3). Asserted: IoU >= 0.35 for every
  fragment, median >= 0.6, and the median not below the similarity's.
* Topology: a convex fragment (genus 0) is never answered by a holed entry:
  over those 240 fragments no matched entry's family is torus or tube, and
  every adapted surface has genus 0.
* Rest: after settling, every collision-piece vertex is above the ground
  minus 3 mm (PyBullet's resting penetration, measured <= 0.2 mm, plus slop),
  and speeds are below 0.05 m/s and 0.5 rad/s.
* Deformation: the modal energy of the rod after the impact falls below 10 %
  of its peak by the end, never increases once the contacts are over (free
  damped oscillators), and the impulses on rod and sphere are opposite.

Measured with ``.venv/bin/python -m pytest -q tests/examples`` on a 2-core
machine against ``data/tiny`` (affine adaptation, the default).
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
import trimesh

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, REPO)

from examples import bullet_bodies as bb  # noqa: E402
from examples import deform, fracture  # noqa: E402

MASS_REL_TOL = 1e-6
OWN_INERTIA_TOL = 1e-9
BULLET_TOL = 1e-6
HULL_VOLUME_TOL = 1e-9
HULL_IOU_MIN = 0.35
HULL_IOU_MEDIAN_MIN = 0.6
HOLED_FAMILIES = ("torus", "tube")
SEEDS = range(6)
FRAGMENT_COUNTS = (6, 8, 10, 16)
GROUND_TOL = 3e-3


@pytest.fixture(scope="module")
def server():
    """URL of a ``shapedb serve`` subprocess on the tiny database (stopped at the end)."""
    from pathlib import Path

    from tests.liveserver import Server
    from tests.tinydb import tiny_db_path

    db = Path(tiny_db_path())
    with Server(db, db_root=db.parent, token=None) as srv:
        yield srv.url


@pytest.fixture(scope="module")
def fracture_run(server, tmp_path_factory):
    out = tmp_path_factory.mktemp("fracture")
    return fracture.run(server, str(out), n_fragments=8, steps=720, seed=1, frames=3, size=(160, 120), quiet=True)


def own_mass(vertices, faces):
    """(volume, centre (3,), inertia (3, 3)) of a closed mesh at unit density, by trimesh."""
    m = trimesh.Trimesh(vertices, faces, process=False)
    return float(m.volume), np.asarray(m.center_mass), np.asarray(m.moment_inertia)


@pytest.fixture(scope="module")
def many_fragments(server):
    """For 240 fragments (SEEDS x FRAGMENT_COUNTS): (vertices, faces, MatchResult, entry family)."""
    from shapedb.client import Client

    out = []
    with Client(server) as client:
        for seed in SEEDS:
            for n in FRAGMENT_COUNTS:
                frags = fracture.break_plate(n, seed)
                results, _, _ = fracture.lookup(client, frags)
                metas = fracture.entry_meta(client, [r.entry_id for r in results])
                out.extend((v, f, r, metas[int(r.entry_id)][1]) for (v, f), r in zip(frags, results))
    return out


def test_fragment_masses_add_up_to_the_plate(fracture_run):
    rep = fracture_run
    assert len(rep.fragments) == 8
    assert rep.fragment_volume_sum == pytest.approx(rep.plate_volume, rel=1e-9)
    assert abs(rep.mass_rel_error) <= MASS_REL_TOL
    for fr in rep.fragments:
        assert fr.mass == pytest.approx(fracture.DENSITY * fr.volume, rel=MASS_REL_TOL)
        assert fr.mass_payload == pytest.approx(fr.mass, rel=MASS_REL_TOL)


def test_rigid_bodies_carry_the_fragments_own_mass_properties(fracture_run):
    """The scenario's bodies: own inertia and centre (vs the SDK's own integration), and PyBullet keeps them."""
    for fr in fracture_run.fragments:
        assert fr.inertia_error <= OWN_INERTIA_TOL, fr
        assert fr.center_error <= OWN_INERTIA_TOL, fr
        assert fr.bullet_inertia_error <= BULLET_TOL, fr
        assert np.all(np.asarray(fr.moments_simulated) > 0)


def test_rigid_props_equal_trimesh_on_every_fragment(many_fragments):
    for v, f, res, _ in many_fragments:
        p, _ = bb.rigid_props(res, fracture.DENSITY)
        vol, center, inertia = own_mass(v, f)
        big = np.linalg.eigvalsh(inertia)[-1] * fracture.DENSITY
        assert p.mass == pytest.approx(fracture.DENSITY * vol, rel=OWN_INERTIA_TOL)
        assert np.linalg.norm(p.center - center) <= OWN_INERTIA_TOL * np.cbrt(vol)
        assert np.max(np.abs(p.inertia - fracture.DENSITY * inertia)) <= OWN_INERTIA_TOL * big
        # The principal frame reproduces the tensor (what PyBullet is given).
        np.testing.assert_allclose(p.axes @ np.diag(p.moments) @ p.axes.T, p.inertia, rtol=0, atol=1e-12 * big)
        assert np.linalg.det(p.axes) == pytest.approx(1.0, abs=1e-12)


def test_no_convex_fragment_is_answered_by_a_holed_entry(many_fragments):
    from shapedb.geometry import surface_topology

    families = [fam for *_, fam in many_fragments]
    assert all(families), "every entry's metadata names its family"
    assert not [fam for fam in families if fam in HOLED_FAMILIES]
    for _, _, res, _ in many_fragments:
        ph = res.physics_in_query_frame(fracture.DENSITY)
        assert surface_topology(ph.surface_faces, len(ph.surface_vertices))[1] == 0


def test_adapted_collision_pieces_cover_the_fragment(many_fragments, fracture_run):
    ious, ious_similarity = [], []
    for v, f, res, _ in many_fragments:
        p, _ = bb.rigid_props(res, fracture.DENSITY)
        pts = np.vstack([pv for pv, _ in p.pieces])
        vol = own_mass(v, f)[0]
        ratio = fracture.convex_volume(pts) / vol
        iou = fracture.convex_iou(pts, v)
        assert abs(ratio - 1.0) <= HULL_VOLUME_TOL, (ratio, res.entry_id)
        assert iou >= HULL_IOU_MIN, (iou, res.entry_id)
        ious.append(iou)
        similarity = bb.rigid_props(res, fracture.DENSITY, adapt="similarity")[0]
        ious_similarity.append(fracture.convex_iou(np.vstack([pv for pv, _ in similarity.pieces]), v))
    assert np.median(ious) >= HULL_IOU_MEDIAN_MIN
    assert np.median(ious) >= np.median(ious_similarity)
    for fr in fracture_run.fragments:
        assert abs(fr.hull_volume_ratio - 1.0) <= HULL_VOLUME_TOL, fr
        assert fr.hull_iou >= HULL_IOU_MIN, fr


def test_fragments_come_to_rest_above_the_ground(fracture_run):
    for fr in fracture_run.fragments:
        assert fr.min_z_collision >= -GROUND_TOL, fr
        assert fr.speed < fracture.REST_SPEED, fr
        assert fr.spin < fracture.REST_SPIN, fr


def test_fracture_writes_frames_gif_and_figure8(fracture_run):
    rep = fracture_run
    assert len(rep.frames) >= 3 and all(os.path.getsize(p) > 0 for p in rep.frames)
    assert os.path.getsize(rep.gif) > 0 and os.path.getsize(rep.figure8) > 0
    assert rep.lookup_ms_per_fragment > 0


@pytest.fixture(scope="module")
def deform_run(server, tmp_path_factory):
    out = tmp_path_factory.mktemp("deform")
    return deform.run(server, str(out), steps=240, size=(160, 110), coarse_every=120, slow_motion=3, quiet=True)


def test_rod_vibration_decays_after_the_impact(deform_run):
    rep = deform_run
    assert 0 <= rep.first_contact_step <= rep.last_contact_step < rep.steps - 1
    e = np.asarray(rep.energy)
    peak = e.max()
    assert peak > 0
    assert e[-1] < 0.1 * peak
    after = e[rep.last_contact_step + 1:]
    assert np.all(np.diff(after) <= 1e-12 * peak)


def test_contact_impulses_are_opposite_and_both_bodies_vibrate(deform_run):
    rod, sphere = deform_run.bodies
    assert rod.impulse > 0
    assert rod.impulse == pytest.approx(sphere.impulse, rel=1e-9)
    assert rod.peak_energy > 0 and sphere.peak_energy > 0
    assert rod.max_displacement > 0
    assert min(rod.frequencies_hz) > 0 and min(sphere.frequencies_hz) > 0
    assert os.path.getsize(deform_run.gif) > 0
