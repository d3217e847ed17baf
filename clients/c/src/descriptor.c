/* The descriptors of the paper, computed on a normalized solid
 * (docs/descriptors.md section 4; shapedb/geometry/descriptor.py). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "descriptor.h"
#include "frames.h"
#include "grid.h"
#include "mesh.h"
#include "sampling.h"
#include "simd.h"
#include "topology.h"
#include "workspace.h"
#include "tolerances.h"

static const char *const KIND_NAMES[] = {"moment", "voxel", "improved_voxel"};
static const char *const OCC_NAMES[] = {"surface", "nodes"};
static const char *const DEGEN_NAMES[] = {"none", "xy", "yz", "xyz"};

const char *shapedb_kind_name(int kind)
{
    return kind >= 0 && kind < 3 ? KIND_NAMES[kind] : NULL;
}

const char *shapedb_occupancy_name(int occ)
{
    return occ >= 0 && occ < 2 ? OCC_NAMES[occ] : NULL;
}

const char *shapedb_degenerate_name(int d)
{
    return d >= 0 && d < 4 ? DEGEN_NAMES[d] : NULL;
}

int shapedb_kind_from_name(const char *name)
{
    int i;
    for (i = 0; name && i < 3; i++)
        if (strcmp(name, KIND_NAMES[i]) == 0)
            return i;
    return -1;
}

int shapedb_occupancy_from_name(const char *name)
{
    int i;
    for (i = 0; name && i < 2; i++)
        if (strcmp(name, OCC_NAMES[i]) == 0)
            return i;
    return -1;
}

void shapedb_options_default(shapedb_options *opt)
{
    if (opt) {
        opt->kind = SHAPEDB_IMPROVED_VOXEL;
        opt->grid = DEFAULT_GRID;
        opt->occupancy = SHAPEDB_OCC_SURFACE;
    }
}

void shapedb_descriptor_free(shapedb_descriptor *d)
{
    size_t i;
    if (!d)
        return;
    for (i = 0; d->frames && i < d->n_frames; i++) {
        free(d->frames[i].bits);
        free(d->frames[i].centroids);
    }
    free(d->frames);
    free(d);
}

/* One vertex's term of vertex_max: max_a |R_a . q|, or |q|^2 when R is NULL. */
SDB_INLINE double vertex_term(const double *q, const double *R)
{
    if (!R)
        return q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
    const double x0 = fabs(R[0] * q[0] + R[1] * q[1] + R[2] * q[2]);
    const double x1 = fabs(R[3] * q[0] + R[4] * q[1] + R[5] * q[2]);
    const double x2 = fabs(R[6] * q[0] + R[7] * q[1] + R[8] * q[2]);
    const double x = x0 > x1 ? x0 : x1;
    return x > x2 ? x : x2;
}

/* The largest |R_a . q| over the vertices and the three rows of R (the grid
 * half side), and the largest |q|^2 (R NULL): maxima in SDB_LANES lanes,
 * exact in any order. */
SDB_CLONES
static double vertex_max(const double *qv, size_t n, const double *R)
{
    double h[SDB_LANES], r = 0.0;
    size_t i, l;
    for (l = 0; l < SDB_LANES; l++)
        h[l] = 0.0;
    for (i = 0; i + SDB_LANES <= n; i += SDB_LANES)
        for (l = 0; l < SDB_LANES; l++) {
            const double x = vertex_term(qv + 3 * (i + l), R);
            h[l] = x > h[l] ? x : h[l];
        }
    for (; i < n; i++) {
        const double x = vertex_term(qv + 3 * i, R);
        r = x > r ? x : r;
    }
    for (l = 0; l < SDB_LANES; l++)
        r = h[l] > r ? h[l] : r;
    return r;
}

/* 1 when every row of b is the row of a or its exact negation (a sign
 * flip: the half sides are then equal bit for bit, see grid.c). */
static int is_flip(const double *a, const double *b)
{
    int r;
    for (r = 0; r < 3; r++) {
        const double *x = a + 3 * r, *y = b + 3 * r;
        if (!((x[0] == y[0] && x[1] == y[1] && x[2] == y[2]) || (x[0] == -y[0] && x[1] == -y[1] && x[2] == -y[2])))
            return 0;
    }
    return 1;
}

/* The sample plan of the solid mapped to q = s (p - c), for grid `grid`. */
static int samples_of(shapedb_ctx *ctx, const double *qv, const sdb_solid *solid, int grid, int store, void *mem,
                      sdb_plan *out)
{
    const double r2max = vertex_max(qv, solid->n, NULL); /* the largest |q|^2, in lanes */
    return sdb_plan_init_ex(ctx, qv, solid->n, solid->f, solid->m, sdb_spacing(sqrt(r2max), grid), store, mem,
                            out);
}

int shapedb_describe(shapedb_ctx *ctx, const double *vertices, size_t n_vertices,
                     const int64_t *faces, size_t n_faces, const shapedb_options *opt_in,
                     shapedb_descriptor **out)
{
    return sdb_describe_ex(ctx, vertices, n_vertices, faces, n_faces, opt_in, 0, NULL, out);
}

static int describe(shapedb_ctx *ctx, const double *vertices, size_t n_vertices, const int64_t *faces,
                    size_t n_faces, const shapedb_options *opt_in, unsigned flags, sdb_describe_stats *stats,
                    shapedb_descriptor **out);

/* The call's scratch comes from the context's workspace (ctx.c), kept
 * between calls: no allocation, page fault or heap trim per call once it
 * has grown to the mesh's size. */
int sdb_describe_ex(shapedb_ctx *ctx, const double *vertices, size_t n_vertices, const int64_t *faces,
                    size_t n_faces, const shapedb_options *opt_in, unsigned flags, sdb_describe_stats *stats,
                    shapedb_descriptor **out)
{
    int rc;
    sdb_ws_begin(ctx);
    rc = describe(ctx, vertices, n_vertices, faces, n_faces, opt_in, flags, stats, out);
    sdb_ws_end(ctx);
    return rc;
}

static int describe(shapedb_ctx *ctx, const double *vertices, size_t n_vertices, const int64_t *faces,
                    size_t n_faces, const shapedb_options *opt_in, unsigned flags, sdb_describe_stats *stats,
                    shapedb_descriptor **out)
{
    sdb_ws *W = sdb_ctx_ws(ctx); /* (NULL: malloc) */
    shapedb_options opt;
    sdb_solid solid;
    sdb_plan ref, fine;
    const sdb_plan *pts;
    sdb_norm norm;
    shapedb_descriptor *d = NULL;
    double *qv = NULL, *scratch = NULL, *cent = NULL, *ws = NULL, s, axes[9], half0 = 0.0;
    sdb_fused *F = NULL;
    size_t i, fi, ncell, nplan, nfused;
    int rc, fused = 0;

    memset(&ref, 0, sizeof ref);
    memset(&fine, 0, sizeof fine);
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_describe: out is NULL");
    *out = NULL;
    if (stats)
        memset(stats, 0, sizeof *stats);
    if (opt_in)
        opt = *opt_in;
    else
        shapedb_options_default(&opt);
    if (!shapedb_kind_name((int)opt.kind) || !shapedb_occupancy_name((int)opt.occupancy))
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "unknown kind %d or occupancy %d", (int)opt.kind, (int)opt.occupancy);
    if (opt.grid < GRID_MIN || opt.grid > GRID_MAX)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "grid must be an integer in [%d, %d], got %d", GRID_MIN, GRID_MAX,
                         opt.grid);
    rc = sdb_prepare_solid(ctx, vertices, n_vertices, faces, n_faces, &solid);
    if (rc != SHAPEDB_OK)
        return rc;

    /* The fused pass (grid.c): distinct principal moments, surface rule on
     * the samples of N_REF. The frames differ from the eigen frame by axis
     * flips only, so the samples are generated, summed for the skewness and
     * classified in one pass, never stored. */
    ncell = (size_t)opt.grid * opt.grid * opt.grid;
    fused = opt.kind != SHAPEDB_MOMENT && opt.occupancy == SHAPEDB_OCC_SURFACE && opt.grid <= N_REF
            && !(flags & (SDB_NO_FUSED | SDB_NO_MIRROR)) && sdb_normalize_begin(&solid.mass, &norm, axes);
    /* The fused pass takes one workspace for what lives until the end of
     * the call: the vertices in q, the cell sums, the centroids of its (at
     * most SDB_GROUP) frames, the per-face plan of N_REF and the vertex
     * cells. Besides saving allocations, a block larger than the solid
     * keeps glibc's adaptive thresholds (mmap threshold = the largest block
     * freed, trim threshold twice that) above the heap's peak, so repeated
     * calls reuse the heap instead of trimming it and faulting it back in
     * (the stored path's sample storage, the largest block there, does the
     * same; it keeps its separate allocations). */
    nplan = fused ? (sdb_plan_face_bytes(solid.m) + sizeof(double) - 1) / sizeof(double) : 0;
    nfused = fused ? (sdb_fused_bytes(solid.n, solid.m) + sizeof(double) - 1) / sizeof(double) : 0;
    ws = sdb_ws_get(W, (3 * (solid.n ? solid.n : 1)
                 + (fused ? SDB_SCRATCH_SLOTS * 4 * ncell + SDB_GROUP * 3 * ncell + nplan + nfused : 0))
                * sizeof *ws);
    if (!ws) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        goto done;
    }
    qv = ws;
    if (fused) {
        scratch = qv + 3 * (solid.n ? solid.n : 1);
        cent = scratch + SDB_SCRATCH_SLOTS * 4 * ncell;
    }
    s = pow(solid.mass.volume, -1.0 / 3.0);
    for (i = 0; i < solid.n; i++) {
        int r;
        for (r = 0; r < 3; r++)
            qv[3 * i + r] = s * (solid.v[3 * i + r] - solid.mass.center[r]);
    }
    rc = samples_of(ctx, qv, &solid, N_REF, !fused, fused ? cent + SDB_GROUP * 3 * ncell : NULL, &ref);
    if (rc != SHAPEDB_OK)
        goto done;
    pts = &ref;
    if (fused) {
        sdb_skew sk;
        half0 = vertex_max(qv, solid.n, axes); /* the half side, as below: equal in every flip of axes */
        if (sdb_fused_begin_mem(&F, &ref, !(flags & SDB_NO_LUMP), flags & SDB_LUMP_BROKEN ? 0.0 : SDB_LUMP_MARGIN,
                                flags & SDB_MIRROR_BROKEN ? 0.0 : SDB_MIRROR_MARGIN, axes, half0, opt.grid, scratch,
                                cent + SDB_GROUP * 3 * ncell + nplan)
            != SHAPEDB_OK) {
            rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
            goto done;
        }
        sdb_skew_init(&sk, axes);
        if (sdb_plan_stream(&ref, sdb_fused_skip(F), sdb_skew_sink, &sk, sdb_fused_sink, F) != SHAPEDB_OK) {
            rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
            goto done;
        }
        sdb_normalize_flips(axes, &sk, &norm);
    } else {
        sdb_normalize(&solid.mass, &ref, &norm);
        if (opt.kind != SHAPEDB_MOMENT && opt.occupancy == SHAPEDB_OCC_SURFACE && opt.grid > N_REF) {
            rc = samples_of(ctx, qv, &solid, opt.grid, 1, NULL, &fine);
            if (rc != SHAPEDB_OK)
                goto done;
            pts = &fine;
        }
    }

    d = calloc(1, sizeof *d);
    if (!d || !(d->frames = calloc(norm.n_frames, sizeof *d->frames))) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        goto done;
    }
    d->kind = opt.kind;
    d->grid = opt.grid;
    d->occupancy = opt.occupancy;
    d->volume = solid.mass.volume;
    memcpy(d->center, solid.mass.center, sizeof d->center);
    d->scale = 1.0 / norm.scale;
    memcpy(d->moments, norm.moments, sizeof d->moments);
    d->closed = solid.closed;
    d->hull_fallback = solid.hull_fallback;
    d->inverted = solid.inverted;
    d->degenerate = norm.degenerate;
    d->n_frames = norm.n_frames;
    d->has_inertia = 1;
    memcpy(d->inertia, solid.mass.inertia, sizeof d->inertia);
    {
        int64_t comps;
        const int trc = sdb_surface_topology(solid.f, solid.m, solid.n, &comps, &d->genus);
        if (trc == SHAPEDB_ERR_NOMEM) {
            rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
            goto done;
        }
        d->has_genus = trc == SHAPEDB_OK; /* (a prepared solid is closed: always) */
    }

    for (fi = 0; fi < norm.n_frames; fi++)
        sdb_make_transform(norm.rot[fi], norm.scale, norm.center, d->frames[fi].T);
    if (opt.kind != SHAPEDB_MOMENT) {
        double half[SHAPEDB_MAX_FRAMES];
        uint8_t *bits[SHAPEDB_MAX_FRAMES];
        double *cents[SHAPEDB_MAX_FRAMES];
        size_t count[SHAPEDB_MAX_FRAMES];
        if (!fused) { /* (the fused pass has them in ws) */
            scratch = sdb_ws_get(W, SDB_SCRATCH_SLOTS * 4 * ncell * sizeof *scratch);
            cent = sdb_ws_get(W, norm.n_frames * 3 * ncell * sizeof *cent);
        }
        if (!scratch || !cent) {
            rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
            goto done;
        }
        for (fi = 0; fi < norm.n_frames; fi++) {
            /* grid half side: the largest |coordinate| of a vertex (a flip of
             * the previous frame has the same one, bit for bit) */
            if (fused)
                half[fi] = half0;
            else if (fi > 0 && is_flip(norm.rot[fi - 1], norm.rot[fi]))
                half[fi] = half[fi - 1];
            else
                half[fi] = vertex_max(qv, solid.n, norm.rot[fi]);
            if (!(bits[fi] = d->frames[fi].bits = malloc(shapedb_grid_bytes(opt.grid)))) {
                rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
                goto done;
            }
            cents[fi] = cent + 3 * ncell * fi;
        }
        {
            const int mirror = !(flags & SDB_NO_MIRROR);
            size_t groups, unsafe;
            if (fused) {
                sdb_occ_stats st;
                rc = sdb_fused_finish(F, (const double(*)[9])norm.rot, norm.n_frames, bits, cents, count, &st);
                if (rc != SHAPEDB_OK) {
                    rc = sdb_error(ctx, rc, rc == SHAPEDB_ERR_NOMEM ? "out of memory" : "internal: not a flip");
                    goto done;
                }
                groups = st.groups;
                unsafe = st.unsafe;
                if (stats) {
                    stats->lumped_faces = st.lumped_faces;
                    stats->lumped_samples = st.lumped_samples;
                    stats->fused = 1;
                }
            }
            else if (opt.occupancy == SHAPEDB_OCC_SURFACE) {
                sdb_occ_stats st;
                const int lump = !(flags & SDB_NO_LUMP);
                if (sdb_occupancy_plan(pts, lump, flags & SDB_LUMP_BROKEN ? 0.0 : SDB_LUMP_MARGIN,
                                       (const double(*)[9])norm.rot, half, norm.n_frames, opt.grid, bits, cents,
                                       count, scratch, mirror, &st) != SHAPEDB_OK) {
                    rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
                    goto done;
                }
                groups = st.groups;
                unsafe = st.unsafe;
                if (stats) {
                    stats->lumped_faces = st.lumped_faces;
                    stats->lumped_samples = st.lumped_samples;
                }
            }
            else {
                double *vs = sdb_ws_get(W, 3 * solid.n * sizeof *vs); /* the vertices as structure of arrays */
                if (!vs) {
                    rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
                    goto done;
                }
                for (i = 0; i < solid.n; i++) {
                    vs[i] = qv[3 * i];
                    vs[solid.n + i] = qv[3 * i + 1];
                    vs[2 * solid.n + i] = qv[3 * i + 2];
                }
                groups = sdb_occupancy_frames_ex(vs, vs + solid.n, vs + 2 * solid.n, NULL, solid.n,
                                                 (const double(*)[9])norm.rot, half, norm.n_frames, opt.grid, bits,
                                                 cents, count, scratch, mirror, &unsafe);
                sdb_ws_put(W, vs);
            }
            if (stats) {
                stats->groups = groups;
                stats->unsafe = unsafe;
            }
        }
        for (fi = 0; fi < norm.n_frames; fi++) {
            shapedb_frame *fr = &d->frames[fi];
            fr->n_occupied = count[fi];
            if (opt.kind == SHAPEDB_IMPROVED_VOXEL) {
                fr->centroids = malloc(3 * count[fi] * sizeof *fr->centroids);
                if (!fr->centroids) {
                    rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
                    goto done;
                }
                memcpy(fr->centroids, cents[fi], 3 * count[fi] * sizeof *cent);
            }
        }
    }
    *out = d;
    d = NULL;
    sdb_ok(ctx);
    rc = SHAPEDB_OK;
done:
    shapedb_descriptor_free(d);
    sdb_plan_free(&ref);
    sdb_plan_free(&fine);
    sdb_fused_free(F);
    if (!fused) {
        sdb_ws_put(W, scratch);
        sdb_ws_put(W, cent);
    }
    sdb_ws_put(W, ws); /* qv (fused: scratch, cent, the plan's per-face arrays, after sdb_plan_free) */
    sdb_solid_free(&solid);
    return rc;
}
