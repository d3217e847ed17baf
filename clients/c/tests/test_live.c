/* (4) Against a running service: skipped (exit 77) unless SHAPEDB_TEST_URL is
 * set. For every vector mesh it matches the local descriptor and the raw mesh,
 * fetches the physics blob, checks the answer's consistency and the payload's
 * radiation data (modes.sound, read through the generic blob views), and
 * prints one JSON line per query (stdout) for the project's runner to compare
 * with the Python client. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mpk.h"
#include "testutil.h"

static void print_result(const char *name, const char *how, const shapedb_result *r)
{
    int k;
    printf("{\"vector\": \"%s\", \"query\": \"%s\", \"entry_id\": %lld, \"distance\": %.17g, \"frame\": %lld, "
           "\"kind\": \"%s\", \"scale\": %.17g, \"physics_bytes\": %zu, \"T\": [",
           name, how, (long long)r->entry_id, r->distance, (long long)r->frame, r->kind, r->scale, r->physics_len);
    for (k = 0; k < 16; k++)
        printf("%s%.17g", k ? ", " : "", r->T[k]);
    printf("]}\n");
}

static void check_result(const char *name, const shapedb_result *r)
{
    double prod[16];
    int i, j, k;
    CHECK(r->entry_id >= 0, "%s: entry id %lld", name, (long long)r->entry_id);
    CHECK(isfinite(r->distance) && r->distance >= 0, "%s: distance %g", name, r->distance);
    for (i = 0; i < 4; i++)
        for (j = 0; j < 4; j++) {
            prod[4 * i + j] = 0;
            for (k = 0; k < 4; k++)
                prod[4 * i + j] += r->T[4 * i + k] * r->T_inv[4 * k + j];
        }
    for (i = 0; i < 16; i++)
        CHECK(fabs(prod[i] - (i % 5 == 0 ? 1.0 : 0.0)) < 1e-9, "%s: T T_inv is not the identity", name);
    /* The server's T_inv (the SDK's or its compiled path's invert_transform) is this
     * client's, bit for bit: the same operations in the same order. */
    shapedb_invert_transform(r->T, prod);
    CHECK(memcmp(prod, r->T_inv, sizeof prod) == 0, "%s: the server's T_inv differs from shapedb_invert_transform", name);
}

/* The payload's radiation data (docs/database.md, payload format 3): the link of
 * every surface vertex (a tet index in range, four non-negative weights summing
 * to 1) and the moments of every mode (flux (k,), first (k, 3), square (k,) >= 0,
 * radius > 0), read by dotted path. */
static void check_sound(shapedb_ctx *ctx, const char *name, const shapedb_blob *b)
{
    shapedb_array_view freq, flux, first, square, tets, weights, verts, tet_conn;
    double format = 0, radius = 0, *w = NULL, *sq = NULL;
    int64_t *ti = NULL;
    size_t k, n, q, i;
    CHECK(shapedb_blob_number(ctx, b->data, b->len, "format", &format) == SHAPEDB_OK && format == 3,
          "%s: payload format %g, expected 3", name, format);
    if (shapedb_blob_array(ctx, b->data, b->len, "modes.frequencies_hz", &freq) != SHAPEDB_OK
        || shapedb_blob_array(ctx, b->data, b->len, "surface.vertices", &verts) != SHAPEDB_OK
        || shapedb_blob_array(ctx, b->data, b->len, "tets.tets", &tet_conn) != SHAPEDB_OK) {
        CHECK(0, "%s: payload without frequencies, surface or tets: %s", name, shapedb_errstr(ctx));
        return;
    }
    k = freq.count;
    n = verts.shape[0];
    q = tet_conn.shape[0];
    CHECK(shapedb_blob_array(ctx, b->data, b->len, "modes.sound.flux", &flux) == SHAPEDB_OK
              && flux.dtype == SHAPEDB_F8 && flux.ndim == 1 && flux.shape[0] == k,
          "%s: modes.sound.flux is not <f8 (%zu,)", name, k);
    CHECK(shapedb_blob_array(ctx, b->data, b->len, "modes.sound.first", &first) == SHAPEDB_OK
              && first.dtype == SHAPEDB_F8 && first.ndim == 2 && first.shape[0] == k && first.shape[1] == 3,
          "%s: modes.sound.first is not <f8 (%zu, 3)", name, k);
    CHECK(shapedb_blob_array(ctx, b->data, b->len, "modes.sound.square", &square) == SHAPEDB_OK
              && square.dtype == SHAPEDB_F8 && square.ndim == 1 && square.shape[0] == k,
          "%s: modes.sound.square is not <f8 (%zu,)", name, k);
    CHECK(shapedb_blob_number(ctx, b->data, b->len, "modes.sound.radius", &radius) == SHAPEDB_OK && radius > 0
              && isfinite(radius),
          "%s: modes.sound.radius %g", name, radius);
    CHECK(shapedb_blob_array(ctx, b->data, b->len, "modes.sound.link.tets", &tets) == SHAPEDB_OK
              && tets.dtype == SHAPEDB_I4 && tets.ndim == 1 && tets.shape[0] == n,
          "%s: modes.sound.link.tets is not <i4 (%zu,)", name, n);
    CHECK(shapedb_blob_array(ctx, b->data, b->len, "modes.sound.link.weights", &weights) == SHAPEDB_OK
              && weights.dtype == SHAPEDB_F4 && weights.ndim == 2 && weights.shape[0] == n && weights.shape[1] == 4,
          "%s: modes.sound.link.weights is not <f4 (%zu, 4)", name, n);
    if (square.count == k && tets.count == n && weights.count == 4 * n) {
        sq = malloc(k * sizeof *sq);
        ti = malloc(n * sizeof *ti);
        w = malloc(4 * n * sizeof *w);
        if (!sq || !ti || !w) {
            CHECK(0, "%s: out of memory", name);
        } else {
            CHECK(shapedb_array_to_f64(&square, sq, k) == SHAPEDB_OK, "%s: square", name);
            for (i = 0; i < k; i++)
                CHECK(sq[i] >= 0 && isfinite(sq[i]), "%s: square[%zu] = %g", name, i, sq[i]);
            CHECK(shapedb_array_to_i64(&tets, ti, n) == SHAPEDB_OK, "%s: link tets", name);
            CHECK(shapedb_array_to_f64(&weights, w, 4 * n) == SHAPEDB_OK, "%s: link weights", name);
            for (i = 0; i < n; i++) {
                double sum = w[4 * i] + w[4 * i + 1] + w[4 * i + 2] + w[4 * i + 3];
                CHECK(ti[i] >= 0 && (size_t)ti[i] < q, "%s: vertex %zu links tet %lld of %zu", name, i,
                      (long long)ti[i], q);
                CHECK(w[4 * i] >= 0 && w[4 * i + 1] >= 0 && w[4 * i + 2] >= 0 && w[4 * i + 3] >= 0
                          && fabs(sum - 1.0) <= 1e-6,
                      "%s: vertex %zu's weights sum to %.9g", name, i, sum);
            }
        }
        free(sq);
        free(ti);
        free(w);
    }
}

int main(int argc, char **argv)
{
    const char *url = getenv("SHAPEDB_TEST_URL"), *dir = argc > 1 ? argv[1] : "../../tests/vectors";
    char **files;
    size_t n, i;
    shapedb_ctx *ctx;
    if (!url || !*url) {
        fprintf(stderr, "SHAPEDB_TEST_URL is not set: skipped\n");
        return 77;
    }
    ctx = shapedb_ctx_new(url);
    n = tu_list_vectors(dir, &files);
    CHECK(n > 0, "no vectors in %s", dir);
    for (i = 0; i < n; i++) {
        size_t len, nv, nf;
        uint8_t *buf = tu_read_file(files[i], &len);
        msgpack_unpacked u;
        double *v;
        int64_t *f;
        char name[64];
        const msgpack_object *nm;
        shapedb_descriptor *d = NULL;
        shapedb_result *r1 = NULL, *r2 = NULL;
        shapedb_blob *blob = NULL;
        int rc;
        if (!buf || sdb_unpack(ctx, buf, len, &u) != SHAPEDB_OK) {
            CHECK(0, "cannot read %s", files[i]);
            free(buf);
            continue;
        }
        nm = sdb_map_get(&u.data, "name", NULL);
        snprintf(name, sizeof name, "%.*s", nm ? (int)nm->via.str.size : 1, nm ? nm->via.str.ptr : "?");
        v = tu_f64(&u.data, "vertices", &nv);
        f = tu_i64(&u.data, "faces", &nf);
        rc = shapedb_describe(ctx, v, nv / 3, f, nf / 3, NULL, &d);
        CHECK(rc == SHAPEDB_OK, "%s: describe: %s", name, shapedb_errstr(ctx));
        if (d) {
            rc = shapedb_match_descriptor(ctx, d, NULL, &r1);
            CHECK(rc == SHAPEDB_OK, "%s: match_descriptor: %s", name, shapedb_errstr(ctx));
            if (r1) {
                check_result(name, r1);
                print_result(name, "descriptor", r1);
                CHECK(fabs(r1->scale - d->scale) <= 1e-9 * d->scale, "%s: scale %g vs %g", name, r1->scale, d->scale);
                /* the query's own mass properties: exactly the descriptor's (it carries the inertia) */
                CHECK(r1->has_query_mass && r1->query_mass.volume == d->volume
                          && memcmp(r1->query_mass.center, d->center, sizeof d->center) == 0
                          && memcmp(r1->query_mass.inertia, d->inertia, sizeof d->inertia) == 0,
                      "%s: query_mass differs from the descriptor's volume, center and inertia", name);
                rc = shapedb_get_physics(ctx, r1->entry_id, &blob);
                CHECK(rc == SHAPEDB_OK, "%s: get_physics: %s", name, shapedb_errstr(ctx));
                if (blob && r1->physics)
                    CHECK(blob->len == r1->physics_len && memcmp(blob->data, r1->physics, blob->len) == 0,
                          "%s: the physics blobs of match and GET differ", name);
                if (blob)
                    check_sound(ctx, name, blob);
            }
        }
        rc = shapedb_match_mesh(ctx, v, nv / 3, f, nf / 3, NULL, &r2);
        CHECK(rc == SHAPEDB_OK, "%s: match_mesh: %s", name, shapedb_errstr(ctx));
        if (r2) {
            check_result(name, r2);
            print_result(name, "mesh", r2);
            if (r1) {
                int k;
                double jmax = 0.0, jerr = 0.0;
                CHECK(r1->entry_id == r2->entry_id && fabs(r1->distance - r2->distance) <= 1e-9,
                      "%s: mesh and descriptor queries disagree (%lld/%g vs %lld/%g)", name,
                      (long long)r1->entry_id, r1->distance, (long long)r2->entry_id, r2->distance);
                for (k = 0; k < 9; k++) {
                    jmax = fmax(jmax, fabs(r1->query_mass.inertia[k]));
                    jerr = fmax(jerr, fabs(r1->query_mass.inertia[k] - r2->query_mass.inertia[k]));
                }
                CHECK(r2->has_query_mass && fabs(r1->query_mass.volume - r2->query_mass.volume) <= 1e-9 * r1->query_mass.volume
                          && jerr <= 1e-9 * jmax,
                      "%s: the mesh query's query_mass differs from the descriptor query's (inertia off by %g)", name,
                      jerr / jmax);
            }
        }
        shapedb_blob_free(blob);
        shapedb_result_free(r1);
        shapedb_result_free(r2);
        shapedb_descriptor_free(d);
        free(v);
        free(f);
        msgpack_unpacked_destroy(&u);
        free(buf);
    }
    {
        /* A service-side rejection arrives as its code. */
        static const double V[] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
        static const int64_t F[] = {0, 1, 2};
        shapedb_result *r = NULL;
        int rc = shapedb_match_mesh(ctx, V, 3, F, 1, NULL, &r);
        CHECK(rc != SHAPEDB_OK && !r && shapedb_http_status(ctx) >= 400, "a one-triangle mesh was accepted (%d)", rc);
        fprintf(stderr, "service rejection: %s (%s)\n", shapedb_status_name(rc), shapedb_errstr(ctx));
    }
    tu_free_list(files, n);
    shapedb_ctx_free(ctx);
    return tu_finish("test_live");
}
