/* Deterministic area-weighted surface samples (docs/descriptors.md section 3;
 * shapedb/geometry/sampling.py). Points in face order, then lattice order. */
#include <math.h>
#include <stdlib.h>

#include "internal.h"
#include "tolerances.h"

double sdb_spacing(double r_max, int grid)
{
    return 2.0 * r_max / (double)(SAMPLES_PER_CELL * (grid > N_REF ? grid : N_REF));
}

void sdb_samples_free(sdb_samples *s)
{
    if (s) {
        free(s->p);
        free(s->w);
        s->p = s->w = NULL;
        s->s = 0;
    }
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

int sdb_surface_samples(shapedb_ctx *ctx, const double *v, const int64_t *f,
                        size_t m, double delta, sdb_samples *out)
{
    const size_t max = sdb_limits(ctx)->max_samples;
    size_t i, total = 0, o = 0;
    out->p = out->w = NULL;
    out->s = 0;
    for (i = 0; i < m; i++) {
        size_t k = face_k(v, f + 3 * i, delta);
        if (k > 65536 || (total += k * k) > max)
            return sdb_error(ctx, SHAPEDB_ERR_LIMIT,
                             "the surface needs more than %zu samples (max_samples)", max);
    }
    out->p = malloc(3 * total * sizeof *out->p);
    out->w = malloc(total * sizeof *out->w);
    if (!out->p || !out->w) {
        sdb_samples_free(out);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu samples)", total);
    }
    for (i = 0; i < m; i++) {
        const double *a = v + 3 * f[3 * i], *b = v + 3 * f[3 * i + 1], *c = v + 3 * f[3 * i + 2];
        size_t k = face_k(v, f + 3 * i, delta), ii, jj;
        double e1[3], e2[3], cr[3], area, wk, dk = (double)k;
        int r;
        for (r = 0; r < 3; r++) {
            e1[r] = b[r] - a[r];
            e2[r] = c[r] - a[r];
        }
        cr[0] = e1[1] * e2[2] - e1[2] * e2[1];
        cr[1] = e1[2] * e2[0] - e1[0] * e2[2];
        cr[2] = e1[0] * e2[1] - e1[1] * e2[0];
        area = 0.5 * sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
        wk = area / (double)(k * k);
        for (ii = 0; ii < k; ii++) {
            double al_up = ((double)ii + 1.0 / 3.0) / dk, al_dn = ((double)ii + 2.0 / 3.0) / dk;
            for (jj = 0; jj < k - ii; jj++) {
                double be = ((double)jj + 1.0 / 3.0) / dk;
                double *p = out->p + 3 * o;
                for (r = 0; r < 3; r++)
                    p[r] = (a[r] + al_up * e1[r]) + be * e2[r];
                out->w[o++] = wk;
                if (ii + jj + 2 <= k) {
                    be = ((double)jj + 2.0 / 3.0) / dk;
                    p = out->p + 3 * o;
                    for (r = 0; r < 3; r++)
                        p[r] = (a[r] + al_dn * e1[r]) + be * e2[r];
                    out->w[o++] = wk;
                }
            }
        }
    }
    out->s = o;
    return SHAPEDB_OK;
}
