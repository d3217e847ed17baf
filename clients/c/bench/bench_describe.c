/* Benchmark of shapedb_describe (not a test).
 *
 *   shapedb_bench MESH [kind occupancy grid [min_seconds [OUT]]]
 *
 * MESH is an OBJ file, or a raw file (extension .mesh): int64 n, int64 m,
 * n x 3 float64 vertices, m x 3 int64 faces, little-endian. Prints one line:
 *   faces=<m> kind=<k> occupancy=<o> grid=<g> frames=<f> runs=<r>
 *   median_ms=<t> min_ms=<t>
 * (process CPU time) followed by a per-phase breakdown of one run (validation+cleaning+mass,
 * sample generation (stored), normalization, occupancy of all frames). With OUT, the
 * descriptor's msgpack wire form is written there (to compare with Python). */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "frames.h"
#include "grid.h"
#include "mesh.h"
#include "obj_reader.h"
#include "sampling.h"

/* Process CPU time: robust to the machine being shared (descheduled time is
 * not counted); the library is single-threaded, so it equals thread time. */
static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static int read_raw(const char *path, obj_mesh *m)
{
    FILE *fp = fopen(path, "rb");
    int64_t hdr[2];
    int ok = 0;
    memset(m, 0, sizeof *m);
    if (!fp)
        return -1;
    if (fread(hdr, 8, 2, fp) == 2 && hdr[0] > 0 && hdr[1] > 0) {
        m->n_vertices = (size_t)hdr[0];
        m->n_faces = (size_t)hdr[1];
        m->vertices = malloc(24 * m->n_vertices);
        m->faces = malloc(24 * m->n_faces);
        ok = m->vertices && m->faces && fread(m->vertices, 24, m->n_vertices, fp) == m->n_vertices
             && fread(m->faces, 24, m->n_faces, fp) == m->n_faces;
    }
    fclose(fp);
    if (!ok) {
        obj_free(m);
        return -1;
    }
    return 0;
}

/* One run split in phases, with the library's internal steps (as
 * shapedb_describe does them: the fused pass for distinct moments, else
 * samples stored, normalization, occupancy). */
static size_t lumped_faces, lumped_samples;
static int fused_run;

static void phases_once(const obj_mesh *m, const shapedb_options *opt, double best[4], size_t *ns, size_t *nf)
{
    sdb_solid solid;
    sdb_plan ref;
    sdb_occ_stats st;
    sdb_norm norm;
    double t0, t1, t2, t3, t4, s, *qv, r2 = 0, *scratch, *cent, half[SHAPEDB_MAX_FRAMES], axes[9], half0 = 0.0;
    double *pcent[SHAPEDB_MAX_FRAMES];
    uint8_t bits[SHAPEDB_MAX_FRAMES][4096], *pbits[SHAPEDB_MAX_FRAMES];
    size_t i, count[SHAPEDB_MAX_FRAMES];
    int fused;
    sdb_fused *F = NULL;
    t0 = now();
    if (sdb_prepare_solid(NULL, m->vertices, m->n_vertices, m->faces, m->n_faces, &solid) != SHAPEDB_OK)
        return;
    t1 = now();
    s = pow(solid.mass.volume, -1.0 / 3.0);
    qv = malloc(24 * solid.n);
    for (i = 0; i < 3 * solid.n; i++)
        qv[i] = s * (solid.v[i] - solid.mass.center[i % 3]);
    for (i = 0; i < solid.n; i++) {
        double q = qv[3 * i] * qv[3 * i] + qv[3 * i + 1] * qv[3 * i + 1] + qv[3 * i + 2] * qv[3 * i + 2];
        if (q > r2)
            r2 = q;
    }
    fused = opt->occupancy == SHAPEDB_OCC_SURFACE && opt->kind != SHAPEDB_MOMENT && opt->grid <= 10
            && sdb_normalize_begin(&solid.mass, &norm, axes);
    sdb_plan_init_ex(NULL, qv, solid.n, solid.f, solid.m, sdb_spacing(sqrt(r2), 10), !fused, NULL, &ref);
    t2 = now();
    scratch = malloc(SDB_SCRATCH_SLOTS * 4 * 32768 * sizeof *scratch);
    cent = malloc(SHAPEDB_MAX_FRAMES * 3 * 32768 * sizeof *cent);
    if (fused) {
        sdb_skew sk;
        for (i = 0; i < solid.n; i++) {
            int a;
            for (a = 0; a < 3; a++) {
                const double *q = qv + 3 * i;
                double x = fabs(axes[3 * a] * q[0] + axes[3 * a + 1] * q[1] + axes[3 * a + 2] * q[2]);
                if (x > half0)
                    half0 = x;
            }
        }
        sdb_fused_begin(&F, &ref, 1, SDB_LUMP_MARGIN, SDB_MIRROR_MARGIN, axes, half0, opt->grid, scratch);
        sdb_skew_init(&sk, axes);
        sdb_plan_stream(&ref, sdb_fused_skip(F), sdb_skew_sink, &sk, sdb_fused_sink, F);
        sdb_normalize_flips(axes, &sk, &norm);
    } else
        sdb_normalize(&solid.mass, &ref, &norm);
    t3 = now();
    for (i = 0; i < norm.n_frames; i++) {
        const double *R = norm.rot[i];
        size_t j;
        int a;
        half[i] = half0; /* as shapedb_describe: the largest |coordinate| of a vertex in the frame */
        for (j = 0; !fused && j < solid.n; j++)
            for (a = 0; a < 3; a++) {
                const double *q = qv + 3 * j;
                double x = fabs(R[3 * a] * q[0] + R[3 * a + 1] * q[1] + R[3 * a + 2] * q[2]);
                if (x > half[i])
                    half[i] = x;
            }
        pbits[i] = bits[i];
        pcent[i] = cent + 3 * 32768 * i;
    }
    if (fused)
        sdb_fused_finish(F, (const double(*)[9])norm.rot, norm.n_frames, pbits, pcent, count, &st);
    else
        sdb_occupancy_plan(&ref, 1, SDB_LUMP_MARGIN, (const double(*)[9])norm.rot, half, norm.n_frames, opt->grid,
                           pbits, pcent, count, scratch, 1, &st);
    t4 = now();
    if (t1 - t0 < best[0]) best[0] = t1 - t0;
    if (t2 - t1 < best[1]) best[1] = t2 - t1;
    if (t3 - t2 < best[2]) best[2] = t3 - t2;
    if (t4 - t3 < best[3]) best[3] = t4 - t3;
    *ns = ref.total;
    lumped_faces = st.lumped_faces;
    lumped_samples = st.lumped_samples;
    fused_run = fused;
    *nf = norm.n_frames;
    sdb_fused_free(F);
    free(scratch);
    free(cent);
    free(qv);
    sdb_plan_free(&ref);
    sdb_solid_free(&solid);
}

static void phases(const obj_mesh *m, const shapedb_options *opt, size_t runs)
{
    double best[4] = {1e30, 1e30, 1e30, 1e30};
    size_t i, ns = 0, nf = 0;
    for (i = 0; i < runs; i++)
        phases_once(m, opt, best, &ns, &nf);
    if (fused_run)
        printf("  phases, min of %zu (ms): validate+clean+mass %.3f | plan (k, area per face; %zu samples) %.3f | "
               "fused pass (vertex cells, face shortcut, generation + skewness + occupancy) %.3f | frames x%zu "
               "(unsafe samples, mirrored cells) %.3f (faces added in one step: %zu, with %zu samples)\n",
               runs, 1e3 * best[0], ns, 1e3 * best[1], 1e3 * best[2], nf, 1e3 * best[3], lumped_faces,
               lumped_samples);
    else
        printf("  phases, min of %zu (ms): validate+clean+mass %.3f | samples (%zu, generated and stored) %.3f | "
               "normalize (1 sample pass) %.3f | occupancy x%zu frames %.3f (faces added in one step: %zu, with %zu "
               "samples)\n", runs, 1e3 * best[0], ns, 1e3 * best[1], 1e3 * best[2], nf, 1e3 * best[3], lumped_faces,
               lumped_samples);
}

int main(int argc, char **argv)
{
    obj_mesh m;
    char err[256];
    shapedb_options opt;
    double min_seconds = 0.5, *times, start;
    size_t runs = 0, cap = 1024, frames = 0;
    const char *path;
    shapedb_ctx *ctx;
    size_t plen;
    if (argc < 2) {
        fprintf(stderr, "usage: shapedb_bench MESH [kind occupancy grid [min_seconds [OUT]]]\n");
        return 2;
    }
    path = argv[1];
    plen = strlen(path);
    shapedb_options_default(&opt);
    if (argc >= 5) {
        opt.kind = (shapedb_kind)shapedb_kind_from_name(argv[2]);
        opt.occupancy = (shapedb_occupancy)shapedb_occupancy_from_name(argv[3]);
        opt.grid = atoi(argv[4]);
    }
    if (argc >= 6)
        min_seconds = atof(argv[5]);
    if (plen > 5 && strcmp(path + plen - 5, ".mesh") == 0 ? read_raw(path, &m) != 0
                                                           : obj_read_file(path, &m, err, sizeof err) != 0) {
        fprintf(stderr, "%s: cannot read\n", path);
        return 1;
    }
    times = malloc(cap * sizeof *times);
    /* One context for all runs, as an application would use it: its
     * workspace is reused from call to call. SHAPEDB_BENCH_NO_CTX: no context
     * (every call allocates its scratch). */
    ctx = getenv("SHAPEDB_BENCH_NO_CTX") ? NULL : shapedb_ctx_new(NULL);
    start = now();
    while (runs < 3 || (now() - start < min_seconds && runs < cap)) {
        shapedb_descriptor *d = NULL;
        double t = now();
        int rc = shapedb_describe(ctx, m.vertices, m.n_vertices, m.faces, m.n_faces, &opt, &d);
        times[runs++] = now() - t;
        if (rc != SHAPEDB_OK) {
            fprintf(stderr, "describe failed: %s\n", shapedb_status_name(rc));
            return 1;
        }
        frames = d->n_frames;
        if (runs == 1 && argc >= 7) {
            uint8_t *buf;
            size_t len;
            FILE *fp = fopen(argv[6], "wb");
            if (!fp || shapedb_descriptor_encode(NULL, d, &buf, &len) != SHAPEDB_OK
                || fwrite(buf, 1, len, fp) != len) {
                fprintf(stderr, "cannot write %s\n", argv[6]);
                return 1;
            }
            fclose(fp);
            shapedb_free(buf);
        }
        shapedb_descriptor_free(d);
    }
    qsort(times, runs, sizeof *times, cmp_d);
    printf("faces=%zu kind=%s occupancy=%s grid=%d frames=%zu runs=%zu median_ms=%.4f min_ms=%.4f\n", m.n_faces,
           shapedb_kind_name(opt.kind), shapedb_occupancy_name(opt.occupancy), opt.grid, frames, runs,
           1e3 * times[runs / 2], 1e3 * times[0]);
    if (!getenv("SHAPEDB_BENCH_NO_PHASES")) /* (for profiling describe alone) */
        phases(&m, &opt, runs < 5 ? 5 : runs);
    free(times);
    shapedb_ctx_free(ctx);
    obj_free(&m);
    return 0;
}
