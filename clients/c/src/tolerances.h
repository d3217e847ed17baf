/* Every tolerance and constant of the geometry protocol, mirroring
 * clients/python/shapedb/geometry/tolerances.py (docs/descriptors.md). */
#ifndef SHAPEDB_TOLERANCES_H
#define SHAPEDB_TOLERANCES_H

/* A volume at or below this times the bounding-box diagonal cubed is degenerate. */
#define VOLUME_MIN_REL 1e-9
/* Largest coordinate magnitude, and smallest largest side of the bounding box, of a mesh:
 * the mass integrals and the inertia of a frame reach the 7th power of the
 * size, which stays within double's normal range (1e+-280 of 2.2e-308..1.8e308). */
#define COORD_MAX 1e40
#define EXTENT_MIN 1e-40
/* Relative eigenvalue gap (over the largest) below which two moments are equal. */
#define DEGENERATE_GAP 5e-3
/* Skewness below which an axis sign is decided by the generic direction. */
#define SKEW_TIE 1e-6
/* Skewness below which the other sign is an admissible frame for queries. */
#define SKEW_AMBIGUOUS 0.05
/* Strength an in-plane harmonic needs to fix the orientation in a degenerate plane. */
#define HARMONIC_MIN 0.05
/* Harmonic orders tried, lowest first: HARMONIC_ORDER_MIN..HARMONIC_ORDER_MAX. */
#define HARMONIC_ORDER_MIN 3
#define HARMONIC_ORDER_MAX 8
/* Relative radius tie for the farthest sample (triple degeneracy). */
#define RADIUS_TIE 1e-9
/* Samples per cell edge, at least, for grid max(n, N_REF). */
#define SAMPLES_PER_CELL 8
/* Grid size whose samples decide frames. */
#define N_REF 10
/* Fixed-point bits of the quantized cell coordinate. */
#define QUANT_BITS 20
/* A frame's T is a similarity when its 3x3 block's rows are orthogonal and of
 * equal squared norm s2 within this times s2 (and its last row is 0 0 0 1). */
#define SIMILARITY_TOL 1e-6
/* Default and allowed grid sizes. */
#define DEFAULT_GRID 10
#define GRID_MIN 4
#define GRID_MAX 32
/* Maximum number of admissible frames of a query. */
#define MAX_FRAMES 16
/* Distances within this of the minimum tie; the lowest frame index wins. */
#define FRAME_TIE 1e-12
/* Generic directions for deterministic sign choices. */
#define G1_X 0.6
#define G1_Y 0.48
#define G1_Z 0.64
#define G2_X 0.64
#define G2_Y (-0.6)
#define G2_Z 0.48
/* Above this |g1 . u| the plane basis uses G2. */
#define G_PARALLEL 0.9
/* Largest genus on the wire (the service's index stores it as int32). */
#define GENUS_MAX 2147483647

#endif
