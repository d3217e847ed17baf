"""``shapedb query MESH_FILE`` (match a mesh file against a running service) and ``shapedb sound
MESH_FILE --out hit.wav`` (the sound of one hit on it, from the matched entry's modes)."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def _query(args: argparse.Namespace) -> int:
    from shapedb.client import Client
    from shapedb.meshfile import load_mesh_file

    vertices, faces = load_mesh_file(args.mesh)
    with Client(args.url, timeout=args.timeout, wire_format="json" if args.wire_json else "msgpack") as client:
        res = client.match(vertices, faces, kind=args.kind, occupancy=args.occupancy, mode=args.mode,
                           local=not args.remote, include_physics=args.physics)
    out = {
        "entry_id": res.entry_id, "distance": res.distance, "kind": res.kind, "frame": res.frame,
        "scale": res.scale, "database": res.database, "T": res.T.tolist(), "T_inv": res.T_inv.tolist(),
        "search": res.search,
    }
    if res.physics_blob is not None:
        ph = res.physics_in_query_frame(args.density)
        out["physics"] = {"volume": ph.volume, "mass": ph.mass, "inertia": ph.inertia.tolist(),
                          "frequencies_hz": ph.frequencies_hz[:6].tolist(), "collision_pieces": len(ph.pieces),
                          "tets": int(len(ph.tets))}
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        np.set_printoptions(precision=4, suppress=True)
        print(f"entry {res.entry_id}  distance {res.distance:.4f}  ({res.kind}, frame {res.frame}, "
              f"scale {res.scale:.4g}, database {res.database.get('name')})")
        print("T (query -> normalized):")
        print(res.T)
        if "physics" in out:
            p = out["physics"]
            print(f"mass {p['mass']:.4g} kg  volume {p['volume']:.4g} m^3  tets {p['tets']}  "
                  f"collision pieces {p['collision_pieces']}")
            print("first frequencies (Hz):", ", ".join(f"{f:.1f}" for f in p["frequencies_hz"]))
    return 0


def _sound(args: argparse.Namespace) -> int:
    from shapedb.client import Client
    from shapedb.materials import material_by_name
    from shapedb.meshfile import load_mesh_file
    from shapedb.sound import one_hit, write_wav

    material = material_by_name(args.material)
    vertices, faces = load_mesh_file(args.mesh)
    with Client(args.url, timeout=args.timeout) as client:
        res = client.match(vertices, faces, include_physics=True)
    ph = res.physics_in_query_frame(material.density)
    hit = one_hit(ph, material, args.duration, args.rate, surface=(vertices, faces), point=args.point,
                  impulse=args.impulse, listener=args.listener, n_modes=args.modes)
    samples, point, impulse, listener = hit.samples, hit.point, hit.impulse, hit.listener
    write_wav(args.out, samples, args.rate)
    ringing = hit.ringing_hz
    out = {"entry_id": res.entry_id, "distance": res.distance, "material": material.name,
           "frequencies_hz": ringing.tolist(), "point": point.tolist(), "impulse": impulse.tolist(),
           "listener": listener.tolist(), "peak_pa": float(np.max(np.abs(samples))), "out": str(args.out),
           "duration": args.duration, "rate": args.rate, "samples": int(len(samples))}
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"entry {res.entry_id}  distance {res.distance:.4f}  {material.name}: {len(ringing)} modes "
              f"from {ringing[0]:.1f} Hz" if len(ringing) else f"entry {res.entry_id}: no mode rings")
        print(f"hit at {np.round(point, 4).tolist()} with {np.round(impulse, 5).tolist()} N s; listener "
              f"{np.round(listener, 3).tolist()}; peak {out['peak_pa']:.3g} Pa")
        print(f"wrote {args.out} ({len(samples)} samples, {args.duration:g} s at {args.rate} Hz)")
    return 0


def _register_sound(sub: argparse._SubParsersAction) -> None:
    from shapedb.materials import MATERIALS
    from shapedb.sound import DEFAULT_IMPULSE, DEFAULT_SAMPLE_RATE

    p = sub.add_parser("sound", help="the sound of one hit on a mesh, from the matched entry's modes (WAV)")
    p.add_argument("mesh", help="mesh file (OBJ, STL, PLY, OFF, GLB)")
    p.add_argument("--out", required=True, help="WAV file to write (mono, 16-bit)")
    p.add_argument("--material", default="steel", help=f"one of {', '.join(sorted(MATERIALS))} (default steel)")
    p.add_argument("--url", default="http://127.0.0.1:8000")
    p.add_argument("--point", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="impact point in the mesh's frame (default: the vertex farthest along a fixed direction)")
    p.add_argument("--impulse", type=float, nargs=3, metavar=("JX", "JY", "JZ"),
                   help=f"impulse in N s (default {DEFAULT_IMPULSE} N s along the inward normal, or toward the "
                        "centre for a given --point)")
    p.add_argument("--listener", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="listener position in the mesh's frame (default: 5 bounding radii from the centre)")
    p.add_argument("--duration", type=float, default=2.0, help="seconds (default 2)")
    p.add_argument("--rate", type=int, default=DEFAULT_SAMPLE_RATE, help="samples per second")
    p.add_argument("--modes", type=int, default=None, help="the first N modes only (default all)")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.add_argument("--timeout", type=float, default=10.0)
    p.set_defaults(func=_sound)


def register(sub: argparse._SubParsersAction) -> None:
    _register_sound(sub)
    p = sub.add_parser("query", help="match a mesh file against a running service")
    p.add_argument("mesh", help="mesh file (OBJ, STL, PLY, OFF, GLB)")
    p.add_argument("--url", default="http://127.0.0.1:8000")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--kind", default="improved_voxel", choices=["moment", "voxel", "improved_voxel"])
    p.add_argument("--occupancy", default="surface", choices=["surface", "nodes"])
    p.add_argument("--mode", default="exact", choices=["exact", "paper"])
    p.add_argument("--remote", action="store_true", help="send the mesh instead of a local descriptor")
    p.add_argument("--no-physics", dest="physics", action="store_false", help="do not fetch the physics blob")
    p.add_argument("--density", type=float, default=None, help="density for mass and inertia (default: material)")
    p.add_argument("--timeout", type=float, default=10.0)
    p.add_argument("--wire-json", action="store_true", help="use JSON on the wire instead of msgpack")
    p.set_defaults(func=_query)
