"""The one ``shapedb`` command line.

The SDK provides ``describe`` (and ``query``); the server distribution adds
``build``, ``inspect``, ``verify``, ``serve`` and ``load`` through the
``shapedb.commands`` entry-point group, so that a client-only install still
has a working CLI.
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib.metadata import entry_points

from shapedb.errors import ShapedbError


def _describe(args: argparse.Namespace) -> int | None:
    from shapedb.geometry import describe
    from shapedb.meshfile import load_mesh_file
    from shapedb.wire import descriptor_to_wire

    vertices, faces = load_mesh_file(args.mesh)
    desc = describe(vertices, faces, kind=args.kind, grid=args.grid, occupancy=args.occupancy,
                    open_mesh=args.open_mesh)
    json.dump(descriptor_to_wire(desc, binary=False), sys.stdout, indent=None if args.compact else 1)
    sys.stdout.write("\n")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the SDK's subcommands to an argparse subparsers object."""
    p = sub.add_parser("describe", help="print a mesh file's normalization and descriptor as JSON")
    p.add_argument("mesh", help="mesh file (OBJ, STL, PLY, OFF, GLB)")
    p.add_argument("--kind", default="improved_voxel", choices=["moment", "voxel", "improved_voxel"])
    p.add_argument("--grid", type=int, default=10)
    p.add_argument("--occupancy", default="surface", choices=["surface", "nodes"])
    p.add_argument("--open-mesh", default="hull", choices=["hull", "reject"],
                   help="what to do with a mesh that is not closed")
    p.add_argument("--compact", action="store_true", help="one-line JSON")
    p.set_defaults(func=_describe)
    try:
        from shapedb import client_cli
    except ImportError:
        return
    client_cli.register(sub)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="shapedb", description="physics for any surface mesh, in milliseconds")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    for ep in sorted(entry_points(group="shapedb.commands"), key=lambda e: e.name):
        try:
            hook = ep.load()
        except ImportError as exc:
            print(f"shapedb: commands of {ep.name!r} unavailable: {exc}", file=sys.stderr)
            continue
        hook(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ShapedbError as exc:
        print(f"shapedb {args.command}: error [{exc.code}]: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"shapedb {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
