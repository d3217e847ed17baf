/* Mesh validation, cleaning, closedness and mass properties
 * (docs/descriptors.md sections 1 and 2; shapedb/geometry/mesh.py, mass.py). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "mesh.h"
#include "simd.h"
#include "workspace.h"
#include "tolerances.h"

SDB_INLINE uint64_t bits_of(double x)
{
    uint64_t u;
    x = x + 0.0; /* -0.0 -> +0.0: equal under == must hash equally */
    memcpy(&u, &x, sizeof u);
    return u;
}

static size_t pow2_at_least(size_t n)
{
    size_t c = 16;
    while (c < n)
        c <<= 1;
    return c;
}

/* Hashes of the vertices' coordinate bits, in lanes (independent of the
 * probing, so the multiplications of many vertices overlap). Any hash is
 * correct: the table only finds equal coordinates. */
SDB_CLONES
static void vertex_hashes(const double *v, size_t n, uint32_t *h)
{
    size_t i;
    for (i = 0; i < n; i++) {
        uint64_t x = bits_of(v[3 * i]) * 0x9e3779b97f4a7c15ULL ^ bits_of(v[3 * i + 1]) * 0xc2b2ae3d27d4eb4fULL
                     ^ bits_of(v[3 * i + 2]) * 0x165667b19e3779f9ULL;
        x ^= x >> 32;
        x *= 0xff51afd7ed558ccdULL;
        h[i] = (uint32_t)(x >> 32);
    }
}

/* rep[i] = the lowest index whose coordinates equal vertex i's (==);
 * *merged = the number of vertices with rep[i] != i. rep doubles as the
 * hash scratch. */
static int merge_vertices(sdb_ws *W, const double *v, size_t n, uint32_t *rep, size_t *merged)
{
    size_t cap = pow2_at_least(2 * n + 1), mask = cap - 1, i;
    uint32_t *table = sdb_ws_get(W, cap * sizeof *table); /* index + 1, 0 = empty */
    if (!table)
        return SHAPEDB_ERR_NOMEM;
    memset(table, 0, cap * sizeof *table);
    *merged = 0;
    vertex_hashes(v, n, rep);
    for (i = 0; i < n; i++) {
        const double *p = v + 3 * i;
        size_t slot = (size_t)rep[i] & mask;
        for (;;) {
            uint32_t e = table[slot];
            if (e == 0) {
                table[slot] = (uint32_t)(i + 1);
                rep[i] = (uint32_t)i;
                break;
            }
            {
                const double *q = v + 3 * (size_t)(e - 1);
                if (q[0] == p[0] && q[1] == p[1] && q[2] == p[2]) {
                    rep[i] = e - 1;
                    ++*merged;
                    break;
                }
            }
            slot = (slot + 1) & mask;
        }
    }
    sdb_ws_put(W, table);
    return SHAPEDB_OK;
}

/* Closed: every directed edge occurs once and its reverse occurs once.
 * Equivalently: no directed edge repeats, and for every vertex v the set of
 * targets of edges leaving v equals the set of sources of edges entering v
 * (then (v, b) is an edge exactly when (b, v) is). Every corner of a face
 * gives its vertex one of each: the next corner is a target, the previous
 * one a source, so the in- and out-degrees are equal by construction and one
 * counting sort of the corners by vertex yields both lists. O(edges).
 * start: n + 2 entries, start[v + 2] = the number of corners of v (counted
 * by the caller while it filtered the faces), start[0] = start[1] = 0; used
 * as scratch. Vertices without corners are allowed (closedness does not
 * depend on the numbering, so the caller checks before renumbering).
 * Returns 1 closed, 0 open, -1 out of memory. */
static int is_closed(sdb_ws *W, const int64_t *f, size_t m, size_t n, uint32_t *start)
{
    uint32_t *mark = sdb_ws_get(W, (n + 1) * sizeof *mark);
    uint32_t *nb = sdb_ws_get(W, 6 * m * sizeof *nb); /* per corner: (next, previous) */
    size_t i;
    int closed = 1;
    if (!mark || !nb) {
        closed = -1;
        goto done;
    }
    for (i = 2; i <= n; i++)
        start[i] += start[i - 1];
    /* start[v + 1] is the fill position of v; after filling, the corners of
     * v are start[v] .. start[v + 1] - 1. */
    for (i = 0; i < m; i++) {
        const uint32_t a = (uint32_t)f[3 * i], b = (uint32_t)f[3 * i + 1], c = (uint32_t)f[3 * i + 2];
        uint32_t k;
        k = start[a + 1]++;
        nb[2 * k] = b;
        nb[2 * k + 1] = c;
        k = start[b + 1]++;
        nb[2 * k] = c;
        nb[2 * k + 1] = a;
        k = start[c + 1]++;
        nb[2 * k] = a;
        nb[2 * k + 1] = b;
    }
    for (i = 0; i < n; i++)
        mark[i] = UINT32_MAX;
    for (i = 0; i < n && closed; i++) {
        const uint32_t v = (uint32_t)i, lo = start[i], hi = start[i + 1];
        uint32_t k, bad = 0;
        for (k = lo; k < hi; k++) {
            const uint32_t b = nb[2 * k];
            bad |= mark[b] == v; /* the directed edge (v, b) repeats */
            mark[b] = v;
        }
        for (k = lo; k < hi; k++)
            bad |= mark[nb[2 * k + 1]] != v; /* a source that is not a target */
        if (bad)
            closed = 0;
    }
done:
    sdb_ws_put(W, mark);
    sdb_ws_put(W, nb);
    return closed;
}

/* The raw sums of the mass properties (volume, first moment, upper second
 * moment) in SDB_LANES interleaved partial sums (face i in lane i mod
 * SDB_LANES, combined pairwise): faces relative to o. A different order than
 * numpy's sums, equal within rounding like any summation order. */
#define NSUM 10
SDB_CLONES
static void mass_sums(const double *v, const int64_t *f, size_t m, double *out)
{
    const double o0 = v[0], o1 = v[1], o2 = v[2];
    double acc[NSUM][SDB_LANES];
    size_t i, l, q;
    memset(acc, 0, sizeof acc);
    for (i = 0; i < m; i += SDB_LANES) {
        double ax[SDB_LANES], ay[SDB_LANES], az[SDB_LANES], bx[SDB_LANES], by[SDB_LANES], bz[SDB_LANES];
        double cx[SDB_LANES], cy[SDB_LANES], cz[SDB_LANES];
        const size_t nl = m - i < SDB_LANES ? m - i : SDB_LANES;
        for (l = 0; l < SDB_LANES; l++) {
            const size_t j = i + (l < nl ? l : 0);
            const double *pa = v + 3 * f[3 * j], *pb = v + 3 * f[3 * j + 1], *pc = v + 3 * f[3 * j + 2];
            ax[l] = pa[0] - o0; ay[l] = pa[1] - o1; az[l] = pa[2] - o2;
            bx[l] = pb[0] - o0; by[l] = pb[1] - o1; bz[l] = pb[2] - o2;
            cx[l] = l < nl ? pc[0] - o0 : 0.0; /* padding lanes: c = 0, so v_f = 0 */
            cy[l] = l < nl ? pc[1] - o1 : 0.0;
            cz[l] = l < nl ? pc[2] - o2 : 0.0;
        }
        for (l = 0; l < SDB_LANES; l++) {
            const double cr0 = by[l] * cz[l] - bz[l] * cy[l];
            const double cr1 = bz[l] * cx[l] - bx[l] * cz[l];
            const double cr2 = bx[l] * cy[l] - by[l] * cx[l];
            const double vf = (ax[l] * cr0 + ay[l] * cr1 + az[l] * cr2) / 6.0;
            const double s0 = ax[l] + bx[l] + cx[l], s1 = ay[l] + by[l] + cy[l], s2 = az[l] + bz[l] + cz[l];
            acc[0][l] += vf;
            acc[1][l] += vf * s0;
            acc[2][l] += vf * s1;
            acc[3][l] += vf * s2;
            acc[4][l] += vf * (ax[l] * ax[l] + bx[l] * bx[l] + cx[l] * cx[l] + s0 * s0);
            acc[5][l] += vf * (ax[l] * ay[l] + bx[l] * by[l] + cx[l] * cy[l] + s0 * s1);
            acc[6][l] += vf * (ax[l] * az[l] + bx[l] * bz[l] + cx[l] * cz[l] + s0 * s2);
            acc[7][l] += vf * (ay[l] * ay[l] + by[l] * by[l] + cy[l] * cy[l] + s1 * s1);
            acc[8][l] += vf * (ay[l] * az[l] + by[l] * bz[l] + cy[l] * cz[l] + s1 * s2);
            acc[9][l] += vf * (az[l] * az[l] + bz[l] * bz[l] + cz[l] * cz[l] + s2 * s2);
        }
    }
    for (q = 0; q < NSUM; q++) {
        double t[SDB_LANES];
        size_t w;
        memcpy(t, acc[q], sizeof t);
        for (w = SDB_LANES / 2; w >= 1; w /= 2)
            for (l = 0; l < w; l++)
                t[l] += t[l + w];
        out[q] = t[0];
    }
}

/* Mass properties from the raw sums; sign -1 for the reversed faces (every
 * v_f changes sign, so every sum does). */
static void mass_finish(const double *v, const double *sums, double sign, shapedb_mass *out)
{
    const double *o = v;
    double vol = sign * sums[0], first[3], second[9];
    size_t r, c;
    static const int up[3][3] = {{4, 5, 6}, {5, 7, 8}, {6, 8, 9}};
    for (r = 0; r < 3; r++)
        first[r] = sign * sums[1 + r];
    for (r = 0; r < 3; r++)
        for (c = 0; c < 3; c++)
            second[3 * r + c] = sign * sums[up[r][c]];
    for (r = 0; r < 3; r++)
        first[r] /= 4.0;
    for (r = 0; r < 9; r++)
        second[r] /= 20.0;
    if (vol == 0.0) {
        out->volume = 0.0;
        memcpy(out->center, o, sizeof out->center);
        memset(out->inertia, 0, sizeof out->inertia);
        return;
    }
    {
        double mm[3], sc[9], tr;
        for (r = 0; r < 3; r++)
            mm[r] = first[r] / vol;
        for (r = 0; r < 3; r++)
            for (c = 0; c < 3; c++)
                sc[3 * r + c] = second[3 * r + c] - vol * (mm[r] * mm[c]);
        tr = sc[0] + sc[4] + sc[8];
        for (r = 0; r < 3; r++)
            for (c = 0; c < 3; c++)
                out->inertia[3 * r + c] = (r == c ? tr : 0.0) - sc[3 * r + c];
        for (r = 0; r < 3; r++)
            for (c = r + 1; c < 3; c++) {
                double x = 0.5 * (out->inertia[3 * r + c] + out->inertia[3 * c + r]);
                out->inertia[3 * r + c] = out->inertia[3 * c + r] = x;
            }
        out->volume = vol;
        for (r = 0; r < 3; r++)
            out->center[r] = o[r] + mm[r];
    }
}

void sdb_surface_mass(const double *v, const int64_t *f, size_t m, shapedb_mass *out)
{
    double sums[NSUM];
    mass_sums(v, f, m, sums);
    mass_finish(v, sums, 1.0, out);
}

void sdb_solid_free(sdb_solid *s)
{
    if (s) {
        if (!s->v_borrowed)
            sdb_ws_put(s->ws, s->v);
        if (!s->f_borrowed)
            sdb_ws_put(s->ws, s->f);
        s->v = NULL;
        s->f = NULL;
    }
}

/* 1 when no x[i] is a NaN or infinite (exponent bits all ones), branch-free. */
SDB_CLONES
static int all_finite(const double *x, size_t n)
{
    const uint64_t e = 0x7ff0000000000000ULL;
    uint64_t bad = 0;
    size_t i;
    for (i = 0; i < n; i++) {
        uint64_t u;
        memcpy(&u, x + i, sizeof u);
        bad |= (u & e) == e;
    }
    return !bad;
}

SDB_CLONES
static void index_range(const int64_t *x, size_t n, int64_t *lo_out, int64_t *hi_out)
{
    int64_t lo = x[0], hi = x[0];
    size_t i;
    for (i = 1; i < n; i++) {
        lo = x[i] < lo ? x[i] : lo;
        hi = x[i] > hi ? x[i] : hi;
    }
    *lo_out = lo;
    *hi_out = hi;
}

/* The bounding box of n points, in lanes over the flat coordinates (8
 * points = 24 lanes; lane j holds coordinate j mod 3): min and max are
 * exact in any order (finite values; -0.0 and 0.0 give the same extent). */
#define BOX_LANES (3 * SDB_LANES)
SDB_CLONES
static void bounds(const double *v, size_t n, double lo[3], double hi[3])
{
    double l[BOX_LANES], h[BOX_LANES];
    size_t i, j;
    int r;
    for (j = 0; j < BOX_LANES; j++)
        l[j] = h[j] = v[j % 3];
    for (i = 0; i + BOX_LANES <= 3 * n; i += BOX_LANES)
        for (j = 0; j < BOX_LANES; j++) {
            const double x = v[i + j];
            l[j] = x < l[j] ? x : l[j];
            h[j] = x > h[j] ? x : h[j];
        }
    for (; i < 3 * n; i++) {
        const double x = v[i];
        j = i % 3;
        l[j] = x < l[j] ? x : l[j];
        h[j] = x > h[j] ? x : h[j];
    }
    for (r = 0; r < 3; r++) {
        lo[r] = l[r];
        hi[r] = h[r];
        for (j = (size_t)r + 3; j < BOX_LANES; j += 3) {
            lo[r] = l[j] < lo[r] ? l[j] : lo[r];
            hi[r] = h[j] > hi[r] ? h[j] : hi[r];
        }
    }
}

/* The largest side of the bounding box lo, hi (3 corners) within
 * EXTENT_MIN, or SHAPEDB_ERR_DEGENERATE (mesh.py check_extent). No squares,
 * which would underflow; zero passes: a mesh whose vertices coincide fails
 * later, on its face count. */
static int check_extent(shapedb_ctx *ctx, const double lo[3], const double hi[3])
{
    double side = hi[0] - lo[0];
    int r;
    for (r = 1; r < 3; r++)
        side = hi[r] - lo[r] > side ? hi[r] - lo[r] : side;
    if (0.0 < side && side < EXTENT_MIN)
        return sdb_error(ctx, SHAPEDB_ERR_DEGENERATE,
                         "the mesh is too small: its bounding box's largest side %.3g is below EXTENT_MIN = %g; "
                         "scale it up (mass integrals reach the 7th power of the size)",
                         side, EXTENT_MIN);
    return SHAPEDB_OK;
}

/* Every |coordinate| of the n finite vertices within COORD_MAX, given their
 * bounding box, or SHAPEDB_ERR_NONFINITE naming the first vertex that holds
 * the largest magnitude (mesh.py check_arrays). */
static int check_range(shapedb_ctx *ctx, const double *v, size_t n, const double lo[3], const double hi[3])
{
    double big = 0.0;
    size_t i;
    int r;
    for (r = 0; r < 3; r++) {
        big = -lo[r] > big ? -lo[r] : big;
        big = hi[r] > big ? hi[r] : big;
    }
    if (!(big > COORD_MAX))
        return SHAPEDB_OK;
    for (i = 0; i < 3 * n && fabs(v[i]) != big; i++)
        ;
    return sdb_error(ctx, SHAPEDB_ERR_NONFINITE,
                     "vertex %zu has a coordinate of magnitude %.3g, beyond COORD_MAX = %g; scale the mesh down "
                     "(mass integrals reach the 7th power of the size)",
                     i / 3, big, COORD_MAX);
}

int sdb_prepare_solid(shapedb_ctx *ctx, const double *vertices, size_t nv,
                      const int64_t *faces, size_t nf, sdb_solid *out)
{
    const shapedb_limits *lim = sdb_limits(ctx);
    sdb_ws *W = sdb_ctx_ws(ctx); /* (NULL: malloc) */
    uint32_t *rep = NULL, *deg = NULL;
    int64_t *f = NULL;
    double *v = NULL;
    double lo[3], hi[3]; /* the bounding box of the input, then of the cleaned vertices */
    size_t i, m = 0, n = 0, r, merged = 0;
    int rc, closed;

    memset(out, 0, sizeof *out);
    if (nv == 0 || nf == 0)
        return sdb_error(ctx, SHAPEDB_ERR_EMPTY, "the mesh is empty: %zu vertices, %zu faces", nv, nf);
    if (!vertices || !faces)
        return sdb_error(ctx, SHAPEDB_ERR_SHAPE, "vertices and faces must not be NULL");
    if (nv > lim->max_vertices || nv >= UINT32_MAX)
        return sdb_error(ctx, SHAPEDB_ERR_LIMIT, "%zu vertices exceed the limit of %zu", nv, lim->max_vertices);
    if (nf > lim->max_faces || nf > SIZE_MAX / (3 * sizeof(int64_t)))
        return sdb_error(ctx, SHAPEDB_ERR_LIMIT, "%zu faces exceed the limit of %zu", nf, lim->max_faces);
    if (!all_finite(vertices, 3 * nv))
        for (i = 0; i < 3 * nv; i++)
            if (!isfinite(vertices[i]))
                return sdb_error(ctx, SHAPEDB_ERR_NONFINITE, "vertex %zu has a NaN or infinite coordinate", i / 3);
    bounds(vertices, nv, lo, hi);
    if ((rc = check_range(ctx, vertices, nv, lo, hi)) != SHAPEDB_OK || (rc = check_extent(ctx, lo, hi)) != SHAPEDB_OK)
        return rc;
    {
        int64_t lo, hi;
        index_range(faces, 3 * nf, &lo, &hi);
        if (lo < 0 || hi >= (int64_t)nv)
            return sdb_error(ctx, SHAPEDB_ERR_INDEX, "face indices must lie in [0, %zu], got [%lld, %lld]",
                             nv - 1, (long long)lo, (long long)hi);
    }

    /* Cleaning: merge equal vertices, drop faces repeating a vertex, drop
     * unreferenced vertices (the others keep their order). One pass maps
     * and filters the faces (branch-free: every face is written, the count
     * advances for the kept ones) and counts the corners of each vertex,
     * which marks the referenced ones and is the closedness check's counting
     * sort; the check runs before renumbering (it does not depend on the
     * numbering). When every vertex is referenced (then none was merged),
     * the numbering is the identity: the faces are final and the solid
     * borrows the caller's vertices. */
    rep = sdb_ws_get(W, nv * sizeof *rep);
    f = sdb_ws_get(W, 3 * nf * sizeof *f);
    deg = sdb_ws_get(W, (nv + 2) * sizeof *deg);
    if (!rep || !f || !deg) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu vertices)", nv);
        goto fail;
    }
    if (merge_vertices(W, vertices, nv, rep, &merged) != SHAPEDB_OK) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu vertices)", nv);
        goto fail;
    }
    memset(deg, 0, (nv + 2) * sizeof *deg);
    if (!merged) {
        /* rep is the identity: count only; when no face repeats a vertex
         * either, the solid borrows the caller's faces (copied only if an
         * inverted mesh must be reversed) */
        for (i = 0; i < nf; i++) {
            const uint32_t a = (uint32_t)faces[3 * i], b = (uint32_t)faces[3 * i + 1], c = (uint32_t)faces[3 * i + 2];
            const uint32_t keep = (a != b) & (b != c) & (a != c);
            deg[a + 2] += keep;
            deg[b + 2] += keep;
            deg[c + 2] += keep;
            m += keep;
        }
        if (m == nf) {
            sdb_ws_put(W, f);
            f = (int64_t *)(uintptr_t)faces;
            out->f_borrowed = 1;
        } else {
            memset(deg, 0, (nv + 2) * sizeof *deg);
            m = 0;
        }
    }
    for (i = 0; i < nf && !out->f_borrowed; i++) {
        const uint32_t a = rep[faces[3 * i]], b = rep[faces[3 * i + 1]], c = rep[faces[3 * i + 2]];
        const uint32_t keep = (a != b) & (b != c) & (a != c);
        f[3 * m] = a;
        f[3 * m + 1] = b;
        f[3 * m + 2] = c;
        deg[a + 2] += keep;
        deg[b + 2] += keep;
        deg[c + 2] += keep;
        m += keep;
    }
    if (m < 4) {
        rc = sdb_error(ctx, SHAPEDB_ERR_DEGENERATE,
                       "only %zu non-degenerate faces; a closed surface needs at least 4", m);
        goto fail;
    }
    for (i = 0; i < nv; i++)
        n += deg[i + 2] != 0;
    if (n < nv) {
        /* the new index of each referenced vertex, in rep (free now) */
        uint32_t next = 0;
        for (i = 0; i < nv; i++) {
            rep[i] = next;
            next += deg[i + 2] != 0;
        }
        v = sdb_ws_get(W, 3 * n * sizeof *v);
        if (!v) {
            rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu vertices)", n);
            goto fail;
        }
        for (i = 0; i < nv; i++)
            if (deg[i + 2])
                memcpy(v + 3 * rep[i], vertices + 3 * i, 3 * sizeof *v);
    }
    closed = is_closed(W, f, m, nv, deg);
    if (closed < 0) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu faces)", m);
        goto fail;
    }
    if (!closed) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOT_WATERTIGHT,
                       "the mesh is not closed: some edge is not shared by exactly two opposite faces");
        goto fail;
    }
    if (n < nv) {
        if (out->f_borrowed) { /* unreferenced vertices: the renumbered faces need their own array */
            int64_t *g = sdb_ws_get(W, 3 * m * sizeof *g);
            if (!g) {
                rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu faces)", m);
                goto fail;
            }
            for (i = 0; i < 3 * m; i++)
                g[i] = rep[f[i]];
            f = g;
            out->f_borrowed = 0;
        } else
            for (i = 0; i < 3 * m; i++)
                f[i] = rep[f[i]];
    }
    else
        v = (double *)(uintptr_t)vertices; /* borrowed: never written, not freed */
    out->v_borrowed = n == nv;
    sdb_ws_put(W, rep);
    sdb_ws_put(W, deg);
    rep = NULL;
    deg = NULL;
    out->closed = 1;
    if (n < nv) { /* cleaning dropped vertices: the box may have shrunk */
        bounds(v, n, lo, hi);
        if ((rc = check_extent(ctx, lo, hi)) != SHAPEDB_OK)
            goto fail;
    }
    {
        double d2 = 0.0, diag;
        for (r = 0; r < 3; r++)
            d2 += (hi[r] - lo[r]) * (hi[r] - lo[r]);
        diag = sqrt(d2);
        double sums[NSUM];
        mass_sums(v, f, m, sums);
        mass_finish(v, sums, 1.0, &out->mass);
        if (out->mass.volume < 0) {
            if (out->f_borrowed) {
                int64_t *g = sdb_ws_get(W, 3 * m * sizeof *g);
                if (!g) {
                    rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory (%zu faces)", m);
                    goto fail;
                }
                for (i = 0; i < m; i++) {
                    g[3 * i] = f[3 * i + 2];
                    g[3 * i + 1] = f[3 * i + 1];
                    g[3 * i + 2] = f[3 * i];
                }
                f = g;
                out->f_borrowed = 0;
            } else
                for (i = 0; i < m; i++) {
                    int64_t t = f[3 * i];
                    f[3 * i] = f[3 * i + 2];
                    f[3 * i + 2] = t;
                }
            out->inverted = 1;
            mass_finish(v, sums, -1.0, &out->mass); /* the reversed faces' sums, without a second pass */
        }
        if (!(out->mass.volume > VOLUME_MIN_REL * diag * diag * diag)) {
            rc = sdb_error(ctx, SHAPEDB_ERR_DEGENERATE, "the mesh encloses no volume (volume %.3g, extent %.3g)",
                           out->mass.volume, diag);
            goto fail;
        }
    }
    out->v = v;
    out->n = n;
    out->f = f;
    out->m = m;
    out->ws = W;
    return SHAPEDB_OK;

fail:
    sdb_ws_put(W, rep);
    sdb_ws_put(W, deg);
    if (!out->f_borrowed)
        sdb_ws_put(W, f);
    if (!out->v_borrowed)
        sdb_ws_put(W, v);
    memset(out, 0, sizeof *out);
    return rc;
}

int shapedb_mass_properties(shapedb_ctx *ctx, const double *vertices, size_t n_vertices,
                            const int64_t *faces, size_t n_faces, shapedb_mass *out)
{
    sdb_solid s;
    int rc;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_mass_properties: out is NULL");
    sdb_ws_begin(ctx);
    rc = sdb_prepare_solid(ctx, vertices, n_vertices, faces, n_faces, &s);
    if (rc == SHAPEDB_OK) {
        *out = s.mass;
        sdb_solid_free(&s);
        sdb_ok(ctx);
    }
    sdb_ws_end(ctx);
    return rc;
}
