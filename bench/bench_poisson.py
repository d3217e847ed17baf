"""What reusing the build's Poisson ratio costs in frequency when the material changes.

``shapedb.materials.rescale_frequencies`` maps the stored frequencies to another
material by ``sqrt((E'/rho') / (E/rho))``: exact at the same nu. For another nu'
it keeps the build's nu. This script measures the error of that on the tets of
``tiny`` entries (one of each family, as the builder meshed them): each is
solved by ``builder.modal.modal_analysis`` (P2, the build's settings) with the
build material (steel, nu = 0.3) and with the same E and rho at each nu' of
``--nus``; the rescaled frequencies are then the build's (same E/rho), so the
error is ``f(nu') / f_rescaled - 1`` over the first 6 modes (sorted). The same
is printed for a rescaling by the shear modulus, ``sqrt(mu'/mu)`` (what
torsion-like modes follow), as a comparison. The baseline (same run) is the
same-nu solve: it must reproduce the rescaling to rounding (printed as "same-nu
check").

    .venv/bin/python bench/bench_poisson.py [--nus 0.2 0.25 0.35] [--per-family 1]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from builder.materials import STEEL, Material  # noqa: E402
from builder.modal import modal_analysis  # noqa: E402
from shapedb.materials import rescale_frequencies  # noqa: E402
from shapedb.payload import decode_physics  # noqa: E402
from store.reader import DatabaseReader  # noqa: E402
from tests.tinydb import tiny_db_path  # noqa: E402

N_FIRST = 6


def sample_entries(reader: DatabaseReader, per_family: int) -> list[tuple[str, object]]:
    """(name, Physics) of the first ``per_family`` entries of each family, in id order."""
    seen: dict[str, int] = {}
    out = []
    for entry_id, _ in reader.iter_descriptors():
        meta = reader.meta(entry_id)
        fam = str(meta.get("family"))
        if seen.get(fam, 0) < per_family:
            seen[fam] = seen.get(fam, 0) + 1
            out.append((str(meta.get("name")), decode_physics(reader.payload_bytes(entry_id))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nus", type=float, nargs="+", default=[0.2, 0.25, 0.35])
    ap.add_argument("--per-family", type=int, default=1)
    ap.add_argument("--db", default=None, help="database (default: the tiny test database)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()}")
    reader = DatabaseReader(args.db or tiny_db_path())
    entries = sample_entries(reader, args.per_family)
    rows = {nu: [] for nu in args.nus}
    rows_mu = {nu: [] for nu in args.nus}
    same_nu = []
    t0 = time.perf_counter()
    print(f"{'entry':<44} {'tets':>5} " + " ".join(f"{'nu=' + str(nu):>22}" for nu in args.nus))
    for name, ph in entries:
        base = modal_analysis(ph.tet_vertices, ph.tets, STEEL, n_modes=N_FIRST)
        glass_like = Material("glass-like", 6.2e10, STEEL.poisson, 2600.0)
        other = modal_analysis(ph.tet_vertices, ph.tets, glass_like, n_modes=N_FIRST)
        same_nu.append(np.max(np.abs(other.frequencies_hz / rescale_frequencies(base.frequencies_hz, STEEL,
                                                                                   glass_like) - 1)))
        cells = []
        for nu in args.nus:
            mat = Material(f"steel-nu{nu}", STEEL.young, nu, STEEL.density)
            res = modal_analysis(ph.tet_vertices, ph.tets, mat, n_modes=N_FIRST)
            err = np.sort(res.frequencies_hz) / np.sort(rescale_frequencies(base.frequencies_hz, STEEL, mat)) - 1
            err_mu = err + 1
            err_mu = err_mu / math.sqrt(mat.shear_modulus / STEEL.shear_modulus) - 1
            rows[nu].append(err)
            rows_mu[nu].append(err_mu)
            cells.append(f"{100 * err.min():+6.2f}..{100 * err.max():+6.2f} %")
        print(f"{name[:44]:<44} {len(ph.tets):>5} " + " ".join(f"{c:>22}" for c in cells))
    print(f"\nsame-nu check (steel -> E 62 GPa, rho 2600, nu 0.3): max |rel. diff| {max(same_nu):.2e}")
    print(f"\nfirst {N_FIRST} modes, {len(entries)} entries: f(nu') / f_rescaled - 1 (E/rho rescaling, build nu 0.3)")
    print(f"{'nu':>6} {'median |err|':>13} {'max |err|':>10} {'mean err':>9}   shear-modulus rescaling: "
          f"{'median |err|':>13} {'max |err|':>10}")
    for nu in args.nus:
        e, m = np.concatenate(rows[nu]), np.concatenate(rows_mu[nu])
        print(f"{nu:>6.2f} {100 * np.median(np.abs(e)):>12.2f}% {100 * np.max(np.abs(e)):>9.2f}% "
              f"{100 * np.mean(e):>+8.2f}%   {'':>24}{100 * np.median(np.abs(m)):>12.2f}% "
              f"{100 * np.max(np.abs(m)):>9.2f}%")
    print(f"\n{time.perf_counter() - t0:.1f} s; load average {os.getloadavg()}")


if __name__ == "__main__":
    main()
