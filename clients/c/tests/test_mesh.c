/* (3) Bad meshes: every rejection returns its code and a message. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "testutil.h"
#include "tolerances.h"

static const double CUBE_V[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
static const int64_t CUBE_F[] = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                                 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};

static void expect(shapedb_ctx *ctx, const char *what, const double *v, size_t nv, const int64_t *f, size_t nf,
                   int want, const char *needle)
{
    shapedb_descriptor *d = (shapedb_descriptor *)&d; /* must be reset to NULL */
    shapedb_mass m;
    int rc = shapedb_describe(ctx, v, nv, f, nf, NULL, &d);
    CHECK(rc == want, "%s: got %d (%s: %s), want %d", what, rc, shapedb_status_name(rc), shapedb_errstr(ctx), want);
    CHECK(shapedb_errcode(ctx) == want, "%s: ctx code %d", what, shapedb_errcode(ctx));
    if (want != SHAPEDB_OK) {
        CHECK(d == NULL, "%s: out not reset", what);
        CHECK(strlen(shapedb_errstr(ctx)) > 10, "%s: no message", what);
        CHECK(!needle || strstr(shapedb_errstr(ctx), needle), "%s: message '%s' lacks '%s'", what,
              shapedb_errstr(ctx), needle);
        fprintf(stderr, "  %-34s -> %-16s %s\n", what, shapedb_status_name(rc), shapedb_errstr(ctx));
        if (want != SHAPEDB_ERR_LIMIT) { /* limits are the context's */
            CHECK(shapedb_mass_properties(ctx, v, nv, f, nf, &m) == want, "%s: mass_properties code", what);
            CHECK(shapedb_describe(NULL, v, nv, f, nf, NULL, &d) == want && d == NULL, "%s: NULL context", what);
        }
    } else {
        shapedb_descriptor_free(d);
    }
}

int main(void)
{
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    double v[3 * 64];
    int64_t f[3 * 64];
    shapedb_descriptor *a = NULL, *b = NULL;
    shapedb_limits lim;
    size_t i;

    fprintf(stderr, "rejections:\n");
    expect(ctx, "no vertex", CUBE_V, 0, CUBE_F, 12, SHAPEDB_ERR_EMPTY, "empty");
    expect(ctx, "no face", CUBE_V, 8, CUBE_F, 0, SHAPEDB_ERR_EMPTY, "empty");
    expect(ctx, "NULL vertices", NULL, 8, CUBE_F, 12, SHAPEDB_ERR_SHAPE, NULL);
    expect(ctx, "NULL faces", CUBE_V, 8, NULL, 12, SHAPEDB_ERR_SHAPE, NULL);

    memcpy(v, CUBE_V, sizeof CUBE_V);
    v[3 * 5 + 1] = NAN;
    expect(ctx, "NaN coordinate", v, 8, CUBE_F, 12, SHAPEDB_ERR_NONFINITE, "vertex 5");
    v[3 * 5 + 1] = -INFINITY;
    expect(ctx, "infinite coordinate", v, 8, CUBE_F, 12, SHAPEDB_ERR_NONFINITE, "vertex 5");

    /* The coordinate range and the extent (COORD_MAX, EXTENT_MIN), checked
     * before cleaning and, for the extent, again after it. */
    memcpy(v, CUBE_V, sizeof CUBE_V);
    v[3 * 5 + 1] = -2e40;
    expect(ctx, "coordinate beyond -COORD_MAX", v, 8, CUBE_F, 12, SHAPEDB_ERR_NONFINITE,
           "vertex 5 has a coordinate of magnitude 2e+40, beyond COORD_MAX = 1e+40");
    for (i = 0; i < 24; i++)
        v[i] = CUBE_V[i] * 1e100;
    expect(ctx, "cube scaled by 1e100", v, 8, CUBE_F, 12, SHAPEDB_ERR_NONFINITE, "vertex 1 has a coordinate");
    for (i = 0; i < 24; i++)
        v[i] = CUBE_V[i] * 1e150;
    expect(ctx, "cube scaled by 1e150", v, 8, CUBE_F, 12, SHAPEDB_ERR_NONFINITE, "beyond COORD_MAX");
    for (i = 0; i < 24; i++)
        v[i] = CUBE_V[i] * 1e-100;
    expect(ctx, "cube scaled by 1e-100", v, 8, CUBE_F, 12, SHAPEDB_ERR_DEGENERATE,
           "largest side 1e-100 is below EXTENT_MIN = 1e-40");
    for (i = 0; i < 24; i++)
        v[i] = CUBE_V[i] * 1e-45;
    v[24] = v[25] = v[26] = 1.0; /* unreferenced: the input's box has side 1, the cleaned one 1e-45 */
    expect(ctx, "too small after cleaning", v, 9, CUBE_F, 12, SHAPEDB_ERR_DEGENERATE,
           "largest side 1e-45 is below EXTENT_MIN");
    {
        /* the limits themselves are accepted, with the analytic volume */
        static const double S[2] = {COORD_MAX, EXTENT_MIN};
        shapedb_mass mp;
        size_t t;
        for (t = 0; t < 2; t++) {
            for (i = 0; i < 24; i++)
                v[i] = CUBE_V[i] * S[t];
            expect(ctx, t ? "cube of side EXTENT_MIN" : "cube of side COORD_MAX", v, 8, CUBE_F, 12, SHAPEDB_OK,
                   NULL);
            CHECK(shapedb_mass_properties(ctx, v, 8, CUBE_F, 12, &mp) == SHAPEDB_OK
                      && fabs(mp.volume / (S[t] * S[t] * S[t]) - 1.0) < 1e-12
                      && fabs(mp.inertia[0] / (S[t] * S[t] * S[t] * S[t] * S[t] / 6.0) - 1.0) < 1e-12,
                  "cube of side %g: volume %g", S[t], mp.volume);
        }
    }

    memcpy(f, CUBE_F, sizeof CUBE_F);
    f[7] = 8;
    expect(ctx, "index == n", CUBE_V, 8, f, 12, SHAPEDB_ERR_INDEX, "[0, 7]");
    f[7] = -1;
    expect(ctx, "negative index", CUBE_V, 8, f, 12, SHAPEDB_ERR_INDEX, "-1");
    f[7] = INT64_MAX;
    expect(ctx, "huge index", CUBE_V, 8, f, 12, SHAPEDB_ERR_INDEX, NULL);

    expect(ctx, "three faces", CUBE_V, 8, CUBE_F, 3, SHAPEDB_ERR_DEGENERATE, "3 non-degenerate");
    memcpy(f, CUBE_F, sizeof CUBE_F);
    for (i = 0; i < 9; i++) /* nine faces repeat a vertex: 3 remain */
        f[3 * i + 1] = f[3 * i];
    expect(ctx, "faces repeating a vertex", CUBE_V, 8, f, 12, SHAPEDB_ERR_DEGENERATE, "3 non-degenerate");

    expect(ctx, "open (a face missing)", CUBE_V, 8, CUBE_F, 11, SHAPEDB_ERR_NOT_WATERTIGHT, "not closed");
    memcpy(f, CUBE_F, sizeof CUBE_F);
    f[0] = CUBE_F[1];
    f[1] = CUBE_F[0];
    expect(ctx, "one face flipped", CUBE_V, 8, f, 12, SHAPEDB_ERR_NOT_WATERTIGHT, "not closed");
    memcpy(f, CUBE_F, sizeof CUBE_F);
    memcpy(f + 36, CUBE_F, 6 * sizeof *f); /* two faces twice */
    expect(ctx, "faces repeated", CUBE_V, 8, f, 14, SHAPEDB_ERR_NOT_WATERTIGHT, "not closed");
    {
        /* two cubes sharing an edge... simpler: a cube plus a detached open triangle */
        memcpy(v, CUBE_V, sizeof CUBE_V);
        v[24] = 5; v[25] = 5; v[26] = 5; v[27] = 6; v[28] = 5; v[29] = 5; v[30] = 5; v[31] = 6; v[32] = 5;
        memcpy(f, CUBE_F, sizeof CUBE_F);
        f[36] = 8; f[37] = 9; f[38] = 10;
        expect(ctx, "stray open triangle", v, 11, f, 13, SHAPEDB_ERR_NOT_WATERTIGHT, "not closed");
    }
    {
        static const double flat[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0.3, 0.3, 0};
        static const int64_t tf[] = {0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2};
        expect(ctx, "zero volume (flat tetrahedron)", flat, 4, tf, 4, SHAPEDB_ERR_DEGENERATE, "no volume");
    }
    {
        static const double thin[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0.3, 0.3, 1e-10};
        static const int64_t tf[] = {0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2};
        expect(ctx, "volume below VOLUME_MIN_REL", thin, 4, tf, 4, SHAPEDB_ERR_DEGENERATE, "no volume");
    }

    /* Limits. */
    shapedb_limits_default(&lim);
    lim.max_vertices = 7;
    shapedb_ctx_set_limits(ctx, &lim);
    expect(ctx, "max_vertices", CUBE_V, 8, CUBE_F, 12, SHAPEDB_ERR_LIMIT, "limit");
    lim.max_vertices = 0; /* default */
    lim.max_faces = 11;
    shapedb_ctx_set_limits(ctx, &lim);
    expect(ctx, "max_faces", CUBE_V, 8, CUBE_F, 12, SHAPEDB_ERR_LIMIT, "limit");
    lim.max_faces = 0;
    lim.max_samples = 100;
    shapedb_ctx_set_limits(ctx, &lim);
    expect(ctx, "max_samples", CUBE_V, 8, CUBE_F, 12, SHAPEDB_ERR_LIMIT, "samples");
    shapedb_limits_default(&lim);
    shapedb_ctx_set_limits(ctx, &lim);

    /* Options. */
    {
        shapedb_options opt;
        shapedb_descriptor *d = NULL;
        shapedb_options_default(&opt);
        opt.grid = 3;
        CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &opt, &d) == SHAPEDB_ERR_ARG && !d, "grid 3");
        opt.grid = 33;
        CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &opt, &d) == SHAPEDB_ERR_ARG && !d, "grid 33");
        opt.grid = 10;
        opt.kind = (shapedb_kind)7;
        CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &opt, &d) == SHAPEDB_ERR_ARG && !d, "kind 7");
        CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, NULL, NULL) == SHAPEDB_ERR_ARG, "NULL out");
    }

    /* Accepted variants: inverted orientation, duplicated (STL) vertices, -0.0. */
    fprintf(stderr, "accepted:\n");
    CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, NULL, &a) == SHAPEDB_OK, "cube: %s", shapedb_errstr(ctx));
    CHECK(a && !a->inverted && a->closed && fabs(a->volume - 1.0) < 1e-15, "cube flags/volume");
    for (i = 0; i < 12; i++) {
        f[3 * i] = CUBE_F[3 * i + 2];
        f[3 * i + 1] = CUBE_F[3 * i + 1];
        f[3 * i + 2] = CUBE_F[3 * i];
    }
    CHECK(shapedb_describe(ctx, CUBE_V, 8, f, 12, NULL, &b) == SHAPEDB_OK, "inverted cube");
    for (i = 0; i < 12; i++)
        CHECK(f[3 * i] == CUBE_F[3 * i + 2] && f[3 * i + 2] == CUBE_F[3 * i], "inverted cube: the faces changed");
    CHECK(b && b->inverted && fabs(b->volume - 1.0) < 1e-15, "inverted flag, positive volume");
    shapedb_descriptor_free(b);
    b = NULL;
    for (i = 0; i < 36; i++) { /* STL soup: every corner repeated, 0.0 written as -0.0 */
        int r;
        for (r = 0; r < 3; r++)
            v[3 * i + r] = CUBE_V[3 * CUBE_F[i] + r] == 0.0 && (i % 2) ? -0.0 : CUBE_V[3 * CUBE_F[i] + r];
        f[i] = (int64_t)i;
    }
    CHECK(shapedb_describe(ctx, v, 36, f, 12, NULL, &b) == SHAPEDB_OK, "soup: %s", shapedb_errstr(ctx));
    if (a && b) {
        double d = -1;
        size_t fr;
        CHECK(a->n_frames == b->n_frames, "soup frames");
        CHECK(shapedb_distance(ctx, b, a, &d, &fr) == SHAPEDB_OK && d < 1e-12, "soup == cube (%g)", d);
    }
    shapedb_descriptor_free(b);
    b = NULL;
    /* Unreferenced vertices (first, between, last: far away) and a face
     * repeating a vertex: dropped, the others renumbered in order. */
    {
        static const double FAR[3] = {50.0, -40.0, 30.0};
        size_t k = 0;
        int r;
        for (i = 0; i < 11; i++) {
            const int fake = i == 0 || i == 5 || i == 10;
            for (r = 0; r < 3; r++)
                v[3 * i + r] = fake ? FAR[r] * (double)(i + 1) : CUBE_V[3 * k + r];
            k += !fake;
        }
        for (i = 0; i < 36; i++) {
            const int64_t c = CUBE_F[i];
            f[i] = c + 1 + (c >= 4); /* old index of cube vertex c */
        }
        f[36] = f[0];
        f[37] = f[0];
        f[38] = f[1];
        for (k = 0; k < 4; k++) {
            /* 13 faces (one repeats a vertex) or 12 (the faces are then
             * borrowed, and copied to be renumbered); each also reversed
             * (inverted: copied to be reversed). The caller's arrays are
             * never written. */
            const size_t nfk = k & 1 ? 12 : 13;
            int64_t keep[3 * 13];
            double keepv[3 * 11];
            if (k == 2)
                for (i = 0; i < 13; i++) {
                    const int64_t t = f[3 * i];
                    f[3 * i] = f[3 * i + 2];
                    f[3 * i + 2] = t;
                }
            memcpy(keep, f, sizeof keep);
            memcpy(keepv, v, sizeof keepv);
            CHECK(shapedb_describe(ctx, v, 11, f, nfk, NULL, &b) == SHAPEDB_OK, "unreferenced %zu: %s", k,
                  shapedb_errstr(ctx));
            CHECK(memcmp(keep, f, sizeof keep) == 0 && memcmp(keepv, v, sizeof keepv) == 0,
                  "unreferenced %zu: the caller's arrays changed", k);
            if (a && b) {
                CHECK(a->n_frames == b->n_frames && fabs(a->volume - b->volume) < 1e-15
                          && b->inverted == (k >= 2),
                      "unreferenced %zu: frames/volume/inverted", k);
                for (i = 0; i < a->n_frames && i < b->n_frames; i++)
                    CHECK(memcmp(a->frames[i].bits, b->frames[i].bits, shapedb_grid_bytes(a->grid)) == 0
                              && a->frames[i].n_occupied == b->frames[i].n_occupied,
                          "unreferenced %zu: frame %zu bits", k, i);
            }
            shapedb_descriptor_free(b);
            b = NULL;
        }
    }
    /* Double cones (apex degree k = 6 .. 20), closed and open. */
    {
        static const size_t KS[] = {6, 10, 14, 20};
        size_t t;
        for (t = 0; t < 4; t++) {
            const size_t k = KS[t];
            double cv[3 * 22];
            int64_t cf[3 * 40];
            shapedb_mass mp;
            for (i = 0; i < k; i++) {
                cv[3 * i] = cos(6.283185307179586 * (double)i / (double)k);
                cv[3 * i + 1] = sin(6.283185307179586 * (double)i / (double)k);
                cv[3 * i + 2] = 0.0;
            }
            cv[3 * k] = cv[3 * k + 1] = cv[3 * k + 3] = cv[3 * k + 4] = 0.0;
            cv[3 * k + 2] = 1.0;
            cv[3 * k + 5] = -1.0;
            for (i = 0; i < k; i++) {
                cf[6 * i] = (int64_t)i;
                cf[6 * i + 1] = (int64_t)((i + 1) % k);
                cf[6 * i + 2] = (int64_t)k;
                cf[6 * i + 3] = (int64_t)((i + 1) % k);
                cf[6 * i + 4] = (int64_t)i;
                cf[6 * i + 5] = (int64_t)k + 1;
            }
            CHECK(shapedb_mass_properties(ctx, cv, k + 2, cf, 2 * k, &mp) == SHAPEDB_OK && mp.volume > 0,
                  "double cone %zu: %s", k, shapedb_errstr(ctx));
            CHECK(shapedb_mass_properties(ctx, cv, k + 2, cf, 2 * k - 1, &mp) == SHAPEDB_ERR_NOT_WATERTIGHT,
                  "double cone %zu, a face missing: open", k);
            cf[3] = 0; /* one face of the lower fan flipped: the same corners, open */
            cf[4] = 1;
            CHECK(shapedb_mass_properties(ctx, cv, k + 2, cf, 2 * k, &mp) == SHAPEDB_ERR_NOT_WATERTIGHT,
                  "double cone %zu, a face flipped: open", k);
        }
    }
    fprintf(stderr, "  inverted cube, STL soup with -0.0, unreferenced vertices, double cones: ok\n");
    shapedb_descriptor_free(a);
    shapedb_descriptor_free(b);

    /* Mismatched descriptors. */
    {
        shapedb_options o1, o2;
        double d;
        shapedb_options_default(&o1);
        o2 = o1;
        o2.kind = SHAPEDB_VOXEL;
        a = b = NULL;
        shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &o1, &a);
        shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &o2, &b);
        CHECK(shapedb_distance(ctx, a, b, &d, NULL) == SHAPEDB_ERR_DESCRIPTOR, "kind mismatch");
        CHECK(strstr(shapedb_errstr(ctx), "cannot compare") != NULL, "mismatch message");
        shapedb_descriptor_free(a);
        shapedb_descriptor_free(b);
    }
    shapedb_ctx_free(ctx);
    return tu_finish("test_mesh");
}
