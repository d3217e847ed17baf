"""PyBullet rigid bodies from the physics a shapedb match returns.

A match gives two things a rigid body needs, both in the query's frame:

* its mass, centre of mass and inertia tensor: the query's *own*
  (``MatchResult.query_mass``, exact integrals over the query's surface at
  unit density, in the query's coordinates), scaled by the density. They do
  not depend on which entry answered;
* its collision pieces: the entry's convex pieces mapped onto the query
  (``MatchResult.physics_in_query_frame``, by default with the affine
  adaptation: the residual axis stretch between entry and query, then T^-1).

PyBullet wants a body whose inertial frame sits at the centre of mass with a
diagonal inertia, so the tensor is diagonalized and the body is created with
``baseInertialFramePosition`` = centre of mass and
``baseInertialFrameOrientation`` = principal axes, relative to the *mesh*
frame (the query's own coordinates). ``basePosition``/``baseOrientation``
place the mesh frame; ``getBasePositionAndOrientation`` reports the inertial
frame, and :func:`mesh_pose` converts back.

Several convex pieces (a CoACD decomposition) become one multibody: the base
carries the first piece and all the mass, every further piece is a link on a
fixed joint with a negligible mass (:data:`LINK_MASS_REL`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb

LINK_MASS_REL = 1e-6
"""Mass of every extra collision piece (fixed link), relative to the body's mass."""


@dataclass(frozen=True)
class RigidProps:
    """Rigid-body data of one matched query, in the query (mesh) frame.

    mass : float [kg]
    center : (3,) centre of mass
    inertia : (3, 3) inertia tensor about the centre of mass [kg m^2]
    moments : (3,) principal moments, ascending
    axes : (3, 3) principal axes as columns, a proper rotation (det +1)
    pieces : list of ((v, 3), (f, 3)) convex collision pieces
    """

    mass: float
    center: np.ndarray
    inertia: np.ndarray
    moments: np.ndarray
    axes: np.ndarray
    pieces: list


def principal_frame(inertia):
    """(moments (3,) ascending, axes (3, 3) columns, det +1) of a symmetric tensor."""
    sym = 0.5 * (np.asarray(inertia, dtype=np.float64) + np.asarray(inertia, dtype=np.float64).T)
    moments, axes = np.linalg.eigh(sym)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return moments, axes


def rigid_props(result, density, adapt="affine"):
    """:class:`RigidProps` of a MatchResult at ``density`` [kg/m^3], and its query-frame Physics.

    Mass, centre and inertia are the query's own (``result.query_mass`` scaled
    by the density); the collision pieces are the entry's, mapped onto the
    query with ``adapt`` (``"affine"`` or ``"similarity"``, see
    ``MatchResult.physics_in_query_frame``), which also gives the returned
    Physics (surface, tets and modes for the deformation scenario).

    Raises
    ------
    ValueError
        If the answer carries no ``query_mass`` (a service older than the
        answers' query mass properties), or the density is not positive.
    """
    if result.query_mass is None:
        raise ValueError("the match carries no query_mass: the query's own mass properties are unknown")
    ph = result.physics_in_query_frame(density, adapt=adapt)
    mass, inertia = result.query_mass.scaled(float(density))
    inertia = np.asarray(inertia, dtype=np.float64)
    moments, axes = principal_frame(inertia)
    center = np.asarray(result.query_mass.center, dtype=np.float64).copy()
    return RigidProps(float(mass), center, inertia, moments, axes, ph.pieces), ph


def quat_from_matrix(R):
    """PyBullet quaternion (x, y, z, w) of a rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([x, y, z, w])
    return tuple(q / np.linalg.norm(q))


def matrix_from_quat(q):
    """Rotation matrix (3, 3) of a PyBullet quaternion (x, y, z, w)."""
    return np.asarray(pb.getMatrixFromQuaternion(q), dtype=np.float64).reshape(3, 3)


def create_body(props, position=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0), *, client,
                linear_velocity=None, angular_velocity=None, friction=0.6, restitution=0.1, rolling_friction=0.0,
                damping=0.04, fixed=False):
    """A PyBullet body with the matched collision pieces, mass and principal inertia.

    position, orientation : pose of the query (mesh) frame in the world
    friction, restitution : Coulomb friction and restitution coefficients
    rolling_friction : PyBullet's rolling and spinning friction [m] (stops rounded
        collision shapes from rocking for ever)
    damping : PyBullet's linear and angular velocity damping [1/s]
    fixed : a static body (mass 0) that keeps the same collision pieces

    Returns
    -------
    int, the body id
    """
    shapes = [pb.createCollisionShape(pb.GEOM_MESH, vertices=np.asarray(v, dtype=np.float64).tolist(),
                                      physicsClientId=client) for v, _ in props.pieces]
    if any(s < 0 for s in shapes):
        raise RuntimeError("PyBullet refused a convex collision piece")
    mass = 0.0 if fixed else props.mass
    n_links = len(shapes) - 1
    body = pb.createMultiBody(
        baseMass=mass, baseCollisionShapeIndex=shapes[0], basePosition=list(position),
        baseOrientation=list(orientation), baseInertialFramePosition=props.center.tolist(),
        baseInertialFrameOrientation=list(quat_from_matrix(props.axes)),
        linkMasses=[0.0 if fixed else LINK_MASS_REL * props.mass] * n_links,
        linkCollisionShapeIndices=shapes[1:], linkVisualShapeIndices=[-1] * n_links,
        linkPositions=[[0, 0, 0]] * n_links, linkOrientations=[[0, 0, 0, 1]] * n_links,
        linkInertialFramePositions=[props.center.tolist()] * n_links,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n_links,
        linkParentIndices=[0] * n_links, linkJointTypes=[pb.JOINT_FIXED] * n_links,
        linkJointAxis=[[0, 0, 1]] * n_links, physicsClientId=client)
    if not fixed:
        pb.changeDynamics(body, -1, localInertiaDiagonal=props.moments.tolist(), physicsClientId=client)
    for link in range(-1, n_links):
        pb.changeDynamics(body, link, lateralFriction=friction, restitution=restitution,
                          rollingFriction=rolling_friction, spinningFriction=rolling_friction,
                          linearDamping=damping, angularDamping=damping, physicsClientId=client)
    if linear_velocity is not None or angular_velocity is not None:
        pb.resetBaseVelocity(body, linearVelocity=list(linear_velocity if linear_velocity is not None else (0, 0, 0)),
                             angularVelocity=list(angular_velocity if angular_velocity is not None else (0, 0, 0)),
                             physicsClientId=client)
    return body


def mesh_pose(body, client):
    """(position (3,), rotation (3, 3)) of the body's query (mesh) frame in the world."""
    com_pos, com_orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    info = pb.getDynamicsInfo(body, -1, physicsClientId=client)
    inv_pos, inv_orn = pb.invertTransform(info[3], info[4])
    pos, orn = pb.multiplyTransforms(com_pos, com_orn, inv_pos, inv_orn)
    return np.asarray(pos), matrix_from_quat(orn)


def to_world(points, body, client):
    """Points (n, 3) of the query (mesh) frame in world coordinates."""
    pos, R = mesh_pose(body, client)
    return np.asarray(points, dtype=np.float64) @ R.T + pos


def to_mesh_frame(points, vectors, body, client):
    """World points (n, 3) and free vectors (n, 3) in the body's query (mesh) frame."""
    pos, R = mesh_pose(body, client)
    return (np.asarray(points, dtype=np.float64) - pos) @ R, np.asarray(vectors, dtype=np.float64) @ R


def body_inertia_world(body, client):
    """(mass, centre of mass (3,), inertia tensor (3, 3)) as PyBullet simulates them, world frame."""
    info = pb.getDynamicsInfo(body, -1, physicsClientId=client)
    com_pos, com_orn = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    R = matrix_from_quat(com_orn)
    return info[0], np.asarray(com_pos), R @ np.diag(info[2]) @ R.T


def speeds(body, client):
    """(|linear velocity| [m/s], |angular velocity| [rad/s]) of a body."""
    lin, ang = pb.getBaseVelocity(body, physicsClientId=client)
    return float(np.linalg.norm(lin)), float(np.linalg.norm(ang))


def contact_forces(body, client, dt):
    """Contact impulses on ``body`` over the last step: list of (world point (3,), impulse (3,)).

    The impulse is (normal force n + both friction forces) x dt, acting on ``body``
    at its own contact point. ``contactNormalOnB`` points from B to A, so the
    force on A is +normal (and +friction) and on B the opposite. All contact
    points are read unfiltered, in the solver's own A/B order: PyBullet's
    ``bodyA=`` filter reports a point flipped to put the body first but leaves
    the friction directions as they were. Points within the contact threshold
    that carried no force are left out.
    """
    out = []
    for c in pb.getContactPoints(physicsClientId=client):
        if body not in (c[1], c[2]):
            continue
        f = c[9] * np.asarray(c[7]) + c[10] * np.asarray(c[11]) + c[12] * np.asarray(c[13])
        if not np.any(f):
            continue
        if c[1] == body:
            out.append((np.asarray(c[5]), f * dt))
        if c[2] == body:
            out.append((np.asarray(c[6]), -f * dt))
    return out
