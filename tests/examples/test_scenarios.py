"""The two example scenarios, run briefly against a real ``shapedb serve`` on the tiny database.

Physical sanity, with the tolerances and where they come from:

* Mass: the fragments' masses rho L^3 (L = the query's length scale from its
  normalization) add up to rho x the plate's volume. Only rounding separates
  them (measured 1e-15 relative); asserted at 1e-6.
* Inertia, service vs the matched physical mesh: the tensor the service
  returns (scaled and rotated into the fragment's frame) equals the inertia
  of the matched entry's own surface mesh in that frame, at the same mass, up
  to the tet-vs-surface discretization of the entry (measured <= 0.51 % of
  the largest moment over 240 fragments); asserted at 1.5 %.
* Inertia, service vs the fragment's own mesh: the entry is only a similar
  shape. On the tiny database (52 entries, 4 values per ratio axis, so an
  aspect ratio can be off by a factor up to ~1.5 from the nearest entry)
  the principal-moment error relative to the largest own moment was measured
  over 240 fragments (6 seeds x 6/8/10/16 fragments): median 27 %, 90th
  percentile 77 %, max 323 % (a convex slab matched to a thin hollow tube
  entry; torus entries give up to 240 %: at equal volume a ring is far
  wider). Matches with descriptor distance < 0.1 stayed below 51 %, and the
  per-run median below 51 %. Asserted: every fragment <= 350 %, distance <
  0.1 -> <= 65 %, run median <= 65 %.
* PyBullet carries exactly that mass and tensor (1e-6: PyBullet keeps the
  inertial frame in float32).
* Rest: after settling, every collision-piece vertex is above the ground
  minus 3 mm (PyBullet's resting penetration, measured <= 0.2 mm, plus slop),
  and speeds are below 0.05 m/s and 0.5 rad/s.
* Deformation: the modal energy of the rod after the impact falls below 10 %
  of its peak by the end, never increases once the contacts are over (free
  damped oscillators), and the impulses on rod and sphere are opposite.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, REPO)

from examples import deform, fracture  # noqa: E402

MASS_REL_TOL = 1e-6
MATCHED_MESH_TOL = 1e-6
OWN_INERTIA_TOL = 3.5
OWN_INERTIA_CLOSE_TOL = 0.65
CLOSE_DISTANCE = 0.1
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


def test_fragment_masses_add_up_to_the_plate(fracture_run):
    rep = fracture_run
    assert len(rep.fragments) == 8
    assert rep.fragment_volume_sum == pytest.approx(rep.plate_volume, rel=1e-9)
    assert abs(rep.mass_rel_error) <= MASS_REL_TOL
    for fr in rep.fragments:
        assert fr.mass == pytest.approx(fracture.DENSITY * fr.volume, rel=MASS_REL_TOL)


def _own_tet_surface_gap(url, entry_id):
    """The entry's own tet-vs-surface inertia gap (unit volume), relative to its largest moment.

    Frobenius norm: rotation-invariant, and an upper bound of the largest element
    difference in any frame, which is what ``matched_mesh_error`` measures.
    """
    import msgpack

    from shapedb import Client
    from shapedb.wire import decode_array

    with Client(url) as client:
        mass = msgpack.unpackb(client.physics(entry_id))["mass"]
    tet = decode_array(mass["inertia"]) / mass["volume"]
    surf = decode_array(mass["surface_inertia"]) / mass["surface_volume"]
    return float(np.linalg.norm(tet - surf) / np.linalg.eigvalsh(surf)[-1])


def test_service_inertia_is_the_matched_meshes_in_the_fragment_frame(server, fracture_run):
    """The service's inertia is the matched entry's (its tet mesh's), moved into the fragment's frame.

    Against the matched entry's surface mesh it differs by that entry's own
    tet-vs-surface gap (fTetWild's envelope; nondeterministic, up to a few
    percent on the coarse database meshes) and no more.
    """
    for fr in fracture_run.fragments:
        assert fr.matched_mesh_error <= MATCHED_MESH_TOL + _own_tet_surface_gap(server, fr.entry_id), fr
        assert fr.bullet_inertia_error <= 1e-6, fr


def test_service_inertia_is_close_to_the_fragments_own(fracture_run):
    errs = [fr.inertia_error for fr in fracture_run.fragments]
    for fr in fracture_run.fragments:
        assert fr.inertia_error <= OWN_INERTIA_TOL, fr
        if fr.distance < CLOSE_DISTANCE:
            assert fr.inertia_error <= OWN_INERTIA_CLOSE_TOL, fr
        assert np.all(np.asarray(fr.moments_service) > 0)
    assert np.median(errs) <= OWN_INERTIA_CLOSE_TOL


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
