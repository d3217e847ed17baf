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
        free(s->x);
        s->x = s->y = s->z = s->w = NULL;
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
    size_t i, total = 0, o = 0, kmax = 0, kcur = 0;
    uint32_t *ks = NULL;
    double *up = NULL, *dn = NULL;
    out->x = out->y = out->z = out->w = NULL;
    out->s = 0;
    if (!(ks = malloc((m ? m : 1) * sizeof *ks)))
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu faces)", m);
    for (i = 0; i < m; i++) {
        size_t k = face_k(v, f + 3 * i, delta);
        if (k > 65536 || (total += k * k) > max) {
            free(ks);
            return sdb_error(ctx, SHAPEDB_ERR_LIMIT,
                             "the surface needs more than %zu samples (max_samples)", max);
        }
        ks[i] = (uint32_t)k;
        if (k > kmax)
            kmax = k;
    }
    out->x = malloc(4 * (total ? total : 1) * sizeof *out->x);
    up = malloc(2 * kmax * sizeof *up);
    if (!out->x || !up) {
        free(ks);
        free(up);
        sdb_samples_free(out);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu samples)", total);
    }
    dn = up + kmax;
    out->y = out->x + total;
    out->z = out->y + total;
    out->w = out->z + total;
    for (i = 0; i < m; i++) {
        const double *a = v + 3 * f[3 * i], *b = v + 3 * f[3 * i + 1], *c = v + 3 * f[3 * i + 2];
        size_t k = ks[i], ii, jj;
        double e1[3], e2[3], cr[3], area, wk;
        if (k != kcur) {
            /* The lattice coefficients of sampling.py: (m + 1/3) / k, (m + 2/3) / k. */
            const double dk = (double)k;
            for (ii = 0; ii < k; ii++) {
                up[ii] = ((double)ii + 1.0 / 3.0) / dk;
                dn[ii] = ((double)ii + 2.0 / 3.0) / dk;
            }
            kcur = k;
        }
        e1[0] = b[0] - a[0]; e1[1] = b[1] - a[1]; e1[2] = b[2] - a[2];
        e2[0] = c[0] - a[0]; e2[1] = c[1] - a[1]; e2[2] = c[2] - a[2];
        cr[0] = e1[1] * e2[2] - e1[2] * e2[1];
        cr[1] = e1[2] * e2[0] - e1[0] * e2[2];
        cr[2] = e1[0] * e2[1] - e1[1] * e2[0];
        area = 0.5 * sqrt(cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]);
        wk = area / (double)(k * k);
        for (ii = 0; ii < k * k; ii++)
            out->w[o + ii] = wk;
        for (ii = 0; ii < k; ii++) {
            /* Row i: A + alpha (B - A), then + beta (C - A), as numpy adds them. */
            const double au = up[ii], ad = dn[ii];
            const double pu0 = a[0] + au * e1[0], pu1 = a[1] + au * e1[1], pu2 = a[2] + au * e1[2];
            const double pd0 = a[0] + ad * e1[0], pd1 = a[1] + ad * e1[1], pd2 = a[2] + ad * e1[2];
            double *X = out->x + o, *Y = out->y + o, *Z = out->z + o, *w = out->w + o;
            const size_t nr = k - ii; /* up samples; nr - 1 down samples between them */
            for (jj = 0; jj < nr; jj++) {
                const double bu = up[jj];
                *X++ = pu0 + bu * e2[0];
                *Y++ = pu1 + bu * e2[1];
                *Z++ = pu2 + bu * e2[2];
                if (jj + 1 < nr) {
                    const double bd = dn[jj];
                    *X++ = pd0 + bd * e2[0];
                    *Y++ = pd1 + bd * e2[1];
                    *Z++ = pd2 + bd * e2[2];
                }
            }
            (void)w;
            o += 2 * nr - 1;
        }
    }
    free(ks);
    free(up);
    out->s = o;
    return SHAPEDB_OK;
}
