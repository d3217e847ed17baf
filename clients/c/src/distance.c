/* Descriptor distances, paper equations (4), (5) and (6)
 * (docs/descriptors.md section 4; shapedb/geometry/distance.py). */
#include <math.h>
#include <string.h>

#include "ctx.h"
#include "grid.h"
#include "tolerances.h"

#define SQRT3 1.7320508075688772

double shapedb_moment_distance(const double d1[3], const double d2[3])
{
    double a = d1[0] - d2[0], b = d1[1] - d2[1], c = d1[2] - d2[2];
    return a * a + b * b + c * c;
}

static int bit(const uint8_t *bits, size_t i)
{
    return (bits[i >> 3] >> (i & 7)) & 1;
}

int shapedb_voxel_distance(const uint8_t *b1, const uint8_t *b2, int grid, double *out)
{
    size_t i, ncell, x = 0, u = 0;
    if (!b1 || !b2 || !out || grid < SHAPEDB_GRID_MIN || grid > SHAPEDB_GRID_MAX)
        return SHAPEDB_ERR_ARG;
    ncell = (size_t)grid * grid * grid;
    for (i = 0; i < ncell; i++) {
        int a = bit(b1, i), b = bit(b2, i);
        x += (size_t)(a ^ b);
        u += (size_t)(a | b);
    }
    if (u == 0)
        return SHAPEDB_ERR_DESCRIPTOR;
    *out = (double)x / (double)u;
    return SHAPEDB_OK;
}

int shapedb_improved_voxel_distance(const uint8_t *b1, const double *c1, const uint8_t *b2,
                                    const double *c2, int grid, double *out)
{
    size_t i, ncell, x = 0, na = 0, nb = 0;
    double diff = 0.0;
    if (!b1 || !b2 || !c1 || !c2 || !out || grid < SHAPEDB_GRID_MIN || grid > SHAPEDB_GRID_MAX)
        return SHAPEDB_ERR_ARG;
    ncell = (size_t)grid * grid * grid;
    for (i = 0; i < ncell; i++) {
        int a = bit(b1, i), b = bit(b2, i);
        if (a && b) {
            const double *p = c1 + 3 * na, *q = c2 + 3 * nb;
            double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
            diff += sqrt(dx * dx + dy * dy + dz * dz);
        }
        x += (size_t)(a ^ b);
        na += (size_t)a;
        nb += (size_t)b;
    }
    if (na + nb == 0)
        return SHAPEDB_ERR_DESCRIPTOR;
    *out = ((double)x + diff / SQRT3) / (double)(na + nb);
    return SHAPEDB_OK;
}

int shapedb_distance(shapedb_ctx *ctx, const shapedb_descriptor *q, const shapedb_descriptor *e,
                     double *distance, size_t *frame)
{
    double best = INFINITY, dists[MAX_FRAMES];
    size_t i, best_i = 0;
    const shapedb_frame *ef;
    if (!q || !e || !distance)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_distance: NULL argument");
    if (q->kind != e->kind || q->grid != e->grid || q->occupancy != e->occupancy)
        return sdb_error(ctx, SHAPEDB_ERR_DESCRIPTOR, "cannot compare %s/%d/%s with %s/%d/%s",
                         shapedb_kind_name(q->kind) ? shapedb_kind_name(q->kind) : "?", q->grid,
                         shapedb_occupancy_name(q->occupancy) ? shapedb_occupancy_name(q->occupancy) : "?",
                         shapedb_kind_name(e->kind) ? shapedb_kind_name(e->kind) : "?", e->grid,
                         shapedb_occupancy_name(e->occupancy) ? shapedb_occupancy_name(e->occupancy) : "?");
    if (q->n_frames == 0 || e->n_frames == 0 || !q->frames || !e->frames)
        return sdb_error(ctx, SHAPEDB_ERR_DESCRIPTOR, "a descriptor without frames has no distance");
    if (q->n_frames > MAX_FRAMES)
        return sdb_error(ctx, SHAPEDB_ERR_DESCRIPTOR, "a query has at most %d frames", MAX_FRAMES);
    ef = &e->frames[0];
    for (i = 0; i < q->n_frames; i++) {
        const shapedb_frame *qf = &q->frames[i];
        double d;
        int rc;
        if (q->kind == SHAPEDB_MOMENT) {
            d = shapedb_moment_distance(q->moments, e->moments);
            rc = SHAPEDB_OK;
        } else if (q->kind == SHAPEDB_VOXEL) {
            rc = shapedb_voxel_distance(qf->bits, ef->bits, q->grid, &d);
        } else {
            if (qf->n_occupied != sdb_popcount(qf->bits, shapedb_grid_bytes(q->grid))
                || ef->n_occupied != sdb_popcount(ef->bits, shapedb_grid_bytes(q->grid)))
                return sdb_error(ctx, SHAPEDB_ERR_DESCRIPTOR, "centroid count must equal occupied-cell count");
            rc = shapedb_improved_voxel_distance(qf->bits, qf->centroids, ef->bits, ef->centroids, q->grid, &d);
        }
        if (rc != SHAPEDB_OK)
            return sdb_error(ctx, rc, rc == SHAPEDB_ERR_ARG ? "frame %zu lacks its bits or centroids"
                                                            : "two empty occupancies have no distance (frame %zu)",
                             i);
        dists[i] = d;
        if (d < best)
            best = d;
    }
    /* Frames related by a symmetry tie in exact arithmetic: the lowest index within FRAME_TIE wins. */
    for (best_i = 0; best_i + 1 < q->n_frames && dists[best_i] > best + FRAME_TIE; best_i++)
        ;
    *distance = best;
    if (frame)
        *frame = best_i;
    sdb_ok(ctx);
    return SHAPEDB_OK;
}
