"""An entry's physics mapped onto a query: the residual axis stretch, then the similarity.

The paper (section 5) maps an entry back to the query by a similarity: the
rotation and uniform scale of the query's normalization ``T``. Entries are
axis scalings of base shapes, so a query between two grid points differs from
its entry by a residual stretch along the shared principal axes, and a
similarity leaves that difference in the answer. The affine adaptation
(``adapt="affine"``, the default) first stretches the entry in its normalized
frame by the volume-keeping ``A = diag(a)`` that makes its second moments
proportional to the query's (:func:`shapedb.stretch.volume_kept_stretch`):

* positions (surface, tets, collision pieces, centre) map by ``A``;
* the unit-density inertia follows from the stretched second moments
  ``A C A`` (``det A = 1``: the volume is kept);
* frequencies and mode shapes follow the stretch sensitivities of the
  quadratic-element solve (:func:`shapedb.stretch.stretched_spectrum`); mode
  shapes keep their values (``u'(x') = u(x)``), mixed by an orthogonal matrix,
  so they stay mass-orthonormal;
* primitives are refitted as bounding primitives of the stretched ones (a
  stretched sphere is an ellipsoid: it becomes the sphere of radius
  ``r max(a)``; a box keeps its axes ``R`` (the closest rotation to ``A R``:
  ``A R = R (R^T A R)``, a polar decomposition) and becomes the box along them
  that bounds the stretched box, exact when its axes are the principal axes; a
  capsule keeps its axis direction ``A R e_z``, its half height grows by
  ``|A R e_z|`` and its radius by ``max(a)``).

A stretch is applied only while ``max |log a_i| <= MAX_LOG_STRETCH`` and, when
the match's descriptor distance is given, while it is at most
``MAX_DISTANCE[kind]``: beyond either the entry is not the query's shape
stretched, and stretching it moves its frequencies about as often away from
the query's as toward them (measured in docs/evaluation/report.md: with
improved-voxel distances above 0.2, fragments and solids of no family, the
stretch made the first-6 frequency error worse in about half of the
queries; below it, better in all but one). Nor is it applied when the
query's genus is known and differs from the entry's (the genus of the
entry's stored surface, ``shapedb.geometry.surface_topology``): a stretch
keeps the topology, so an entry with another number of holes is not the
query stretched, and its stretched spectrum is not the query's (a holed
CAD part answered by a solid entry, docs/evaluation/report.md, was the
real set's worst stretched answer). The answer is then the similarity's,
and :class:`Adaptation` says why. The identity stretch is not
applied at all, so the answer is bit for bit the similarity's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from shapedb.geometry.topology import surface_topology
from shapedb.stretch import (
    check_stretch,
    second_moment_tensor,
    stretch_inertia,
    stretch_magnitude,
    stretched_spectrum,
    volume_kept_stretch,
)

if TYPE_CHECKING:
    from shapedb.payload import Physics

ADAPT_MODES = ("affine", "similarity")
"""``affine``: residual axis stretch, then the similarity (default); ``similarity``: the paper's mapping."""

MAX_LOG_STRETCH = math.log(1.3)
"""A residual stretch with some factor beyond 1.3 (or below 1/1.3) is not applied."""

MAX_DISTANCE = {"improved_voxel": 0.2, "voxel": 0.2}
"""Descriptor distance (per kind) above which the entry is too unlike the query to be stretched onto it.
Calibrated for improved voxel on the evaluation's queries; voxel distances share its scale (1 - Tanimoto
of the same occupancy). Moment distances have no such scale: only the stretch limit applies to them."""


@dataclass(frozen=True)
class Adaptation:
    """How an entry was mapped onto the query.

    mode : str, ``affine`` or ``similarity`` (what was asked)
    residual_stretch : (3,) float64, the axis stretch from the entry to the query (ones if unknown)
    stretch : (3,) float64, the stretch applied (ones when none was)
    applied : bool, whether the stretch was applied
    too_large : bool, the residual stretch exceeded ``MAX_LOG_STRETCH`` (so it was not applied)
    too_far : bool, the match's distance exceeded ``MAX_DISTANCE`` (so it was not applied)
    topology_mismatch : bool, the query's genus differs from the entry's (so it was not applied)
    """

    mode: str = "similarity"
    residual_stretch: np.ndarray = field(default_factory=lambda: np.ones(3))
    stretch: np.ndarray = field(default_factory=lambda: np.ones(3))
    applied: bool = False
    too_large: bool = False
    too_far: bool = False
    topology_mismatch: bool = False

    def as_dict(self) -> dict:
        """Plain values (lists of floats) for the wire."""
        return {"mode": self.mode, "residual_stretch": [float(x) for x in self.residual_stretch],
                "stretch": [float(x) for x in self.stretch], "applied": bool(self.applied),
                "too_large": bool(self.too_large), "too_far": bool(self.too_far),
                "topology_mismatch": bool(self.topology_mismatch)}


def check_moments(moments: ArrayLike) -> np.ndarray:
    """``(3,) float64`` principal moments of inertia of a normalized solid, finite (ValueError otherwise)."""
    m = np.asarray(moments, dtype=np.float64)
    if m.shape != (3,) or not np.all(np.isfinite(m)):
        raise ValueError(f"moments must be three finite values, got {moments!r}")
    return m


def residual_stretch(ph: Physics, moments: ArrayLike) -> np.ndarray | None:
    """The volume-keeping axis stretch from an entry to a query.

    Parameters
    ----------
    ph : Physics
        The entry, in its normalized frame.
    moments : (3,) float64
        The query's normalized principal moments of inertia ``l1 <= l2 <= l3``
        (its descriptor's ``moments``, docs/descriptors.md section 3).

    Returns
    -------
    (3,) float64, product 1, along the normalized axes; None when the moments
    are not those of a solid (a second moment <= 0: a descriptor may carry
    ``l3 > l1 + l2``, which no solid has), so that nothing is stretched.
    """
    query = np.diag(second_moment_tensor(np.diag(check_moments(moments))))
    entry = np.diag(second_moment_tensor(ph.surface_inertia))
    if not (np.all(np.isfinite(query)) and np.all(query > 0.0) and np.all(entry > 0.0)):
        return None
    return volume_kept_stretch(entry, query)


def _stack(prims: list[dict], key: str, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray([p[key] for p in prims], dtype=np.float64).reshape((len(prims), *shape))


def stretch_primitives(prims: list[dict], a: np.ndarray) -> list[dict]:
    """Bounding primitives of ``prims`` stretched by ``diag(a)`` (see the module docstring), in order.

    One stacked computation per kind (an entry holds up to 16 primitives: a loop of small
    numpy calls per primitive cost more than the rest of the stretch)."""
    a = np.asarray(a, dtype=np.float64)
    grow = float(np.max(a))
    out = [dict(p) for p in prims]
    by_kind: dict[str, list[int]] = {}
    for i, p in enumerate(prims):
        kind = p.get("type")
        if kind not in ("sphere", "box", "capsule"):
            raise ValueError(f"unknown primitive type {kind!r}")
        by_kind.setdefault(kind, []).append(i)
    for kind, idx in by_kind.items():
        group = [prims[i] for i in idx]
        centers = _stack(group, "center", (3,)) * a
        if kind == "sphere":
            for j, i in enumerate(idx):
                out[i]["radius"] = float(group[j]["radius"]) * grow
        elif kind == "box":
            # A R = R (R^T A R) with R^T A R symmetric positive definite: R is the polar rotation of
            # A R, so the box keeps its axes and bounds the stretched box along them.
            rot = _stack(group, "rotation", (3, 3))
            along = np.matmul(np.swapaxes(rot, 1, 2), a[None, :, None] * rot)
            half = np.sum(np.abs(along) * _stack(group, "half_extents", (3,))[:, None, :], axis=2)
            for j, i in enumerate(idx):
                out[i]["rotation"] = rot[j]
                out[i]["half_extents"] = half[j]
        else:
            cols = a[None, :, None] * _stack(group, "rotation", (3, 3))
            axis = cols[:, :, 2]
            length = np.sqrt(np.sum(axis * axis, axis=1))
            z = axis / length[:, None]
            x = cols[:, :, 0] - np.sum(cols[:, :, 0] * z, axis=1)[:, None] * z
            x /= np.sqrt(np.sum(x * x, axis=1))[:, None]
            rot = np.empty((len(idx), 3, 3))
            rot[:, :, 0], rot[:, :, 2] = x, z
            rot[:, :, 1] = z[:, [1, 2, 0]] * x[:, [2, 0, 1]] - z[:, [2, 0, 1]] * x[:, [1, 2, 0]]  # z x x
            for j, i in enumerate(idx):
                out[i]["rotation"] = rot[j]
                out[i]["half_height"] = float(group[j]["half_height"]) * float(length[j])
                out[i]["radius"] = float(group[j]["radius"]) * grow
        for j, i in enumerate(idx):
            out[i]["center"] = centers[j]
    return out


def stretch_primitive(prim: dict, a: np.ndarray) -> dict:
    """A bounding primitive of ``prim`` stretched by ``diag(a)``: :func:`stretch_primitives` of one."""
    return stretch_primitives([prim], a)[0]


def stretch_physics(ph: Physics, a: ArrayLike) -> Physics:
    """The entry stretched by ``diag(a)`` in its normalized frame (``det(a)`` must be 1).

    Parameters
    ----------
    ph : Physics
        Normalized physics with stretch sensitivities (payload format 2).
    a : (3,) float64
        Axis factors with product 1.

    Returns
    -------
    Physics, still in the normalized frame, without sensitivities and
    radiation moments (they describe the unstretched entry; the surface link
    stays valid, so :func:`shapedb.radiation.physics_moments` recomputes the
    moments); its mode shapes are the mixing's float64 (not rounded back to
    the payload's float32).
    """
    if ph.frame != "normalized":
        raise ValueError("stretch_physics applies to normalized physics")
    s = check_stretch(a)
    if abs(float(np.prod(s)) - 1.0) > 1e-9:
        raise ValueError(f"the stretch must keep the volume (product 1), got {s!r}")
    if ph.sensitivities is None:
        raise ValueError("this payload has no stretch sensitivities")
    eig, mixing = stretched_spectrum(ph.eigenvalues, ph.sensitivities, s)
    # einsum, not a BLAS product: OpenBLAS threads a product this size, and waking its threads on a
    # loaded machine cost a 4k-tet entry 14 ms a call instead of 0.2 ms (bench/bench_adapt.py at load 3).
    shapes = np.einsum("bj,bpc->jpc", mixing, ph.mode_shapes.astype(np.float64))
    return replace(
        ph,
        surface_vertices=ph.surface_vertices * s,
        tet_vertices=ph.tet_vertices * s,
        center=ph.center * s,
        inertia=stretch_inertia(ph.inertia, s),
        surface_inertia=stretch_inertia(ph.surface_inertia, s),
        eigenvalues=eig,
        frequencies_hz=np.sqrt(eig) / (2.0 * math.pi),
        mode_shapes=shapes,
        pieces=[(v * s, f) for v, f in ph.pieces],
        primitives=stretch_primitives(ph.primitives, s),
        sensitivities=None,
        radiation_moments=None,
    )


def entry_genus(ph: Physics) -> int | None:
    """Genus of the entry's stored surface (int), or None if it is not a closed orientable one."""
    try:
        return int(surface_topology(ph.surface_faces, len(ph.surface_vertices))[1])
    except ValueError:
        return None


def adapt_normalized(ph: Physics, moments: ArrayLike | None = None, adapt: str = "affine", kind: str | None = None,
                     distance: float | None = None, genus: int | None = None,
                     db_genus: int | None = None) -> Physics:
    """The entry mapped onto the query's shape in the normalized frame (before the similarity).

    Parameters
    ----------
    ph : Physics, normalized
    moments : (3,) float64 or None
        The query's normalized principal moments; without them only the
        similarity is possible.
    adapt : str, ``affine`` or ``similarity``
    kind, distance : the match's descriptor kind and distance, optional (the distance guard)
    genus : int, optional, the query's genus (its descriptor's); None: unknown, no topology guard
    db_genus : int, optional, the entry's genus as the database holds it (its descriptor
        record's ``genus``, the genus of the same stored surface: a service passes its index's);
        None or negative: computed here by :func:`entry_genus` (about 0.5-0.8 ms for 1k triangles)

    Returns
    -------
    Physics with its ``adaptation`` set.
    """
    if adapt not in ADAPT_MODES:
        raise ValueError(f"adapt must be one of {ADAPT_MODES}, got {adapt!r}")
    if moments is None or adapt == "similarity" or ph.sensitivities is None:
        return replace(ph, adaptation=Adaptation(mode=adapt))
    a = residual_stretch(ph, moments)
    if a is None:
        return replace(ph, adaptation=Adaptation(mode=adapt))
    too_large = stretch_magnitude(a) > MAX_LOG_STRETCH
    too_far = distance is not None and kind in MAX_DISTANCE and float(distance) > MAX_DISTANCE[kind]
    mismatch = False
    if not (too_large or too_far) and genus is not None:
        own = entry_genus(ph) if db_genus is None or int(db_genus) < 0 else int(db_genus)
        mismatch = own is not None and own != int(genus)
    if too_large or too_far or mismatch or np.all(a == 1.0):
        return replace(ph, adaptation=Adaptation(mode=adapt, residual_stretch=a, too_large=too_large,
                                                 too_far=too_far, topology_mismatch=mismatch))
    out = stretch_physics(ph, a)
    return replace(out, adaptation=Adaptation(mode=adapt, residual_stretch=a, stretch=a, applied=True))
