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

/* ---- one describe call, step by step ----
 *
 * describe() runs these steps on one `call`:
 *   resolve_options    defaults, kind, occupancy and grid checked
 *   sdb_prepare_solid  the cleaned, closed, outward-oriented solid (mesh.c)
 *   choose_path        the fused pass, or the stored path
 *   take_block         one workspace block for what lives until the end
 *   map_vertices       the vertices in q = s (p - c)
 *   normalize_fused    samples of N_REF generated once: skewness and occupancy
 *   | normalize_stored samples stored, then read by the normalization (and
 *                      a finer grid's samples for the occupancy)
 *   new_descriptor     the header: mass, scale, moments, flags, genus, T
 *   occupancy          every frame's bits and centroids (kinds other than
 *                      moment): half sides, then the fused pass's result,
 *                      the surface rule on the samples or the nodes rule
 *   release            what the call took, in the order it must go back */

/* What the steps of one call share. */
typedef struct call {
    shapedb_ctx *ctx;
    sdb_ws *W;                 /* the context's workspace (NULL: malloc) */
    shapedb_options opt;
    unsigned flags;            /* SDB_NO_MIRROR, ... (descriptor.h) */
    sdb_describe_stats *stats; /* may be NULL */
    sdb_solid solid;
    sdb_norm norm;
    sdb_plan ref, fine;        /* the samples of N_REF; of a finer grid (stored path, surface rule) */
    const sdb_plan *pts;       /* the samples the stored path's occupancy reads */
    int fused;                 /* the fused pass applies (choose_path) */
    double axes[9], half0;     /* fused: the eigen frame and its half side */
    sdb_fused *F;
    size_t ncell, nplan;       /* grid^3; the per-face plan of N_REF in doubles (fused) */
    double *ws;                /* the block of take_block */
    double *qv;                /* n x 3: the vertices in q (in ws) */
    double *scratch, *cent;    /* cell sums and centroids (fused: in ws) */
    shapedb_descriptor *d;
} call;

static int resolve_options(shapedb_ctx *ctx, const shapedb_options *opt_in, shapedb_options *opt)
{
    if (opt_in)
        *opt = *opt_in;
    else
        shapedb_options_default(opt);
    if (!shapedb_kind_name((int)opt->kind) || !shapedb_occupancy_name((int)opt->occupancy))
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "unknown kind %d or occupancy %d", (int)opt->kind,
                         (int)opt->occupancy);
    if (opt->grid < GRID_MIN || opt->grid > GRID_MAX)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "grid must be an integer in [%d, %d], got %d", GRID_MIN, GRID_MAX,
                         opt->grid);
    return SHAPEDB_OK;
}

/* The fused pass (grid.c): distinct principal moments, surface rule on the
 * samples of N_REF. The frames differ from the eigen frame by axis flips
 * only, so the samples are generated, summed for the skewness and
 * classified in one pass, never stored. sdb_normalize_begin (frames.c) then
 * holds scale, centre, moments and the axes. */
static void choose_path(call *c)
{
    const shapedb_options *opt = &c->opt;
    c->ncell = (size_t)opt->grid * opt->grid * opt->grid;
    c->fused = opt->kind != SHAPEDB_MOMENT && opt->occupancy == SHAPEDB_OCC_SURFACE && opt->grid <= N_REF
               && !(c->flags & (SDB_NO_FUSED | SDB_NO_MIRROR)) && sdb_normalize_begin(&c->solid.mass, &c->norm, c->axes);
}

/* The fused pass takes one workspace for what lives until the end of the
 * call: the vertices in q, the cell sums, the centroids of its (at most
 * SDB_GROUP) frames, the per-face plan of N_REF and the vertex cells.
 * Besides saving allocations, a block larger than the solid keeps glibc's
 * adaptive thresholds (mmap threshold = the largest block freed, trim
 * threshold twice that) above the heap's peak, so repeated calls reuse the
 * heap instead of trimming it and faulting it back in (the stored path's
 * sample storage, the largest block there, does the same; it keeps its
 * separate allocations). The stored path's block holds the vertices in q
 * only. */
static int take_block(call *c)
{
    const size_t n3 = 3 * (c->solid.n ? c->solid.n : 1);
    size_t doubles = n3;
    c->nplan = 0;
    if (c->fused) {
        c->nplan = (sdb_plan_face_bytes(c->solid.m) + sizeof(double) - 1) / sizeof(double);
        doubles += SDB_SCRATCH_SLOTS * 4 * c->ncell + SDB_GROUP * 3 * c->ncell + c->nplan
                   + (sdb_fused_bytes(c->solid.n, c->solid.m) + sizeof(double) - 1) / sizeof(double);
    }
    c->ws = sdb_ws_get(c->W, doubles * sizeof *c->ws);
    if (!c->ws)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    c->qv = c->ws;
    if (c->fused) {
        c->scratch = c->qv + n3;
        c->cent = c->scratch + SDB_SCRATCH_SLOTS * 4 * c->ncell;
    }
    return SHAPEDB_OK;
}

/* The per-face plan of N_REF (fused) follows the centroids of the block,
 * the fused pass's per-vertex and per-face arrays follow the plan. */
static void *block_plan(const call *c)
{
    return c->cent + SDB_GROUP * 3 * c->ncell;
}

static void *block_fused(const call *c)
{
    return c->cent + SDB_GROUP * 3 * c->ncell + c->nplan;
}

/* q = s (p - c): unit volume, centred on the centre of mass. */
static void map_vertices(call *c)
{
    const double s = pow(c->solid.mass.volume, -1.0 / 3.0);
    size_t i;
    for (i = 0; i < c->solid.n; i++) {
        int r;
        for (r = 0; r < 3; r++)
            c->qv[3 * i + r] = s * (c->solid.v[3 * i + r] - c->solid.mass.center[r]);
    }
}

/* The samples of N_REF generated once, summed for the skewness (the frames'
 * signs) and classified in the eigen frame, never stored. */
static int normalize_fused(call *c)
{
    sdb_skew sk;
    const unsigned flags = c->flags;
    int rc = samples_of(c->ctx, c->qv, &c->solid, N_REF, 0, block_plan(c), &c->ref);
    if (rc != SHAPEDB_OK)
        return rc;
    c->pts = &c->ref;
    c->half0 = vertex_max(c->qv, c->solid.n, c->axes); /* the half side, as below: equal in every flip of axes */
    if (sdb_fused_begin_mem(&c->F, &c->ref, !(flags & SDB_NO_LUMP), flags & SDB_LUMP_BROKEN ? 0.0 : SDB_LUMP_MARGIN,
                            flags & SDB_MIRROR_BROKEN ? 0.0 : SDB_MIRROR_MARGIN, c->axes, c->half0, c->opt.grid,
                            c->scratch, block_fused(c))
        != SHAPEDB_OK)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    sdb_skew_init(&sk, c->axes);
    if (sdb_plan_stream(&c->ref, sdb_fused_skip(c->F), sdb_skew_sink, &sk, sdb_fused_sink, c->F) != SHAPEDB_OK)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    sdb_normalize_flips(c->axes, &sk, &c->norm);
    return SHAPEDB_OK;
}

/* The samples of N_REF stored and read by the normalization; under the
 * surface rule a grid finer than N_REF gets its own samples. */
static int normalize_stored(call *c)
{
    const shapedb_options *opt = &c->opt;
    int rc = samples_of(c->ctx, c->qv, &c->solid, N_REF, 1, NULL, &c->ref);
    if (rc != SHAPEDB_OK)
        return rc;
    c->pts = &c->ref;
    sdb_normalize(&c->solid.mass, &c->ref, &c->norm);
    if (opt->kind != SHAPEDB_MOMENT && opt->occupancy == SHAPEDB_OCC_SURFACE && opt->grid > N_REF) {
        rc = samples_of(c->ctx, c->qv, &c->solid, opt->grid, 1, NULL, &c->fine);
        if (rc != SHAPEDB_OK)
            return rc;
        c->pts = &c->fine;
    }
    return SHAPEDB_OK;
}

/* The descriptor with everything but the occupancy: mass properties,
 * scale, moments, the solid's flags, genus, and each frame's T. */
static int new_descriptor(call *c)
{
    const sdb_norm *norm = &c->norm;
    const sdb_solid *solid = &c->solid;
    shapedb_descriptor *d;
    int64_t comps;
    int trc;
    size_t fi;
    d = c->d = calloc(1, sizeof *d);
    if (!d || !(d->frames = calloc(norm->n_frames, sizeof *d->frames)))
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    d->kind = c->opt.kind;
    d->grid = c->opt.grid;
    d->occupancy = c->opt.occupancy;
    d->volume = solid->mass.volume;
    memcpy(d->center, solid->mass.center, sizeof d->center);
    d->scale = 1.0 / norm->scale;
    memcpy(d->moments, norm->moments, sizeof d->moments);
    d->closed = solid->closed;
    d->hull_fallback = solid->hull_fallback;
    d->inverted = solid->inverted;
    d->degenerate = norm->degenerate;
    d->n_frames = norm->n_frames;
    d->has_inertia = 1;
    memcpy(d->inertia, solid->mass.inertia, sizeof d->inertia);
    trc = sdb_surface_topology(solid->f, solid->m, solid->n, &comps, &d->genus);
    if (trc == SHAPEDB_ERR_NOMEM)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    d->has_genus = trc == SHAPEDB_OK; /* (a prepared solid is closed: always) */
    for (fi = 0; fi < norm->n_frames; fi++)
        sdb_make_transform(norm->rot[fi], norm->scale, norm->center, d->frames[fi].T);
    return SHAPEDB_OK;
}

/* The occupancy's output, frame by frame. */
typedef struct frames_out {
    double half[SHAPEDB_MAX_FRAMES];   /* grid half sides */
    uint8_t *bits[SHAPEDB_MAX_FRAMES]; /* the descriptor's bits */
    double *cents[SHAPEDB_MAX_FRAMES]; /* centroids, in the call's cent */
    size_t count[SHAPEDB_MAX_FRAMES];  /* occupied cells */
    size_t groups, unsafe;             /* for the stats */
} frames_out;

/* Each frame's grid half side (the largest |coordinate| of a vertex; a flip
 * of the previous frame has the same one, bit for bit), its bits and its
 * slot of centroids. */
static int frame_grids(call *c, frames_out *o)
{
    const sdb_norm *norm = &c->norm;
    size_t fi;
    for (fi = 0; fi < norm->n_frames; fi++) {
        if (c->fused)
            o->half[fi] = c->half0;
        else if (fi > 0 && is_flip(norm->rot[fi - 1], norm->rot[fi]))
            o->half[fi] = o->half[fi - 1];
        else
            o->half[fi] = vertex_max(c->qv, c->solid.n, norm->rot[fi]);
        if (!(o->bits[fi] = c->d->frames[fi].bits = malloc(shapedb_grid_bytes(c->opt.grid))))
            return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        o->cents[fi] = c->cent + 3 * c->ncell * fi;
    }
    return SHAPEDB_OK;
}

/* The fused pass's result: every frame a sign flip of the eigen frame. */
static int occupancy_fused(call *c, frames_out *o)
{
    sdb_occ_stats st;
    int rc = sdb_fused_finish(c->F, (const double(*)[9])c->norm.rot, c->norm.n_frames, o->bits, o->cents, o->count,
                              &st);
    if (rc != SHAPEDB_OK)
        return sdb_error(c->ctx, rc, rc == SHAPEDB_ERR_NOMEM ? "out of memory" : "internal: not a flip");
    o->groups = st.groups;
    o->unsafe = st.unsafe;
    if (c->stats) {
        c->stats->lumped_faces = st.lumped_faces;
        c->stats->lumped_samples = st.lumped_samples;
        c->stats->fused = 1;
    }
    return SHAPEDB_OK;
}

/* The surface rule on the stored samples (face shortcut unless SDB_NO_LUMP). */
static int occupancy_surface(call *c, frames_out *o)
{
    sdb_occ_stats st;
    const unsigned flags = c->flags;
    if (sdb_occupancy_plan(c->pts, !(flags & SDB_NO_LUMP), flags & SDB_LUMP_BROKEN ? 0.0 : SDB_LUMP_MARGIN,
                           (const double(*)[9])c->norm.rot, o->half, c->norm.n_frames, c->opt.grid, o->bits,
                           o->cents, o->count, c->scratch, !(flags & SDB_NO_MIRROR), &st)
        != SHAPEDB_OK)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    o->groups = st.groups;
    o->unsafe = st.unsafe;
    if (c->stats) {
        c->stats->lumped_faces = st.lumped_faces;
        c->stats->lumped_samples = st.lumped_samples;
    }
    return SHAPEDB_OK;
}

/* The nodes rule: the vertices themselves, as structure of arrays. */
static int occupancy_nodes(call *c, frames_out *o)
{
    const size_t n = c->solid.n;
    const double *qv = c->qv;
    double *vs = sdb_ws_get(c->W, 3 * n * sizeof *vs);
    size_t i;
    if (!vs)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    for (i = 0; i < n; i++) {
        vs[i] = qv[3 * i];
        vs[n + i] = qv[3 * i + 1];
        vs[2 * n + i] = qv[3 * i + 2];
    }
    o->groups = sdb_occupancy_frames_ex(vs, vs + n, vs + 2 * n, NULL, n, (const double(*)[9])c->norm.rot, o->half,
                                        c->norm.n_frames, c->opt.grid, o->bits, o->cents, o->count, c->scratch,
                                        !(c->flags & SDB_NO_MIRROR), &o->unsafe);
    sdb_ws_put(c->W, vs);
    return SHAPEDB_OK;
}

/* Every frame's bits, occupied count and (improved voxel) centroids. */
static int occupancy(call *c)
{
    frames_out o;
    size_t fi;
    int rc;
    if (!c->fused) { /* (the fused pass has them in its block) */
        c->scratch = sdb_ws_get(c->W, SDB_SCRATCH_SLOTS * 4 * c->ncell * sizeof *c->scratch);
        c->cent = sdb_ws_get(c->W, c->norm.n_frames * 3 * c->ncell * sizeof *c->cent);
    }
    if (!c->scratch || !c->cent)
        return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    if ((rc = frame_grids(c, &o)) != SHAPEDB_OK)
        return rc;
    if (c->fused)
        rc = occupancy_fused(c, &o);
    else if (c->opt.occupancy == SHAPEDB_OCC_SURFACE)
        rc = occupancy_surface(c, &o);
    else
        rc = occupancy_nodes(c, &o);
    if (rc != SHAPEDB_OK)
        return rc;
    if (c->stats) {
        c->stats->groups = o.groups;
        c->stats->unsafe = o.unsafe;
    }
    for (fi = 0; fi < c->norm.n_frames; fi++) {
        shapedb_frame *fr = &c->d->frames[fi];
        fr->n_occupied = o.count[fi];
        if (c->opt.kind == SHAPEDB_IMPROVED_VOXEL) {
            fr->centroids = malloc(3 * o.count[fi] * sizeof *fr->centroids);
            if (!fr->centroids)
                return sdb_error(c->ctx, SHAPEDB_ERR_NOMEM, "out of memory");
            memcpy(fr->centroids, o.cents[fi], 3 * o.count[fi] * sizeof *c->cent);
        }
    }
    return SHAPEDB_OK;
}

/* Everything the call took; the block goes back after the plan that lives
 * in it (fused: scratch, cent, the plan's per-face arrays). */
static void release(call *c)
{
    shapedb_descriptor_free(c->d);
    sdb_plan_free(&c->ref);
    sdb_plan_free(&c->fine);
    sdb_fused_free(c->F);
    if (!c->fused) {
        sdb_ws_put(c->W, c->scratch);
        sdb_ws_put(c->W, c->cent);
    }
    sdb_ws_put(c->W, c->ws);
    sdb_solid_free(&c->solid);
}

static int describe(shapedb_ctx *ctx, const double *vertices, size_t n_vertices, const int64_t *faces,
                    size_t n_faces, const shapedb_options *opt_in, unsigned flags, sdb_describe_stats *stats,
                    shapedb_descriptor **out)
{
    call c;
    int rc;

    memset(&c, 0, sizeof c);
    c.ctx = ctx;
    c.W = sdb_ctx_ws(ctx);
    c.flags = flags;
    c.stats = stats;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_describe: out is NULL");
    *out = NULL;
    if (stats)
        memset(stats, 0, sizeof *stats);
    if ((rc = resolve_options(ctx, opt_in, &c.opt)) != SHAPEDB_OK)
        return rc;
    if ((rc = sdb_prepare_solid(ctx, vertices, n_vertices, faces, n_faces, &c.solid)) != SHAPEDB_OK)
        return rc;

    choose_path(&c);
    if ((rc = take_block(&c)) == SHAPEDB_OK) {
        map_vertices(&c);
        rc = c.fused ? normalize_fused(&c) : normalize_stored(&c);
    }
    if (rc == SHAPEDB_OK)
        rc = new_descriptor(&c);
    if (rc == SHAPEDB_OK && c.opt.kind != SHAPEDB_MOMENT)
        rc = occupancy(&c);
    if (rc == SHAPEDB_OK) {
        *out = c.d;
        c.d = NULL;
        sdb_ok(ctx);
    }
    release(&c);
    return rc;
}

/* The call's scratch comes from the context's workspace (workspace.c),
 * kept between calls: no allocation, page fault or heap trim per call once
 * it has grown to the mesh's size. */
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
