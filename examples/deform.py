"""Scenario 2 (paper, figure 10): a rigid rod thrown against a rigid sphere, enriched with modes.

A steel rod (box, 1.0 x 0.1 x 0.1 m, finely tessellated) and a steel sphere
(radius 0.25 m) retrieve their physics from a running shapedb service (one
batch request): mass, centre of mass and inertia are each query's own
(``MatchResult.query_mass``); the collision shape and the elastic modes
(frequencies and mass-normalized shapes) are the entry's, adapted onto the
query and expressed in its frame (``MatchResult.physics_in_query_frame``,
affine: the residual axis stretch, then T^-1). In weightlessness, PyBullet simulates the rigid
impact; every step, the contact forces PyBullet applied (normal + friction,
``getContactPoints``) at their contact points drive the modes:

    q_i'' + 2 zeta w_i q_i' + w_i^2 q_i = phi_i(x_c) . f(t)

with phi_i(x_c) interpolated through the barycentric link of the contact
point into the matched tet mesh and f held constant over the step; the
oscillators are integrated exactly (``examples.modal.ModalOscillators``).
Each body's surface is deformed through the barycentric link of its vertices
(eq. 7), u(x) = sum_k w_k sum_i q_i phi_i(node_k), exaggerated for
visibility, and rendered with TinyRenderer: frames every step (slow motion)
while the vibration is strongest, then sparser.

The rigid step must resolve the contact well below the rod's first period
(about 2 ms: 502 Hz on the tiny database): the default is 1/4000 s.

Usage::

    python examples/deform.py --url http://127.0.0.1:8000 --out out/deform [--steps 480] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pybullet as pb

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from examples import bullet_bodies as bb  # noqa: E402
from examples import modal, render  # noqa: E402
from shapedb.client import Client  # noqa: E402

DENSITY = 7850.0
"""kg/m^3, steel (the database's own material: frequencies are not rescaled)."""
ROD = (1.0, 0.1, 0.1)
"""Rod extents [m] (a box: the family of the paper's beam)."""
ROD_EDGE = 0.025
"""Longest edge of the rod's surface triangles [m] (fine enough to show bending)."""
SPHERE_RADIUS = 0.25
ROD_SPEED = 4.0
"""Throw speed [m/s]."""
HIT_OFFSET = 0.3
"""The rod hits the sphere this far [m] from its own centre (off-centre: bending and spin)."""
GAP = 0.012
"""Initial gap between rod and sphere [m]."""
DAMPING = 0.01
"""Modal damping ratio zeta of every mode."""
DT = 1.0 / 4000.0
"""Rigid (and modal) time step [s]."""
EXAGGERATION_REL = 0.06
"""Displayed deformation: the largest displacement over the run is scaled to this fraction of the body's size."""
SLOW_MOTION_STEPS = 48
"""After the first contact, this many consecutive steps are rendered (one frame per step)."""


@dataclass
class BodyReport:
    name: str
    entry_id: int
    entry_name: str
    distance: float
    mass: float
    frequencies_hz: list
    impulse: float = 0.0            # total |contact impulse| received [N s]
    peak_energy: float = 0.0        # peak modal energy [J]
    end_energy: float = 0.0         # modal energy at the end [J]
    max_displacement: float = 0.0   # largest surface displacement [m] (true scale)
    exaggeration: float = 1.0       # display factor
    outside_link: int = 0           # surface vertices outside the matched tet mesh (clamped link)


@dataclass
class DeformReport:
    bodies: list = field(default_factory=list)
    lookup_ms: float = 0.0
    steps: int = 0
    dt: float = DT
    damping: float = DAMPING
    first_contact_step: int = -1
    last_contact_step: int = -1
    energy: list = field(default_factory=list)        # rod modal energy per step [J]
    envelope: list = field(default_factory=list)      # rod max |u| per first-mode period after the last contact [m]
    frames: list = field(default_factory=list)
    gif: str = ""


def box_grid(extents, divisions):
    """Closed, outward surface of a box centred at the origin, each face a regular grid.

    extents : (3,) float, side lengths; divisions : (3,) int, cells along each axis

    Returns
    -------
    vertices (n, 3) float64, faces (m, 3) int64
    """
    ext = np.asarray(extents, dtype=np.float64)
    div = np.asarray(divisions, dtype=np.int64)
    pts, tris = [], []
    for a in range(3):
        u, v = [k for k in range(3) if k != a]
        gu = np.linspace(-ext[u] / 2, ext[u] / 2, div[u] + 1)
        gv = np.linspace(-ext[v] / 2, ext[v] / 2, div[v] + 1)
        U, V = np.meshgrid(gu, gv, indexing="ij")
        i = np.arange((div[u] + 1) * (div[v] + 1)).reshape(div[u] + 1, div[v] + 1)
        quad = np.stack([i[:-1, :-1], i[1:, :-1], i[1:, 1:], i[:-1, 1:]], axis=-1).reshape(-1, 4)
        tri = np.vstack([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
        for sign in (-1.0, 1.0):
            p = np.zeros((U.size, 3))
            p[:, u], p[:, v], p[:, a] = U.ravel(), V.ravel(), sign * ext[a] / 2
            n0 = np.cross(p[tri[0, 1]] - p[tri[0, 0]], p[tri[0, 2]] - p[tri[0, 0]])
            t = tri if n0[a] * sign > 0 else tri[:, ::-1]
            tris.append(t + sum(len(q) for q in pts))
            pts.append(p)
    v = np.vstack(pts)
    f = np.vstack(tris)
    _, first, inverse = np.unique(np.round(v, 12), axis=0, return_index=True, return_inverse=True)
    # Keep vertices in order of first appearance; unique id -> its rank among the kept.
    rank = np.argsort(np.argsort(first))
    return v[np.sort(first)], rank[inverse.reshape(-1)][f]


def rod_mesh():
    """The rod along x, centred at the origin, as a grid of cells about ROD_EDGE: vertices, faces."""
    return box_grid(ROD, np.maximum(1, np.ceil(np.asarray(ROD) / ROD_EDGE)).astype(int))


def sphere_mesh():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=SPHERE_RADIUS)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


class ModalBody:
    """A rigid PyBullet body with modal deformation driven by its contact forces."""

    def __init__(self, name, vertices, faces, result, density, client, position, velocity=None, spin=None):
        self.name, self.vertices, self.faces, self.client = name, vertices, faces, client
        self.props, self.physics = bb.rigid_props(result, density)
        self.body = bb.create_body(self.props, position, client=client, linear_velocity=velocity,
                                   angular_velocity=spin, friction=0.3, restitution=0.9, damping=0.0)
        ph = self.physics
        self.osc = modal.ModalOscillators(modal.elastic_omega(ph.frequencies_hz), DAMPING)
        self.surface = modal.LinkedModes(vertices, ph.tet_vertices, ph.tets, ph.mode_shapes)
        self.impulse = 0.0
        self.q_history = []
        self.pose_history = []
        self.energy = []

    def step(self, dt):
        """Read this step's contact impulses, advance the modes over dt, record the state."""
        contacts = bb.contact_forces(self.body, self.client, dt)
        g = None
        if contacts:
            pts = np.array([p for p, _ in contacts])
            imp = np.array([j for _, j in contacts])
            local_p, local_j = bb.to_mesh_frame(pts, imp, self.body, self.client)
            phi, _ = modal.modes_at(local_p, self.physics.tet_vertices, self.physics.tets, self.physics.mode_shapes)
            g = modal.generalized_force(phi, local_j) / dt  # impulse over the step -> held force
            self.impulse += float(np.linalg.norm(imp, axis=1).sum())
        self.osc.step(dt, g)
        self.q_history.append(self.osc.q.copy())
        self.pose_history.append(bb.mesh_pose(self.body, self.client))
        self.energy.append(float(self.osc.energy().sum()))
        return bool(contacts)

    def deformed_world(self, s, exaggeration):
        """World vertices at recorded step s with the deformation scaled by ``exaggeration``."""
        pos, R = self.pose_history[s]
        v = self.vertices + exaggeration * self.surface.displacement(self.q_history[s])
        return v @ R.T + pos

    def max_displacement(self):
        return max(float(np.linalg.norm(self.surface.displacement(q), axis=1).max()) for q in self.q_history)


def _envelope(body, start, period_steps):
    """Max |u| of the surface over consecutive windows of one period, from step ``start``."""
    out = []
    for a in range(start, len(body.q_history) - period_steps + 1, period_steps):
        out.append(max(float(np.linalg.norm(body.surface.displacement(q), axis=1).max())
                       for q in body.q_history[a:a + period_steps]))
    return out


def run(url, out, steps=480, seed=0, size=(480, 320), coarse_every=8, slow_motion=SLOW_MOTION_STEPS, quiet=False):
    """Run the scenario; write frames and a GIF into ``out``.

    seed : jitters the throw (direction, spin) reproducibly; 0 is the reference throw.
    coarse_every : render every n-th step outside the slow-motion window
    slow_motion : steps rendered one by one from the first contact on

    Returns
    -------
    DeformReport
    """
    say = (lambda *a: None) if quiet else print
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(seed)
    rod_v, rod_f = rod_mesh()
    sph_v, sph_f = sphere_mesh()
    rep = DeformReport(steps=steps)

    with Client(url) as c:
        t0 = time.perf_counter()
        results = c.match_batch([(rod_v, rod_f), (sph_v, sph_f)])
        rep.lookup_ms = 1e3 * (time.perf_counter() - t0)
        names = [str(c.entry(r.entry_id).get("meta", {}).get("name", r.entry_id)) for r in results]
    say(f"rod and sphere matched in one batch: {rep.lookup_ms:.1f} ms ({rep.lookup_ms / 2:.1f} ms per body)")

    cid = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, 0, physicsClientId=cid)
        pb.setTimeStep(DT, physicsClientId=cid)
        pb.setPhysicsEngineParameter(numSolverIterations=50, restitutionVelocityThreshold=0.05,
                                     physicsClientId=cid)
        jitter = rng.normal(scale=0.05, size=3) if seed else np.zeros(3)
        rod_pos = (HIT_OFFSET, 0.0, SPHERE_RADIUS + ROD[2] / 2 + GAP)
        rod = ModalBody("rod", rod_v, rod_f, results[0], DENSITY, cid, rod_pos,
                        velocity=ROD_SPEED * np.array([0.0, 0.0, -1.0]) + jitter, spin=(0.0, 0.0, 0.0))
        sphere = ModalBody("sphere", sph_v, sph_f, results[1], DENSITY, cid, (0.0, 0.0, 0.0))
        bodies = [rod, sphere]
        for b, res, nm in zip(bodies, results, names):
            say(f"  {b.name}: entry {res.entry_id} {nm} distance {res.distance:.4f} mass {b.props.mass:.2f} kg, "
                f"modes {', '.join(f'{f:.0f}' for f in b.physics.frequencies_hz[:4])} ... Hz")

        for s in range(steps):
            pb.stepSimulation(physicsClientId=cid)
            touching = [b.step(DT) for b in bodies]
            if any(touching):
                if rep.first_contact_step < 0:
                    rep.first_contact_step = s
                rep.last_contact_step = s
        rep.energy = rod.energy
        if rep.first_contact_step < 0:
            raise RuntimeError("the rod never touched the sphere")

        f1 = float(rod.physics.frequencies_hz[0])
        period = max(1, int(round(1.0 / (f1 * DT))))
        rep.envelope = _envelope(rod, rep.last_contact_step + 1, period)
        for b, res, nm in zip(bodies, results, names):
            umax = b.max_displacement()
            size_b = float(np.ptp(b.vertices, axis=0).max())
            br = BodyReport(b.name, res.entry_id, nm, res.distance, b.props.mass, b.physics.frequencies_hz.tolist(),
                            impulse=b.impulse, peak_energy=max(b.energy), end_energy=b.energy[-1],
                            max_displacement=umax,
                            exaggeration=EXAGGERATION_REL * size_b / umax if umax > 0 else 1.0,
                            outside_link=int((~b.surface.inside).sum()))
            rep.bodies.append(br)
        for br in rep.bodies:
            say(f"  {br.name}: impulse {br.impulse:.2f} N s, max displacement {1e6 * br.max_displacement:.1f} um "
                f"(shown x{br.exaggeration:.0f}), modal energy peak {br.peak_energy:.3g} J "
                f"-> end {br.end_energy:.3g} J "
                f"({br.end_energy / br.peak_energy if br.peak_energy else 0:.2%})")
        say(f"contact from step {rep.first_contact_step} to {rep.last_contact_step} "
            f"({1e3 * rep.first_contact_step * DT:.2f}-{1e3 * (rep.last_contact_step + 1) * DT:.2f} ms); "
            f"rod envelope per {1e3 * period * DT:.2f} ms period: "
            + ", ".join(f"{1e6 * e:.1f}" for e in rep.envelope[:8]) + (" ..." if len(rep.envelope) > 8 else "") + " um")

        # Frames: sparse before the impact, every step for SLOW_MOTION_STEPS after it, sparse again after.
        a = rep.first_contact_step
        chosen = sorted({s for s in range(steps) if s % coarse_every == 0 or a - 2 <= s < a + slow_motion}
                        | {steps - 1})
        with render.Renderer(*size) as r:
            handles = [r.add_mesh(b.deformed_world(0, br.exaggeration), b.faces, render.color(1 if i else 0))
                       for i, (b, br) in enumerate(zip(bodies, rep.bodies))]
            r.look_at(eye=(0.35, -2.3, 0.55), target=(0.3, 0.0, 0.2), fov=40)
            images = []
            for s in chosen:
                for h, b, br in zip(handles, bodies, rep.bodies):
                    r.set_vertices(h, b.deformed_world(s, br.exaggeration))
                img = render.caption(r.image(), f"t = {1e3 * (s + 1) * DT:6.2f} ms   "
                                                f"deformation x{rep.bodies[0].exaggeration:.0f}"
                                                f" (rod), x{rep.bodies[1].exaggeration:.0f} (sphere)")
                path = os.path.join(out, f"deform_{len(images):03d}.png")
                render.save_png(img, path)
                rep.frames.append(path)
                images.append(img)
            rep.gif = os.path.join(out, "deform.gif")
            render.save_gif(images, rep.gif, fps=12)
    finally:
        pb.disconnect(cid)
    say(f"wrote {len(rep.frames)} frames and {rep.gif}")
    with open(os.path.join(out, "deform_report.json"), "w") as fh:
        json.dump(asdict(rep), fh, indent=1)
    return rep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", required=True, help="shapedb service, e.g. http://127.0.0.1:8000")
    ap.add_argument("--out", required=True, help="output folder for PNG frames, the GIF and the report")
    ap.add_argument("--steps", type=int, default=480, help=f"steps of {DT * 1e3:.2f} ms")
    ap.add_argument("--seed", type=int, default=0, help="0: reference throw; other: jittered throw")
    ap.add_argument("--every", type=int, default=8, help="render every n-th step outside the slow-motion window")
    args = ap.parse_args(argv)
    run(args.url, args.out, args.steps, args.seed, coarse_every=args.every)
    return 0


if __name__ == "__main__":
    sys.exit(main())
