/* Deterministic area-weighted surface samples (docs/descriptors.md section 3;
 * shapedb/geometry/sampling.py). Points in face order, then lattice order.
 *
 * The samples are never stored: a plan keeps what is per face (k, the weight
 * area / k^2, the area) and sdb_plan_run regenerates the samples, in order,
 * into chunks of SDB_CHUNK that it hands to a sink. Every run computes each
 * sample with the same floating-point operations as sampling.py
 * (A + alpha (B - A), then + beta (C - A), coefficients (m + 1/3) / k and
 * (m + 2/3) / k), so every pass sees bitwise the same samples. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"
#include "tolerances.h"

double sdb_spacing(double r_max, int grid)
{
    return 2.0 * r_max / (double)(SAMPLES_PER_CELL * (grid > N_REF ? grid : N_REF));
}

static size_t face_k(const double *v, const int64_t *f, double delta)
{
    const double *a = v + 3 * f[0], *b = v + 3 * f[1], *c = v + 3 * f[2];
    double e1[3], e2[3], e3[3], l1, l2, l3, emax, k;
    int r;
    for (r = 0; r < 3; r++) {
        e1[r] = b[r] - a[r];
        e2[r] = c[r] - a[r];
        e3[r] = e2[r] - e1[r];
    }
    l1 = e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2];
    l2 = e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2];
    l3 = e3[0] * e3[0] + e3[1] * e3[1] + e3[2] * e3[2];
    emax = l1 > l2 ? l1 : l2;
    emax = sqrt(emax > l3 ? emax : l3);
    k = ceil(emax / delta);
    if (!(k >= 1.0))
        return 1;
    if (k > 1e9)
        return (size_t)1000000000;
    return (size_t)k;
}

void sdb_plan_free(sdb_plan *p)
{
    if (p) {
        free(p->k);
        free(p->wk);
        free(p->lat);
        memset(p, 0, sizeof *p);
    }
}

int sdb_plan_init(shapedb_ctx *ctx, const double *v, size_t n, const int64_t *f, size_t m, double delta,
                  sdb_plan *p)
{
    const size_t max = sdb_limits(ctx)->max_samples;
    size_t i, total = 0, kmax = 0, kt, k, lat = 0;
    memset(p, 0, sizeof *p);
    p->v = v;
    p->n = n;
    p->f = f;
    p->m = m;
    p->k = malloc((m ? m : 1) * sizeof *p->k);
    p->wk = malloc(2 * (m ? m : 1) * sizeof *p->wk);
    if (!p->k || !p->wk) {
        sdb_plan_free(p);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu faces)", m);
    }
    p->area = p->wk + m;
    for (i = 0; i < m; i++) {
        const double *a = v + 3 * f[3 * i], *b = v + 3 * f[3 * i + 1], *c = v + 3 * f[3 * i + 2];
        double e1[3], e2[3], cr[3], area;
        k = face_k(v, f + 3 * i, delta);
        if (k > 65536 || (total += k * k) > max) {
            sdb_plan_free(p);
            return sdb_error(ctx, SHAPEDB_ERR_LIMIT, "the surface needs more than %zu samples (max_samples)", max);
        }
        p->k[i] = (uint32_t)k;
        if (k > kmax)
            kmax = k;
        e1[0] = b[0] - a[0]; e1[1] = b[1] - a[1]; e1[2] = b[2] - a[2];
        e2[0] = c[0] - a[0]; e2[1] = c[1] - a[1]; e2[2] = c[2] - a[2];
        cr[0] = e1[1] * e2[2] - e1[2] * e2[1];
        cr[1] = e1[2] * e2[0] - e1[0] * e2[2];
        cr[2] = e1[0] * e2[1] - e1[1] * e2[0];
        area = 0.5 * sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
        p->area[i] = area;
        p->wk[i] = area / (double)(k * k);
    }
    p->total = total;
    p->kmax = (uint32_t)kmax;
    /* Lattice tables (alpha, beta in sample order) for k <= SDB_LAT_K, and the
     * row coefficients (m + 1/3) / k, (m + 2/3) / k of the largest k. */
    kt = kmax < SDB_LAT_K ? kmax : SDB_LAT_K;
    for (k = 1; k <= kt; k++) {
        p->lat_off[k] = lat;
        lat += 2 * k * k;
    }
    p->lat = malloc((lat + 2 * kmax + 1) * sizeof *p->lat);
    if (!p->lat) {
        sdb_plan_free(p);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu samples)", total);
    }
    for (k = 1; k <= kt; k++) {
        double *al = p->lat + p->lat_off[k], *be = al + k * k;
        const double dk = (double)k;
        size_t ii, jj, o = 0;
        for (ii = 0; ii < k; ii++)
            for (jj = 0; jj < k - ii; jj++) {
                al[o] = ((double)ii + 1.0 / 3.0) / dk;
                be[o++] = ((double)jj + 1.0 / 3.0) / dk;
                if (ii + jj + 2 <= k) {
                    al[o] = ((double)ii + 2.0 / 3.0) / dk;
                    be[o++] = ((double)jj + 2.0 / 3.0) / dk;
                }
            }
    }
    p->rows = p->lat + lat;
    return SHAPEDB_OK;
}

/* The chunk buffer holds SDB_CHUNK samples plus the largest tabled face. */
#define CAP (SDB_CHUNK + SDB_LAT_K * SDB_LAT_K)

SDB_CLONES
void sdb_plan_run(const sdb_plan *p, const uint8_t *skip, sdb_sink sink, void *arg)
{
    double X[CAP], Y[CAP], Z[CAP], W[CAP];
    const double *v = p->v;
    const int64_t *f = p->f;
    double *up = p->rows, *dn = p->rows + p->kmax;
    size_t i, o = 0, krow = 0;
    for (i = 0; i < p->m; i++) {
        const double *a, *b, *c;
        double e1[3], e2[3], wk;
        size_t k;
        if (skip && skip[i])
            continue;
        a = v + 3 * f[3 * i];
        b = v + 3 * f[3 * i + 1];
        c = v + 3 * f[3 * i + 2];
        k = p->k[i];
        wk = p->wk[i];
        e1[0] = b[0] - a[0]; e1[1] = b[1] - a[1]; e1[2] = b[2] - a[2];
        e2[0] = c[0] - a[0]; e2[1] = c[1] - a[1]; e2[2] = c[2] - a[2];
        if (k <= SDB_LAT_K) {
            const size_t kk = k * k;
            const double *al = p->lat + p->lat_off[k], *be = al + kk;
            const double a0 = a[0], a1 = a[1], a2 = a[2], p0 = e1[0], p1 = e1[1], p2 = e1[2];
            const double q0 = e2[0], q1 = e2[1], q2 = e2[2];
            double *Xo = X + o, *Yo = Y + o, *Zo = Z + o, *Wo = W + o;
            size_t j;
            for (j = 0; j < kk; j++) {
                /* A + alpha (B - A), then + beta (C - A), as numpy adds them. */
                Xo[j] = (a0 + al[j] * p0) + be[j] * q0;
                Yo[j] = (a1 + al[j] * p1) + be[j] * q1;
                Zo[j] = (a2 + al[j] * p2) + be[j] * q2;
                Wo[j] = wk;
            }
            o += kk;
            if (o >= SDB_CHUNK) {
                sink(arg, X, Y, Z, W, SDB_CHUNK);
                o -= SDB_CHUNK;
                memmove(X, X + SDB_CHUNK, o * sizeof *X);
                memmove(Y, Y + SDB_CHUNK, o * sizeof *Y);
                memmove(Z, Z + SDB_CHUNK, o * sizeof *Z);
                memmove(W, W + SDB_CHUNK, o * sizeof *W);
            }
        } else {
            size_t ii, jj;
            if (k != krow) {
                const double dk = (double)k;
                for (ii = 0; ii < k; ii++) {
                    up[ii] = ((double)ii + 1.0 / 3.0) / dk;
                    dn[ii] = ((double)ii + 2.0 / 3.0) / dk;
                }
                krow = k;
            }
            for (ii = 0; ii < k; ii++) {
                const double au = up[ii], ad = dn[ii];
                const double pu0 = a[0] + au * e1[0], pu1 = a[1] + au * e1[1], pu2 = a[2] + au * e1[2];
                const double pd0 = a[0] + ad * e1[0], pd1 = a[1] + ad * e1[1], pd2 = a[2] + ad * e1[2];
                const size_t nr = k - ii; /* up samples; nr - 1 down samples between them */
                for (jj = 0; jj < nr; jj++) {
                    const double bu = up[jj];
                    X[o] = pu0 + bu * e2[0];
                    Y[o] = pu1 + bu * e2[1];
                    Z[o] = pu2 + bu * e2[2];
                    W[o] = wk;
                    if (++o == SDB_CHUNK) {
                        sink(arg, X, Y, Z, W, SDB_CHUNK);
                        o = 0;
                    }
                    if (jj + 1 < nr) {
                        const double bd = dn[jj];
                        X[o] = pd0 + bd * e2[0];
                        Y[o] = pd1 + bd * e2[1];
                        Z[o] = pd2 + bd * e2[2];
                        W[o] = wk;
                        if (++o == SDB_CHUNK) {
                            sink(arg, X, Y, Z, W, SDB_CHUNK);
                            o = 0;
                        }
                    }
                }
            }
        }
    }
    if (o)
        sink(arg, X, Y, Z, W, o);
}
