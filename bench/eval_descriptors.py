"""Descriptor variants compared by the evaluation, for entries and queries.

A variant is ``(kind, occupancy, grid)``. The database stores grid 10 (the
paper's); entry descriptors at the other grids are computed here, in
process, from each payload's normalized surface, in the entry's own
normalized frame as the builder does (``builder.pipeline.descriptor_record``:
the normalization of the normalized surface with the identity rotation).
The voxel kind's occupancy is the improved kind's (same rule, same grid), so
one SDK call per occupancy rule and grid gives both. Grid 10 is recomputed
for a sample of entries, both this way and with the builder's own
``descriptor_record``, and checked against the stored records.

Searches use the brute-force references of :mod:`service.index` (every entry,
every query frame), so the retrieved entry of each variant is the exact
nearest neighbour under that descriptor.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from dataclasses import dataclass, replace

import numpy as np

from builder.pipeline import VARIANTS, descriptor_record
from service.index import BruteForceMoment, BruteForceVoxel
from service.index.validate import record_genus
from shapedb.geometry import describe_solid, normalization_of, prepare_solid
from shapedb.wire import decode_array

GRIDS = (8, 10, 16)
DB_GRID = 10
DEFAULT = ("improved_voxel", "surface", 10)
OCCUPANCIES = ("surface", "nodes")


@dataclass(frozen=True)
class Variant:
    """One descriptor variant: kind, occupancy rule, grid (the moment kind ignores the last two)."""

    kind: str
    occupancy: str
    grid: int

    @property
    def label(self):
        if self.kind == "moment":
            return "moment"
        short = {"voxel": "voxel", "improved_voxel": "improved"}[self.kind]
        return f"{short}/{self.occupancy}/{self.grid}"


def all_variants(grids=GRIDS):
    """moment, then voxel and improved voxel x {surface, nodes} x grids: list of Variant."""
    out = [Variant("moment", "surface", DB_GRID)]
    for kind in ("voxel", "improved_voxel"):
        for occ in OCCUPANCIES:
            for g in grids:
                out.append(Variant(kind, occ, g))
    return out


def entry_frames(solid, grid):
    """Canonical (bits, centroids) of an entry's normalized surface, per occupancy rule, in its own frame.

    Parameters
    ----------
    solid : Solid, the payload's normalized surface
    grid : int

    Returns
    -------
    dict occupancy -> (bits (B,) uint8, centroids (a, 3) float64)
    """
    norm = replace(normalization_of(solid), rotations=np.eye(3)[None])
    out = {}
    for occ in OCCUPANCIES:
        f = describe_solid(solid, "improved_voxel", grid, occ, norm=norm).frames[0]
        out[occ] = (f.bits, f.centroids)
    return out


def _entry_job(args):
    v, f, grids = args
    solid = prepare_solid(v, f, open_mesh="reject")
    return {g: entry_frames(solid, g) for g in grids}


def _builder_job(args):
    v, f = args
    return descriptor_record(prepare_solid(v, f, open_mesh="reject"), DB_GRID)


def _pool_map(fn, jobs, workers):
    if workers <= 1:
        return [fn(j) for j in jobs]
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(workers) as pool:
        return pool.map(fn, jobs, chunksize=4)


def _stored_frames(rec, occ):
    r = rec[f"improved_voxel/{occ}"]
    return decode_array(r["bits"]), decode_array(r["centroids"])


def _differs(a, b):
    (ba, ca), (bb, cb) = a, b
    return not np.array_equal(ba, bb) or ca.shape != cb.shape or np.max(np.abs(ca - cb), initial=0.0) > 1e-9


class EntryTable:
    """Descriptors of every database entry for every variant, with brute-force searchers.

    Parameters
    ----------
    ids : (N,) int64, entry ids in row order
    solids : list of N Solid, the entries' normalized surfaces (payloads)
    records : list of N dict, the stored descriptor records (grid 10: what the service searches)
    variants : list of Variant
    check_sample : int or None, entries (seeded sample) whose grid-10 record is recomputed; all when None
    seed : int
    workers : int, processes for the entry descriptors
    cache : str or None, a directory where the computed frames are kept (keyed by ``cache_key``)
    cache_key : str, e.g. the database checksum

    Attributes
    ----------
    searchers : dict label -> BruteForceVoxel | BruteForceMoment
    arrays : dict label -> dict of the search arrays (bits, centroids, offsets or moments)
    stored_checked : int
    stored_mismatch : dict check -> int, entries whose recomputed grid-10 descriptor differs from the
        stored one (bits differ or centroids by > 1e-9): ``"this module"`` and ``"builder"`` per occupancy
    """

    def __init__(self, ids, solids, records, variants, check_sample=None, seed=0, workers=1, cache=None,
                 cache_key=""):
        self.ids = np.asarray(ids, dtype=np.int64)
        self.variants = list(variants)
        grids = sorted({v.grid for v in self.variants if v.kind != "moment"} - {DB_GRID})
        meshes = [(s.vertices, s.faces) for s in solids]
        computed = self._computed(meshes, grids, workers, cache, cache_key)
        rows = np.arange(len(solids))
        if check_sample is not None and check_sample < len(rows):
            rows = np.sort(np.random.default_rng(seed).choice(rows, check_sample, replace=False))
        mine = _pool_map(_entry_job, [(*meshes[i], (DB_GRID,)) for i in rows], workers)
        theirs = _pool_map(_builder_job, [meshes[i] for i in rows], workers)
        self.stored_checked = int(len(rows))
        self.stored_mismatch = {}
        for occ in OCCUPANCIES:
            stored = [_stored_frames(records[i], occ) for i in rows]
            self.stored_mismatch[f"this module, {occ}"] = sum(
                _differs(m[DB_GRID][occ], s) for m, s in zip(mine, stored))
            self.stored_mismatch[f"builder, {occ}"] = sum(
                _differs(_stored_frames(t, occ), s) for t, s in zip(theirs, stored))
        self.searchers, self.arrays = {}, {}
        # The service ranks entries of the query's genus first (docs/api.md, "Topology"): so do these
        # brute-force searches, with the genus the records store.
        self.genus = record_genus([r.get("improved_voxel/surface") for r in records], "improved_voxel/surface")
        for var in self.variants:
            if var.kind == "moment":
                m = np.array([decode_array(r["moment/surface"]["moments"]) for r in records], dtype=np.float64)
                self.arrays[var.label] = {"moments": m}
                self.searchers[var.label] = BruteForceMoment(m, self.genus)
                continue
            if var.grid == DB_GRID:
                frames = [_stored_frames(r, var.occupancy) for r in records]
            else:
                frames = [c[var.grid][var.occupancy] for c in computed]
            bits = np.array([b for b, _ in frames], dtype=np.uint8)
            cents = offsets = None
            if var.kind == "improved_voxel":
                offsets = np.zeros(len(frames) + 1, dtype=np.int64)
                offsets[1:] = np.cumsum([len(c) for _, c in frames])
                cents = np.concatenate([c for _, c in frames]).astype(np.float32)
            self.arrays[var.label] = {"bits": bits, "centroids": cents, "offsets": offsets}
            self.searchers[var.label] = BruteForceVoxel(bits, var.grid, cents, offsets, genus=self.genus)

    @staticmethod
    def _computed(meshes, grids, workers, cache, cache_key):
        path = None
        if cache:
            h = hashlib.sha256(f"{cache_key}|{grids}|{len(meshes)}".encode()).hexdigest()[:24]
            path = os.path.join(cache, f"entry-frames-{h}.pkl")
            if os.path.isfile(path):
                with open(path, "rb") as fh:
                    return pickle.load(fh)
        out = _pool_map(_entry_job, [(v, f, tuple(grids)) for v, f in meshes], workers)
        if path:
            os.makedirs(cache, exist_ok=True)
            tmp = path + f".{os.getpid()}.tmp"
            with open(tmp, "wb") as fh:
                pickle.dump(out, fh)
            os.replace(tmp, path)
        return out

    def search(self, var, frames, genus=None):
        """Best entry row under a variant: (row, distance, frame_index).

        frames : list of (bits, centroids) (see :func:`describe_query`), or (F, 3) moments for the moment kind
        genus : int or None, the query's genus (the service's combined ranking; None: distance only)
        """
        s = self.searchers[var.label]
        hit = s.search(frames, k=1, genus=genus)[0]
        return int(hit.entry_id), float(hit.distance), int(hit.frame_index)


def describe_query(solid, variants):
    """Search-ready frames of a prepared query for every variant, and the frames' T.

    All variants share one normalization (same admissible frames, same T per
    frame); the voxel kind reuses the improved kind's occupancy.

    Returns
    -------
    frames : dict label -> list of (bits, centroids or None), or (1, 3) moments for "moment"
    Ts : list of (4, 4) float64, one per admissible frame
    """
    norm = normalization_of(solid)
    cache = {}
    out = {}
    for v in variants:
        if v.kind == "moment":
            out[v.label] = np.asarray(norm.moments, dtype=np.float64)[None, :]
            continue
        key = (v.occupancy, v.grid)
        if key not in cache:
            cache[key] = describe_solid(solid, "improved_voxel", v.grid, v.occupancy, norm=norm).frames
        out[v.label] = [(f.bits, f.centroids if v.kind == "improved_voxel" else None) for f in cache[key]]
    Ts = [norm.transform(i) for i in range(len(norm.rotations))]
    return out, Ts


def entry_solid(physics):
    """The normalized surface of a decoded payload as a Solid (closed, outward)."""
    return prepare_solid(physics.surface_vertices, physics.surface_faces.astype(np.int64), open_mesh="reject")


__all__ = ["DEFAULT", "GRIDS", "VARIANTS", "EntryTable", "Variant", "all_variants", "describe_query",
           "entry_frames", "entry_solid"]
