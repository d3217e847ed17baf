"""Unit tests of the example helpers: the exact modal integrator, the mode link, PyBullet bodies.

No server needed; everything is checked against closed forms.
"""

import os
import sys

import numpy as np
import pybullet as pb
import pytest
import trimesh

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from examples import bullet_bodies as bb  # noqa: E402
from examples import modal  # noqa: E402


def damped(t, w, z, q0, v0):
    """Closed-form free motion (q, v) of q'' + 2 z w q' + w^2 q = 0."""
    wd = w * np.sqrt(1 - z * z)
    e = np.exp(-z * w * t)
    q = e * (q0 * np.cos(wd * t) + (v0 + z * w * q0) / wd * np.sin(wd * t))
    v = e * (v0 * np.cos(wd * t) - (z * w * v0 + w * w * q0) / wd * np.sin(wd * t))
    return q, v


@pytest.mark.parametrize("dt", [1e-5, 1.0 / 4000, 1.0 / 240])  # from well resolved to 20 periods per step
def test_free_decay_matches_the_analytic_damped_oscillator(dt):
    w = 2 * np.pi * np.array([500.0, 836.0, 5000.0])
    z = np.array([0.0, 0.01, 0.2])
    osc = modal.ModalOscillators(w, z)
    q0, v0 = np.array([1e-3, -2e-4, 5e-5]), np.array([0.3, 0.0, -1.0])
    osc.q, osc.v = q0.copy(), v0.copy()
    for n in range(1, 201):
        osc.step(dt)
        q, v = damped(n * dt, w, z, q0, v0)
        # Exact scheme: only rounding accumulates (relative to the initial amplitude).
        np.testing.assert_allclose(osc.q, q, rtol=0, atol=1e-12 * (np.abs(q0) + np.abs(v0) / w).max() * n)
        np.testing.assert_allclose(osc.v, v, rtol=0, atol=1e-12 * (np.abs(v0) + np.abs(q0) * w).max() * n)
    assert osc.t == pytest.approx(200 * dt)


def test_free_damped_energy_never_increases():
    osc = modal.ModalOscillators(2 * np.pi * np.array([100.0, 370.0]), 0.05)
    osc.impulse([1.0, 0.5])
    e = []
    for _ in range(2000):
        osc.step(1e-4)
        e.append(osc.energy().sum())
    assert np.all(np.diff(e) <= 1e-15 * e[0])
    assert e[-1] < 1e-3 * e[0]


def test_impulse_response_amplitude():
    """J at t=0: q(t) = J / wd exp(-z w t) sin(wd t); the undamped peak is J / w."""
    f, z, J = 200.0, 0.02, 0.7
    w = 2 * np.pi * f
    wd = w * np.sqrt(1 - z * z)
    osc = modal.ModalOscillators([w], z)
    osc.impulse([J])
    dt = 1.0 / (f * 400)
    qs = []
    for _ in range(2000):
        osc.step(dt)
        qs.append(osc.q[0])
    t = dt * np.arange(1, 2001)
    np.testing.assert_allclose(qs, J / wd * np.exp(-z * w * t) * np.sin(wd * t), rtol=0, atol=1e-12 * J / w)
    # First peak at wd t = atan(sqrt(1-z^2)/z), within one sample of it.
    tp = np.arctan(np.sqrt(1 - z * z) / z) / wd
    assert max(qs[:400]) == pytest.approx(J / wd * np.exp(-z * w * tp) * np.sin(wd * tp), rel=1e-5)
    assert max(qs[:400]) == pytest.approx(J / w, rel=0.04)  # light damping: close to J / w


def test_held_force_gives_the_step_response_and_short_pulses_tend_to_the_impulse():
    w, z, g = 2 * np.pi * 50.0, 0.1, 3.0
    osc = modal.ModalOscillators([w], z)
    for _ in range(4000):
        osc.step(1e-3, [g])  # 4 s = 20 decay times: at the static deflection
    assert osc.q[0] == pytest.approx(g / w**2, rel=1e-9)
    assert abs(osc.v[0]) < 1e-9
    # A force J/tau held for tau << period gives (almost) the impulse response.
    J, tau = 0.2, 1e-6
    a, b = modal.ModalOscillators([w], z), modal.ModalOscillators([w], z)
    a.step(tau, [J / tau])
    b.impulse([J])
    b.step(tau)
    a.step(5e-3)
    b.step(5e-3)
    assert a.q[0] == pytest.approx(b.q[0], rel=1e-4)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        modal.ModalOscillators([0.0], 0.01)
    with pytest.raises(ValueError):
        modal.ModalOscillators([10.0], 1.0)
    with pytest.raises(ValueError):
        modal.ModalOscillators([10.0], 0.1).step(-1.0)


def test_linked_modes_reproduce_linear_fields_and_project_forces():
    """Barycentric interpolation is exact for fields linear in x (both tets of a split cube)."""
    tv = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    A = np.random.default_rng(1).normal(size=(2, 3, 3))
    b = np.array([[0.1, 0.2, 0.3], [-0.3, 0.0, 0.5]])
    shapes = np.einsum("kij,pj->kpi", A, tv) + b[:, None, :]
    pts = np.array([[0.1, 0.2, 0.3], [0.5, 0.5, 0.5], [0.25, 0.25, 0.25]])
    lm = modal.LinkedModes(pts, tv, tets, shapes)
    expect = np.einsum("kij,pj->kpi", A, pts) + b[:, None, :]
    np.testing.assert_allclose(lm.shapes, expect, atol=1e-12)
    assert lm.inside.all()
    q = np.array([2.0, -1.0])
    np.testing.assert_allclose(lm.displacement(q), 2.0 * expect[0] - expect[1], atol=1e-12)
    f = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    np.testing.assert_allclose(modal.generalized_force(lm.shapes, f), np.einsum("kcd,cd->k", expect, f))


def _props(vertices, faces, density, rotation, offset):
    """RigidProps of a box mesh placed with ``rotation`` and ``offset`` in its own frame (no service)."""
    from shapedb.geometry import prepare_solid

    v = vertices @ rotation.T + offset
    m = prepare_solid(v, faces).mass
    moments, axes = bb.principal_frame(density * m.inertia)
    return bb.RigidProps(density * m.volume, m.center, density * m.inertia, moments, axes, [(v, faces)]), v


def test_body_inertial_frame_and_mesh_pose_round_trip():
    box = trimesh.creation.box((0.8, 0.3, 0.1))
    R = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])[:3, :3]
    props, v = _props(np.asarray(box.vertices), np.asarray(box.faces), 2400.0, R, np.array([2.0, -1.0, 0.5]))
    cid = pb.connect(pb.DIRECT)
    try:
        place = bb.quat_from_matrix(trimesh.transformations.rotation_matrix(-0.4, [0, 1, 0])[:3, :3])
        body = bb.create_body(props, position=(0.3, 0.2, 1.0), orientation=place, client=cid)
        # PyBullet keeps the local inertial frame in single precision: 1e-6 (m, rad).
        pos, Rw = bb.mesh_pose(body, cid)
        np.testing.assert_allclose(pos, [0.3, 0.2, 1.0], atol=1e-6)
        np.testing.assert_allclose(Rw, bb.matrix_from_quat(place), atol=1e-6)
        mass, com, I = bb.body_inertia_world(body, cid)
        assert mass == pytest.approx(props.mass, rel=1e-12)
        np.testing.assert_allclose(com, props.center @ Rw.T + pos, atol=1e-6)
        np.testing.assert_allclose(I, Rw @ props.inertia @ Rw.T, atol=1e-6 * props.moments[-1])
        # The collision shape sits where the mesh is: a ray down the mesh's centre hits its top face.
        world = bb.to_world(v, body, cid)
        top = world[:, 2].max()
        pb.performCollisionDetection(physicsClientId=cid)
        hit = pb.rayTest(list(com + [0, 0, 5]), list(com - [0, 0, 5]), physicsClientId=cid)[0]
        assert hit[0] == body and hit[3][2] <= top + 1e-6 and hit[3][2] > com[2]
    finally:
        pb.disconnect(cid)


def test_contact_impulses_balance_the_weight_of_a_resting_box():
    box = trimesh.creation.box((0.4, 0.3, 0.1))
    props, _ = _props(np.asarray(box.vertices), np.asarray(box.faces), 1000.0, np.eye(3), np.zeros(3))
    cid = pb.connect(pb.DIRECT)
    try:
        dt = 1.0 / 240
        pb.setGravity(0, 0, -9.81, physicsClientId=cid)
        pb.setTimeStep(dt, physicsClientId=cid)
        ground = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid),
                                    physicsClientId=cid)
        body = bb.create_body(props, position=(0, 0, 0.05), client=cid)
        for _ in range(240):
            pb.stepSimulation(physicsClientId=cid)
        on_box = sum(j for _, j in bb.contact_forces(body, cid, dt))
        on_ground = sum(j for _, j in bb.contact_forces(ground, cid, dt))
        np.testing.assert_allclose(on_box, [0, 0, props.mass * 9.81 * dt], rtol=0, atol=1e-3 * props.mass * 9.81 * dt)
        np.testing.assert_allclose(on_ground, -on_box, atol=1e-12)
        assert all(p[2] == pytest.approx(0.0, abs=2e-3) for p, _ in bb.contact_forces(body, cid, dt))
    finally:
        pb.disconnect(cid)


@pytest.mark.parametrize("shift, scale, iou", [
    ((0.5, 0.0, 0.0), 1.0, 1.0 / 3.0),        # half overlap: 0.5 / (2 - 0.5)
    ((0.25, 0.5, 0.0), 1.0, 0.375 / 1.625),   # 0.75 x 0.5 overlap
    ((0.0, 0.0, 0.0), 0.5, 0.125),            # nested: the small one's volume over the big one's
    ((1.5, 0.0, 0.0), 1.0, 0.0),              # apart
])
def test_convex_iou_of_boxes_is_the_analytic_overlap(shift, scale, iou):
    from examples import fracture

    a = trimesh.creation.box((1.0, 1.0, 1.0)).vertices
    rot = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])[:3, :3]
    b = a * scale + shift
    assert fracture.convex_iou(a @ rot.T, b @ rot.T) == pytest.approx(iou, abs=1e-12)
    assert fracture.convex_volume(b) == pytest.approx(scale**3, rel=1e-12)
