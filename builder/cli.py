"""``shapedb build``, ``shapedb inspect`` and ``shapedb verify`` (entry point ``shapedb.commands``)."""

from __future__ import annotations

import json
import os
import sys

VARIANT_ROW_BYTES = 8
"""Per-entry index overhead of a variant in the service (its int64 row id)."""


def _build(args):
    from builder.pipeline import BuildOptions
    from builder.report import format_report
    from builder.runner import build

    options = BuildOptions(n_modes=args.modes) if args.modes is not None else None
    manifest = build(args.preset, args.out, workers=args.workers, dask_address=args.dask,
                     from_meshes=args.from_meshes, name=args.name, options=options, limit=args.limit,
                     progress=not args.no_progress, log=lambda m: print(m, file=sys.stderr),
                     progress_file=args.progress_file)
    print(format_report(manifest))
    return 0


def descriptor_ram(reader):
    """Bytes the service holds in RAM for the descriptors, per variant (dict) -- see service/state.py.

    Bits are kept packed, improved-voxel centroids as float32 with int64 offsets, moments as float64.
    """
    from shapedb.wire import decode_array

    out = {}
    for _, rec in reader.iter_descriptors():
        for variant, r in rec.items():
            n = VARIANT_ROW_BYTES
            if "moments" in r:
                n += 3 * 8
            if "bits" in r:
                n += len(r["bits"]["data"])
            if "centroids" in r:
                n += decode_array(r["centroids"]).shape[0] * 3 * 4 + 8
            out[variant] = out.get(variant, 0) + n
    return out


def inspect_summary(path):
    """A dict describing a database (manifest summary, counts, sizes)."""
    from store import DatabaseReader, columns, layout

    reader = DatabaseReader(path, require_complete=False)
    try:
        m = reader.manifest
        counts = {name.decode(): reader.count(name) for name in layout.ALL_DBS}
        disk = {name.decode(): reader.db_bytes(name) for name in layout.ALL_DBS}
        ram = descriptor_ram(reader)
        stored_columns = columns.status(reader)
    finally:
        reader.close()
    report = m.get("report") or {}
    return {
        "path": os.path.abspath(path),
        "name": m.get("name"), "preset": m.get("preset"), "complete": m.get("complete"),
        "builder_version": m.get("builder_version"), "format_version": m.get("format_version"),
        "created": m.get("created"), "completed": m.get("completed"), "checksum": m.get("checksum"),
        "tasks": m.get("tasks"), "entries": m.get("entries"), "failures": m.get("failures"),
        "counts": counts, "columns": stored_columns, "families": m.get("families"), "material": m.get("material"),
        "modes": m.get("modes"),
        "tetra": m.get("tetra"), "collision": m.get("collision"), "variants": m.get("variants"),
        "grid": m.get("grid"),
        "bytes": {"data_mdb": os.path.getsize(os.path.join(path, "data.mdb")), "on_disk": disk,
                  "descriptors_ram": ram, "descriptors_ram_total": sum(ram.values()),
                  "payloads_on_disk": disk["payloads"]},
        "report": {k: report[k] for k in ("wall_seconds", "workers", "backend", "failures_by_stage", "timings")
                   if k in report},
    }


def _mib(n):
    return f"{n / 2**20:.2f} MiB"


def _inspect(args):
    s = inspect_summary(args.db)
    if args.json:
        json.dump(s, sys.stdout, indent=1, default=str)
        sys.stdout.write("\n")
        return 0
    b = s["bytes"]
    print(f"{s['path']}: {s['name']!r} (preset {s['preset']}), {'complete' if s['complete'] else 'INCOMPLETE'}, "
          f"builder {s['builder_version']}, format {s['format_version']}")
    print(f"created {s['created']}, completed {s['completed']}, checksum {s['checksum']}")
    print(f"tasks {s['tasks']}: entries {s['counts']['meta']} (manifest {s['entries']}), "
          f"failures {s['counts']['failures']} (manifest {s['failures']})")
    for fam, f in (s["families"] or {}).items():
        print(f"  {fam:10s} {f['count']:6d} tasks  {f['description']}")
    print(f"material {s['material']}, modes {s['modes']}, tetra {s['tetra']}, collision {s['collision']}")
    print(f"data.mdb {_mib(b['data_mdb'])}; pages per sub-database: "
          + ", ".join(f"{k} {_mib(v)}" for k, v in b["on_disk"].items()))
    print(f"descriptors need {_mib(b['descriptors_ram_total'])} of RAM in the service "
          f"({', '.join(f'{k} {_mib(v)}' for k, v in b['descriptors_ram'].items())}); "
          f"payloads stay on disk: {_mib(b['payloads_on_disk'])}")
    return 0


def _verify(args):
    from store.verify import verify_database

    problems = verify_database(args.db)
    if problems:
        for p in problems:
            print(f"shapedb verify: {args.db}: {p}", file=sys.stderr)
        return 1
    print(f"{args.db}: sound")
    return 0


def register(sub):
    """Add build, inspect and verify to an argparse subparsers object."""
    p = sub.add_parser("build", help="build (or resume) a shape database")
    p.add_argument("--preset", required=True, help="starter (17 shapes), tiny (60), demo (642) or paper (5040)")
    p.add_argument("--out", required=True, help="database directory (created; a rerun resumes)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run the tasks on this Dask scheduler")
    p.add_argument("--from-meshes", default=None, metavar="DIR", help="append the mesh files of DIR")
    p.add_argument("--name", default=None, help="database name (default: the preset)")
    p.add_argument("--modes", type=int, default=None, help="elastic modes per entry (default 16)")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="only the first N shapes of the preset (tests, benchmarks)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--progress-file", default=None, metavar="FILE",
                   help="keep a JSON progress record in FILE (tasks done of total; docs/api.md, 'Background build')")
    p.set_defaults(func=_build)

    p = sub.add_parser("inspect", help="summary of a database: manifest, counts, sizes")
    p.add_argument("db", help="database directory")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_inspect)

    p = sub.add_parser("verify", help="check a database's checksum and structure (exit 1 when unsound)")
    p.add_argument("db", help="database directory")
    p.set_defaults(func=_verify)
