/* The fast paths of shapedb_describe against the full computation
 * (sdb_describe_ex with SDB_NO_MIRROR | SDB_NO_LUMP):
 * - the mirror shortcut (frames that are sign flips of the canonical one
 *   are derived from it): identical bits, centroids within 1e-12, on meshes
 *   where it applies cleanly (posed shapes) and where many samples sit on
 *   cell boundaries and must be treated one by one (axis-aligned box, cube,
 *   cylinder);
 * - the face shortcut (a face inside one cell with margin is added in one
 *   step): identical bits, centroids within 1e-12, on the meshes above and
 *   on synthetic triangles on, and a quantum or less from, cell boundaries
 *   in a frame and its flips. The same checks run with the margin broken
 *   (0): they must fail, or the tests would not see a wrong margin. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "descriptor.h"
#include "frames.h"
#include "grid.h"
#include "meshgen.h"
#include "sampling.h"
#include "testutil.h"

#define CENT_TOL 1e-12

static double maxdiff(const double *a, const double *b, size_t n)
{
    double m = 0.0;
    size_t i;
    for (i = 0; i < n; i++)
        if (fabs(a[i] - b[i]) > m)
            m = fabs(a[i] - b[i]);
    return m;
}

static size_t total_unsafe, total_mirrored, total_lumped, broken_mismatch;
static size_t fused_runs, fused_unsafe, mirror_broken_runs, mirror_broken_mismatch, stored_runs;

/* 1 when two descriptors differ beyond what the tests accept. */
static int differs(const shapedb_descriptor *a, const shapedb_descriptor *b, int grid)
{
    size_t i;
    if (a->n_frames != b->n_frames)
        return 1;
    for (i = 0; i < a->n_frames; i++) {
        const shapedb_frame *x = &a->frames[i], *y = &b->frames[i];
        if (x->n_occupied != y->n_occupied || memcmp(x->bits, y->bits, shapedb_grid_bytes(grid)) != 0
            || maxdiff(x->centroids, y->centroids, 3 * x->n_occupied) > CENT_TOL)
            return 1;
    }
    return 0;
}

/* Describe with and without the fast paths; everything must agree. With
 * distinct moments and grid <= 10 (surface rule), the default is the fused
 * pass; it is compared with the full computation, and so is the stored path
 * (SDB_NO_FUSED) and the fused pass with a broken mirror margin (0), which
 * must be noticed somewhere. */
/* One context for the fast calls (its workspace grows and is reused from
 * mesh to mesh, under ASan too); the full computation runs without one
 * (plain malloc). */
static shapedb_ctx *g_ctx;

static void compare(const char *name, const tm_mesh *m, int grid, shapedb_occupancy occ, size_t min_mirrored,
                    int want_unsafe)
{
    shapedb_options opt;
    shapedb_descriptor *fast = NULL, *full = NULL, *nolump = NULL, *broken = NULL, *stored = NULL, *mbroken = NULL;
    sdb_describe_stats st, st_full, st_x;
    size_t i;
    int rc1, rc2;
    shapedb_options_default(&opt);
    opt.grid = grid;
    opt.occupancy = occ;
    rc1 = sdb_describe_ex(g_ctx, m->v, m->nv, m->f, m->nf, &opt, 0, &st, &fast);
    rc2 = sdb_describe_ex(NULL, m->v, m->nv, m->f, m->nf, &opt, SDB_NO_MIRROR | SDB_NO_LUMP, &st_full, &full);
    CHECK(st_full.lumped_faces == 0, "%s: the full computation lumped faces", name);
    if (occ == SHAPEDB_OCC_SURFACE) {
        /* each shortcut alone, and the shortcut with a broken margin */
        CHECK(sdb_describe_ex(g_ctx, m->v, m->nv, m->f, m->nf, &opt, SDB_NO_LUMP, &st_x, &nolump) == SHAPEDB_OK
                  && !differs(nolump, full, grid),
              "%s grid %d: the mirror shortcut alone differs", name, grid);
        if (sdb_describe_ex(g_ctx, m->v, m->nv, m->f, m->nf, &opt, SDB_LUMP_BROKEN, &st_x, &broken) == SHAPEDB_OK)
            broken_mismatch += (size_t)differs(broken, full, grid);
        total_lumped += st.lumped_faces;
        CHECK(sdb_describe_ex(g_ctx, m->v, m->nv, m->f, m->nf, &opt, SDB_NO_FUSED, &st_x, &stored) == SHAPEDB_OK
                  && !st_x.fused && !differs(stored, full, grid),
              "%s grid %d: the stored path differs", name, grid);
        stored_runs++;
        if (stored && rc2 == SHAPEDB_OK && stored->n_frames == full->n_frames) {
            /* the frames too: the statistics of the fused pass, or taken while
             * the samples are generated (pairs), are the same sums bit for bit */
            size_t j;
            for (j = 0; j < full->n_frames; j++)
                CHECK(memcmp(stored->frames[j].T, full->frames[j].T, sizeof full->frames[j].T) == 0,
                      "%s grid %d frame %zu: T of the stored path differs", name, grid, j);
        }
        if (rc2 == SHAPEDB_OK && full->degenerate == SHAPEDB_DEGEN_NONE && grid <= 10) {
            CHECK(st.fused, "%s grid %d: distinct moments but no fused pass", name, grid);
            fused_runs += (size_t)st.fused;
            fused_unsafe += st.unsafe;
            if (sdb_describe_ex(g_ctx, m->v, m->nv, m->f, m->nf, &opt, SDB_MIRROR_BROKEN, &st_x, &mbroken)
                == SHAPEDB_OK) {
                mirror_broken_runs++;
                mirror_broken_mismatch += (size_t)differs(mbroken, full, grid);
            }
        } else
            CHECK(!st.fused, "%s grid %d: fused pass on a degenerate shape or a fine grid", name, grid);
    }
    CHECK(rc1 == SHAPEDB_OK && rc2 == SHAPEDB_OK, "%s: describe failed (%d, %d)", name, rc1, rc2);
    if (rc1 != SHAPEDB_OK || rc2 != SHAPEDB_OK)
        goto done;
    CHECK(fast->n_frames == full->n_frames, "%s grid %d: %zu vs %zu frames", name, grid, fast->n_frames,
          full->n_frames);
    CHECK(st_full.groups == full->n_frames, "%s: the full computation grouped frames", name);
    CHECK(full->n_frames - st.groups >= min_mirrored, "%s grid %d: only %zu of %zu frames mirrored", name, grid,
          full->n_frames - st.groups, full->n_frames);
    if (want_unsafe)
        CHECK(st.unsafe > 0, "%s grid %d: no sample near a boundary (the fallback is not exercised)", name, grid);
    total_unsafe += st.unsafe;
    total_mirrored += full->n_frames - st.groups;
    for (i = 0; i < fast->n_frames && i < full->n_frames; i++) {
        const shapedb_frame *a = &fast->frames[i], *b = &full->frames[i];
        CHECK(memcmp(a->T, b->T, sizeof a->T) == 0, "%s grid %d frame %zu: T differs", name, grid, i);
        CHECK(a->n_occupied == b->n_occupied, "%s grid %d frame %zu: %zu vs %zu cells", name, grid, i,
              a->n_occupied, b->n_occupied);
        CHECK(memcmp(a->bits, b->bits, shapedb_grid_bytes(grid)) == 0, "%s grid %d frame %zu: bits differ", name,
              grid, i);
        if (a->n_occupied == b->n_occupied)
            CHECK(maxdiff(a->centroids, b->centroids, 3 * a->n_occupied) <= CENT_TOL,
                  "%s grid %d frame %zu: centroids off by %g", name, grid, i,
                  maxdiff(a->centroids, b->centroids, 3 * a->n_occupied));
    }
    fprintf(stderr,
            "  %-22s grid %2d %-7s frames %2zu, mirrored %2zu, unsafe samples %zu, faces in one step %zu%s\n", name,
            grid, shapedb_occupancy_name(occ), full->n_frames, full->n_frames - st.groups, st.unsafe,
            st.lumped_faces, st.fused ? ", fused" : "");
done:
    shapedb_descriptor_free(fast);
    shapedb_descriptor_free(full);
    shapedb_descriptor_free(nolump);
    shapedb_descriptor_free(broken);
    shapedb_descriptor_free(stored);
    shapedb_descriptor_free(mbroken);
}

static void all_grids(const char *name, const tm_mesh *m, size_t min_mirrored, int want_unsafe)
{
    static const int grids[] = {4, 5, 10, 11, 16, 32};
    size_t g;
    for (g = 0; g < sizeof grids / sizeof *grids; g++) {
        /* want_unsafe: the vertices lie on the mid-planes (nodes rule, even grids) */
        compare(name, m, grids[g], SHAPEDB_OCC_SURFACE, min_mirrored, 0);
        compare(name, m, grids[g], SHAPEDB_OCC_NODES, min_mirrored, want_unsafe && grids[g] % 2 == 0);
    }
}

/* Points placed on, and at every distance that matters from, cell
 * boundaries and quantization ties (surface rule: weighted, some weights
 * zero), in a frame and its three flips: the one-by-one path directly. */
static void synthetic(int grid, const double *rot0, uint64_t seed)
{
    static const double offs[] = {0.0, 1.0 / 2097152, -1.0 / 2097152, 1.0 / 4194304, -1.0 / 4194304, 1e-9,
                                  -1e-9, 1.0 / 1048576, -1.0 / 1048576, 3e-6, -3e-6, 1e-5, -1e-5, 1e-17, 0.25};
    const size_t noff = sizeof offs / sizeof *offs, ncell = (size_t)grid * grid * grid;
    const double flips[4][3] = {{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};
    const double half = 0.75;
    size_t s = 0, cap = 20000, i, f, count[2][4], groups, unsafe;
    double *p = malloc(3 * cap * sizeof *p), *w = malloc(cap * sizeof *w), rot[4][9], hv[4];
    double *scratch = malloc(SDB_SCRATCH_SLOTS * 4 * ncell * sizeof *scratch);
    double *cent = malloc(2 * 4 * 3 * ncell * sizeof *cent), *cents[2][4];
    uint8_t *bitbuf = malloc(2 * 4 * shapedb_grid_bytes(grid)), *bits[2][4];
    int a, r, mode;
    uint64_t st = seed;
    if (!p || !w || !scratch || !cent || !bitbuf)
        abort();
    for (f = 0; f < 4; f++) {
        for (a = 0; a < 3; a++)
            for (r = 0; r < 3; r++)
                rot[f][3 * a + r] = flips[f][a] * rot0[3 * a + r];
        hv[f] = half;
        for (mode = 0; mode < 2; mode++) {
            bits[mode][f] = bitbuf + (4 * mode + f) * shapedb_grid_bytes(grid);
            cents[mode][f] = cent + 3 * ncell * (4 * mode + f);
        }
    }
    while (s < cap) {
        /* frame coordinates x_a = (2 t / n - 1) half, t = k + offset (or random) */
        double x[3];
        for (a = 0; a < 3; a++) {
            uint64_t rr = tu_rand(&st);
            double t = (double)(rr % (uint64_t)(grid + 1)) + offs[(rr >> 20) % noff];
            if ((rr >> 40) % 4 == 0)
                t = (double)(rr >> 11) / 9007199254740992.0 * grid;
            if (t < 0 || t > grid)
                t = grid / 2.0;
            x[a] = (2.0 * t / grid - 1.0) * half;
        }
        /* q = R0^T x: the frame's projection gives back x up to rounding */
        for (r = 0; r < 3; r++)
            p[r * cap + s] = rot0[r] * x[0] + rot0[3 + r] * x[1] + rot0[6 + r] * x[2];
        w[s] = (tu_rand(&st) % 7 == 0) ? 0.0 : (double)(tu_rand(&st) % 1000 + 1) / 997.0;
        s++;
    }
    for (mode = 0; mode < 2; mode++) {
        groups = sdb_occupancy_frames_ex(p, p + cap, p + 2 * cap, w, s, (const double(*)[9])rot, hv, 4, grid, bits[mode], cents[mode],
                                         count[mode], scratch, mode == 0, mode == 0 ? &unsafe : NULL);
        CHECK(groups == (mode == 0 ? 1u : 4u), "synthetic grid %d: %zu groups", grid, groups);
    }
    CHECK(unsafe > s / 10, "synthetic grid %d: only %zu unsafe samples", grid, unsafe);
    for (f = 0; f < 4; f++) {
        CHECK(count[0][f] == count[1][f], "synthetic grid %d frame %zu: %zu vs %zu cells", grid, f, count[0][f],
              count[1][f]);
        CHECK(memcmp(bits[0][f], bits[1][f], shapedb_grid_bytes(grid)) == 0, "synthetic grid %d frame %zu: bits",
              grid, f);
        if (count[0][f] == count[1][f])
            CHECK(maxdiff(cents[0][f], cents[1][f], 3 * count[0][f]) <= CENT_TOL,
                  "synthetic grid %d frame %zu: centroids off by %g", grid, f,
                  maxdiff(cents[0][f], cents[1][f], 3 * count[0][f]));
    }
    for (i = 0, f = 0; i < 3 * ncell; i++) /* the flipped frames really differ from the canonical one */
        f += i < 3 * count[0][1] && cents[0][1][i] != cents[0][0][i];
    CHECK(f > 0, "synthetic grid %d: flipped frame equals the canonical one", grid);
    fprintf(stderr, "  synthetic grid %2d: %zu points, %zu unsafe\n", grid, s, unsafe);
    free(p);
    free(w);
    free(scratch);
    free(cent);
    free(bitbuf);
}

/* Triangles whose vertices sit on, and a quantum or less from, cell
 * boundaries (frame coordinates t = cell + offset), some lying in a boundary
 * plane, in a frame and its three flips: samples generated from a plan,
 * with the face shortcut (margin `margin`) and without (one by one, every
 * frame in full). Returns the number of frames that differ. */
static size_t synthetic_faces_ex(int grid, const double *rot0, uint64_t seed, double margin, int fused, double mm,
                                 size_t *lumped, size_t *unsafe)
{
    static const double offs[] = {0.0, 1.0 / 2097152, -1.0 / 2097152, 1.0 / 65536, -1.0 / 65536, 1.0 / 32768,
                                  -1.0 / 32768, 1e-9, -1e-9, 3e-6, -3e-6, 0.25, 0.5, 0.75};
    const size_t noff = sizeof offs / sizeof *offs, ncell = (size_t)grid * grid * grid, nf = 3000;
    const double flips[4][3] = {{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};
    const double half = 0.75;
    double *v = malloc(9 * nf * sizeof *v), rot[4][9], hv[4];
    int64_t *fc = malloc(3 * nf * sizeof *fc);
    double *scratch = malloc(SDB_SCRATCH_SLOTS * 4 * ncell * sizeof *scratch);
    double *cent = malloc(2 * 4 * 3 * ncell * sizeof *cent), *cents[2][4];
    uint8_t *bitbuf = malloc(2 * 4 * shapedb_grid_bytes(grid)), *bits[2][4];
    size_t i, f, count[2][4], bad = 0;
    sdb_plan plan;
    sdb_occ_stats st[2];
    uint64_t rs = seed;
    int a, r, mode;
    if (!v || !fc || !scratch || !cent || !bitbuf)
        abort();
    for (f = 0; f < 4; f++) {
        for (a = 0; a < 3; a++)
            for (r = 0; r < 3; r++)
                rot[f][3 * a + r] = flips[f][a] * rot0[3 * a + r];
        hv[f] = half;
        for (mode = 0; mode < 2; mode++) {
            bits[mode][f] = bitbuf + (4 * mode + f) * shapedb_grid_bytes(grid);
            cents[mode][f] = cent + 3 * ncell * (4 * mode + f);
        }
    }
    for (i = 0; i < nf; i++) {
        /* a small triangle around a corner cell + offset; on a random axis all
         * three vertices share the coordinate (the triangle lies in that plane) */
        double t0[3];
        const int flat = (int)(tu_rand(&rs) % 4);
        size_t j;
        for (a = 0; a < 3; a++) {
            const uint64_t rr = tu_rand(&rs);
            t0[a] = (double)(rr % (uint64_t)grid) + offs[(rr >> 20) % noff];
        }
        for (j = 0; j < 3; j++) {
            double x[3];
            for (a = 0; a < 3; a++) {
                double t = t0[a];
                if (a != flat && j > 0)
                    t += (double)(tu_rand(&rs) % 1000) / 1000.0 * 0.3 * ((j + (size_t)a) % 2 ? 1.0 : -1.0);
                if (t < 0 || t > grid)
                    t = t0[a];
                x[a] = (2.0 * t / grid - 1.0) * half;
            }
            for (r = 0; r < 3; r++)
                v[9 * i + 3 * j + r] = rot0[r] * x[0] + rot0[3 + r] * x[1] + rot0[6 + r] * x[2];
            fc[3 * i + j] = (int64_t)(3 * i + j);
        }
    }
    if (sdb_plan_init(NULL, v, 3 * nf, fc, nf, 0.02, &plan) != SHAPEDB_OK)
        abort();
    if (fused) {
        /* mode 0: the fused pass with base frame rot0 (frames: its flips, in
         * an order that does not start with rot0) */
        static const int order[4] = {2, 0, 3, 1};
        const double(*rp)[9] = (const double(*)[9])rot;
        double rord[4][9];
        uint8_t *bo[4];
        double *co[4];
        size_t co_n[4];
        sdb_fused *F = NULL;
        sdb_skew sk;
        for (f = 0; f < 4; f++) {
            memcpy(rord[f], rp[order[f]], sizeof rord[f]);
        }
        CHECK(sdb_fused_begin(&F, &plan, 1, margin, mm, rot0, half, grid, scratch) == SHAPEDB_OK, "fused begin");
        sdb_skew_init(&sk, rot0);
        CHECK(sdb_plan_stream(&plan, sdb_fused_skip(F), sdb_skew_sink, &sk, sdb_fused_sink, F) == SHAPEDB_OK,
              "fused stream");
        for (f = 0; f < 4; f++) {
            bo[f] = bits[0][order[f]];
            co[f] = cents[0][order[f]];
        }
        CHECK(sdb_fused_finish(F, (const double(*)[9])rord, 4, bo, co, co_n, &st[0]) == SHAPEDB_OK, "fused finish");
        for (f = 0; f < 4; f++)
            count[0][order[f]] = co_n[f];
        sdb_fused_free(F);
        CHECK(sdb_occupancy_plan(&plan, 0, 0.0, (const double(*)[9])rot, hv, 4, grid, bits[1], cents[1], count[1],
                                 scratch, 0, &st[1]) == SHAPEDB_OK,
              "synthetic faces grid %d: occupancy failed", grid);
    } else
    for (mode = 0; mode < 2; mode++)
        CHECK(sdb_occupancy_plan(&plan, mode == 0, margin, (const double(*)[9])rot, hv, 4, grid, bits[mode],
                                 cents[mode], count[mode], scratch, mode == 0, &st[mode]) == SHAPEDB_OK,
              "synthetic faces grid %d: occupancy failed", grid);
    for (f = 0; f < 4; f++)
        bad += count[0][f] != count[1][f] || memcmp(bits[0][f], bits[1][f], shapedb_grid_bytes(grid)) != 0
               || maxdiff(cents[0][f], cents[1][f], 3 * count[0][f]) > CENT_TOL;
    *lumped = st[0].lumped_faces;
    if (unsafe)
        *unsafe = st[0].unsafe;
    sdb_plan_free(&plan);
    free(v);
    free(fc);
    free(scratch);
    free(cent);
    free(bitbuf);
    return bad;
}

static size_t synthetic_faces(int grid, const double *rot0, uint64_t seed, double margin, size_t *lumped)
{
    return synthetic_faces_ex(grid, rot0, seed, margin, 0, 0.0, lumped, NULL);
}

static void synthetic_faces_all(void)
{
    static const double ident[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    static const double rot1[9] = {0.36, 0.48, -0.8, -0.8, 0.6, 0.0, 0.48, 0.64, 0.6};
    static const int grids[] = {4, 10, 11, 32};
    size_t g, bad, lumped, broken = 0;
    for (g = 0; g < sizeof grids / sizeof *grids; g++) {
        bad = synthetic_faces(grids[g], g % 2 ? rot1 : ident, 100 + g, SDB_LUMP_MARGIN, &lumped);
        CHECK(bad == 0, "synthetic faces grid %d: %zu frames differ with the face shortcut", grids[g], bad);
        CHECK(lumped > 20, "synthetic faces grid %d: only %zu faces in one step", grids[g], lumped);
        fprintf(stderr, "  synthetic faces grid %2d: 3000 faces, %zu in one step, identical\n", grids[g], lumped);
        broken += synthetic_faces(grids[g], g % 2 ? rot1 : ident, 100 + g, 0.0, &lumped);
    }
    CHECK(broken > 0, "synthetic faces: a margin of 0 went unnoticed");
    fprintf(stderr, "  synthetic faces with margin 0 (unsound): %zu frames differ (must be > 0)\n", broken);
}

/* The fused pass (base frame rot0, all four flips as frames) against every
 * frame in full, on the synthetic triangles: many samples exactly on, and a
 * quantum or less from, interior boundaries (triangles in boundary planes).
 * With a mirror margin of 0, or a face-shortcut margin of 0, frames must
 * differ. */
static void synthetic_fused_all(void)
{
    static const double ident[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    static const double rot1[9] = {0.36, 0.48, -0.8, -0.8, 0.6, 0.0, 0.48, 0.64, 0.6};
    static const int grids[] = {4, 5, 10};
    size_t g, bad, lumped, unsafe, broken_m = 0, broken_l = 0;
    for (g = 0; g < sizeof grids / sizeof *grids; g++) {
        int r;
        for (r = 0; r < 2; r++) {
            const double *R = r ? rot1 : ident;
            bad = synthetic_faces_ex(grids[g], R, 200 + g, SDB_LUMP_MARGIN, 1, SDB_MIRROR_MARGIN, &lumped, &unsafe);
            CHECK(bad == 0, "synthetic fused grid %d: %zu frames differ", grids[g], bad);
            CHECK(unsafe > 100, "synthetic fused grid %d: only %zu samples set aside", grids[g], unsafe);
            CHECK(lumped > 20, "synthetic fused grid %d: only %zu faces in one step", grids[g], lumped);
            fprintf(stderr, "  synthetic fused grid %2d%s: %zu in one step, %zu set aside, identical\n", grids[g],
                    r ? " (rotated)" : "", lumped, unsafe);
            broken_m += synthetic_faces_ex(grids[g], R, 200 + g, SDB_LUMP_MARGIN, 1, 0.0, &lumped, &unsafe);
            broken_l += synthetic_faces_ex(grids[g], R, 200 + g, 0.0, 1, SDB_MIRROR_MARGIN, &lumped, &unsafe);
        }
    }
    CHECK(broken_m > 0, "synthetic fused: a mirror margin of 0 went unnoticed");
    CHECK(broken_l > 0, "synthetic fused: a face-shortcut margin of 0 went unnoticed");
    fprintf(stderr, "  synthetic fused, mirror margin 0: %zu frames differ; face margin 0: %zu (both must be > 0)\n",
            broken_m, broken_l);
}

int main(void)
{
    static const double q1[4] = {0.9, 0.2, -0.3, 0.25}, q2[4] = {0.3, -0.7, 0.4, 0.5}, t[3] = {3.0, -1.0, 0.5};
    static const double lop_pos[3] = {1.6, 1.1, 0.7}, lop_neg[3] = {1.0, 0.8, 0.6};
    static const double ell[3] = {1.5, 1.0, 0.6};
    tm_mesh m;

    static const double ident[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    static const double rot1[9] = {0.36, 0.48, -0.8, -0.8, 0.6, 0.0, 0.48, 0.64, 0.6};
    g_ctx = shapedb_ctx_new(NULL);
    fprintf(stderr, "mirror shortcut vs full computation:\n");
    synthetic(4, ident, 1);
    synthetic(10, ident, 2);
    synthetic(11, ident, 3);
    synthetic(32, ident, 4);
    synthetic(10, rot1, 5);
    synthetic(17, rot1, 6);
    /* Axis-aligned box: 4 frames, samples exactly on the mid-planes. */
    tm_box(&m, 1.0, 2.0, 3.0, 4);
    all_grids("box 1x2x3", &m, 3, 1);
    tm_pose(&m, q1, t);
    all_grids("box 1x2x3 posed", &m, 3, 0);
    tm_free(&m);
    /* Cube: triple degeneracy (frames from harmonics, mirrored when they are flips). */
    tm_box(&m, 1.0, 1.0, 1.0, 3);
    all_grids("cube", &m, 0, 0);
    tm_free(&m);
    /* Cylinder: pair degeneracy, axis-aligned (boundary samples on the caps' plane). */
    tm_cylinder(&m, 0.5, 2.0, 24, 3);
    all_grids("cylinder", &m, 1, 0);
    tm_pose(&m, q2, t);
    all_grids("cylinder posed", &m, 1, 0);
    tm_free(&m);
    /* Lopsided ovoid (clear skews: fewer frames) and an ellipsoid (4 frames). */
    tm_ovoid(&m, 24, 40, lop_pos, lop_neg);
    tm_pose(&m, q1, t);
    all_grids("ovoid posed", &m, 0, 0);
    tm_free(&m);
    tm_ovoid(&m, 30, 48, ell, ell);
    all_grids("ellipsoid", &m, 3, 0);
    tm_pose(&m, q2, t);
    all_grids("ellipsoid posed", &m, 3, 0);
    tm_free(&m);
    /* Fused-pass cases (distinct moments): a coarse box (12 faces: faces of
     * k > 16 generated in pieces), rotated and not, a box whose samples sit on
     * the mid-planes of odd and even grids, a rough (fragment-like) ovoid. */
    tm_box(&m, 1.0, 2.0, 3.0, 1);
    all_grids("box 1x2x3 coarse", &m, 3, 0);
    tm_pose(&m, q2, t);
    all_grids("box 1x2x3 coarse posed", &m, 3, 0);
    tm_free(&m);
    tm_box(&m, 1.5, 2.5, 3.5, 6);
    all_grids("box 1.5x2.5x3.5", &m, 3, 0);
    tm_free(&m);
    /* a = c / 2: the faces x = +-a/2 lie on the interior planes t = 1, 3 of
     * grid 4 (x / half = +-1/2): their samples are set aside. */
    tm_box(&m, 1.0, 1.5, 2.0, 4);
    all_grids("box 1x1.5x2", &m, 3, 0);
    tm_free(&m);
    {
        uint64_t rs = 77;
        size_t i;
        tm_ovoid(&m, 40, 64, lop_pos, lop_neg);
        for (i = 0; i < m.nv; i++) { /* radial noise: still closed and outward */
            const double f = 1.0 + 0.08 * ((double)(tu_rand(&rs) % 1000) / 1000.0 - 0.5);
            m.v[3 * i] *= f;
            m.v[3 * i + 1] *= f;
            m.v[3 * i + 2] *= f;
        }
        all_grids("rough ovoid", &m, 0, 0);
        tm_pose(&m, q2, t);
        all_grids("rough ovoid posed", &m, 0, 0);
        tm_free(&m);
    }
    tm_torus(&m, 1.0, 0.35, 60, 24);
    all_grids("torus", &m, 0, 0);
    tm_pose(&m, q1, t);
    all_grids("torus posed", &m, 0, 0);
    tm_free(&m);
    CHECK(total_unsafe > 1000, "the one-by-one path saw only %zu samples", total_unsafe);
    CHECK(fused_runs >= 20, "the fused pass ran only %zu times", fused_runs);
    CHECK(fused_unsafe > 100, "the fused pass set aside only %zu samples", fused_unsafe);
    CHECK(mirror_broken_mismatch > 0, "the fused pass with mirror margin 0 went unnoticed (%zu runs)",
          mirror_broken_runs);
    fprintf(stderr, "  fused pass: %zu runs (stored path %zu), %zu samples set aside; with mirror margin 0, %zu of %zu "
                    "differ (must be > 0)\n", fused_runs, stored_runs, fused_unsafe, mirror_broken_mismatch,
            mirror_broken_runs);
    CHECK(total_lumped > 10000, "the face shortcut took only %zu faces", total_lumped);
    fprintf(stderr, "  total: %zu faces in one step; with margin 0, %zu meshes differ\n", total_lumped,
            broken_mismatch);
    fprintf(stderr, "face shortcut vs one by one (synthetic faces):\n");
    synthetic_faces_all();
    fprintf(stderr, "fused pass vs full computation (synthetic faces):\n");
    synthetic_fused_all();
    CHECK(total_mirrored > 50, "only %zu frames mirrored", total_mirrored);
    fprintf(stderr, "  total: %zu frames mirrored, %zu unsafe samples\n", total_mirrored, total_unsafe);
    shapedb_ctx_free(g_ctx);
    return tu_finish("fastpath");
}
