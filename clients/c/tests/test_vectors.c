/* (1) The shared protocol vectors: recompute every descriptor variant from the
 * mesh and compare with the Python reference; then the pairwise distances,
 * and the meshes refused with the SDK's error code and message. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mesh.h"
#include "mpk.h"
#include "testutil.h"
#include "topology.h"
#include "wire.h"

#define TOL 1e-9
#define MAXV 64

typedef struct vec {
    char name[64];
    shapedb_descriptor *mine[5];
} vec;

static const char *const KEYS[5] = {"moment/surface", "voxel/surface", "improved_voxel/surface", "voxel/nodes",
                                    "improved_voxel/nodes"};

static double maxabs(const double *a, size_t n)
{
    double m = 0;
    size_t i;
    for (i = 0; i < n; i++)
        if (fabs(a[i]) > m)
            m = fabs(a[i]);
    return m;
}

static double maxdiff(const double *a, const double *b, size_t n)
{
    double m = 0;
    size_t i;
    for (i = 0; i < n; i++)
        if (fabs(a[i] - b[i]) > m)
            m = fabs(a[i] - b[i]);
    return m;
}

/* Occurs `needle` verbatim in `hay`? (the C encoding is byte-identical to Python's) */
static int contains(const uint8_t *hay, size_t hn, const uint8_t *needle, size_t nn)
{
    size_t i;
    for (i = 0; i + nn <= hn; i++)
        if (hay[i] == needle[0] && memcmp(hay + i, needle, nn) == 0)
            return 1;
    return 0;
}

static void compare(const char *name, const char *key, const shapedb_descriptor *c, const shapedb_descriptor *p)
{
    size_t i, nb = shapedb_grid_bytes(p->grid);
    CHECK(c->kind == p->kind && c->grid == p->grid && c->occupancy == p->occupancy, "%s %s: kind/grid/occupancy",
          name, key);
    CHECK(c->degenerate == p->degenerate, "%s %s: degenerate %s vs %s", name, key,
          shapedb_degenerate_name(c->degenerate), shapedb_degenerate_name(p->degenerate));
    CHECK(c->closed == p->closed && c->hull_fallback == p->hull_fallback && c->inverted == p->inverted,
          "%s %s: flags", name, key);
    CHECK(fabs(c->volume - p->volume) <= TOL * p->volume, "%s %s: volume %.17g vs %.17g", name, key, c->volume,
          p->volume);
    CHECK(fabs(c->scale - p->scale) <= TOL * p->scale, "%s %s: scale", name, key);
    CHECK(maxdiff(c->center, p->center, 3) <= TOL, "%s %s: center off by %g", name, key,
          maxdiff(c->center, p->center, 3));
    CHECK(maxdiff(c->moments, p->moments, 3) <= TOL, "%s %s: moments off by %g", name, key,
          maxdiff(c->moments, p->moments, 3));
    CHECK(c->has_inertia && p->has_inertia, "%s %s: no exact inertia", name, key);
    CHECK(maxdiff(c->inertia, p->inertia, 9) <= TOL * maxabs(p->inertia, 9), "%s %s: inertia off by %g (rel)", name,
          key, maxdiff(c->inertia, p->inertia, 9) / maxabs(p->inertia, 9));
    CHECK(c->has_genus && p->has_genus && c->genus == p->genus, "%s %s: genus %lld vs %lld", name, key,
          (long long)c->genus, (long long)p->genus);
    CHECK(c->n_frames == p->n_frames, "%s %s: %zu frames vs %zu", name, key, c->n_frames, p->n_frames);
    for (i = 0; i < c->n_frames && i < p->n_frames; i++) {
        const shapedb_frame *a = &c->frames[i], *b = &p->frames[i];
        CHECK(maxdiff(a->T, b->T, 16) <= TOL, "%s %s frame %zu: T off by %g", name, key, i, maxdiff(a->T, b->T, 16));
        if (p->kind == SHAPEDB_MOMENT)
            continue;
        CHECK(a->bits && memcmp(a->bits, b->bits, nb) == 0, "%s %s frame %zu: occupancy bits differ", name, key, i);
        CHECK(a->n_occupied == b->n_occupied, "%s %s frame %zu: %zu vs %zu occupied", name, key, i, a->n_occupied,
              b->n_occupied);
        if (p->kind == SHAPEDB_IMPROVED_VOXEL && a->n_occupied == b->n_occupied)
            CHECK(maxdiff(a->centroids, b->centroids, 3 * a->n_occupied) <= TOL,
                  "%s %s frame %zu: centroids off by %g", name, key, i,
                  maxdiff(a->centroids, b->centroids, 3 * a->n_occupied));
    }
}

static int one_vector(const char *path, vec *out, double *worst)
{
    size_t len, nv, nf, n3, k;
    uint8_t *buf = tu_read_file(path, &len);
    msgpack_unpacked u;
    const msgpack_object *root, *descs, *nm;
    double *v = NULL, *center = NULL, *inertia = NULL, volume;
    int64_t *f = NULL, genus = -1, components = -1;
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    shapedb_mass mass;
    int rc;

    CHECK(buf != NULL, "cannot read %s", path);
    if (!buf)
        return -1;
    rc = sdb_unpack(ctx, buf, len, &u);
    CHECK(rc == SHAPEDB_OK, "%s: %s", path, shapedb_errstr(ctx));
    root = &u.data;
    nm = sdb_map_get(root, "name", NULL);
    snprintf(out->name, sizeof out->name, "%.*s", nm ? (int)nm->via.str.size : 1, nm ? nm->via.str.ptr : "?");
    v = tu_f64(root, "vertices", &nv);
    f = tu_i64(root, "faces", &nf);
    center = tu_f64(root, "center", &n3);
    inertia = tu_f64(root, "inertia", &n3);
    CHECK(v && f && center && inertia && sdb_as_double(sdb_map_get(root, "volume", NULL), &volume) == 0
              && sdb_as_int64(sdb_map_get(root, "genus", NULL), &genus) == 0
              && sdb_as_int64(sdb_map_get(root, "components", NULL), &components) == 0,
          "%s: missing fields", path);
    nv /= 3;
    nf /= 3;

    rc = shapedb_mass_properties(ctx, v, nv, f, nf, &mass);
    CHECK(rc == SHAPEDB_OK, "%s: mass: %s", out->name, shapedb_errstr(ctx));
    if (rc == SHAPEDB_OK) {
        double jmax = maxabs(inertia, 9);
        CHECK(fabs(mass.volume - volume) <= TOL * volume, "%s: volume %.17g vs %.17g", out->name, mass.volume, volume);
        CHECK(maxdiff(mass.center, center, 3) <= TOL, "%s: center off by %g", out->name,
              maxdiff(mass.center, center, 3));
        CHECK(maxdiff(mass.inertia, inertia, 9) <= TOL * jmax, "%s: inertia off by %g (rel)", out->name,
              maxdiff(mass.inertia, inertia, 9) / jmax);
    }

    {
        sdb_solid s;
        int64_t cc = -1, gg = -1;
        if (sdb_prepare_solid(ctx, v, nv, f, nf, &s) == SHAPEDB_OK) {
            CHECK(sdb_surface_topology(s.f, s.m, s.n, &cc, &gg) == SHAPEDB_OK && cc == components && gg == genus,
                  "%s: %lld components of genus %lld, the vector's %lld and %lld", out->name, (long long)cc,
                  (long long)gg, (long long)components, (long long)genus);
            sdb_solid_free(&s);
        }
    }
    descs = sdb_map_get(root, "descriptors", NULL);
    for (k = 0; k < 5; k++) {
        const msgpack_object *wire = descs ? sdb_map_get(descs, KEYS[k], NULL) : NULL;
        shapedb_descriptor *ref = NULL;
        shapedb_options opt;
        uint8_t *enc = NULL;
        size_t enc_len = 0, i;
        CHECK(wire != NULL, "%s: no descriptor %s", out->name, KEYS[k]);
        if (!wire)
            continue;
        rc = sdb_descriptor_from_object(ctx, wire, &ref);
        CHECK(rc == SHAPEDB_OK, "%s %s: decode: %s", out->name, KEYS[k], shapedb_errstr(ctx));
        if (rc != SHAPEDB_OK)
            continue;
        /* Re-encoding Python's descriptor gives Python's bytes. */
        rc = shapedb_descriptor_encode(ctx, ref, &enc, &enc_len);
        CHECK(rc == SHAPEDB_OK && contains(buf, len, enc, enc_len), "%s %s: encoding not byte-identical",
              out->name, KEYS[k]);
        shapedb_free(enc);

        shapedb_options_default(&opt);
        opt.kind = ref->kind;
        opt.occupancy = ref->occupancy;
        opt.grid = ref->grid;
        rc = shapedb_describe(ctx, v, nv, f, nf, &opt, &out->mine[k]);
        CHECK(rc == SHAPEDB_OK, "%s %s: describe: %s", out->name, KEYS[k], shapedb_errstr(ctx));
        if (rc == SHAPEDB_OK) {
            const shapedb_descriptor *c = out->mine[k];
            compare(out->name, KEYS[k], c, ref);
            CHECK(c->genus == genus, "%s %s: genus %lld, the vector's %lld", out->name, KEYS[k], (long long)c->genus,
                  (long long)genus);
            for (i = 0; i < c->n_frames && i < ref->n_frames; i++) {
                double e = maxdiff(c->frames[i].T, ref->frames[i].T, 16);
                if (e > worst[0]) worst[0] = e;
                if (c->kind == SHAPEDB_IMPROVED_VOXEL && c->frames[i].n_occupied == ref->frames[i].n_occupied) {
                    e = maxdiff(c->frames[i].centroids, ref->frames[i].centroids, 3 * c->frames[i].n_occupied);
                    if (e > worst[1]) worst[1] = e;
                }
            }
        }
        shapedb_descriptor_free(ref);
    }
    msgpack_unpacked_destroy(&u);
    free(v);
    free(f);
    free(center);
    free(inertia);
    free(buf);
    shapedb_ctx_free(ctx);
    return 0;
}

/* Distance of one frame of a to b's canonical frame. */

static void pairs(const char *dir, vec *vs, size_t nvec)
{
    char path[4096];
    size_t len, k, i, j, n = 0, nd, nfr;
    uint8_t *buf;
    msgpack_unpacked u;
    const msgpack_object *names, *prs;
    size_t idx[MAXV];
    double worst = 0;
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    snprintf(path, sizeof path, "%s/pairs.msgpack", dir);
    buf = tu_read_file(path, &len);
    CHECK(buf != NULL, "cannot read %s", path);
    if (!buf || sdb_unpack(ctx, buf, len, &u) != SHAPEDB_OK) {
        free(buf);
        shapedb_ctx_free(ctx);
        return;
    }
    names = sdb_map_get(&u.data, "names", NULL);
    prs = sdb_map_get(&u.data, "pairs", NULL);
    CHECK(names && prs && names->type == MSGPACK_OBJECT_ARRAY, "pairs.msgpack layout");
    n = names ? names->via.array.size : 0;
    for (i = 0; i < n && i < MAXV; i++) {
        idx[i] = (size_t)-1;
        for (j = 0; j < nvec; j++)
            if (sdb_str_eq(&names->via.array.ptr[i], vs[j].name))
                idx[i] = j;
        CHECK(idx[i] != (size_t)-1, "pairs: vector %u has no file", (unsigned)i);
    }
    for (k = 0; k < 5 && prs; k++) {
        const msgpack_object *p = sdb_map_get(prs, KEYS[k], NULL);
        double *dist = p ? tu_f64(p, "distance", &nd) : NULL;
        int64_t *fr = p ? tu_i64(p, "frame", &nfr) : NULL;
        CHECK(dist && fr && nd == n * n && nfr == n * n, "pairs %s: bad arrays", KEYS[k]);
        for (i = 0; dist && fr && i < n; i++)
            for (j = 0; j < n; j++) {
                const shapedb_descriptor *a, *b;
                double d = -1;
                size_t f = 0;
                if (idx[i] == (size_t)-1 || idx[j] == (size_t)-1)
                    continue;
                a = vs[idx[i]].mine[k];
                b = vs[idx[j]].mine[k];
                if (!a || !b)
                    continue;
                CHECK(shapedb_distance(ctx, a, b, &d, &f) == SHAPEDB_OK, "distance: %s", shapedb_errstr(ctx));
                CHECK(fabs(d - dist[i * n + j]) <= TOL, "pairs %s [%s, %s]: %.17g vs %.17g", KEYS[k], vs[idx[i]].name,
                      vs[idx[j]].name, d, dist[i * n + j]);
                /* Symmetric frames tie in exact arithmetic; the FRAME_TIE rule
                 * (docs/descriptors.md section 3b) makes the reported index exact. */
                CHECK((int64_t)f == fr[i * n + j], "pairs %s [%s, %s]: frame %zu vs %lld", KEYS[k], vs[idx[i]].name,
                      vs[idx[j]].name, f, (long long)fr[i * n + j]);
                if (fabs(d - dist[i * n + j]) > worst)
                    worst = fabs(d - dist[i * n + j]);
            }
        free(dist);
        free(fr);
    }
    fprintf(stderr, "pairs: %zu x %zu x 5 distances, worst difference %.3g\n", n, n, worst);
    msgpack_unpacked_destroy(&u);
    free(buf);
    shapedb_ctx_free(ctx);
}

static int str_is(const msgpack_object *o, const char *s)
{
    return o && o->type == MSGPACK_OBJECT_STR && o->via.str.size == strlen(s)
           && memcmp(o->via.str.ptr, s, o->via.str.size) == 0;
}

/* The "cases" array of <dir>/errors/<file>, at least min_cases long, or NULL (a
 * check failed). On success *buf and *u hold it: free them with free and
 * msgpack_unpacked_destroy. */
static const msgpack_object *load_cases(shapedb_ctx *ctx, const char *dir, const char *file, size_t min_cases,
                                        uint8_t **buf, msgpack_unpacked *u)
{
    char path[4096];
    size_t len;
    const msgpack_object *cases;

    snprintf(path, sizeof path, "%s/errors/%s", dir, file);
    *buf = tu_read_file(path, &len);
    CHECK(*buf != NULL, "cannot read %s", path);
    if (!*buf || sdb_unpack(ctx, *buf, len, u) != SHAPEDB_OK) {
        CHECK(0, "%s: %s", path, shapedb_errstr(ctx));
        free(*buf);
        return NULL;
    }
    cases = sdb_map_get(&u->data, "cases", NULL);
    if (!(cases && cases->type == MSGPACK_OBJECT_ARRAY && cases->via.array.size >= min_cases)) {
        CHECK(0, "%s layout", path);
        msgpack_unpacked_destroy(u);
        free(*buf);
        return NULL;
    }
    return cases;
}

/* errors/errors.msgpack: meshes the SDK refuses, with its error code and
 * message; describe and mass_properties refuse each with the same status
 * name and the same message. */
static void rejections(const char *dir)
{
    size_t i, n = 0;
    uint8_t *buf;
    msgpack_unpacked u;
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    const msgpack_object *cases = load_cases(ctx, dir, "errors.msgpack", 5, &buf, &u);

    if (!cases) {
        shapedb_ctx_free(ctx);
        return;
    }
    for (i = 0; i < cases->via.array.size; i++) {
        const msgpack_object *c = &cases->via.array.ptr[i], *nm = sdb_map_get(c, "name", NULL);
        const msgpack_object *code = sdb_map_get(c, "code", NULL), *msg = sdb_map_get(c, "message", NULL);
        const int nlen = nm && nm->type == MSGPACK_OBJECT_STR ? (int)nm->via.str.size : 1;
        const char *name = nm && nm->type == MSGPACK_OBJECT_STR ? nm->via.str.ptr : "?";
        size_t nv, nf;
        double *v = tu_f64(c, "vertices", &nv);
        int64_t *f = tu_i64(c, "faces", &nf);
        CHECK(v && f && code && code->type == MSGPACK_OBJECT_STR && msg && msg->type == MSGPACK_OBJECT_STR,
              "%.*s: missing fields", nlen, name);
        if (v && f && code && msg) {
            shapedb_descriptor *d = NULL;
            shapedb_mass mass;
            int k;
            for (k = 0; k < 2; k++) {
                const int rc = k ? shapedb_mass_properties(ctx, v, nv / 3, f, nf / 3, &mass)
                                 : shapedb_describe(ctx, v, nv / 3, f, nf / 3, NULL, &d);
                CHECK(str_is(code, shapedb_status_name(rc)) && str_is(msg, shapedb_errstr(ctx)),
                      "%.*s (%s): %s '%s', the SDK's %.*s '%.*s'", nlen, name, k ? "mass" : "describe",
                      shapedb_status_name(rc), shapedb_errstr(ctx), (int)code->via.str.size, code->via.str.ptr,
                      (int)msg->via.str.size, msg->via.str.ptr);
                CHECK(d == NULL, "%.*s: a descriptor for a refused mesh", nlen, name);
            }
            n++;
        }
        free(v);
        free(f);
    }
    fprintf(stderr, "rejections: %zu meshes, the SDK's code and message\n", n);
    msgpack_unpacked_destroy(&u);
    free(buf);
    shapedb_ctx_free(ctx);
}

/* errors/descriptors.msgpack: descriptors around each range of the wire form;
 * shapedb_descriptor_decode accepts those the SDK accepts and refuses the others
 * with the SDK's status name and a message that begins with the same field. */
static void wire_ranges(const char *dir)
{
    size_t i, n_ok = 0, n_refused = 0;
    uint8_t *buf;
    msgpack_unpacked u;
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    const msgpack_object *cases = load_cases(ctx, dir, "descriptors.msgpack", 18, &buf, &u);

    if (!cases) {
        shapedb_ctx_free(ctx);
        return;
    }
    for (i = 0; i < cases->via.array.size; i++) {
        const msgpack_object *c = &cases->via.array.ptr[i], *nm = sdb_map_get(c, "name", NULL);
        const msgpack_object *code = sdb_map_get(c, "code", NULL), *field = sdb_map_get(c, "field", NULL);
        const msgpack_object *wire = sdb_map_get(c, "descriptor", NULL);
        const int nlen = nm && nm->type == MSGPACK_OBJECT_STR ? (int)nm->via.str.size : 1;
        const char *name = nm && nm->type == MSGPACK_OBJECT_STR ? nm->via.str.ptr : "?";
        shapedb_descriptor *d = NULL;
        int rc;
        if (!(code && code->type == MSGPACK_OBJECT_STR && field && field->type == MSGPACK_OBJECT_STR && wire
              && wire->type == MSGPACK_OBJECT_BIN)) {
            CHECK(0, "%.*s: missing fields", nlen, name);
            continue;
        }
        rc = shapedb_descriptor_decode(ctx, (const uint8_t *)wire->via.bin.ptr, wire->via.bin.size, &d);
        CHECK(str_is(code, shapedb_status_name(rc)), "%.*s: %s '%s', the SDK's %.*s", nlen, name,
              shapedb_status_name(rc), rc ? shapedb_errstr(ctx) : "", (int)code->via.str.size, code->via.str.ptr);
        if (rc == SHAPEDB_OK) {
            n_ok++;
        } else {
            const char *msg = shapedb_errstr(ctx);
            const size_t fl = field->via.str.size;
            CHECK(d == NULL, "%.*s: a descriptor for a refused wire form", nlen, name);
            CHECK(strlen(msg) > fl && memcmp(msg, field->via.str.ptr, fl) == 0 && (msg[fl] == ' ' || msg[fl] == ':'),
                  "%.*s: '%s' does not begin with %.*s", nlen, name, msg, (int)fl, field->via.str.ptr);
            n_refused++;
        }
        shapedb_descriptor_free(d);
    }
    fprintf(stderr, "wire ranges: %zu accepted, %zu refused as the SDK does\n", n_ok, n_refused);
    msgpack_unpacked_destroy(&u);
    free(buf);
    shapedb_ctx_free(ctx);
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "../../tests/vectors";
    char **files;
    size_t n = tu_list_vectors(dir, &files), i, k;
    vec *vs = calloc(n ? n : 1, sizeof *vs);
    double worst[2] = {0, 0};
    CHECK(n >= 10, "expected the shared vectors in %s, found %zu", dir, n);
    for (i = 0; i < n && i < MAXV; i++)
        one_vector(files[i], &vs[i], worst);
    fprintf(stderr, "vectors: %zu files, worst |dT| %.3g, worst |dcentroid| %.3g\n", n, worst[0], worst[1]);
    pairs(dir, vs, n < MAXV ? n : MAXV);
    rejections(dir);
    wire_ranges(dir);
    for (i = 0; i < n; i++)
        for (k = 0; k < 5; k++)
            shapedb_descriptor_free(vs[i].mine[k]);
    free(vs);
    tu_free_list(files, n);
    return tu_finish("test_vectors");
}
