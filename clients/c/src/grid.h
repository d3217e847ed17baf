/* Occupancy bits and cell centroids, and the fused pass (grid.c). */
#ifndef SHAPEDB_GRID_H
#define SHAPEDB_GRID_H

#include <stddef.h>
#include <stdint.h>

#include "sampling.h"

/* Occupancy of points (x, y, z: s coordinates each) with weights (NULL: plain mean) in nf frames:
 * frame f rotates by rot[f] (rows = axes) and has half side half[f]. For each
 * frame, bits[f] (shapedb_grid_bytes) and, when centroids is not NULL,
 * centroids[f] (grid^3 x 3 capacity) receive the result, count[f] the number
 * of occupied cells. scratch: SDB_SCRATCH_SLOTS x grid^3 x 4 doubles.
 * Frames that are sign flips of an earlier frame (up to SDB_GROUP in a group)
 * are derived from it by the mirror shortcut (grid.c), with bits identical
 * to the full computation and centroids equal within rounding. */
#define SDB_GROUP 4
#define SDB_SCRATCH_SLOTS (SDB_GROUP + 1)
void sdb_occupancy_frames(const double *px, const double *py, const double *pz, const double *w, size_t s, const double (*rot)[9],
                          const double *half, size_t nf, int grid, uint8_t **bits, double **centroids,
                          size_t *count, double *scratch);
/* The same with the shortcut switchable (mirror = 0: every frame computed in
 * full) and, when unsafe is not NULL, the number of samples it had to treat
 * one by one. Returns the number of frame groups. */
size_t sdb_occupancy_frames_ex(const double *px, const double *py, const double *pz, const double *w, size_t s, const double (*rot)[9],
                               const double *half, size_t nf, int grid, uint8_t **bits, double **centroids,
                               size_t *count, double *scratch, int mirror, size_t *unsafe);
/* The surface rule on generated samples: the same result, frames grouped as
 * above. With lump, a face whose vertices lie in one cell, margin (cell
 * units) inside it on every axis, is added in one step (the face shortcut,
 * grid.c; margin SDB_LUMP_MARGIN: bits identical to the per-sample
 * computation, centroids within rounding). Returns SHAPEDB_OK or
 * SHAPEDB_ERR_NOMEM. */
#define SDB_LUMP_MARGIN (1.0 / 65536.0)
typedef struct sdb_occ_stats {
    size_t groups, unsafe, nv;
    size_t lumped_faces, lumped_samples; /* summed over the frame groups */
} sdb_occ_stats;
int sdb_occupancy_plan(const sdb_plan *plan, int lump, double margin, const double (*rot)[9], const double *half,
                       size_t nf, int grid, uint8_t **bits, double **centroids, size_t *count, double *scratch,
                       int mirror, sdb_occ_stats *st);
size_t sdb_popcount(const uint8_t *bits, size_t nbytes);
/* The fused pass (grid.c: proof there): occupancy in the eigen frame axes
 * (half side half) as the mirror group of all its flips, fed by
 * sdb_plan_stream (sink sdb_fused_sink, faces sdb_fused_skip left out: the
 * face shortcut, applied by sdb_fused_begin when lump); sdb_fused_finish
 * then gives each frame (a sign flip of axes) its bits, centroids and
 * count. scratch: 2 x grid^3 x 4 doubles. mirror_margin: MIRROR_MARGIN
 * (SDB_MIRROR_MARGIN; tests break it to show that the tests notice). */
#define SDB_MIRROR_MARGIN (1.0 / 262144.0)
typedef struct sdb_fused sdb_fused;
int sdb_fused_begin(sdb_fused **out, const sdb_plan *plan, int lump, double margin, double mirror_margin,
                    const double axes[9], double half, int grid, double *scratch);
/* The same with the per-vertex and per-face arrays of the face shortcut in
 * mem (sdb_fused_bytes(vertices, faces), aligned for double; may be NULL). */
size_t sdb_fused_bytes(size_t n, size_t m);
int sdb_fused_begin_mem(sdb_fused **out, const sdb_plan *plan, int lump, double margin, double mirror_margin,
                        const double axes[9], double half, int grid, double *scratch, void *mem);
const uint8_t *sdb_fused_skip(const sdb_fused *F);
void sdb_fused_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n);
int sdb_fused_finish(sdb_fused *F, const double (*rot)[9], size_t nf, uint8_t **bits, double **centroids,
                     size_t *count, sdb_occ_stats *st);
void sdb_fused_free(sdb_fused *F);

#endif
