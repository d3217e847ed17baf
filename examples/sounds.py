"""The sound of matched shapes: one hit per material, and PyBullet contacts turned into impacts.

Run as a script, it matches a few shapes against a running shapedb service
(one batch request; the SDK describes them locally) and writes, for each shape
and each material of :data:`shapedb.materials.MATERIALS`, the sound of one hit
(:func:`shapedb.sound.default_impact`: the vertex farthest along a fixed
direction, struck along its inward normal) heard at
:func:`shapedb.sound.default_listener`, as a mono 16-bit WAV, with a JSON
report and a spectrogram of each shape's materials::

    python examples/sounds.py --url http://127.0.0.1:8000 --out out/sounds [--duration 2] [--rate 44100]

For a simulation (``examples/fracture.py --sound``), :class:`ContactImpacts`
reads PyBullet's contact points after each step and reports impacts: a pair of
bodies that touches now and did not in the previous step, or whose total normal
impulse grew beyond :data:`RISE` times the previous step's plus its weight's
impulse over the step (a bounce inside a lasting contact). Each impact carries
the normal impulse (sum of ``normalForce x dt`` along the contact normals) at the
force-weighted contact point. :func:`bodies_sound` renders every impact on every
body with that body's modes: its point and impulse in the body's mesh frame at
that moment, and its listener transfer for the listener's position in that
frame then (the body's turning while it rings is left out).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pybullet as pb

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from examples import bullet_bodies as bb  # noqa: E402
from shapedb.client import Client  # noqa: E402
from shapedb.geometry import describe  # noqa: E402
from shapedb.materials import MATERIALS, DampedMaterial  # noqa: E402
from shapedb.payload import Physics  # noqa: E402
from shapedb.sound import (  # noqa: E402
    DEFAULT_SAMPLE_RATE,
    ModalSoundModel,
    default_impact,
    default_listener,
    modal_impulses,
    render,
    sound_model,
    synthesize,
    write_wav,
)

IMPULSE = 0.01
"""N s of each hit of the script (the WAVs are normalized; the report gives the peak pressure)."""
RISE = 2.0
"""An impulse above RISE x the previous step's (plus the weight's) is a new impact inside a contact."""
GRAVITY = 9.81


def shapes():
    """The script's shapes: name -> (vertices (n, 3) float64, faces (m, 3) int64), in metres."""
    import trimesh

    out = {"bar": trimesh.creation.box((0.50, 0.05, 0.03)),
           "ball": trimesh.creation.icosphere(3, radius=0.3),
           "rod": trimesh.creation.cylinder(radius=0.015, height=0.6, sections=24)}
    bunny = trimesh.load(Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "meshes" / "bunny.obj",
                         force="mesh")
    bunny.apply_scale(0.3 / float(np.max(bunny.extents)))
    out["bunny"] = bunny
    return {k: (np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64))
            for k, m in out.items()}


def match_shapes(url, meshes):
    """One batch request for every mesh: name -> (MatchResult, Physics in the mesh's frame)."""
    with Client(url) as client:
        descs = [describe(v, f, kind="improved_voxel", grid=client.grid, occupancy="surface")
                 for v, f in meshes.values()]
        results = client.match_batch(descriptors=descs)
    return {name: (res, res.physics_in_query_frame()) for name, res in zip(meshes, results)}


def hit_sound(ph: Physics, vertices, faces, material: DampedMaterial, duration: float, rate: int):
    """(samples (n,) float64 Pa, model) of one default hit on a mesh with its matched physics."""
    point, inward = default_impact(vertices, faces, ph.center)
    ph = ph.with_radiation_moments()  # a stretched answer leaves them to be computed
    model = sound_model(ph, default_listener(ph.radiation_moments), material)
    return synthesize(model, point[None], IMPULSE * inward[None], [0.0], duration, rate), model


def ringing_frequencies(model: ModalSoundModel, rate: int) -> np.ndarray:
    """Damped frequencies (Hz) of the modes that ring below the Nyquist frequency, (j,) float64."""
    keep = model.rings & (model.omega_d < np.pi * rate) & (model.omega_d > 0)
    return model.omega_d[keep] / (2 * np.pi)


def spectrogram_png(tracks, rate, path, title):
    """A PNG of the spectrograms of ``tracks`` (list of (label, samples (n,) float)), one row each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(tracks), 1, figsize=(8, 1.6 + 1.6 * len(tracks)), sharex=True, squeeze=False)
    for ax, (label, x) in zip(axes[:, 0], tracks):
        x = np.asarray(x, dtype=np.float64)
        peak = float(np.max(np.abs(x))) or 1.0
        with np.errstate(divide="ignore"):  # a silent segment's power is 0: -inf dB, drawn as the floor
            ax.specgram(x / peak, NFFT=1024, Fs=rate, noverlap=768, cmap="magma", vmin=-120, vmax=-20)
        ax.set_ylabel("Hz")
        ax.set_title(label, fontsize=9, loc="left")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


@dataclass
class Impact:
    """One impact on a body: time (s), point (3,) and impulse (3,) N s in the body's mesh frame, and
    the listener (3,) in that frame at that moment."""

    time: float
    body: int
    point: np.ndarray
    impulse: np.ndarray
    listener: np.ndarray


@dataclass
class ContactImpacts:
    """Impacts from PyBullet's contact points, step by step (see the module docstring).

    bodies : the bodies that sound (others, e.g. the ground, only take part in contacts)
    masses : {body: kg} of those bodies (their weight's impulse per step sets the rise threshold)
    listener : (3,) world position of the listener
    """

    bodies: list
    masses: dict
    listener: np.ndarray
    client: int
    dt: float
    impacts: list = field(default_factory=list)
    _last: dict = field(default_factory=dict)

    def step(self, t: float) -> None:
        """Read the contacts after the step ending at ``t`` (s) and record the impacts they make."""
        pairs: dict = {}
        for c in pb.getContactPoints(physicsClientId=self.client):
            a, b, pos_a, pos_b, normal, force = c[1], c[2], c[5], c[6], c[7], c[9]
            if force <= 0.0 or (a not in self.masses and b not in self.masses):
                continue
            key = (min(a, b), max(a, b))
            sign = 1.0 if a == key[0] else -1.0  # the impulse on key[0] is +normalOnB when key[0] is A
            acc = pairs.setdefault(key, [0.0, np.zeros(3), np.zeros(3), np.zeros(3)])
            acc[0] += force * self.dt
            acc[1] += sign * force * self.dt * np.asarray(normal)
            acc[2] += force * np.asarray(pos_a if sign > 0 else pos_b)  # the point on key[0]
            acc[3] += force * np.asarray(pos_b if sign > 0 else pos_a)  # the point on key[1]
        for key, (j, vec, p_first, p_second) in pairs.items():
            before = self._last.get(key, 0.0)
            weight = GRAVITY * self.dt * max(self.masses.get(k, 0.0) for k in key)
            if before == 0.0 or j > RISE * before + weight:
                force = j / self.dt
                for body, point, impulse in ((key[0], p_first / force, vec), (key[1], p_second / force, -vec)):
                    if body in self.masses:
                        self._record(t, body, point, impulse)
        self._last = {key: acc[0] for key, acc in pairs.items()}

    def _record(self, t, body, point, impulse):
        (p, listener), (j, _) = (bb.to_mesh_frame(np.array([point, self.listener]), np.array([impulse, impulse]),
                                                  body, self.client))
        self.impacts.append(Impact(t, body, p, j, listener))

    def add(self, t: float, body: int, world_point, world_impulse) -> None:
        """Record an impact given by the caller (e.g. the blow that breaks the plate), world frame."""
        self._record(t, body, np.asarray(world_point, dtype=np.float64), np.asarray(world_impulse, dtype=np.float64))


def bodies_sound(impacts, models, duration, rate=DEFAULT_SAMPLE_RATE):
    """Pressure at the listener (float64 Pa) of every impact on the bodies that have a model.

    impacts : list of Impact; models : {body: ModalSoundModel}; duration : s
    """
    out = np.zeros(int(round(duration * rate)))
    for imp in impacts:
        model = models.get(imp.body)
        if model is None:
            continue
        heard = replace(model, transfer=model.radiation.pressure(imp.listener))
        kicks = modal_impulses(heard, imp.point[None], imp.impulse[None])
        out += render(heard, [imp.time], kicks, duration, rate)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--url", required=True, help="shapedb service, e.g. http://127.0.0.1:8000")
    ap.add_argument("--out", required=True, help="output folder for the WAVs, spectrograms and the report")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--rate", type=int, default=DEFAULT_SAMPLE_RATE)
    ap.add_argument("--materials", nargs="*", default=sorted(MATERIALS), choices=sorted(MATERIALS))
    ap.add_argument("--shapes", nargs="*", default=None, help="a subset of the shapes (default all)")
    args = ap.parse_args(argv)
    run(args.url, args.out, args.duration, args.rate, args.materials, args.shapes)
    return 0


def run(url, out, duration=2.0, rate=DEFAULT_SAMPLE_RATE, materials=None, only=None, quiet=False):
    """Write ``<shape>_<material>.wav`` for every shape and material, ``<shape>.png`` spectrograms and
    ``sounds_report.json`` into ``out``; returns the report (dict)."""
    say = (lambda *a: None) if quiet else print
    os.makedirs(out, exist_ok=True)
    meshes = {k: v for k, v in shapes().items() if only is None or k in only}
    matched = match_shapes(url, meshes)
    report = {"duration": duration, "rate": rate, "shapes": {}}
    for name, (v, f) in meshes.items():
        res, ph = matched[name]
        tracks, rows = [], {}
        for mat_name in materials or sorted(MATERIALS):
            samples, model = hit_sound(ph, v, f, MATERIALS[mat_name], duration, rate)
            path = os.path.join(out, f"{name.replace(' ', '_')}_{mat_name}.wav")
            write_wav(path, samples, rate)
            freqs = ringing_frequencies(model, rate)
            rows[mat_name] = {"wav": path, "frequencies_hz": freqs.tolist(), "peak_pa": float(np.abs(samples).max())}
            tracks.append((f"{name}, {mat_name}: lowest mode {freqs[0]:.0f} Hz" if len(freqs) else mat_name, samples))
            say(f"{name:<15} {mat_name:<14} entry {res.entry_id:3d}  {len(freqs):2d} modes from "
                f"{freqs[0] if len(freqs) else float('nan'):8.1f} Hz  peak {rows[mat_name]['peak_pa']:.3g} Pa  {path}")
        png = os.path.join(out, f"{name.replace(' ', '_')}.png")
        spectrogram_png(tracks, rate, png, f"one hit on the {name} (entry {res.entry_id}), per material")
        report["shapes"][name] = {"entry_id": res.entry_id, "distance": res.distance, "materials": rows,
                                  "spectrogram": png}
    with open(os.path.join(out, "sounds_report.json"), "w") as fh:
        json.dump(report, fh, indent=1)
    return report


if __name__ == "__main__":
    sys.exit(main())
