"""Typed results of the HTTP client."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shapedb.geometry.mass import MassProperties
from shapedb.payload import Physics, decode_physics


@dataclass(frozen=True)
class MatchResult:
    """One match.

    entry_id : int
    distance : float
    kind, occupancy : str
    frame : int, index of the query's admissible frame that won
    T, T_inv : (4, 4) float64 (query frame -> normalized frame, and back)
    scale : float, the query's length scale L = V^(1/3)
    database : dict, {name, version}
    search : dict, {mode, buckets_visited, entries_scanned, micros}
    physics_blob : bytes or None, the raw msgpack payload (normalized frame)
    physics_ref : str or None, where to fetch it when not inlined
    query_mass : MassProperties or None, the query's own volume, centre and
        inertia at unit density in its frame (exact; ``query_mass.scaled(density)``
        gives mass and inertia at a density; None from an older service)
    query_genus : int or None, the query's genus when the client computed or sent its
        descriptor (None when the server described a mesh): the affine adaptation
        does not stretch an entry of another genus
    """

    entry_id: int
    distance: float
    kind: str
    occupancy: str
    frame: int
    T: np.ndarray
    T_inv: np.ndarray
    scale: float
    database: dict[str, Any]
    physics_blob: bytes | None = None
    physics_ref: str | None = None
    search: dict[str, Any] = field(default_factory=dict)
    query_mass: MassProperties | None = None
    query_genus: int | None = None

    @property
    def physics(self) -> Physics | None:
        """The payload decoded to numpy arrays, in the normalized frame (or None)."""
        return None if self.physics_blob is None else decode_physics(self.physics_blob)

    @property
    def query_moments(self) -> np.ndarray | None:
        """``(3,) float64`` the query's normalized principal moments ``l1 <= l2 <= l3`` (or None).

        From :attr:`query_mass` and ``T``: the normalized inertia is
        ``s^3 M J M^T`` with ``M = T[:3, :3] = s R`` (docs/descriptors.md, section 3).
        """
        if self.query_mass is None:
            return None
        m = np.asarray(self.T, dtype=np.float64)[:3, :3]
        s = float(np.cbrt(abs(np.linalg.det(m))))
        normalized = s**3 * (m @ np.asarray(self.query_mass.inertia, dtype=np.float64) @ m.T)
        return np.linalg.eigvalsh((normalized + normalized.T) * 0.5)

    def physics_in_query_frame(self, density: float | None = None, adapt: str = "affine") -> Physics:
        """The payload mapped onto the query, in the query's frame.

        ``adapt="affine"`` (default) applies the residual axis stretch between the
        entry and the query first (:mod:`shapedb.adapt`; it needs the answer's
        ``query_mass``), ``"similarity"`` only ``T^-1``, the scale and the density.
        """
        ph = self.physics
        if ph is None:
            raise ValueError("this result carries no physics; fetch it with Client.physics(entry_id)")
        return ph.in_query_frame(self.T, density, moments=self.query_moments, adapt=adapt, kind=self.kind,
                                 distance=self.distance, genus=self.query_genus)
