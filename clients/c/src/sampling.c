/* Deterministic area-weighted surface samples (docs/descriptors.md section 3;
 * shapedb/geometry/sampling.py). Points in face order, then lattice order.
 *
 * The samples are generated once, into structure-of-arrays storage, with the
 * floating-point operations of sampling.py (A + alpha (B - A), then
 * + beta (C - A), coefficients (m + 1/3) / k and (m + 2/3) / k); face i owns
 * the samples off[i] .. off[i + 1] (the face shortcut of grid.c skips whole
 * faces). Faces with k <= SDB_LAT_K read their (alpha, beta) from a table in
 * sample order, so the loop over a face's samples is a straight vector loop
 * (the same operations per lane: the same bits). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "sampling.h"
#include "simd.h"
#include "workspace.h"
#include "tolerances.h"

double sdb_spacing(double r_max, int grid)
{
    return 2.0 * r_max / (double)(SAMPLES_PER_CELL * (grid > N_REF ? grid : N_REF));
}

/* Per face, in lanes, with the operations of sampling.py: k = ceil(e_max /
 * delta) clamped to [1, 65537] (NaN -> 1; above 65536 the caller rejects
 * the surface), the area and the sample weight area / k^2 (k^2 <= 2^34 is
 * exact in double: the value of area / (double)(k * k)). */
SDB_CLONES
static void face_setup(const double *v, const int64_t *f, size_t m, double delta, uint32_t *kout, double *wk,
                       double *area)
{
    size_t i, l;
    for (i = 0; i < m; i += SDB_LANES) {
        double ax[SDB_LANES], ay[SDB_LANES], az[SDB_LANES], bx[SDB_LANES], by[SDB_LANES], bz[SDB_LANES];
        double cx[SDB_LANES], cy[SDB_LANES], cz[SDB_LANES], ko[SDB_LANES], ar[SDB_LANES], wl[SDB_LANES];
        const size_t nl = m - i < SDB_LANES ? m - i : SDB_LANES;
        for (l = 0; l < SDB_LANES; l++) {
            const size_t j = i + (l < nl ? l : 0);
            const double *pa = v + 3 * f[3 * j], *pb = v + 3 * f[3 * j + 1], *pc = v + 3 * f[3 * j + 2];
            ax[l] = pa[0]; ay[l] = pa[1]; az[l] = pa[2];
            bx[l] = pb[0]; by[l] = pb[1]; bz[l] = pb[2];
            cx[l] = pc[0]; cy[l] = pc[1]; cz[l] = pc[2];
        }
        for (l = 0; l < SDB_LANES; l++) {
            const double e10 = bx[l] - ax[l], e11 = by[l] - ay[l], e12 = bz[l] - az[l];
            const double e20 = cx[l] - ax[l], e21 = cy[l] - ay[l], e22 = cz[l] - az[l];
            const double e30 = e20 - e10, e31 = e21 - e11, e32 = e22 - e12;
            const double l1 = e10 * e10 + e11 * e11 + e12 * e12;
            const double l2 = e20 * e20 + e21 * e21 + e22 * e22;
            const double l3 = e30 * e30 + e31 * e31 + e32 * e32;
            const double c0 = e11 * e22 - e12 * e21, c1 = e12 * e20 - e10 * e22, c2 = e10 * e21 - e11 * e20;
            double em = l1 > l2 ? l1 : l2;
            em = em > l3 ? em : l3;
            double kd = ceil(sqrt(em) / delta);
            kd = !(kd >= 1.0) ? 1.0 : (kd > 65537.0 ? 65537.0 : kd);
            ko[l] = kd;
            ar[l] = 0.5 * sqrt(c0 * c0 + c1 * c1 + c2 * c2);
            wl[l] = ar[l] / (kd * kd);
        }
        for (l = 0; l < nl; l++) {
            kout[i + l] = (uint32_t)ko[l];
            wk[i + l] = wl[l];
            area[i + l] = ar[l];
        }
    }
}

void sdb_plan_free(sdb_plan *p)
{
    if (p) {
        if (!p->borrowed) {
            sdb_ws_put(p->ws, p->k);
            sdb_ws_put(p->ws, p->wk);
            sdb_ws_put(p->ws, p->off);
        }
        sdb_ws_put(p->ws, p->x);
        memset(p, 0, sizeof *p);
    }
}

/* Lattice (alpha, beta) tables in sample order for k = 1..kt: alpha of k at
 * lat + lat_off[k], beta after it (k^2 each). */
static void lattices(size_t kt, double *lat, size_t *lat_off)
{
    size_t k, o = 0;
    for (k = 1; k <= kt; k++) {
        double *al, *be;
        const double dk = (double)k;
        size_t ii, jj, j = 0;
        lat_off[k] = o;
        al = lat + o;
        be = al + k * k;
        for (ii = 0; ii < k; ii++)
            for (jj = 0; jj < k - ii; jj++) {
                al[j] = ((double)ii + 1.0 / 3.0) / dk;
                be[j++] = ((double)jj + 1.0 / 3.0) / dk;
                if (ii + jj + 2 <= k) {
                    al[j] = ((double)ii + 2.0 / 3.0) / dk;
                    be[j++] = ((double)jj + 2.0 / 3.0) / dk;
                }
            }
        o += 2 * k * k;
    }
}

/* The samples of face i into X, Y, Z, W (k^2 each), with the operations of
 * sampling.py: A + alpha (B - A), then + beta (C - A), as numpy adds them.
 * rows: 2 kmax scratch for the faces of k > SDB_LAT_K, holding the
 * coefficients of k = *krow. */
SDB_INLINE void gen_face(const sdb_plan *p, size_t i, const double *lat, const size_t *lat_off, double *rows,
                         size_t *krow, double *X, double *Y, double *Z, double *W)
{
    const double *v = p->v;
    const int64_t *f = p->f;
    double *up = rows, *dn = rows + p->kmax;
    const double *a = v + 3 * f[3 * i], *b = v + 3 * f[3 * i + 1], *c = v + 3 * f[3 * i + 2];
    const size_t k = p->k[i];
    const double wk = p->wk[i];
    const double a0 = a[0], a1 = a[1], a2 = a[2];
    const double p0 = b[0] - a0, p1 = b[1] - a1, p2 = b[2] - a2;
    const double q0 = c[0] - a0, q1 = c[1] - a1, q2 = c[2] - a2;
    if (k == 1) {
        const double third = lat[0]; /* k = 1: alpha = beta = (0 + 1/3) / 1 */
        X[0] = (a0 + third * p0) + third * q0;
        Y[0] = (a1 + third * p1) + third * q1;
        Z[0] = (a2 + third * p2) + third * q2;
        W[0] = wk;
    } else if (k <= SDB_LAT_K) {
        const size_t kk = k * k;
        const double *al = lat + lat_off[k], *be = al + kk;
        size_t j;
        for (j = 0; j < kk; j++) {
            X[j] = (a0 + al[j] * p0) + be[j] * q0;
            Y[j] = (a1 + al[j] * p1) + be[j] * q1;
            Z[j] = (a2 + al[j] * p2) + be[j] * q2;
            W[j] = wk;
        }
    } else {
        size_t ii, jj, s = 0;
        if (k != *krow) {
            const double dk = (double)k;
            for (ii = 0; ii < k; ii++) {
                up[ii] = ((double)ii + 1.0 / 3.0) / dk;
                dn[ii] = ((double)ii + 2.0 / 3.0) / dk;
            }
            *krow = k;
        }
        for (ii = 0; ii < k; ii++) {
            const double au = up[ii], ad = dn[ii];
            const double pu0 = a0 + au * p0, pu1 = a1 + au * p1, pu2 = a2 + au * p2;
            const double pd0 = a0 + ad * p0, pd1 = a1 + ad * p1, pd2 = a2 + ad * p2;
            const size_t nr = k - ii; /* up samples; nr - 1 down samples between them */
            for (jj = 0; jj < nr; jj++) {
                const double bu = up[jj];
                X[s] = pu0 + bu * q0;
                Y[s] = pu1 + bu * q1;
                Z[s] = pu2 + bu * q2;
                W[s++] = wk;
                if (jj + 1 < nr) {
                    const double bd = dn[jj];
                    X[s] = pd0 + bd * q0;
                    Y[s] = pd1 + bd * q1;
                    Z[s] = pd2 + bd * q2;
                    W[s++] = wk;
                }
            }
        }
    }
}

/* The samples of every face into p->x, y, z, w. */
SDB_CLONES
static void generate(sdb_plan *p)
{
    size_t i, krow = 0;
    for (i = 0; i < p->m; i++) {
        const size_t o = p->off[i];
        gen_face(p, i, p->lat, p->lat_off, p->rows, &krow, p->x + o, p->y + o, p->z + o, p->w + o);
    }
}

int sdb_plan_init(shapedb_ctx *ctx, const double *v, size_t n, const int64_t *f, size_t m, double delta,
                  sdb_plan *p)
{
    return sdb_plan_init_ex(ctx, v, n, f, m, delta, 1, NULL, p);
}

size_t sdb_plan_face_bytes(size_t m)
{
    const size_t mm = m ? m : 1;
    return 2 * mm * sizeof(double) + (m + 1) * sizeof(size_t) + mm * sizeof(uint32_t);
}

int sdb_plan_init_ex(shapedb_ctx *ctx, const double *v, size_t n, const int64_t *f, size_t m, double delta,
                     int store, void *mem, sdb_plan *p)
{
    const size_t max = sdb_limits(ctx)->max_samples;
    size_t i, total = 0, kmax = 0, kt, k, lat_n = 0, ns;
    memset(p, 0, sizeof *p);
    p->v = v;
    p->n = n;
    p->f = f;
    p->m = m;
    p->ws = sdb_ctx_ws(ctx);
    if (mem) { /* the caller's block of sdb_plan_face_bytes(m) (aligned for double) */
        p->wk = mem;
        p->off = (size_t *)(void *)(p->wk + 2 * (m ? m : 1));
        p->k = (uint32_t *)(void *)(p->off + m + 1);
        p->borrowed = 1;
    } else {
        p->k = sdb_ws_get(p->ws, (m ? m : 1) * sizeof *p->k);
        p->wk = sdb_ws_get(p->ws, 2 * (m ? m : 1) * sizeof *p->wk);
        p->off = sdb_ws_get(p->ws, (m + 1) * sizeof *p->off);
    }
    if (!p->k || !p->wk || !p->off) {
        sdb_plan_free(p);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu faces)", m);
    }
    p->area = p->wk + m;
    face_setup(v, f, m, delta, p->k, p->wk, p->area);
    for (i = 0; i < m; i++) {
        k = p->k[i];
        p->off[i] = total;
        if (k > 65536 || (total += k * k) > max) {
            sdb_plan_free(p);
            return sdb_error(ctx, SHAPEDB_ERR_LIMIT, "the surface needs more than %zu samples (max_samples)", max);
        }
        if (k > kmax)
            kmax = k;
    }
    p->off[m] = total;
    p->total = total;
    p->kmax = (uint32_t)kmax;
    kt = kmax < SDB_LAT_K ? kmax : SDB_LAT_K;
    if (kt < 1)
        kt = 1;
    for (k = 1; k <= kt; k++)
        lat_n += 2 * k * k;
    ns = store ? 4 * (total ? total : 1) : 0;
    p->x = sdb_ws_get(p->ws, (ns + lat_n + 2 * kmax + 1) * sizeof *p->x);
    if (!p->x) {
        sdb_plan_free(p);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu samples)", total);
    }
    p->lat = p->x + ns;
    p->rows = p->lat + lat_n;
    lattices(kt, p->lat, p->lat_off);
    if (store) {
        p->y = p->x + total;
        p->z = p->y + total;
        p->w = p->z + total;
        p->stored = 1;
        generate(p);
    }
    return SHAPEDB_OK;
}

/* Runs of faces shorter than this are gathered into one chunk buffer. */
#define DIRECT 64

void sdb_plan_run(const sdb_plan *p, const uint8_t *skip, sdb_sink sink, void *arg)
{
    double X[SDB_CHUNK], Y[SDB_CHUNK], Z[SDB_CHUNK], W[SDB_CHUNK];
    size_t i = 0, o = 0, b;
    if (!skip) {
        for (b = 0; b < p->total; b += SDB_CHUNK)
            sink(arg, p->x + b, p->y + b, p->z + b, p->w + b, p->total - b < SDB_CHUNK ? p->total - b : SDB_CHUNK);
        return;
    }
    while (i < p->m) {
        size_t j = i, s0, s1;
        if (skip[i]) {
            i++;
            continue;
        }
        while (j < p->m && !skip[j])
            j++;
        s0 = p->off[i];
        s1 = p->off[j];
        i = j;
        if (s1 - s0 >= DIRECT) {
            for (b = s0; b < s1; b += SDB_CHUNK)
                sink(arg, p->x + b, p->y + b, p->z + b, p->w + b, s1 - b < SDB_CHUNK ? s1 - b : SDB_CHUNK);
            continue;
        }
        while (s0 < s1) {
            const size_t c = s1 - s0 < SDB_CHUNK - o ? s1 - s0 : SDB_CHUNK - o;
            size_t t;
            for (t = 0; t < c; t++) { /* short runs: a loop beats four memcpy calls */
                X[o + t] = p->x[s0 + t];
                Y[o + t] = p->y[s0 + t];
                Z[o + t] = p->z[s0 + t];
                W[o + t] = p->w[s0 + t];
            }
            o += c;
            s0 += c;
            if (o == SDB_CHUNK) {
                sink(arg, X, Y, Z, W, o);
                o = 0;
            }
        }
    }
    if (o)
        sink(arg, X, Y, Z, W, o);
}

/* The samples generated on the fly (a plan without storage; see sampling.h).
 * Every face is generated into B at its place in protocol order; B is handed
 * to `all` in chunks of SDB_CHUNK (the last one shorter), exactly the chunks
 * sdb_plan_run hands out from storage. The samples of the faces without
 * skip are also copied into O, handed to `sel` in blocks of at most
 * SDB_CHUNK. Faces of k > SDB_LAT_K (more than SDB_CHUNK samples) are
 * generated into a temporary and copied in pieces. */
typedef struct stream_buf {
    double x[2 * SDB_CHUNK], y[2 * SDB_CHUNK], z[2 * SDB_CHUNK], w[2 * SDB_CHUNK];
} stream_buf;

SDB_INLINE void copy4(double *X, double *Y, double *Z, double *W, const double *x, const double *y, const double *z,
                      const double *w, size_t c)
{
    size_t t;
    for (t = 0; t < c; t++) {
        X[t] = x[t];
        Y[t] = y[t];
        Z[t] = z[t];
        W[t] = w[t];
    }
}

SDB_CLONES
static void stream(const sdb_plan *p, const uint8_t *skip, sdb_sink all, void *aarg, sdb_sink sel, void *sarg,
                   stream_buf *B, stream_buf *O, double *big)
{
    size_t i, o = 0, oo = 0, krow = 0;
    for (i = 0; i < p->m; i++) {
        const size_t k = p->k[i], kk = k * k;
        const int take = skip && !skip[i]; /* (without skip, sel reads the chunks of B) */
        if (kk <= SDB_CHUNK) { /* o < SDB_CHUNK: the face fits in B */
            gen_face(p, i, p->lat, p->lat_off, p->rows, &krow, B->x + o, B->y + o, B->z + o, B->w + o);
            if (take) {
                if (oo + kk > SDB_CHUNK) {
                    sel(sarg, O->x, O->y, O->z, O->w, oo);
                    oo = 0;
                }
                copy4(O->x + oo, O->y + oo, O->z + oo, O->w + oo, B->x + o, B->y + o, B->z + o, B->w + o, kk);
                oo += kk;
            }
            o += kk;
            if (o >= SDB_CHUNK) {
                all(aarg, B->x, B->y, B->z, B->w, SDB_CHUNK);
                if (!skip)
                    sel(sarg, B->x, B->y, B->z, B->w, SDB_CHUNK);
                o -= SDB_CHUNK;
                copy4(B->x, B->y, B->z, B->w, B->x + SDB_CHUNK, B->y + SDB_CHUNK, B->z + SDB_CHUNK,
                      B->w + SDB_CHUNK, o);
            }
        } else {
            double *X = big, *Y = big + kk, *Z = Y + kk, *W = Z + kk;
            size_t j;
            gen_face(p, i, p->lat, p->lat_off, p->rows, &krow, X, Y, Z, W);
            for (j = 0; j < kk;) {
                const size_t c = kk - j < SDB_CHUNK - o ? kk - j : SDB_CHUNK - o;
                copy4(B->x + o, B->y + o, B->z + o, B->w + o, X + j, Y + j, Z + j, W + j, c);
                o += c;
                j += c;
                if (o == SDB_CHUNK) {
                    all(aarg, B->x, B->y, B->z, B->w, SDB_CHUNK);
                    if (!skip)
                        sel(sarg, B->x, B->y, B->z, B->w, SDB_CHUNK);
                    o = 0;
                }
            }
            if (take) {
                if (oo) {
                    sel(sarg, O->x, O->y, O->z, O->w, oo);
                    oo = 0;
                }
                for (j = 0; j < kk; j += SDB_CHUNK)
                    sel(sarg, X + j, Y + j, Z + j, W + j, kk - j < SDB_CHUNK ? kk - j : SDB_CHUNK);
            }
        }
    }
    if (o) {
        all(aarg, B->x, B->y, B->z, B->w, o);
        if (!skip)
            sel(sarg, B->x, B->y, B->z, B->w, o);
    }
    if (oo)
        sel(sarg, O->x, O->y, O->z, O->w, oo);
}

int sdb_plan_stream(const sdb_plan *p, const uint8_t *skip, sdb_sink all, void *aarg, sdb_sink sel, void *sarg)
{
    stream_buf *buf = sdb_ws_get(p->ws, 2 * sizeof *buf);
    double *big = NULL;
    if (p->kmax > SDB_LAT_K)
        big = sdb_ws_get(p->ws, 4 * (size_t)p->kmax * p->kmax * sizeof *big);
    if (!buf || (p->kmax > SDB_LAT_K && !big)) {
        sdb_ws_put(p->ws, buf);
        sdb_ws_put(p->ws, big);
        return SHAPEDB_ERR_NOMEM;
    }
    stream(p, skip, all, aarg, sel, sarg, buf, buf + 1, big);
    sdb_ws_put(p->ws, buf);
    sdb_ws_put(p->ws, big);
    return SHAPEDB_OK;
}
