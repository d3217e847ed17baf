"""In-process search time per query: bucketed index vs numpy brute force vs faiss.

Synthetic database: surface occupancy of random solids (superquadrics from
octahedron-like through ellipsoids to boxes, two-lobed shapes, tori), scaled
as the protocol's grid does (largest half-extent = half the grid side),
slightly rotated, voxelized on their surface (a cell is occupied when the
implicit function changes sign over its corners), with a few boundary cells
flipped per entry. Improved-voxel centroids: the corners' positions weighted
by closeness to the surface, in cell-local coordinates.

Baselines, measured in the same run on the same queries:

- numpy brute force (``service.index.BruteForceVoxel``): every entry, same
  word-major packed layout, same exact result;
- faiss ``IndexBinaryFlat``, 1 thread: Hamming k-NN over the same bits. It
  optimizes a different metric (``|A xor B|``, not ``|A xor B| / |A union B|``),
  so it is a speed baseline only; the "agree" column says how often its
  nearest entry has the exact best voxel distance.

Usage: ``python bench/bench_search.py [--seed 0] [--quick]``. Seeded; about
two minutes on 2 cores (``--quick``: seconds).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from service.index import BruteForceVoxel, VoxelIndex

#: Grid side of the benchmark (the protocol's default).
GRID = 10
#: Distinct base solids; entries are noisy copies of them.
N_BASE = 20_000
#: Corner-evaluation batch (bases per numpy batch).
BATCH = 4_096
#: Boundary cells flipped per entry: candidates drawn, kept if near the surface.
FLIP_CANDIDATES = 24
#: Two distances are "the same" for the agreement columns within this.
AGREE_TOL = 1e-12


# ------------------------------------------------------------------ shapes

def _rotations(rng: np.random.Generator, m: int, max_angle: float) -> np.ndarray:
    """Small random rotations ``(m, 3, 3)``: random axis, angle up to ``max_angle`` rad."""
    axis = rng.normal(size=(m, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ang = rng.uniform(0, max_angle, size=m)
    k = np.zeros((m, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(0, 2, 1)
    s, c = np.sin(ang)[:, None, None], (1 - np.cos(ang))[:, None, None]
    return np.eye(3)[None] + s * k + c * (k @ k)


def _implicit(rng: np.random.Generator, pts: np.ndarray) -> np.ndarray:
    """Inside-negative implicit values of ``m`` random solids at ``pts (P, 3)``: ``(m, P)``."""
    m = BATCH
    half = np.sort(rng.uniform(0.15, 1.0, size=(m, 3)), axis=1)[:, ::-1]  # x longest
    half[:, 0] = 1.0
    rot = _rotations(rng, m, 0.35)
    # Shrink so the rotated solid stays inside the grid (largest extent ~ 1).
    local = np.einsum("mij,pj->mpi", rot, pts) / 0.97
    family = rng.choice(4, size=m, p=[0.55, 0.2, 0.15, 0.1])
    p = rng.uniform(1.0, 8.0, size=(m, 1))
    x, y, z = (np.abs(local[..., i]) / half[:, i:i + 1] for i in range(3))
    f = x ** p + y ** p + z ** p - 1.0  # superquadric (family 0)
    # Two lobes along x (family 1): union of two superquadrics.
    sep = rng.uniform(0.3, 0.6, size=(m, 1))
    xl = np.abs(np.abs(local[..., 0]) - sep) / (1.0 - sep)
    f1 = xl ** p + y ** p + z ** p - 1.0
    f = np.where(family[:, None] == 1, f1, f)
    # Torus in the x-y plane (family 2).
    ring = rng.uniform(0.25, 0.45, size=(m, 1))
    rxy = np.hypot(local[..., 0], local[..., 1] / np.maximum(half[:, 1:2], 0.5))
    f2 = ((rxy - (1.0 - ring)) ** 2 + (local[..., 2] / half[:, 2:3]) ** 2 * ring ** 2) / ring ** 2 - 1.0
    f = np.where(family[:, None] == 2, f2, f)
    # A fragment (family 3): the superquadric cut by a random plane.
    normal = rng.normal(size=(m, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    cut = np.einsum("mpi,mi->mp", local, normal) - rng.uniform(-0.2, 0.5, size=(m, 1))
    f = np.where(family[:, None] == 3, np.maximum(f, cut), f)
    return f


def synthetic_shapes(rng: np.random.Generator, n_base: int, grid: int = GRID):
    """Surface occupancy and centroids of ``n_base`` random solids.

    Returns
    -------
    flags : (n_base, n^3) bool
    cent : (n_base, n^3, 3) float32
        Cell-local centroid estimate of every cell (meaningful where occupied).
    near : (n_base, n^3) bool
        Cells within one step of the surface (candidates for noise flips).
    """
    t = np.linspace(-1.0, 1.0, grid + 1)
    corners = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    offs = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    cell_ix = np.stack(np.meshgrid(np.arange(grid), np.arange(grid), np.arange(grid), indexing="ij"), -1).reshape(-1, 3)
    corner_of = ((cell_ix[:, None, :] + offs[None]) * [(grid + 1) ** 2, grid + 1, 1]).sum(-1)  # (n^3, 8)
    flags, cents, nears = [], [], []
    made = 0
    while made < n_base:
        f = _implicit(rng, corners)[:, corner_of]  # (m, n^3, 8)
        occ = (f.min(axis=2) < 0) & (f.max(axis=2) >= 0)
        w = 1.0 / (np.abs(f) + 0.05)
        cent = np.einsum("mck,kd->mcd", w, offs.astype(np.float64)) / w.sum(axis=2, keepdims=True)
        cube = occ.reshape(-1, grid, grid, grid)
        grown = cube.copy()
        for ax in (1, 2, 3):
            grown |= np.roll(cube, 1, axis=ax) | np.roll(cube, -1, axis=ax)
        good = occ.sum(axis=1) > 0
        flags.append(occ[good])
        cents.append(cent[good].astype(np.float32))
        nears.append(grown.reshape(occ.shape)[good])
        made += int(good.sum())
    return (np.concatenate(flags)[:n_base], np.concatenate(cents)[:n_base], np.concatenate(nears)[:n_base])


def synthetic_database(rng: np.random.Generator, n_entries: int, shapes, improved: bool):
    """``n_entries`` noisy copies of random base shapes, packed.

    Returns
    -------
    bits : (N, B) uint8
    centroids : (T, 3) float32 or None
    offsets : (N + 1,) int64 or None
    """
    flags_b, cent_b, near_b = shapes
    cells = flags_b.shape[1]
    bits, cparts, counts = [], [], []
    for s in range(0, n_entries, 50_000):
        m = min(50_000, n_entries - s)
        src = rng.integers(flags_b.shape[0], size=m)
        fl = flags_b[src].copy()
        cand = rng.integers(cells, size=(m, FLIP_CANDIDATES))
        rows = np.repeat(np.arange(m), FLIP_CANDIDATES)
        keep = near_b[src][rows, cand.ravel()] & (rng.random(rows.size) < rng.uniform(0, 1, m)[rows])
        fl[rows[keep], cand.ravel()[keep]] ^= True
        fl[fl.sum(axis=1) == 0, 0] = True
        bits.append(np.packbits(fl, axis=1, bitorder="little"))
        if improved:
            r, c = np.nonzero(fl)
            jitter = rng.normal(0, 0.03, size=(r.size, 3))
            cparts.append(np.clip(cent_b[src[r], c] + jitter, 0, 1).astype(np.float32))
            counts.append(fl.sum(axis=1))
    bits = np.concatenate(bits)
    if not improved:
        return bits, None, None
    counts = np.concatenate(counts)
    return bits, np.concatenate(cparts), np.concatenate(([0], np.cumsum(counts))).astype(np.int64)


def queries(rng: np.random.Generator, m: int, improved: bool):
    """``m`` single-frame queries from fresh solids (not database copies)."""
    flags, cent, _ = synthetic_shapes(rng, m)
    out = []
    for j in range(m):
        bits = np.packbits(flags[j], bitorder="little")
        c = cent[j][flags[j]].astype(np.float64) if improved else None
        out.append([(bits, c)])
    return out


# ------------------------------------------------------------------ timing

#: Passes over the query set per method; the fastest pass is reported (the
#: machine is shared, and the first pass also pays for cold caches).
REPEATS = 5


def _time(fn, qs) -> tuple[float, list]:
    """Mean ms per query of the fastest of :data:`REPEATS` passes, and the results."""
    fn(qs[0])  # warm-up
    best = float("inf")
    for _ in range(REPEATS):
        res = []
        t0 = time.perf_counter()
        for q in qs:
            res.append(fn(q))
        best = min(best, time.perf_counter() - t0)
    return best / len(qs) * 1e3, res


def run_case(rng, shapes, n_entries: int, improved: bool, n_queries: int, faiss_mod) -> list[dict]:
    t0 = time.perf_counter()
    bits, cents, offs = synthetic_database(rng, n_entries, shapes, improved)
    index = VoxelIndex(bits, GRID, cents, offs)
    brute = BruteForceVoxel(bits, GRID, cents, offs)
    build = time.perf_counter() - t0
    qs = queries(rng, n_queries, improved)
    counts = np.bitwise_count(bits).sum(axis=1)
    kind = "improved" if improved else "voxel"
    print(f"# {kind} N={n_entries}: {index.n_buckets} buckets, counts {counts.min()}..{counts.max()} "
          f"(median {int(np.median(counts))}), index {index.nbytes / 2**20:.1f} MiB, data+build {build:.1f} s",
          flush=True)

    rows = []
    t_exact, r_exact = _time(lambda q: index.search(q, k=1), qs)
    t_paper, r_paper = _time(lambda q: index.search(q, k=1, mode="paper", radius=6), qs)
    t_brute, r_brute = _time(lambda q: brute.search(q, k=1), qs)
    exact_d = np.array([r[0].distance for r in r_exact])
    if not all(list(a) == list(b) for a, b in zip(r_exact, r_brute)):
        raise RuntimeError("exact index disagrees with brute force")
    paper_ok = np.mean([len(r) and abs(r[0].distance - d) <= AGREE_TOL for r, d in zip(r_paper, exact_d)])

    t_faiss = faiss_agree = None
    if faiss_mod is not None and not improved:
        fidx = faiss_mod.IndexBinaryFlat(bits.shape[1] * 8)
        fidx.add(bits)

        def fsearch(q):
            return fidx.search(q[0][0][None, :], 1)[1][0, 0]

        t_faiss, r_faiss = _time(fsearch, qs)
        agree = []
        for q, j, d in zip(qs, r_faiss, exact_d):
            dj = brute.distances(q)[0, int(j)]
            agree.append(abs(dj - d) <= AGREE_TOL)
        faiss_agree = float(np.mean(agree))

    def stat(res, field):
        return float(np.mean([getattr(r.stats, field) for r in res]))

    for name, t, res, extra in [
        ("index exact", t_exact, r_exact, "= brute"),
        ("index paper r=6", t_paper, r_paper, f"best found {paper_ok:.0%}"),
        ("numpy brute force", t_brute, None, ""),
        ("faiss BinaryFlat (Hamming)", t_faiss, None, None if faiss_agree is None else f"agree {faiss_agree:.0%}"),
    ]:
        if t is None:
            continue
        rows.append(dict(kind=kind, n=n_entries, method=name, ms=t,
                         vs_brute=t_brute / t, vs_faiss=None if t_faiss is None else t_faiss / t,
                         buckets=None if res is None else stat(res, "buckets_visited"),
                         total=index.n_buckets,
                         scanned=None if res is None else stat(res, "entries_scanned"),
                         terms=None if res is None or not improved else stat(res, "centroid_terms"),
                         note=extra or ""))
    return rows


def print_table(rows: list[dict]) -> None:
    print()
    print("| kind | N | method | µs/query | speed-up vs brute | speed-up vs faiss | buckets visited | "
          "entries scanned | centroid terms | note |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        def fmt(x, f):
            return "" if x is None else format(x, f)
        buckets = "" if r["buckets"] is None else f"{r['buckets']:.1f} / {r['total']}"
        print(f"| {r['kind']} | {r['n']:,} | {r['method']} | {1e3 * r['ms']:,.1f} | {fmt(r['vs_brute'], '.1f')}x | "
              f"{fmt(r['vs_faiss'], '.1f')}{'x' if r['vs_faiss'] is not None else ''} | {buckets} | "
              f"{fmt(r['scanned'], ',.0f')} | {fmt(r['terms'], ',.0f')} | {r['note']} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    args = ap.parse_args()
    try:
        import faiss
        faiss.omp_set_num_threads(1)
    except ImportError:
        faiss = None
        print("# faiss not installed: no faiss baseline")
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    shapes = synthetic_shapes(rng, 2_000 if args.quick else N_BASE)
    print(f"# {shapes[0].shape[0]} base solids in {time.perf_counter() - t0:.1f} s", flush=True)
    cases = [(4_500, False, 50), (1_000_000, False, 20), (4_500, True, 50), (100_000, True, 10)]
    if args.quick:
        cases = [(4_500, False, 10), (20_000, False, 5), (4_500, True, 10), (10_000, True, 5)]
    rows = []
    for n, improved, nq in cases:
        rows += run_case(rng, shapes, n, improved, nq, faiss)
    print_table(rows)
    print(f"\n# total {time.perf_counter() - t0:.0f} s, seed {args.seed}, grid {GRID}, k = 1, 1 query frame")


if __name__ == "__main__":
    main()
