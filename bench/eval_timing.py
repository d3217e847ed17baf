"""Timings of the lookup: in process, over HTTP, and against the database size.

In process, a lookup is what the service does for one mesh (``service.matching``):
the SDK descriptor of the query (improved voxel, surface occupancy, grid 10,
all admissible frames), the exact :class:`service.index.VoxelIndex` search,
and reading, decoding and adapting the winning entry's payload
(:meth:`shapedb.payload.Physics.in_query_frame` with the service's guards). Over HTTP it is one
``Client.match`` round trip to ``shapedb serve`` on 127.0.0.1 with the
payload inlined, plus its adaptation to the query frame.

The database-size curve times the search alone (plus the measured constant
descriptor and payload costs) on indexes over subsets of the real entries
and over synthetic databases made by replicating real descriptors with noise
(:func:`synthetic_descriptors`).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time

import numpy as np

from service.index import VoxelIndex
from shapedb.geometry import describe
from shapedb.payload import decode_physics

PAPER_MS_PER_FRAGMENT = 4.0
PAPER_ENTRIES = 4500
SERVER_START_TIMEOUT = 120.0


def _median_time(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def lookup_in_process(vertices, faces, vi, reader, grid, repeats=3, adapt="affine"):
    """Median seconds of the three lookup steps for one query mesh, as ``service.matching.run`` takes them.

    Parameters
    ----------
    vertices : (n, 3) float64, faces : (m, 3) int64
    vi : service.indexes.VariantIndex (improved voxel, surface, the database's grid)
    reader : DatabaseReader
    grid : int
    repeats : int
    adapt : str, the payload step's adaptation: ``affine`` (the service's default) or ``similarity``

    Returns
    -------
    dict: describe, search, payload, total (seconds), entry_id (int), stretched (bool: the
    adaptation applied a stretch)
    """
    t_desc, desc = _median_time(lambda: describe(vertices, faces, "improved_voxel", grid, "surface"), repeats)
    frames = [(f.bits, f.centroids) for f in desc.frames]
    t_search, res = _median_time(lambda: vi.index.search(frames, k=1, mode="exact", genus=desc.genus), repeats)
    hit = res[0]
    entry = int(vi.row_ids[hit.entry_id])
    T = desc.frames[hit.frame_index].T
    # The service's frame=query answer: the affine adaptation with the match's guards (distance, the
    # query's genus against the index's genus of the entry); radiation moments are not computed.
    kw = dict(moments=desc.moments, kind=vi.kind, distance=float(hit.distance), genus=desc.genus,
              db_genus=vi.genus_of(hit.entry_id), adapt=adapt)
    t_pay, ph = _median_time(lambda: decode_physics(reader.payload_bytes(entry)).in_query_frame(T, **kw), repeats)
    return {"describe": t_desc, "search": t_search, "payload": t_pay, "total": t_desc + t_search + t_pay,
            "entry_id": entry, "stretched": bool(ph.adaptation.applied)}


# ------------------------------------------------------------------ HTTP

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shapedb_executable():
    """Path of the ``shapedb`` command next to this interpreter, or on PATH (or None)."""
    here = os.path.join(os.path.dirname(sys.executable), "shapedb")
    return here if os.path.isfile(here) else shutil.which("shapedb")


class LocalServer:
    """``shapedb serve --db DIR`` on 127.0.0.1 as a subprocess (context manager).

    Attributes
    ----------
    url : str or None; error : str ("" when it started)
    """

    def __init__(self, db, log_path):
        self.db, self.log_path = db, log_path
        self.proc, self.url, self.error = None, None, ""

    def __enter__(self):
        import httpx

        exe = shapedb_executable()
        if exe is None:
            self.error = "no shapedb command"
            return self
        port = _free_port()
        self._log = open(self.log_path, "w")
        env = dict(os.environ)
        self.proc = subprocess.Popen([exe, "serve", "--db", self.db, "--host", "127.0.0.1", "--port", str(port),
                                      "--log-level", "warning"], stdout=self._log, stderr=subprocess.STDOUT, env=env)
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + SERVER_START_TIMEOUT
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self.error = f"shapedb serve exited with code {self.proc.returncode} (log: {self.log_path})"
                return self
            try:
                if httpx.get(url + "/readyz", timeout=2.0).status_code == 200:
                    self.url = url
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        self.error = f"shapedb serve not ready within {SERVER_START_TIMEOUT:.0f} s (log: {self.log_path})"
        return self

    def __exit__(self, *exc):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc is not None:
            self._log.close()


def lookup_http(client, vertices, faces, repeats=3):
    """Median seconds of a ``Client.match`` (descriptor computed locally, payload inlined) + adaptation.

    Returns
    -------
    dict: total (seconds), server_search_micros (int), entry_id (int)
    """
    def once():
        r = client.match(vertices, faces, include_physics=True)
        r.physics_in_query_frame()
        return r

    t, r = _median_time(once, repeats)
    return {"total": t, "server_search_micros": int(r.search.get("micros", -1)) if r.search else -1,
            "entry_id": int(r.entry_id)}


# ------------------------------------------------------- database size curve

def synthetic_descriptors(bits, centroids, offsets, grid, size, seed=0, flips=3, jitter=0.05):
    """A synthetic improved-voxel database of ``size`` entries from real ones.

    Each synthetic entry copies a random real entry, toggles ``Poisson(flips)``
    random cells next to occupied ones (a new cell gets a uniform centroid),
    and jitters every centroid by ``N(0, jitter)`` (clipped to [0, 1]).

    Parameters
    ----------
    bits : (N, B) uint8, centroids : (T, 3) float32, offsets : (N + 1,) int64
    grid : int
    size : int
    seed : int

    Returns
    -------
    bits (size, B) uint8, centroids (T', 3) float32, offsets (size + 1,) int64
    """
    rng = np.random.default_rng(seed)
    n_cells = grid ** 3
    n = len(bits)
    out_bits, out_cents = [], []
    for _ in range(size):
        i = int(rng.integers(n))
        occ = np.unpackbits(bits[i], bitorder="little")[:n_cells].astype(bool)
        cents = np.zeros((n_cells, 3), dtype=np.float32)
        cents[occ] = centroids[offsets[i]:offsets[i + 1]]
        for _ in range(int(rng.poisson(flips))):
            c = int(rng.choice(np.flatnonzero(occ)))
            x, y, z = c // (grid * grid), (c // grid) % grid, c % grid
            d = rng.integers(-1, 2, 3)
            nb = (int(np.clip(x + d[0], 0, grid - 1)) * grid + int(np.clip(y + d[1], 0, grid - 1))) * grid + \
                int(np.clip(z + d[2], 0, grid - 1))
            if occ[nb] and occ.sum() > 1:
                occ[nb] = False
            elif not occ[nb]:
                occ[nb] = True
                cents[nb] = rng.random(3)
        cents[occ] = np.clip(cents[occ] + rng.normal(0.0, jitter, (int(occ.sum()), 3)), 0.0, 1.0)
        packed = np.packbits(np.concatenate([occ, np.zeros(bits.shape[1] * 8 - n_cells, dtype=bool)]),
                             bitorder="little")
        out_bits.append(packed)
        out_cents.append(cents[occ])
    off = np.zeros(size + 1, dtype=np.int64)
    off[1:] = np.cumsum([len(c) for c in out_cents])
    return np.asarray(out_bits, dtype=np.uint8), np.concatenate(out_cents).astype(np.float32), off


def subset_descriptors(bits, centroids, offsets, rows):
    """The improved-voxel arrays of the entries ``rows`` (in that order)."""
    cents = [centroids[offsets[r]:offsets[r + 1]] for r in rows]
    off = np.zeros(len(rows) + 1, dtype=np.int64)
    off[1:] = np.cumsum([len(c) for c in cents])
    return bits[rows], np.concatenate(cents).astype(np.float32), off


def search_time_vs_size(bits, centroids, offsets, grid, query_frame_sets, sizes, seed=0, repeats=3):
    """Median search seconds per query (exact and paper mode) for databases of several sizes.

    Sizes up to the real count subsample the real entries; larger ones are
    synthetic (:func:`synthetic_descriptors`).

    Parameters
    ----------
    query_frame_sets : list of list of (bits, centroids), one per query
    sizes : list of int

    Returns
    -------
    list of dict: size, synthetic (bool), exact_s, paper_s (medians over queries)
    """
    rng = np.random.default_rng(seed)
    n = len(bits)
    rows = []
    for size in sizes:
        if size <= n:
            b, c, o = subset_descriptors(bits, centroids, offsets, np.sort(rng.choice(n, size, replace=False)))
            synthetic = False
        else:
            b, c, o = synthetic_descriptors(bits, centroids, offsets, grid, size, seed=seed + size)
            synthetic = True
        index = VoxelIndex(b, grid, c, o)
        ex, pa = [], []
        for frames in query_frame_sets:
            ex.append(_median_time(lambda: index.search(frames, k=1, mode="exact"), repeats)[0])
            pa.append(_median_time(lambda: index.search(frames, k=1, mode="paper"), repeats)[0])
        rows.append({"size": int(size), "synthetic": synthetic, "exact_s": float(np.median(ex)),
                     "paper_s": float(np.median(pa))})
    return rows
