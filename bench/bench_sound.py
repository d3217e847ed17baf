"""Time of synthesizing impact sounds with shapedb.sound, against the direct evaluation.

One second of audio at 44.1 kHz from 16 modes and 50 impacts (random surface
points, impulses and times in [0, 1) s) on the tiny-database entry with the most
tets (``--entry median``: the median count), steel, listener 3 m away. Timed (wall clock, median of ``--repeats``):

* ``synthesize``: the impacts' barycentric link and modal impulses, then :func:`render`;
* ``render`` alone (modal impulses given): the block phasor method;
* ``modal_impulses`` alone: the link of the 50 points to the tets (``shapedb.link.link_points``);
* ``sound_model``, once per body: with the radiation moments given (as a payload would store
  them) and without (the surface vertices linked to the tets first);
* the baseline, ``render_reference`` in the same run: per impact and mode, ``exp`` over every
  later sample (the naive numpy evaluation), median of ``--baseline-repeats``.

Both renderers must agree (max difference printed, relative to the peak). Prints
``os.getloadavg`` before and after. Not a test.

    .venv/bin/python bench/bench_sound.py [--repeats 31] [--baseline-repeats 3] [--impacts 50] [--modes 16]
                                         [--entry largest|median]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from shapedb.payload import decode_physics  # noqa: E402
from shapedb.radiation import physics_moments  # noqa: E402
from shapedb.sound import modal_impulses, render, render_reference, sound_model, synthesize  # noqa: E402
from store.reader import DatabaseReader  # noqa: E402
from tests.tinydb import tiny_db_path  # noqa: E402


def pick_entry(db: str, which: str):
    """(name, Physics) of the entry with the most tets (``largest``) or the median count (``median``)."""
    reader = DatabaseReader(db)
    try:
        entries = sorted(((len(ph.tets), entry_id, ph) for entry_id, ph in
                          ((i, decode_physics(reader.payload_bytes(i))) for i, _ in reader.iter_descriptors())),
                         key=lambda e: (e[0], e[1]))
        _, entry_id, ph = entries[-1] if which == "largest" else entries[len(entries) // 2]
        return str(reader.meta(entry_id).get("name")), ph
    finally:
        reader.close()


def timed(fn, repeats: int) -> tuple[float, object]:
    """Median wall seconds of ``repeats`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=31)
    ap.add_argument("--baseline-repeats", type=int, default=3)
    ap.add_argument("--impacts", type=int, default=50)
    ap.add_argument("--modes", type=int, default=16)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--rate", type=int, default=44100)
    ap.add_argument("--entry", choices=["largest", "median"], default="largest",
                    help="the entry with the most tets, or the median count")
    ap.add_argument("--db", default=None, help="database (default: the tiny test database)")
    args = ap.parse_args()
    print(f"load average before {os.getloadavg()}")
    name, ph = pick_entry(args.db or tiny_db_path(), args.entry)
    rng = np.random.default_rng(0)
    points = ph.surface_vertices[rng.integers(len(ph.surface_vertices), size=args.impacts)]
    impulses = rng.normal(size=(args.impacts, 3))
    times = rng.uniform(0.0, args.duration, args.impacts)
    listener = ph.center + np.array([0.0, 0.0, 3.0])

    t_model, model = timed(lambda: sound_model(ph, listener, "steel", n_modes=args.modes), 3)
    moments = physics_moments(ph, args.modes)
    t_stored, _ = timed(lambda: sound_model(ph, listener, "steel", n_modes=args.modes, moments=moments),
                        args.repeats)
    t_link, kicks = timed(lambda: modal_impulses(model, points, impulses), args.repeats)
    t_synth, y = timed(lambda: synthesize(model, points, impulses, times, args.duration, args.rate), args.repeats)
    t_render, y2 = timed(lambda: render(model, times, kicks, args.duration, args.rate), args.repeats)
    t_ref, y_ref = timed(lambda: render_reference(model, times, kicks, args.duration, args.rate),
                         args.baseline_repeats)
    diff = float(np.max(np.abs(y2 - y_ref)) / np.max(np.abs(y_ref)))
    print(f"entry {name}: {len(ph.tets)} tets, {len(ph.surface_faces)} surface triangles; "
          f"{args.modes} modes, {args.impacts} impacts, {args.duration:g} s at {args.rate} Hz "
          f"({len(y)} float64 samples)")
    print(f"{'what':<38} {'median ms':>10} {'baseline / this':>16}")
    print(f"{'synthesize (link + render)':<38} {1e3 * t_synth:>10.2f} {t_ref / t_synth:>16.1f}")
    print(f"{'render (block phasors)':<38} {1e3 * t_render:>10.2f} {t_ref / t_render:>16.1f}")
    print(f"{'render_reference (baseline)':<38} {1e3 * t_ref:>10.2f} {1.0:>16.1f}")
    print(f"{'modal_impulses (link of the impacts)':<38} {1e3 * t_link:>10.2f}")
    print(f"{'sound_model, moments given':<38} {1e3 * t_stored:>10.2f}")
    print(f"{'sound_model, moments computed':<38} {1e3 * t_model:>10.2f}")
    print(f"max |render - reference| / peak: {diff:.1e}")
    print(f"load average after {os.getloadavg()}")


if __name__ == "__main__":
    main()
