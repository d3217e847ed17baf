"""Descriptor variants compared by the evaluation, for entries and queries.

A variant is ``(kind, occupancy, grid)``. The database stores grid 10 (the
paper's); entry descriptors at the other grids are computed here, in
process, from each payload's normalized surface with the builder's
:func:`builder.pipeline.descriptor_record` (the code that wrote the stored
records), which is also rerun at grid 10 to check the stored records.

Searches use the brute-force references of :mod:`service.index` (every entry,
every query frame), so the retrieved entry of each variant is the exact
nearest neighbour under that descriptor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.index import BruteForceMoment, BruteForceVoxel
from builder.pipeline import VARIANTS, descriptor_record
from shapedb.geometry import describe_solid, normalization_of, prepare_solid
from shapedb.wire import decode_array

GRIDS = (8, 10, 16)
DB_GRID = 10
DEFAULT = ("improved_voxel", "surface", 10)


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
        for occ in ("surface", "nodes"):
            for g in grids:
                out.append(Variant(kind, occ, g))
    return out


def query_frames(desc):
    """Search-ready frames of a Descriptor: list of (bits, centroids or None)."""
    return [(f.bits, f.centroids if desc.kind == "improved_voxel" else None) for f in desc.frames]


class EntryTable:
    """Descriptors of every database entry for every variant, with brute-force searchers.

    Grid 10 uses the stored records (what the service searches); other grids
    are computed from the payloads' normalized surfaces with the builder's
    own :func:`builder.pipeline.descriptor_record` (the entry's normalized
    frame, identity rotation), and grid 10 is recomputed the same way to
    check the stored records.

    Parameters
    ----------
    ids : (N,) int64, entry ids in row order
    solids : list of N Solid, the entries' normalized surfaces (payloads)
    records : list of N dict, the stored descriptor records (grid 10)
    variants : list of Variant
    check_sample : int or None, entries (seeded sample) whose grid-10 record is checked; all when None
    seed : int

    Attributes
    ----------
    searchers : dict label -> BruteForceVoxel | BruteForceMoment
    arrays : dict label -> dict of the search arrays (bits, centroids, offsets or moments)
    stored_mismatch : dict variant key -> int, entries whose recomputed grid-10
        descriptor differs from the stored one (bits differ or centroids by > 1e-9)
    """

    def __init__(self, ids, solids, records, variants, check_sample=None, seed=0):
        self.ids = np.asarray(ids, dtype=np.int64)
        self.variants = list(variants)
        self.searchers = {}
        self.arrays = {}
        by_grid = {DB_GRID: records}
        for g in sorted({v.grid for v in self.variants if v.kind != "moment"} - {DB_GRID}):
            by_grid[g] = [descriptor_record(s, g) for s in solids]
        rows = np.arange(len(solids))
        if check_sample is not None and check_sample < len(rows):
            rows = np.sort(np.random.default_rng(seed).choice(rows, check_sample, replace=False))
        recomputed = [descriptor_record(solids[i], DB_GRID) for i in rows]
        stored = [records[i] for i in rows]
        self.stored_checked = int(len(rows))
        self.stored_mismatch = {key: self._mismatches(key, stored, recomputed) for key in VARIANTS}
        for var in self.variants:
            if var.kind == "moment":
                m = np.array([decode_array(r["moment/surface"]["moments"]) for r in records], dtype=np.float64)
                self.arrays[var.label] = {"moments": m}
                self.searchers[var.label] = BruteForceMoment(m)
                continue
            key = f"{var.kind}/{var.occupancy}"
            recs = [r[key] for r in by_grid[var.grid]]
            bits = np.array([decode_array(r["bits"]) for r in recs], dtype=np.uint8)
            cents = offsets = None
            if var.kind == "improved_voxel":
                cl = [decode_array(r["centroids"]) for r in recs]
                offsets = np.zeros(len(cl) + 1, dtype=np.int64)
                offsets[1:] = np.cumsum([len(c) for c in cl])
                cents = np.concatenate(cl).astype(np.float32)
            self.arrays[var.label] = {"bits": bits, "centroids": cents, "offsets": offsets}
            self.searchers[var.label] = BruteForceVoxel(bits, var.grid, cents, offsets)

    @staticmethod
    def _mismatches(key, stored, recomputed):
        bad = 0
        for a, b in zip(stored, recomputed):
            ra, rb = a[key], b[key]
            fields = [f for f in ("moments", "bits", "centroids") if f in ra]
            for f in fields:
                x, y = decode_array(ra[f]), decode_array(rb[f])
                if x.shape != y.shape or (f == "bits" and not np.array_equal(x, y)) or \
                        (f != "bits" and np.max(np.abs(x - y), initial=0.0) > 1e-9):
                    bad += 1
                    break
        return bad

    def search(self, var, desc):
        """Best entry row of a query Descriptor under a variant: (row, distance, frame_index)."""
        s = self.searchers[var.label]
        if var.kind == "moment":
            hit = s.search(np.asarray(desc.moments, dtype=np.float64)[None, :], k=1)[0]
        else:
            hit = s.search(query_frames(desc), k=1)[0]
        return int(hit.entry_id), float(hit.distance), int(hit.frame_index)


def describe_query(solid, variants):
    """Descriptors of a prepared query solid for every variant: dict label -> Descriptor.

    All variants share one normalization (same admissible frames, same T per frame).
    """
    norm = normalization_of(solid)
    return {v.label: describe_solid(solid, v.kind, v.grid, v.occupancy, norm=norm) for v in variants}


def entry_solid(physics):
    """The normalized surface of a decoded payload as a Solid (closed, outward)."""
    return prepare_solid(physics.surface_vertices, physics.surface_faces.astype(np.int64), open_mesh="reject")
