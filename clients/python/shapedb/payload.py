"""The physics payload of a database entry (docs/database.md), decoded and adapted.

Decoding turns the msgpack blob into numpy arrays; :meth:`Physics.in_query_frame`
maps the entry onto the query: the residual axis stretch (:mod:`shapedb.adapt`),
then the paper's section 5: positions by T^-1, mass and inertia for a
density, frequencies by 1/L, mode shapes rotated and rescaled, the radiation
moments of the sound (:class:`shapedb.radiation.RadiationMoments`) scaled or,
after a stretch, recomputed through the stored surface link.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import msgpack
import numpy as np
from numpy.typing import ArrayLike

from shapedb.adapt import Adaptation, adapt_normalized
from shapedb.errors import WireError
from shapedb.link import SurfaceLink
from shapedb.radiation import RadiationMoments, physics_moments
from shapedb.wire import decode_array, encode_array

PAYLOAD_FORMAT = 3
"""The payload format this SDK decodes (docs/database.md)."""

PAYLOAD_HISTORY = {
    1: "modes of linear tetrahedra, tens of percent too stiff, no stretch sensitivities",
    2: "no radiation data for the sound (modes.sound)",
}
"""What each older payload format lacked, for the refusal message."""

SHAPES_DTYPE = {"normalized": np.float32, "query": np.float64}
"""Wire dtype of the mode shapes per frame (:func:`encode_physics`)."""


@dataclass(frozen=True)
class Physics:
    """Physical data of one entry.

    surface_vertices (n, 3) float64, surface_faces (m, 3) int32
    tet_vertices (p, 3) float64, tets (q, 4) int32
    volume float, center (3,) float64, inertia (3, 3) float64 (unit density, from the tets)
    surface_inertia (3, 3) float64, the surface's (unit density; the stretch is fitted on it)
    frequencies_hz (k,) float64, eigenvalues (k,) float64
    mode_shapes (k, p, 3): float32 as stored (decoded payload), float64 once computed (stretched or
        in the query frame: mass-normalized shapes scale as (rho L^3)^-1/2, beyond float32's range
        for a query under about 1e-26 m or over about 1e24 m at 2500 kg/m^3)
    element_order int, the tetrahedra's polynomial order of the modal solve (2)
    sensitivities (3, k, k) float64 or None, the stretch sensitivities (normalized, unstretched entries)
    material dict (name, young, poisson, density)
    pieces list of ((v, 3) float64, (f, 3) int32) convex collision pieces
    primitives list of dict (sphere / box / capsule)
    collision_method str
    frame str, "normalized" or "query"
    density float, the density mass and inertia are given for (1.0 = unit density)
    adaptation Adaptation or None, how the entry was mapped onto the query (query frame)
    surface_link SurfaceLink or None, the surface vertices' tets (n,) int64 and barycentric weights
        (n, 4) float64 (valid in every frame: barycentric weights are affine-invariant)
    radiation_moments RadiationMoments or None, the modes' radiation moments in this physics' frame
        and density (:func:`shapedb.radiation.physics_moments`); None after a stretch until
        :meth:`with_radiation_moments`
    """

    entry_id: int
    surface_vertices: np.ndarray
    surface_faces: np.ndarray
    tet_vertices: np.ndarray
    tets: np.ndarray
    volume: float
    center: np.ndarray
    inertia: np.ndarray
    frequencies_hz: np.ndarray
    eigenvalues: np.ndarray
    mode_shapes: np.ndarray
    material: dict[str, Any]
    pieces: list[tuple[np.ndarray, np.ndarray]]
    primitives: list[dict[str, Any]]
    collision_method: str
    surface_inertia: np.ndarray
    element_order: int = 2
    sensitivities: np.ndarray | None = None
    frame: str = "normalized"
    density: float = 1.0
    adaptation: Adaptation | None = None
    surface_link: SurfaceLink | None = None
    radiation_moments: RadiationMoments | None = None

    @property
    def mass(self) -> float:
        """Mass (float) at :attr:`density`."""
        return self.density * self.volume

    def in_query_frame(self, T: ArrayLike, density: float | None = None, moments: ArrayLike | None = None,
                       adapt: str = "affine", kind: str | None = None, distance: float | None = None,
                       genus: int | None = None, db_genus: int | None = None) -> Physics:
        """The same physics mapped onto the query, in the query's frame.

        Parameters
        ----------
        T : (4, 4) float64, the query's normalization (query frame -> normalized frame)
        density : float, optional; mass and inertia are for this density
            (default: the entry's material density). Frequencies and mode shapes are
            rescaled for it too (same stiffness, other density).
        moments : (3,) float64, optional; the query's normalized principal moments of
            inertia (its descriptor's ``moments``). Needed by the affine adaptation.
        adapt : str, ``affine`` (default: the residual axis stretch, then the
            similarity; see :mod:`shapedb.adapt`) or ``similarity`` (the paper's mapping)
        kind, distance : optional, the match's descriptor kind and distance; a match
            farther than ``shapedb.adapt.MAX_DISTANCE`` is not stretched
        genus : int, optional, the query's genus (its descriptor's ``genus``); an entry of
            another genus is not stretched (None: unknown, not checked)
        db_genus : int, optional, the entry's own genus as the database's index holds it;
            None: computed from the stored surface when ``genus`` is given

        Returns
        -------
        Physics with frame "query" and its ``adaptation``. Its volume is the
        query's own, ``L^3`` (the normalized solid has volume 1 by definition);
        the inertia is the (stretched) entry's, rescaled to that volume, so mass
        and inertia are consistent. Its radiation moments are the stored ones
        scaled (:meth:`shapedb.radiation.RadiationMoments.similarity`); when a
        stretch was applied it carries none (they describe the unstretched entry),
        and :meth:`with_radiation_moments` computes them on its surface through the
        stored surface link (the link holds after the stretch), which the sound
        functions do when they need them: the lookup does not pay for them.
        """
        if self.frame != "normalized":
            raise ValueError("in_query_frame applies to normalized physics")
        return adapt_normalized(self, moments, adapt, kind, distance, genus, db_genus)._similarity(T, density)

    def with_radiation_moments(self) -> Physics:
        """This physics with its modes' radiation moments: itself when it carries them (or has
        no surface link to compute them with), else a copy with :func:`shapedb.radiation.physics_moments`
        of its own surface, modes and frame through the stored link (a stretched answer of
        :meth:`in_query_frame`: about 1-2 ms for a 1k-triangle surface and 16 modes)."""
        if self.radiation_moments is not None or self.surface_link is None:
            return self
        return replace(self, radiation_moments=physics_moments(self, link=self.surface_link))

    def _similarity(self, T: ArrayLike, density: float | None) -> Physics:
        """Section 5 of the paper: normalized frame -> query frame by ``T^-1``."""
        T = np.asarray(T, dtype=np.float64)
        sr = T[:3, :3]
        s = float(np.cbrt(np.linalg.det(sr)))
        if not np.all(np.isfinite(T)) or not s > 0:
            raise ValueError("T must be a finite similarity with positive scale")
        R = sr / s
        L = 1.0 / s
        Tinv = np.eye(4)
        Tinv[:3, :3] = R.T * L
        Tinv[:3, 3] = -(R.T @ T[:3, 3]) * L
        rho_db = float(self.material.get("density", 1.0))
        rho = rho_db if density is None else float(density)
        if not rho > 0:
            raise ValueError(f"density must be positive, got {density}")

        def pos(p: np.ndarray) -> np.ndarray:
            return p @ Tinv[:3, :3].T + Tinv[:3, 3]

        ratio = rho / rho_db
        rad = (None if self.radiation_moments is None else
               self.radiation_moments.similarity(R, L, ratio, pos(self.radiation_moments.center)))
        freq = self.frequencies_hz / L / np.sqrt(ratio)
        # Mass-normalized shapes: phi^T M phi = 1 with M scaling as rho L^3.
        shapes = (self.mode_shapes.astype(np.float64) @ R) / np.sqrt(ratio * L**3)
        primitives = _similar_primitives(self.primitives, R, L, pos)
        return replace(
            self,
            surface_vertices=pos(self.surface_vertices),
            tet_vertices=pos(self.tet_vertices),
            volume=L**3,
            center=pos(self.center),
            inertia=(R.T @ self.inertia @ R) * L**5 * (rho / self.density) / self.volume,
            surface_inertia=(R.T @ self.surface_inertia @ R) * L**5 * (rho / self.density),
            frequencies_hz=freq,
            eigenvalues=(2 * np.pi * freq) ** 2,
            mode_shapes=shapes,
            pieces=_map_pieces(self.pieces, pos),
            primitives=primitives,
            sensitivities=None,  # they describe the entry along its normalized axes
            frame="query",
            density=rho,
            radiation_moments=rad,
        )


def _map_pieces(pieces: list[tuple[np.ndarray, np.ndarray]],
                fn: Callable[[np.ndarray], np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[(fn(v), f) ...]`` with ``fn`` (a row-wise map of (n, 3) float64) applied once to all the
    pieces' vertices stacked: an entry holds up to 16 pieces of a few dozen vertices."""
    if not pieces:
        return []
    mapped = fn(np.concatenate([v for v, _ in pieces]))
    out, start = [], 0
    for v, f in pieces:
        out.append((mapped[start:start + len(v)], f))
        start += len(v)
    return out


def _similar_primitives(prims: list[dict], R: np.ndarray, L: float,
                        pos: Callable[[np.ndarray], np.ndarray]) -> list[dict]:
    """Primitives mapped by the similarity ``x -> pos(x)`` of rotation ``R.T`` and scale ``L``."""
    if not prims:
        return []
    centers = pos(np.asarray([p["center"] for p in prims], dtype=np.float64).reshape(-1, 3))
    out = []
    for prim, c in zip(prims, centers):
        q = dict(prim)
        q["center"] = c
        for key in ("radius", "half_height"):
            if key in q:
                q[key] = float(q[key]) * L
        if "half_extents" in q:
            q["half_extents"] = np.asarray(q["half_extents"], dtype=np.float64) * L
        if "rotation" in q:
            q["rotation"] = R.T @ np.asarray(q["rotation"], dtype=np.float64)
        out.append(q)
    return out


def _arr(obj: Any, name: str, dtype: str | None = None, shape: tuple | None = None) -> np.ndarray:
    return decode_array(obj, name, dtype, shape)


def _sound(sound: dict[str, Any], k: int, n: int, q: int,
           center: np.ndarray) -> tuple[SurfaceLink, RadiationMoments]:
    """The surface link and radiation moments of a payload's ``modes.sound`` map."""
    link = SurfaceLink(_arr(sound["link"]["tets"], "modes.sound.link.tets", "<i4", (n,)).astype(np.int64),
                       _arr(sound["link"]["weights"], "modes.sound.link.weights", "<f4", (n, 4)).astype(np.float64))
    if n and (link.tets.min() < 0 or link.tets.max() >= q):
        raise WireError(f"modes.sound.link.tets must index the {q} tets")
    radius = float(sound["radius"])
    moments = RadiationMoments(flux=_arr(sound["flux"], "modes.sound.flux", "<f8", (k,)),
                               first=_arr(sound["first"], "modes.sound.first", "<f8", (k, 3)),
                               square=_arr(sound["square"], "modes.sound.square", "<f8", (k,)),
                               center=center, radius=radius)
    if not np.isfinite(radius) or radius <= 0:
        raise WireError(f"modes.sound.radius must be finite and > 0, got {radius!r}")
    return link, moments


def decode_physics(blob: bytes | bytearray | memoryview | dict[str, Any]) -> Physics:
    """Physics from a payload blob (bytes) or an already unpacked dict.

    Raises
    ------
    WireError if the blob is not a payload of format 3 (:data:`PAYLOAD_FORMAT`); an older
    format is named with what it lacks (:data:`PAYLOAD_HISTORY`).
    """
    if isinstance(blob, (bytes, bytearray, memoryview)):
        try:
            p = msgpack.unpackb(bytes(blob), raw=False, strict_map_key=False)
        except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError) as exc:
            raise WireError(f"the physics blob does not decode: {exc}") from None
    else:
        p = blob
    try:
        version = p.get("format")
        if version != PAYLOAD_FORMAT:
            hint = PAYLOAD_HISTORY.get(version, "an unknown format") if isinstance(version, int) else "no format"
            raise WireError(f"payload format {version!r} ({hint}): this SDK reads format {PAYLOAD_FORMAT} "
                            "(quadratic-element modes, stretch sensitivities, radiation data); "
                            "rebuild the database with `shapedb build`")
        mass, modes, coll = p["mass"], p["modes"], p["collision"]
        eigenvalues = _arr(modes["eigenvalues"], "modes.eigenvalues", "<f8", (None,))
        k = eigenvalues.shape[0]
        center = _arr(mass["center"], "mass.center", "<f8", (3,))
        surface_vertices = _arr(p["surface"]["vertices"], "surface.vertices", "<f8", (None, 3))
        tets = _arr(p["tets"]["tets"], "tets.tets", "<i4", (None, 4))
        link, rad = _sound(modes["sound"], k, len(surface_vertices), len(tets), center)
        return Physics(
            entry_id=int(p["id"]),
            surface_vertices=surface_vertices,
            surface_faces=_arr(p["surface"]["faces"], "surface.faces", "<i4", (None, 3)),
            tet_vertices=_arr(p["tets"]["vertices"], "tets.vertices", "<f8", (None, 3)),
            tets=tets,
            volume=float(mass["volume"]),
            center=center,
            inertia=_arr(mass["inertia"], "mass.inertia", "<f8", (3, 3)),
            frequencies_hz=_arr(modes["frequencies_hz"], "modes.frequencies_hz", "<f8", (None,)),
            eigenvalues=eigenvalues,
            mode_shapes=_arr(modes["shapes"], "modes.shapes", "<f4", (k, None, 3)),
            material=dict(modes["material"]),
            pieces=[(_arr(pc["vertices"], "piece.vertices", "<f8", (None, 3)),
                     _arr(pc["faces"], "piece.faces", "<i4", (None, 3))) for pc in coll["pieces"]],
            primitives=[{k: (_arr(v, k) if isinstance(v, dict) else v) for k, v in prim.items()}
                        for prim in coll["primitives"]],
            collision_method=str(coll["method"]),
            surface_inertia=_arr(mass["surface_inertia"], "mass.surface_inertia", "<f8", (3, 3)),
            element_order=int(modes["element_order"]),
            sensitivities=(None if modes.get("sensitivities") is None else
                           _arr(modes["sensitivities"], "modes.sensitivities", "<f8", (3, k, k))),
            surface_link=link,
            radiation_moments=rad,
        )
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise WireError(f"the physics blob lacks a field or has a wrong type: {exc!r}") from None


def sound_dict(link: SurfaceLink, moments: RadiationMoments, binary: bool = True) -> dict[str, Any]:
    """The payload's ``modes.sound`` map (docs/database.md): the link's tets ``<i4 (n,)>`` and weights
    ``<f4 (n, 4)>``, the moments ``flux <f8 (k,)>``, ``first <f8 (k, 3)>``, ``square <f8 (k,)>``, ``radius``."""
    return {"link": {"tets": encode_array(np.asarray(link.tets, dtype=np.int32), binary),
                     "weights": encode_array(np.asarray(link.weights, dtype=np.float32), binary)},
            "flux": encode_array(np.asarray(moments.flux, dtype=np.float64), binary),
            "first": encode_array(np.asarray(moments.first, dtype=np.float64), binary),
            "square": encode_array(np.asarray(moments.square, dtype=np.float64), binary),
            "radius": float(moments.radius)}


def encode_physics(ph: Physics, binary: bool = True) -> dict[str, Any]:
    """Wire dict of a Physics (normalized or query frame), same layout as the payload.

    Mode shapes are ``<f4`` in the normalized frame (the payload's format) and ``<f8`` in the
    query frame, where their scale ``(rho L^3)^-1/2`` can leave float32's range. ``modes.sound``
    is written when the physics has both its surface link and its radiation moments (a stretched
    answer of :meth:`Physics.in_query_frame` has them after :meth:`Physics.with_radiation_moments`).
    """
    def a(x: Any, dt: Any = None) -> Any:
        return encode_array(np.asarray(x, dtype=dt) if dt else np.asarray(x), binary)

    def prim(p: dict[str, Any]) -> dict[str, Any]:
        return {k: (a(v, np.float64) if isinstance(v, np.ndarray) else v) for k, v in p.items()}

    return {
        "format": PAYLOAD_FORMAT, "id": ph.entry_id, "frame": ph.frame, "density": ph.density,
        "surface": {"vertices": a(ph.surface_vertices, np.float64), "faces": a(ph.surface_faces, np.int32)},
        "tets": {"vertices": a(ph.tet_vertices, np.float64), "tets": a(ph.tets, np.int32)},
        "mass": {"volume": ph.volume, "mass": ph.mass, "center": a(ph.center, np.float64),
                 "inertia": a(ph.inertia, np.float64), "surface_inertia": a(ph.surface_inertia, np.float64)},
        "modes": {"material": ph.material, "eigenvalues": a(ph.eigenvalues, np.float64),
                  "frequencies_hz": a(ph.frequencies_hz, np.float64),
                  "shapes": a(ph.mode_shapes, SHAPES_DTYPE[ph.frame]),
                  "element_order": ph.element_order,
                  **({} if ph.sensitivities is None else {"sensitivities": a(ph.sensitivities, np.float64)}),
                  **({} if ph.surface_link is None or ph.radiation_moments is None else
                     {"sound": sound_dict(ph.surface_link, ph.radiation_moments, binary)})},
        "collision": {"method": ph.collision_method,
                      "pieces": [{"vertices": a(v, np.float64), "faces": a(f, np.int32)} for v, f in ph.pieces],
                      "primitives": [prim(p) for p in ph.primitives]},
        **({} if ph.adaptation is None else {"adaptation": ph.adaptation.as_dict()}),
    }
