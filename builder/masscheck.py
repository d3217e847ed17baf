"""Cross-check of the tet mesh's mass properties against the surface integrals.

Tolerance (from the fTetWild envelope)
--------------------------------------
fTetWild keeps the boundary of its tet mesh within ``eps * D`` of the input
surface (``eps`` the relative envelope, ``D`` the bounding-box diagonal).
The two solids therefore differ by a shell of thickness at most ``eps * D``
over the surface area ``A``, of volume at most ``dV = eps * D * A``. Every
point of that shell is within ``r = r_max + eps * D`` of the surface's centre
of mass (``r_max`` the largest vertex distance from it), so, up to the factor
``SAFETY`` that covers the envelope being enforced on samples and curvature
terms of second order:

* volume: ``|V_t - V_s| <= SAFETY * dV``;
* centre: ``|c_t - c_s| <= SAFETY * 2 dV r / V_s`` (the first moment moves by
  at most ``dV r``, and the division by ``V`` adds as much again);
* inertia about the surface centre: ``||J_t - J_s||_2 <= SAFETY * 2 dV r^2``
  (the trace of the second moment and the moment itself each move by at most
  ``dV r^2``), plus the parallel-axis term ``2 V_t |c_t - c_s|^2``.

At the build's ``eps = 5e-3`` the volume bound is 10 % for the unit ball and
up to 48 % for the thinnest plates (``D * A`` grows with flatness); the
measured fTetWild errors are 0.01 to 2.5 %. The check is therefore a guard
against gross failures (lost components, missing or doubled regions), not a
statement of the accuracy, which docs/shapes.md reports as measured.
"""

from __future__ import annotations

import numpy as np

from builder.errors import BuilderError

SAFETY = 2.0
"""Factor over the first-order envelope bounds (see the module docstring)."""


class MassCheckError(BuilderError):
    """The tet mesh's mass properties disagree with the surface integrals."""


def envelope_bounds(surface_vertices, surface_faces, surface_mass, epsilon):
    """The three tolerances of the module docstring.

    Parameters
    ----------
    surface_vertices : (n, 3) float64
    surface_faces : (m, 3) int64
    surface_mass : MassProperties of the surface
    epsilon : float, fTetWild's relative envelope

    Returns
    -------
    dict with "volume", "center", "inertia" (floats) and "shell" (dV)
    """
    v = np.asarray(surface_vertices, dtype=np.float64)
    f = np.asarray(surface_faces, dtype=np.int64)
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    area = float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())
    shell = epsilon * diag * area
    r = float(np.max(np.linalg.norm(v - surface_mass.center, axis=1))) + epsilon * diag
    return {
        "shell": shell,
        "volume": SAFETY * shell,
        "center": SAFETY * 2.0 * shell * r / surface_mass.volume,
        "inertia": SAFETY * 2.0 * shell * r * r,
    }


def check_mass(tet_mass, surface_mass, bounds):
    """Compare tet and surface mass properties; return the measured differences.

    Parameters
    ----------
    tet_mass, surface_mass : MassProperties
    bounds : dict from :func:`envelope_bounds`

    Returns
    -------
    dict "volume", "center", "inertia": the measured differences (floats)

    Raises
    ------
    MassCheckError naming the first quantity outside its bound.
    """
    dc = float(np.linalg.norm(tet_mass.center - surface_mass.center))
    # Tet inertia moved from its own centre to the surface's (parallel-axis theorem).
    d = surface_mass.center - tet_mass.center
    j_t = tet_mass.inertia + tet_mass.volume * (float(d @ d) * np.eye(3) - np.outer(d, d))
    diffs = {
        "volume": abs(tet_mass.volume - surface_mass.volume),
        "center": dc,
        "inertia": float(np.linalg.norm(j_t - surface_mass.inertia, ord=2)),
    }
    limits = dict(bounds)
    limits["inertia"] = bounds["inertia"] + 2.0 * tet_mass.volume * dc * dc
    for key in ("volume", "center", "inertia"):
        if not diffs[key] <= limits[key]:
            raise MassCheckError(
                f"tet {key} differs from the surface integrals by {diffs[key]:.3g}, over the envelope bound "
                f"{limits[key]:.3g} (tet volume {tet_mass.volume:.6g}, surface volume {surface_mass.volume:.6g})")
    return diffs
