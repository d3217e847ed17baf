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

/* One axis: t = (x / half + 1) n / 2; tq = floor(t 2^20 + 0.5); cell. */
static int cell_of(double x, double half, double n2, int grid, double *local)
{
    double t = (x / half + 1.0) * n2;
    double tq = floor(t * (double)(1L << QUANT_BITS) + 0.5);
    long long iq = (long long)tq, c;
    double u;
    c = iq >> QUANT_BITS;
    if (c > grid - 1)
        c = grid - 1;
    if (c < 0) /* unreachable for points inside the grid; keeps indices valid */
        c = 0;
    u = t - (double)c;
    *local = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
    return (int)c;
}

void sdb_occupancy(const double *pts, const double *rot, const double *w, size_t s, double half,
                   int grid, uint8_t *bits, double *centroids, size_t *count,
                   double *scratch)
{
    const size_t ncell = (size_t)grid * grid * grid;
    const double n2 = (double)grid / 2.0;
    size_t i, k = 0;
    memset(scratch, 0, 4 * ncell * sizeof *scratch);
    memset(bits, 0, shapedb_grid_bytes(grid));
    for (i = 0; i < s; i++) {
        const double *q = pts + 3 * i;
        double p[3], lx, ly, lz, wi = w ? w[i] : 1.0;
        p[0] = rot[0] * q[0] + rot[1] * q[1] + rot[2] * q[2];
        p[1] = rot[3] * q[0] + rot[4] * q[1] + rot[5] * q[2];
        p[2] = rot[6] * q[0] + rot[7] * q[1] + rot[8] * q[2];
        int cx = cell_of(p[0], half, n2, grid, &lx);
        int cy = cell_of(p[1], half, n2, grid, &ly);
        int cz = cell_of(p[2], half, n2, grid, &lz);
        size_t idx = ((size_t)cx * grid + cy) * grid + cz;
        double *acc = scratch + 4 * idx;
        bits[idx >> 3] |= (uint8_t)(1u << (idx & 7));
        acc[0] += wi;
        acc[1] += wi * lx;
        acc[2] += wi * ly;
        acc[3] += wi * lz;
    }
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
    *count = k;
}
