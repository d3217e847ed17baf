/* Occupancy grids and cell centroids (docs/descriptors.md section 4;
 * shapedb/geometry/grid.py). */
#include <math.h>
#include <string.h>

#include "internal.h"
#include "tolerances.h"

size_t shapedb_grid_bytes(int grid)
{
    size_t n = grid > 0 ? (size_t)grid : 0;
    return (n * n * n + 7) / 8;
}

size_t sdb_popcount(const uint8_t *bits, size_t nbytes)
{
    size_t i, c = 0;
    for (i = 0; i < nbytes; i++) {
        unsigned b = bits[i];
        while (b) {
            b &= b - 1;
            c++;
        }
    }
    return c;
}

#define BLOCK 256

/* d = (R q) / half per axis for a block of points (the part of the cell
 * classification that frames differing only by axis signs share exactly:
 * (-r) . q / half is bitwise -(r . q / half) in IEEE arithmetic). */
static void project(const double *pts, const double *rot, size_t s, double half, double *d)
{
    const double r0 = rot[0], r1 = rot[1], r2 = rot[2], r3 = rot[3], r4 = rot[4], r5 = rot[5];
    const double r6 = rot[6], r7 = rot[7], r8 = rot[8];
    size_t i;
    for (i = 0; i < s; i++) {
        const double *q = pts + 3 * i;
        d[i] = (r0 * q[0] + r1 * q[1] + r2 * q[2]) / half;
        d[BLOCK + i] = (r3 * q[0] + r4 * q[1] + r5 * q[2]) / half;
        d[2 * BLOCK + i] = (r6 * q[0] + r7 * q[1] + r8 * q[2]) / half;
    }
}

/* The rest of the classification, written so that it vectorizes:
 * t = (sign d + 1) n / 2; tq = floor(t 2^20 + 0.5) (a truncating conversion
 * is floor for the non-negative values that occur; negative ones clamp to
 * cell 0 either way); cell = min(n - 1, tq >> 20); local = clip(t - cell, 0, 1).
 * The operations and their order are grid.py's. */
static void classify(const double *d, const double *sign, size_t s, int grid, double n2, int32_t *idx,
                     double *loc)
{
    const double q20 = (double)(1L << QUANT_BITS);
    const int32_t top = grid - 1;
    int32_t c[3][BLOCK];
    size_t i;
    int a;
    /* Structure of arrays (d[a * BLOCK + i], loc likewise) so that it vectorizes. */
    for (a = 0; a < 3; a++) {
        const double sg = sign[a], *da = d + a * BLOCK;
        double *la = loc + a * BLOCK;
        int32_t *ca = c[a];
        for (i = 0; i < s; i++) {
            double t = (sg * da[i] + 1.0) * n2;
            double v = t * q20 + 0.5, u;
            int32_t tq = v > 0.0 ? (int32_t)v : 0; /* t <= n (+rounding): no overflow */
            int32_t cc = tq >> QUANT_BITS;
            cc = cc > top ? top : cc;
            ca[i] = cc;
            u = t - (double)cc;
            la[i] = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
        }
    }
    for (i = 0; i < s; i++)
        idx[i] = (c[0][i] * grid + c[1][i]) * grid + c[2][i];
}

/* Signs s (+-1 per row) with rot_f = diag(s) rot_0 exactly, or 0. */
static int sign_of(const double *rot0, const double *rot, double *sign)
{
    int a;
    for (a = 0; a < 3; a++) {
        const double *r = rot + 3 * a, *r0 = rot0 + 3 * a;
        if (r[0] == r0[0] && r[1] == r0[1] && r[2] == r0[2])
            sign[a] = 1.0;
        else if (r[0] == -r0[0] && r[1] == -r0[1] && r[2] == -r0[2])
            sign[a] = -1.0;
        else
            return 0; /* (the sign of a zero entry cannot change t) */
    }
    return 1;
}

/* Sequential sums per cell, in sample order (numpy's bincount order). Runs
 * of samples in the same cell are summed in registers: the same additions in
 * the same order, without a store-to-load dependency per sample. */
static void accumulate(const int32_t *idx, const double *loc, const double *w, size_t nb, uint8_t *bits,
                       double *scratch)
{
    size_t i = 0;
    while (i < nb) {
        const int32_t id = idx[i];
        double *acc = scratch + 4 * (size_t)id;
        double s0 = acc[0], s1 = acc[1], s2 = acc[2], s3 = acc[3];
        bits[id >> 3] |= (uint8_t)(1u << (id & 7));
        do {
            const double wi = w ? w[i] : 1.0;
            s0 += wi;
            s1 += wi * loc[i];
            s2 += wi * loc[BLOCK + i];
            s3 += wi * loc[2 * BLOCK + i];
            i++;
        } while (i < nb && idx[i] == id);
        acc[0] = s0;
        acc[1] = s1;
        acc[2] = s2;
        acc[3] = s3;
    }
}

static size_t compact(const double *scratch, int grid, const uint8_t *bits, double *centroids)
{
    const size_t ncell = (size_t)grid * grid * grid;
    size_t i, k = 0;
    /* A cell is occupied when it received a point, whatever its weight. */
    for (i = 0; i < ncell; i++) {
        const double *acc = scratch + 4 * i;
        if (!(bits[i >> 3] & (1u << (i & 7))))
            continue;
        if (centroids) {
            if (acc[0] > 0.0) {
                centroids[3 * k] = acc[1] / acc[0];
                centroids[3 * k + 1] = acc[2] / acc[0];
                centroids[3 * k + 2] = acc[3] / acc[0];
            } else {
                /* Only zero-area faces sampled here: Python divides 0 by 0
                 * (NaN); the cell centre keeps the descriptor valid. */
                centroids[3 * k] = centroids[3 * k + 1] = centroids[3 * k + 2] = 0.5;
            }
        }
        k++;
    }
    return k;
}

void sdb_occupancy_frames(const double *pts, const double *w, size_t s, const double (*rot)[9],
                          const double *half, size_t nf, int grid, uint8_t **bits, double **centroids,
                          size_t *count, double *scratch)
{
    const size_t ncell = (size_t)grid * grid * grid;
    const double n2 = (double)grid / 2.0;
    double signs[SHAPEDB_MAX_FRAMES][3], d[3 * BLOCK], loc[3 * BLOCK];
    int32_t idx[BLOCK];
    size_t f, b, first = 0;
    while (first < nf) {
        /* Frames first..last-1 are sign flips of frame `first` with its half side. */
        size_t last = first + 1;
        signs[first][0] = signs[first][1] = signs[first][2] = 1.0;
        while (last < nf && last - first < SDB_GROUP && half[last] == half[first]
               && sign_of(rot[first], rot[last], signs[last]))
            last++;
        for (f = first; f < last; f++) {
            memset(scratch + 4 * ncell * (f - first), 0, 4 * ncell * sizeof *scratch);
            memset(bits[f], 0, shapedb_grid_bytes(grid));
        }
        for (b = 0; b < s; b += BLOCK) {
            size_t nb = s - b < BLOCK ? s - b : BLOCK;
            project(pts + 3 * b, rot[first], nb, half[first], d);
            for (f = first; f < last; f++) {
                classify(d, signs[f], nb, grid, n2, idx, loc);
                accumulate(idx, loc, w ? w + b : NULL, nb, bits[f], scratch + 4 * ncell * (f - first));
            }
        }
        for (f = first; f < last; f++)
            count[f] = compact(scratch + 4 * ncell * (f - first), grid, bits[f], centroids ? centroids[f] : NULL);
        first = last;
    }
}
