"""Every tolerance and constant of the geometry protocol, in one place.

The C client mirrors these in ``clients/c/src/tolerances.h``; see
``docs/descriptors.md`` for what each one decides.
"""

#: A volume at or below this times the bounding-box diagonal cubed is degenerate.
VOLUME_MIN_REL = 1e-9
#: Largest coordinate magnitude, and smallest largest side of the bounding box, of a mesh:
#: the mass integrals and the inertia of a frame reach the 7th power of the
#: size, which stays within float64's normal range (1e+-280 of 2.2e-308..1.8e308).
COORD_MAX = 1e40
EXTENT_MIN = 1e-40
#: Relative eigenvalue gap (over the largest) below which two moments are equal.
DEGENERATE_GAP = 5e-3
#: Skewness below which an axis sign is decided by the generic direction.
SKEW_TIE = 1e-6
#: Skewness below which the other sign is an admissible frame for queries.
SKEW_AMBIGUOUS = 0.05
#: Strength an in-plane harmonic needs to fix the orientation in a degenerate plane.
HARMONIC_MIN = 0.05
#: Harmonic orders tried, lowest first.
HARMONIC_ORDERS = (3, 4, 5, 6, 7, 8)
#: Relative radius tie for the farthest sample (triple degeneracy).
RADIUS_TIE = 1e-9
#: Samples per cell edge, at least, for grid max(n, N_REF).
SAMPLES_PER_CELL = 8
#: Grid size whose samples decide frames.
N_REF = 10
#: Fixed-point bits of the quantized cell coordinate.
QUANT_BITS = 20
#: Default and allowed grid sizes.
DEFAULT_GRID = 10
GRID_MIN = 4
GRID_MAX = 32
#: Distances within this of the minimum tie; the lowest frame index wins.
FRAME_TIE = 1e-12
#: A frame's T is a similarity when its 3x3 block's rows are orthogonal and of
#: equal squared norm s2 within this times s2 (and its last row is 0 0 0 1).
SIMILARITY_TOL = 1e-6
#: Maximum number of admissible frames of a query.
MAX_FRAMES = 16
#: Generic directions for deterministic sign choices.
G1 = (0.6, 0.48, 0.64)
G2 = (0.64, -0.6, 0.48)
#: Above this |g1 . u| the plane basis uses G2.
G_PARALLEL = 0.9
#: Largest genus on the wire (the service's index stores it as int32).
GENUS_MAX = 2**31 - 1
