"""Scenario 1 (paper, figures 1 and 8): a plate broken by a procedural fracture.

A concrete/glass plate (box, 1.0 x 0.6 x 0.05 m) is cut into Voronoi cells
around an impact point (``builder.fracture.voronoi_fracture``). Every fragment
is matched by a running shapedb service in ONE batch request (the SDK
describes the fragments locally, only descriptors travel). Each result gives
its fragment:

* mass, centre of mass and inertia tensor at the stated density: the
  fragment's own (``MatchResult.query_mass``, exact integrals over the
  fragment's surface; ``examples.bullet_bodies.rigid_props``);
* the collision shape: the entry's convex pieces mapped onto the fragment
  (``MatchResult.physics_in_query_frame``, affine: the residual axis stretch
  between entry and fragment, then T^-1 into the fragment's frame).

Retrieval ranks entries of the fragment's genus first, so a convex fragment
(genus 0) is answered by a genus-0 entry, never by a torus or a tube.

The fragments then fly apart from the impact, fall onto a ground plane and
onto each other in PyBullet (DIRECT, headless). Frames are rendered with
TinyRenderer into PNGs and a GIF, next to a picture of the fragments beside
their physical shapes (figure 8: the adapted entries' surfaces).

With ``--sound out.wav`` the scene is also heard, at the camera's position:
each fragment rings with its matched entry's modes (``shapedb.sound``, glass).
The blow that breaks the plate strikes every fragment at t = 0 at its point
nearest the impact, with its burst momentum; after each step PyBullet's contact
points give the landings and collisions (``examples.sounds.ContactImpacts``:
new contacts, and impulses that rise within a contact). The WAV (mono, 16-bit,
normalized) lasts the simulation plus :data:`SOUND_TAIL`; a spectrogram PNG is
written next to it.

Usage::

    python examples/fracture.py --url http://127.0.0.1:8000 --out out/fracture [--fragments 16] [--steps 720] [--seed 0]
        [--sound out/fracture/fracture.wav]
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

from builder.collision import convex_hull  # noqa: E402
from builder.fracture import solid_halfspaces, voronoi_fracture  # noqa: E402
from examples import bullet_bodies as bb  # noqa: E402
from examples import render, sounds  # noqa: E402
from shapedb.client import Client  # noqa: E402
from shapedb.geometry import describe, prepare_solid  # noqa: E402
from shapedb.sound import DEFAULT_SAMPLE_RATE, default_listener, sound_model, write_wav  # noqa: E402

DENSITY = 2400.0
"""kg/m^3, concrete (glass: 2500)."""
PLATE = (1.0, 0.6, 0.05)
"""Plate extents along x, y, z [m]."""
PLATE_HEIGHT = 0.45
"""Height of the plate's centre above the ground [m] when it breaks."""
IMPACT = (0.18, 0.08, 0.0)
"""Impact point, relative to the plate's centre [m]: seeds cluster around it."""
SPREAD = 0.28
"""Standard deviation of the seed cluster [m]."""
BURST_SPEED = 1.2
"""Outward speed [m/s] given by the impact at the impact point, decaying with distance."""
BURST_DECAY = 0.35
"""Distance [m] over which the outward speed falls by e."""
EXPLODE = 0.12
"""Fragments start pushed apart radially by this fraction of their distance from the impact."""
DT = 1.0 / 240.0
"""Rigid time step [s]."""
ROLLING_FRICTION = 2e-3
"""PyBullet rolling/spinning friction [m]: collision pieces of a matched entry can be rounder
than the fragment they stand for (an ellipsoid for a slab) and would otherwise rock on the
ground for seconds."""
SOUND_MATERIAL = "glass"
"""What the fragments sound like (shapedb.materials.MATERIALS)."""
SOUND_TAIL = 0.5
"""Seconds of sound after the last simulated step (the last impacts ring out)."""
EYE = (1.1, -1.5, 1.05)
"""The camera, and the listener of ``--sound`` [m]."""
REST_SPEED = 0.05
"""A fragment is at rest below this linear speed [m/s] ..."""
REST_SPIN = 0.5
"""... and this angular speed [rad/s]."""


@dataclass
class FragmentReport:
    index: int
    entry_id: int
    entry_name: str
    entry_family: str
    distance: float
    stretch: list            # the residual axis stretch applied to the entry (ones when none was)
    stretch_too_large: bool  # the residual stretch was beyond the adaptation's guard (not applied)
    volume: float            # the fragment's own volume [m^3]
    mass: float              # simulated mass (rho x the query's own volume) [kg]
    mass_payload: float      # Physics.mass of the adapted payload (rho L^3) [kg]
    moments_simulated: list  # principal moments of the simulated inertia [kg m^2]
    moments_own: list        # principal moments of the fragment's own mesh at the same density
    inertia_error: float     # max |tensor difference| / largest own moment (simulated vs own, same frame)
    center_error: float      # |simulated centre - own centre| / L
    entry_inertia_error: float   # the adapted entry's tet inertia vs the own, relative (what the entry alone gives)
    bullet_inertia_error: float  # PyBullet's world inertia and mass vs the simulated ones, relative
    hull_volume_ratio: float     # volume of the convex hull of the collision pieces / the fragment's volume
    hull_iou: float              # IoU of that hull with the fragment (both convex)
    pieces: int
    min_z_collision: float = float("nan")  # lowest collision-piece vertex after settling [m]
    min_z_mesh: float = float("nan")       # lowest vertex of the fragment's own surface [m]
    speed: float = float("nan")
    spin: float = float("nan")


@dataclass
class FractureReport:
    fragments: list = field(default_factory=list)
    plate_volume: float = 0.0
    plate_mass: float = 0.0
    total_mass: float = 0.0
    mass_rel_error: float = 0.0
    fragment_volume_sum: float = 0.0
    describe_s: float = 0.0
    request_s: float = 0.0
    lookup_ms_per_fragment: float = 0.0
    steps: int = 0
    sim_s: float = 0.0
    frames: list = field(default_factory=list)
    gif: str = ""
    figure8: str = ""
    sound: str = ""                  # the WAV ("" without --sound)
    sound_spectrogram: str = ""
    sound_impacts: list = field(default_factory=list)  # (time s, fragment index, |impulse| N s) of each impact
    sound_seconds: float = 0.0
    sound_rate: int = 0
    sound_frequencies: list = field(default_factory=list)  # per fragment, its ringing modes' damped frequencies [Hz]


def plate_mesh():
    """Vertices (8, 3) and faces (12, 3) of the plate, centred at (0, 0, PLATE_HEIGHT)."""
    import trimesh

    m = trimesh.creation.box(PLATE)
    return np.asarray(m.vertices) + [0.0, 0.0, PLATE_HEIGHT], np.asarray(m.faces, dtype=np.int64)


def break_plate(n_fragments, seed):
    """The plate's Voronoi fragments [(vertices, faces)] in world coordinates."""
    v, f = plate_mesh()
    impact = np.asarray(IMPACT) + [0.0, 0.0, PLATE_HEIGHT]
    return voronoi_fracture(v, f, n_fragments, seed=seed, impact=impact, spread=SPREAD)


def lookup(client, fragments):
    """Match all fragments in one batch request.

    Returns
    -------
    results : list of MatchResult, in fragment order
    describe_s, request_s : float, seconds spent describing locally and in the request
    """
    t0 = time.perf_counter()
    descriptors = [describe(v, f, kind="improved_voxel", grid=client.grid, occupancy="surface")
                   for v, f in fragments]
    t1 = time.perf_counter()
    results = client.match_batch(descriptors=descriptors)
    t2 = time.perf_counter()
    return results, t1 - t0, t2 - t1


def entry_meta(client, entry_ids):
    """``{entry_id: (name, family)}`` of the entries' metadata (one request per distinct id)."""
    out = {}
    for i in sorted(set(int(e) for e in entry_ids)):
        meta = client.entry(i).get("meta", {})
        out[i] = (str(meta.get("name", i)), str(meta.get("family", "")))
    return out


def convex_volume(points):
    """Volume (float) of the convex hull of points (n, 3)."""
    return convex_hull(np.asarray(points, dtype=np.float64))[2]


def convex_iou(points_a, points_b):
    """Intersection over union (float) of the convex hulls of two point sets (n, 3), (m, 3).

    The intersection is the half-space intersection of both hulls around a
    strictly interior point (the Chebyshev centre of both, by linear
    programming); 0.0 when the hulls do not overlap.
    """
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection

    a = np.asarray(points_a, dtype=np.float64)
    b = np.asarray(points_b, dtype=np.float64)
    (na, oa), (nb, ob) = solid_halfspaces(a), solid_halfspaces(b)
    hs = np.vstack([np.c_[na, oa], np.c_[nb, ob]])
    norms = np.linalg.norm(hs[:, :3], axis=1)
    # max r  s.t.  n.x + r |n| <= -d  (the largest ball inside both hulls)
    lp = linprog(c=[0, 0, 0, -1], A_ub=np.c_[hs[:, :3], norms], b_ub=-hs[:, 3],
                 bounds=[(None, None)] * 3 + [(0, None)])
    if not lp.success or lp.x[3] <= 0.0:
        return 0.0
    inter = convex_volume(HalfspaceIntersection(hs, lp.x[:3]).intersections)
    va, vb = convex_volume(a), convex_volume(b)
    return float(inter / (va + vb - inter))


def _start_offsets(fragments, rng):
    """Initial translation (3,) and velocities of each fragment (pushed away from the impact)."""
    impact = np.asarray(IMPACT) + [0.0, 0.0, PLATE_HEIGHT]
    out = []
    for v, _ in fragments:
        c = v.mean(axis=0)
        r = c - impact
        r[2] = 0.0
        d = np.linalg.norm(r)
        u = r / d if d > 1e-9 else np.array([1.0, 0.0, 0.0])
        speed = BURST_SPEED * np.exp(-d / BURST_DECAY)
        lin = speed * u + [0.0, 0.0, -0.6 * speed]
        ang = rng.normal(scale=2.0 * speed, size=3)
        out.append((EXPLODE * r, lin, ang))
    return out


def _separate(bodies, client, clearance=0.002, max_rounds=60):
    """Lift bodies whose matched collision shapes overlap earlier ones, until none overlaps."""
    for i, b in enumerate(bodies):
        for _ in range(max_rounds):
            depth = 0.0
            for other in bodies[:i]:
                for c in pb.getClosestPoints(b, other, distance=clearance, physicsClientId=client):
                    depth = max(depth, clearance - c[8])
            if depth <= 0.0:
                break
            pos, orn = pb.getBasePositionAndOrientation(b, physicsClientId=client)
            pb.resetBasePositionAndOrientation(b, [pos[0], pos[1], pos[2] + depth + 1e-3], orn,
                                               physicsClientId=client)


def _figure8(fragments, physics, out_path, size=(420, 320)):
    """Fragments (left) beside the physical shapes they get, the adapted entries (right)."""
    centre = np.array([0.0, 0.0, PLATE_HEIGHT])
    imgs = []
    for side in ("fragments", "physical shapes (adapted entries)"):
        with render.Renderer(*size) as r:
            for i, ((v, f), ph) in enumerate(zip(fragments, physics)):
                c = v.mean(axis=0)
                shift = 0.25 * (c - centre) * [1, 1, 0]  # exploded view
                if side == "fragments":
                    r.add_mesh(v + shift, f, render.color(i))
                else:
                    r.add_mesh(ph.surface_vertices + shift, ph.surface_faces, render.color(i))
            r.look_at(eye=(0.25, -1.35, PLATE_HEIGHT + 1.25), target=(0.0, 0.0, PLATE_HEIGHT), fov=45)
            imgs.append(render.caption(r.image(shadow=False), side))
    render.save_png(render.side_by_side(*imgs), out_path)


def _break_impacts(tracker, bodies, fragments, offsets, props, client_id):
    """The blow at t = 0: each fragment struck at its vertex nearest the impact with its burst momentum."""
    impact = np.asarray(IMPACT) + [0.0, 0.0, PLATE_HEIGHT]
    for b, (v, _), (_, lin, _), p in zip(bodies, fragments, offsets, props):
        world = bb.to_world(v, b, client_id)
        point = world[int(np.argmin(np.linalg.norm(world - impact, axis=1)))]
        tracker.add(0.0, b, point, p.mass * np.asarray(lin, dtype=np.float64))


def _write_sound(rep, path, tracker, bodies, physics, steps):
    """Render the impacts with each fragment's modes into ``path`` (WAV) and a spectrogram beside it."""
    physics = [ph.with_radiation_moments() for ph in physics]  # a stretched answer leaves them to be computed
    models = {b: sound_model(ph, default_listener(ph.radiation_moments), SOUND_MATERIAL)
              for b, ph in zip(bodies, physics)}
    rep.sound_seconds = steps * DT + SOUND_TAIL
    rep.sound_rate = DEFAULT_SAMPLE_RATE
    samples = sounds.bodies_sound(tracker.impacts, models, rep.sound_seconds, rep.sound_rate)
    write_wav(path, samples, rep.sound_rate)
    index = {b: i for i, b in enumerate(bodies)}
    rep.sound_frequencies = [sounds.ringing_frequencies(models[b], rep.sound_rate).tolist() for b in bodies]
    rep.sound = str(path)
    rep.sound_impacts = [(float(m.time), index[m.body], float(np.linalg.norm(m.impulse))) for m in tracker.impacts]
    rep.sound_spectrogram = str(Path(path).with_suffix(".png"))
    sounds.spectrogram_png([(f"{len(bodies)} {SOUND_MATERIAL} fragments: the break at t = 0, then landings",
                             samples)], rep.sound_rate, rep.sound_spectrogram,
                           f"fracture: {len(tracker.impacts)} impacts heard at the camera")


def run(url, out, n_fragments=16, steps=720, seed=0, frames=48, size=(480, 360), quiet=False, sound=None):
    """Run the scenario; write frames, a GIF and the figure-8 image into ``out``, and with ``sound`` (a path)
    the WAV of the scene and its spectrogram.

    Returns
    -------
    FractureReport
    """
    say = (lambda *a: None) if quiet else print
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(seed)
    fragments = break_plate(n_fragments, seed)
    rep = FractureReport(plate_volume=float(np.prod(PLATE)), steps=steps)
    rep.plate_mass = DENSITY * rep.plate_volume

    with Client(url) as client:
        results, rep.describe_s, rep.request_s = lookup(client, fragments)
        metas = entry_meta(client, [r.entry_id for r in results])
    n = len(fragments)
    rep.lookup_ms_per_fragment = 1e3 * (rep.describe_s + rep.request_s) / n
    say(f"{n} fragments matched in one batch: {1e3 * (rep.describe_s + rep.request_s):.1f} ms "
        f"(describe {1e3 * rep.describe_s:.1f} ms + request {1e3 * rep.request_s:.1f} ms), "
        f"{rep.lookup_ms_per_fragment:.2f} ms per fragment")

    client_id = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=client_id)
        pb.setTimeStep(DT, physicsClientId=client_id)
        pb.setPhysicsEngineParameter(numSolverIterations=50, physicsClientId=client_id)
        ground = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client_id),
                                    physicsClientId=client_id)
        pb.changeDynamics(ground, -1, lateralFriction=0.7, restitution=0.1, rollingFriction=ROLLING_FRICTION,
                          spinningFriction=ROLLING_FRICTION, physicsClientId=client_id)

        bodies, props, physics = [], [], []
        offsets = _start_offsets(fragments, rng)
        for i, ((v, f), res) in enumerate(zip(fragments, results)):
            own = prepare_solid(v, f).mass
            p, ph = bb.rigid_props(res, DENSITY)
            props.append(p)
            physics.append(ph)
            body = bb.create_body(p, position=offsets[i][0], client=client_id, friction=0.6, restitution=0.1,
                                  rolling_friction=ROLLING_FRICTION)
            bodies.append(body)
            m_b, _, I_b = bb.body_inertia_world(body, client_id)
            own_I = DENSITY * own.inertia
            own_m = np.linalg.eigvalsh(own_I)
            hull_pts = np.vstack([pv for pv, _ in p.pieces])
            name, family = metas[int(res.entry_id)]
            ad = ph.adaptation
            fr = FragmentReport(
                index=i, entry_id=res.entry_id, entry_name=name, entry_family=family, distance=res.distance,
                stretch=[float(x) for x in ad.stretch], stretch_too_large=bool(ad.too_large),
                volume=own.volume, mass=p.mass, mass_payload=ph.mass,
                moments_simulated=p.moments.tolist(), moments_own=own_m.tolist(),
                inertia_error=float(np.max(np.abs(p.inertia - own_I)) / own_m[-1]),
                center_error=float(np.linalg.norm(p.center - own.center) / np.cbrt(own.volume)),
                entry_inertia_error=float(np.max(np.abs(ph.inertia - own_I)) / own_m[-1]),
                bullet_inertia_error=float(np.max(np.abs(I_b - p.inertia)) / p.moments[-1]
                                           + abs(m_b - p.mass) / p.mass),
                hull_volume_ratio=float(convex_volume(hull_pts) / own.volume),
                hull_iou=convex_iou(hull_pts, v),
                pieces=len(p.pieces))
            rep.fragments.append(fr)
            say(f"  fragment {i:2d}: entry {res.entry_id:3d} {name:<24s} distance {res.distance:.4f}  "
                f"mass {p.mass:6.3f} kg  stretch {' '.join(f'{x:.3f}' for x in ad.stretch)}  "
                f"entry inertia {fr.entry_inertia_error:6.1%}  pieces' hull IoU {fr.hull_iou:.3f}")
        rep.total_mass = float(sum(p.mass for p in props))
        rep.fragment_volume_sum = float(sum(fr.volume for fr in rep.fragments))
        rep.mass_rel_error = (rep.total_mass - rep.plate_mass) / rep.plate_mass
        say(f"total mass {rep.total_mass:.6f} kg, plate {rep.plate_mass:.6f} kg "
            f"(relative error {rep.mass_rel_error:.2e}; payload masses would give "
            f"{sum(fr.mass_payload for fr in rep.fragments) / rep.plate_mass - 1:.2e})")

        _separate(bodies, client_id)
        for b, (_, lin, ang) in zip(bodies, offsets):
            pb.resetBaseVelocity(b, list(lin), list(ang), physicsClientId=client_id)

        tracker = None
        if sound:
            tracker = sounds.ContactImpacts(bodies, {b: p.mass for b, p in zip(bodies, props)}, np.asarray(EYE),
                                            client_id, DT)
            _break_impacts(tracker, bodies, fragments, offsets, props, client_id)

        _figure8(fragments, physics, os.path.join(out, "fracture_fragments_vs_physical.png"))
        rep.figure8 = os.path.join(out, "fracture_fragments_vs_physical.png")

        with render.Renderer(*size) as r:
            r.add_ground()
            handles = [r.add_mesh(v, f, render.color(i)) for i, (v, f) in enumerate(fragments)]
            r.look_at(eye=EYE, target=(0.05, 0.0, 0.12), fov=45)
            images = []
            every = max(1, steps // max(1, frames))
            t_sim = 0.0
            for s in range(steps + 1):
                if s % every == 0 or s == steps:
                    for h, b in zip(handles, bodies):
                        r.set_pose(h, *bb.mesh_pose(b, client_id))
                    img = render.caption(r.image(), f"t = {s * DT:.2f} s   {n} fragments, shapedb physics")
                    path = os.path.join(out, f"fracture_{len(images):03d}.png")
                    render.save_png(img, path)
                    rep.frames.append(path)
                    images.append(img)
                if s < steps:
                    t = time.perf_counter()
                    pb.stepSimulation(physicsClientId=client_id)
                    t_sim += time.perf_counter() - t
                    if tracker is not None:
                        tracker.step((s + 1) * DT)
            rep.sim_s = t_sim
            rep.gif = os.path.join(out, "fracture.gif")
            render.save_gif(images, rep.gif, fps=16)

        for fr, b, p, (v, _) in zip(rep.fragments, bodies, props, fragments):
            fr.min_z_collision = float(min(bb.to_world(pv, b, client_id)[:, 2].min() for pv, _ in p.pieces))
            fr.min_z_mesh = float(bb.to_world(v, b, client_id)[:, 2].min())
            fr.speed, fr.spin = bb.speeds(b, client_id)
        if tracker is not None:
            _write_sound(rep, sound, tracker, bodies, physics, steps)
    finally:
        pb.disconnect(client_id)

    worst = max(rep.fragments, key=lambda fr: fr.entry_inertia_error)
    say(f"simulated inertia vs the fragments' own: max {max(fr.inertia_error for fr in rep.fragments):.1e} "
        f"(relative); the adapted entries' own inertia would be off by median "
        f"{np.median([fr.entry_inertia_error for fr in rep.fragments]):.1%}, "
        f"max {worst.entry_inertia_error:.1%} (fragment {worst.index}, {worst.entry_name}); "
        f"collision hull IoU with the fragment: median {np.median([fr.hull_iou for fr in rep.fragments]):.3f}, "
        f"min {min(fr.hull_iou for fr in rep.fragments):.3f}")
    say(f"after {steps * DT:.2f} s: lowest collision vertex {min(fr.min_z_collision for fr in rep.fragments):+.4f} m, "
        f"lowest fragment-mesh vertex {min(fr.min_z_mesh for fr in rep.fragments):+.4f} m, "
        f"max speed {max(fr.speed for fr in rep.fragments):.4f} m/s, "
        f"max spin {max(fr.spin for fr in rep.fragments):.4f} rad/s; simulation {rep.sim_s:.2f} s")
    say(f"wrote {len(rep.frames)} frames, {rep.gif}, {rep.figure8}")
    if rep.sound:
        say(f"wrote {rep.sound} ({rep.sound_seconds:.2f} s, {len(rep.sound_impacts)} impacts, "
            f"{sum(1 for t, _, _ in rep.sound_impacts if t > 0)} after the break) and {rep.sound_spectrogram}")
    with open(os.path.join(out, "fracture_report.json"), "w") as fh:
        json.dump(asdict(rep), fh, indent=1)
    return rep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", required=True, help="shapedb service, e.g. http://127.0.0.1:8000")
    ap.add_argument("--out", required=True, help="output folder for PNG frames, the GIF and the report")
    ap.add_argument("--fragments", type=int, default=16)
    ap.add_argument("--steps", type=int, default=720, help=f"rigid steps of {DT:.5f} s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=48, help="frames to render")
    ap.add_argument("--sound", default=None, help="also write the scene's sound to this WAV (and a spectrogram PNG)")
    args = ap.parse_args(argv)
    run(args.url, args.out, args.fragments, args.steps, args.seed, args.frames, sound=args.sound)
    return 0


if __name__ == "__main__":
    sys.exit(main())
