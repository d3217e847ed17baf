"""A synthetic database of N entries (default 1,000,000) from the real descriptors of ``tiny``.

Descriptors: entry ``i`` is a noisy replica of the descriptor record of the
``tiny`` entry at position ``i % 60`` (its five variants, grid 10), perturbed
so that every entry is distinct and stays a well-formed descriptor:

- occupancy, per rule (surface, nodes): a Poisson(``FLIPS``) number of cells
  flipped, each either an occupied cell turned empty (its centroid row goes)
  or an empty cell next to an occupied one turned occupied (a centroid row,
  uniform in the cell, comes); ``voxel/<rule>`` and ``improved_voxel/<rule>``
  get the same bits, as the builder writes them;
- centroids: every kept centroid moved by a normal jitter of ``JITTER`` cell
  units per axis, clipped to the cell ``[0, 1]^3``; stored as float64;
- moments: each multiplied by ``exp(N(0, MOMENT_JITTER))``, then sorted;
- ``T`` and ``genus``: the source's.

Payloads: small and real, one physics for every entry. The builder's stages
(``builder.modal.modal_analysis`` with quadratic tetrahedra and stretch
sensitivities, ``builder.collision.collision_shape``, the mass properties)
run once on a box of half-extents (1, 0.8, 0.6) split into 6 tetrahedra
(Kuhn's triangulation of the cube, no fTetWild), and every entry's payload
record is that payload with its own ``id`` (``builder.pipeline.payload_record``
then ``store.layout.pack``; about 9 KB). The real payloads of ``tiny`` (31 to
354 KB, median 96 KB) would take about 100 GB at a million entries. The meta
record is the builder's ``meta_record`` of that box with the entry's own id,
name (``<source name>~<i>``), family ``synthetic`` (``params: {source}``)
and payload checksums. So the physics of an entry is not that of its
descriptor's shape: the database measures the index and the store at size,
not the answers' physics.

Writing: through ``store.DatabaseWriter`` (its manifest, resume and
``finish``: counts, content checksum, report), with ``BATCH`` entries per
write transaction of the writer's own environment (``writer.env``,
``writer.dbs``, under ``store.writer.disk_write``) instead of
``writer.write``'s one synced transaction per entry, which would spend about
a million fsyncs. A batch is atomic: a killed run resumes at the first batch
not written (the noise of batch ``b`` is drawn from ``default_rng([seed,
b])``, so a resumed run writes the same records).

Usage::

    .venv/bin/python bench/synth_million.py --out data/million [--entries 1000000] [--seed 0] [--verify]

prints the build time, the disk size and, with ``--verify``, the time of
``store.verify_database`` and its problems.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from builder.collision import collision_shape  # noqa: E402
from builder.manifest import initial_manifest  # noqa: E402
from builder.materials import STEEL  # noqa: E402
from builder.modal import modal_analysis  # noqa: E402
from builder.pipeline import (  # noqa: E402
    VARIANTS,
    BuildOptions,
    EntryParts,
    apply_transform,
    descriptor_record,
    meta_record,
    payload_record,
)
from builder.report import build_report  # noqa: E402
from builder.shapes import Task  # noqa: E402
from shapedb.geometry import normalization_of, prepare_solid, tet_mass_properties  # noqa: E402
from shapedb.wire import decode_array, encode_array  # noqa: E402
from store import DatabaseReader, DatabaseWriter, layout  # noqa: E402
from store.verify import verify_database  # noqa: E402
from store.writer import disk_write  # noqa: E402

#: Generator version: part of the build key (a change of the noise model is another database).
GENERATOR_VERSION = 1
#: Mean number of occupancy cells flipped per rule and entry (Poisson).
FLIPS = 2.0
#: Standard deviation of the centroid jitter, cell units per axis.
JITTER = 0.03
#: Standard deviation of the log of each moment's factor.
MOMENT_JITTER = 0.02
#: Entries per write transaction.
BATCH = 2_000
#: The box of the shared payload: half-extents.
BOX_HALF = (1.0, 0.8, 0.6)
#: Kuhn's triangulation of the cube (corner index = x + 2 y + 4 z): 6 tetrahedra around the diagonal 0-7.
KUHN_TETS = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]],
                     dtype=np.int64)


# ------------------------------------------------------------------ payload

def _box_surface() -> tuple[np.ndarray, np.ndarray]:
    """The box's corners ``(8, 3) float64`` (index x + 2y + 4z) and its 12 outward faces ``(12, 3) int64``."""
    corners = np.array([[(i & 1) * 2 - 1, ((i >> 1) & 1) * 2 - 1, ((i >> 2) & 1) * 2 - 1] for i in range(8)],
                       dtype=np.float64) * np.asarray(BOX_HALF)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    faces = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return corners, np.asarray(faces, dtype=np.int64)


def shared_payload() -> tuple[dict, dict]:
    """The payload record (dict, before packing, id 0) and meta record (dict) of the 6-tet box."""
    v, f = _box_surface()
    solid = prepare_solid(v, f, open_mesh="reject")
    source_T = normalization_of(solid).transform(0)
    normalized = prepare_solid(apply_transform(source_T, solid.vertices), solid.faces, open_mesh="reject")
    if len(normalized.vertices) != 8:
        raise RuntimeError(f"the box's surface has {len(normalized.vertices)} vertices after preparation, not 8")
    tet_v = np.asarray(normalized.vertices, dtype=np.float64)
    # prepare_solid keeps the corners; map Kuhn's corner order onto its vertex order by position.
    src = apply_transform(source_T, v)
    order = np.array([int(np.argmin(np.linalg.norm(tet_v - p, axis=1))) for p in src])
    tets = order[KUHN_TETS]
    tet_mass = tet_mass_properties(tet_v, tets)
    modes = modal_analysis(tet_v, tets, STEEL, BuildOptions().n_modes, order=2, stretch=True)
    shape = collision_shape(normalized.vertices, normalized.faces)
    parts = EntryParts(solid, source_T, normalized, tet_v, tets, tet_mass, descriptor_record(normalized, 10),
                       modes, shape)
    payload = payload_record(0, parts, STEEL)
    task = Task(0, "synthetic", {"source": 0.0}, "box-6tets", v, f)
    meta = meta_record(task, parts, layout.pack(payload))
    meta["timings"] = {}
    return payload, meta


# -------------------------------------------------------------- descriptors

@dataclass
class Occupancy:
    """One occupancy rule of a source entry, dense over the grid's cells.

    flags : (C,) bool, occupied cells; cents : (C, 3) float64, cell-local centroids (0 where empty);
    frontier : (E,) int64, empty cells with an occupied 6-neighbour; cells : (a,) int64, occupied cells.
    """

    flags: np.ndarray
    cents: np.ndarray
    frontier: np.ndarray
    cells: np.ndarray


@dataclass
class Source:
    """A ``tiny`` entry's descriptor record, decoded."""

    entry_id: int
    name: str
    record: dict
    moments: np.ndarray
    occ: dict  # rule -> Occupancy


def _occupancy(rec: dict, grid: int, what: str) -> Occupancy:
    n_cells = grid ** 3
    bits = decode_array(rec["bits"], f"{what}.bits", "|u1", ((n_cells + 7) // 8,))
    flags = np.unpackbits(bits, count=n_cells, bitorder="little").astype(bool)
    cells = np.flatnonzero(flags)
    cents = np.zeros((n_cells, 3), dtype=np.float64)
    cents[cells] = decode_array(rec["centroids"], f"{what}.centroids", "<f8", (cells.size, 3))
    cube = flags.reshape(grid, grid, grid)
    near = np.zeros_like(cube)
    for axis in range(3):
        near |= np.roll(cube, 1, axis) & (np.arange(grid) != 0).reshape([-1 if a == axis else 1 for a in range(3)])
        near |= np.roll(cube, -1, axis) & (np.arange(grid) != grid - 1).reshape(
            [-1 if a == axis else 1 for a in range(3)])
    frontier = np.flatnonzero(near.reshape(-1) & ~flags)
    return Occupancy(flags, cents, frontier, cells)


def load_sources(path: str) -> tuple[list[Source], dict]:
    """The descriptor records of the database at ``path``, decoded, and its manifest."""
    reader = DatabaseReader(path)
    try:
        grid = int(reader.manifest["grid"])
        out = []
        for entry_id, rec in reader.iter_descriptors():
            moments = decode_array(rec["moment/surface"]["moments"], "moments", "<f8", (3,))
            occ = {}
            for rule in ("surface", "nodes"):
                imp, vox = rec[f"improved_voxel/{rule}"], rec[f"voxel/{rule}"]
                if vox["bits"]["data"] != imp["bits"]["data"]:
                    raise RuntimeError(f"{path}: entry {entry_id}: voxel/{rule} and improved_voxel/{rule} differ")
                occ[rule] = _occupancy(imp, grid, f"descriptors {entry_id} {rule}")
            out.append(Source(entry_id, reader.meta(entry_id)["name"], rec, moments, occ))
        return out, dict(reader.manifest)
    finally:
        reader.close()


def _perturbed_occupancy(o: Occupancy, rng: np.random.Generator) -> tuple[bytes, bytes]:
    """Packed bits and float64 centroid bytes of one noisy replica of ``o``."""
    flags = o.flags.copy()
    cents = np.clip(o.cents + rng.normal(0.0, JITTER, o.cents.shape), 0.0, 1.0)
    for _ in range(int(rng.poisson(FLIPS))):
        if rng.random() < 0.5 and o.cells.size > 1:
            flags[o.cells[rng.integers(o.cells.size)]] = False
        elif o.frontier.size:
            c = o.frontier[rng.integers(o.frontier.size)]
            flags[c] = True
            cents[c] = rng.random(3)
    if not flags.any():
        flags[o.cells[0]] = True
    return np.packbits(flags, bitorder="little").tobytes(), np.ascontiguousarray(cents[flags]).tobytes()


def replica(src: Source, rng: np.random.Generator) -> dict:
    """A noisy descriptor record (dict of the five variants) of ``src``."""
    rec = {}
    moments = np.sort(src.moments * np.exp(rng.normal(0.0, MOMENT_JITTER, 3)))
    by_rule = {rule: _perturbed_occupancy(o, rng) for rule, o in src.occ.items()}
    for variant in VARIANTS:
        kind, _, rule = variant.partition("/")
        r = dict(src.record[variant])
        if kind == "moment":
            r["moments"] = encode_array(moments)
        else:
            bits, cents = by_rule[rule]
            r["bits"] = {"dtype": "|u1", "shape": [len(bits)], "data": bits}
            if kind == "improved_voxel":
                r["centroids"] = {"dtype": "<f8", "shape": [len(cents) // 24, 3], "data": cents}
        rec[variant] = r
    return rec


# ------------------------------------------------------------------ writing

def build_key(n: int, seed: int, source_checksum: str) -> str:
    """The build key of a synthetic database: generator version, size, seed and the sources' checksum."""
    text = f"synth_million/{GENERATOR_VERSION}/{n}/{seed}/{source_checksum}/{FLIPS}/{JITTER}/{MOMENT_JITTER}"
    return hashlib.sha256(text.encode()).hexdigest()


def batch_records(ids: range, sources: list[Source], payload: dict, meta: dict, seed: int, batch: int):
    """``(key, meta, descriptors, payload)`` msgpack bytes of the entries ``ids`` (one batch)."""
    rng = np.random.default_rng([seed, ids.start // batch])
    out = []
    for i in ids:
        src = sources[i % len(sources)]
        blob = layout.pack(dict(payload, id=i))
        m = dict(meta, id=i, name=f"{src.name}~{i}", params={"source": float(src.entry_id)},
                 payload_bytes=len(blob), **layout.payload_checksums(blob))
        out.append((layout.encode_id(i), layout.pack(m), layout.pack(replica(src, rng)), blob))
    return out


def generate(out: str, n: int, seed: int = 0, source_path: str | None = None, batch: int = BATCH,
             log=print) -> dict:
    """Write (or resume) the synthetic database at ``out``; returns its final manifest."""
    if source_path is None:
        from tests.tinydb import tiny_db_path

        source_path = tiny_db_path()
    t0 = time.perf_counter()
    sources, src_manifest = load_sources(source_path)
    payload, meta = shared_payload()
    options = BuildOptions(grid=int(src_manifest["grid"]))
    families = {"synthetic": {"description": f"noisy replicas of the descriptors of {src_manifest['name']}",
                              "params": ["source"], "count": n}}
    manifest = initial_manifest("million" if n == 1_000_000 else f"synthetic-{n}", "synthetic", options,
                                build_key(n, seed, str(src_manifest["checksum"])), n, families)
    writer = DatabaseWriter(out, manifest)
    try:
        if writer.was_complete:
            log(f"{out}: already complete ({writer.manifest['entries']} entries)")
            if not writer.columns_current():
                log(f"  wrote its descriptor columns in {writer.write_columns():.1f} s")
            return writer.manifest
        done = writer.done_ids()
        log(f"{len(sources)} sources, payload {len(layout.pack(payload))} bytes; {len(done)} entries already there")
        t_write = time.perf_counter()
        for start in range(0, n, batch):
            ids = range(start, min(n, start + batch))
            if ids.start in done:
                continue
            recs = batch_records(ids, sources, payload, meta, seed, batch)
            with disk_write(writer.path, f"entries {ids.start}..{ids.stop - 1}"), \
                    writer.env.begin(write=True) as txn:
                for key, m, d, p in recs:
                    txn.put(key, m, db=writer.dbs[layout.DB_META])
                    txn.put(key, d, db=writer.dbs[layout.DB_DESCRIPTORS])
                    txn.put(key, p, db=writer.dbs[layout.DB_PAYLOADS])
            if (ids.stop // batch) % 50 == 0:
                rate = (ids.stop - len(done)) / max(time.perf_counter() - t_write, 1e-9)
                log(f"  {ids.stop} / {n} entries ({rate:.0f} entries/s)")
        report = build_report(writer.iter_records(layout.DB_META), [], time.perf_counter() - t0,
                              writer.data_bytes(), 1, "synth_million", len(done))
        final = writer.finish(report)
        log(f"written in {time.perf_counter() - t0:.1f} s")
        return final
    finally:
        writer.close()


def disk_bytes(path: str) -> int:
    """Bytes allocated on disk by the files of a directory (sparse files count what they hold)."""
    return sum(os.stat(os.path.join(path, f)).st_blocks * 512 for f in os.listdir(path))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="data/million")
    ap.add_argument("--entries", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--verify", action="store_true", help="run store.verify_database afterwards (minutes at 1M)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    m = generate(args.out, args.entries, args.seed, batch=args.batch)
    wall = time.perf_counter() - t0
    size = disk_bytes(args.out)
    print(f"entries {m['entries']}, build {wall:.1f} s, data.mdb {size / 1e9:.2f} GB on disk "
          f"({size / max(m['entries'], 1):.0f} bytes per entry)")
    if args.verify:
        t0 = time.perf_counter()
        problems = verify_database(args.out)
        print(f"verify {time.perf_counter() - t0:.1f} s: " + ("sound" if not problems else "; ".join(problems[:5])))
        return 1 if problems else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
