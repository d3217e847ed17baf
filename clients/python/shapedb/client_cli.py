"""``shapedb query MESH_FILE --url URL [--json]``: match a mesh file against a running service."""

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


def register(sub: argparse._SubParsersAction) -> None:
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
