/* (2) msgpack encode/decode round trips, and malformed input: truncated at
 * every byte, random and mutated bytes, hostile lengths, wrong types, nested
 * garbage. Every case must give an error code, never a crash or a leak
 * (run-tests.sh runs this under ASan/UBSan too). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "mpk.h"
#include "testutil.h"

static const double CUBE_V[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
static const int64_t CUBE_F[] = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                                 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};

static int same_descriptor(const shapedb_descriptor *a, const shapedb_descriptor *b)
{
    size_t i, nb = shapedb_grid_bytes(a->grid);
    if (a->kind != b->kind || a->grid != b->grid || a->occupancy != b->occupancy || a->volume != b->volume
        || a->scale != b->scale || memcmp(a->center, b->center, sizeof a->center)
        || memcmp(a->moments, b->moments, sizeof a->moments) || a->closed != b->closed
        || a->hull_fallback != b->hull_fallback || a->inverted != b->inverted || a->degenerate != b->degenerate
        || a->n_frames != b->n_frames)
        return 0;
    for (i = 0; i < a->n_frames; i++) {
        const shapedb_frame *x = &a->frames[i], *y = &b->frames[i];
        if (memcmp(x->T, y->T, sizeof x->T) || x->n_occupied != y->n_occupied)
            return 0;
        if (a->kind != SHAPEDB_MOMENT && memcmp(x->bits, y->bits, nb))
            return 0;
        if (a->kind == SHAPEDB_IMPROVED_VOXEL && memcmp(x->centroids, y->centroids, 3 * x->n_occupied * 8))
            return 0;
    }
    return 1;
}

/* Decoding must fail, or succeed with a descriptor that re-encodes. */
static int decode_any(shapedb_ctx *ctx, const uint8_t *buf, size_t len)
{
    shapedb_descriptor *d = NULL;
    int rc = shapedb_descriptor_decode(ctx, buf, len, &d);
    if (rc == SHAPEDB_OK) {
        uint8_t *enc;
        size_t n;
        CHECK(d != NULL, "OK without a descriptor");
        CHECK(shapedb_descriptor_encode(ctx, d, &enc, &n) == SHAPEDB_OK, "decoded but cannot re-encode: %s",
              shapedb_errstr(ctx));
        shapedb_free(enc);
        shapedb_descriptor_free(d);
    } else {
        CHECK(d == NULL, "error %d left a descriptor", rc);
        CHECK(shapedb_errstr(ctx)[0] != '\0', "error %d without a message", rc);
        CHECK(rc == SHAPEDB_ERR_ENCODING || rc == SHAPEDB_ERR_DESCRIPTOR || rc == SHAPEDB_ERR_LIMIT,
              "unexpected code %d (%s)", rc, shapedb_errstr(ctx));
    }
    return rc;
}

static void round_trips(shapedb_ctx *ctx, const char *dir)
{
    int kind, occ, grid;
    for (kind = 0; kind < 3; kind++)
        for (occ = 0; occ < 2; occ++)
            for (grid = 4; grid <= 32; grid += 7) {
                shapedb_options opt;
                shapedb_descriptor *d = NULL, *e = NULL;
                uint8_t *b1 = NULL, *b2 = NULL;
                size_t n1 = 0, n2 = 0;
                opt.kind = (shapedb_kind)kind;
                opt.occupancy = (shapedb_occupancy)occ;
                opt.grid = grid;
                CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &opt, &d) == SHAPEDB_OK, "describe: %s",
                      shapedb_errstr(ctx));
                if (!d)
                    continue;
                CHECK(shapedb_descriptor_encode(ctx, d, &b1, &n1) == SHAPEDB_OK, "encode: %s", shapedb_errstr(ctx));
                CHECK(shapedb_descriptor_decode(ctx, b1, n1, &e) == SHAPEDB_OK, "decode: %s", shapedb_errstr(ctx));
                CHECK(e && same_descriptor(d, e), "round trip changed the descriptor (%d/%d/%d)", kind, occ, grid);
                if (e)
                    CHECK(shapedb_descriptor_encode(ctx, e, &b2, &n2) == SHAPEDB_OK && n1 == n2
                              && memcmp(b1, b2, n1) == 0,
                          "re-encoding is not byte-identical");
                shapedb_free(b1);
                shapedb_free(b2);
                shapedb_descriptor_free(d);
                shapedb_descriptor_free(e);
            }
    (void)dir;
}

/* A valid encoding to break: the cube (6 frames) or a tetrahedron (1 frame,
 * small enough to truncate at every byte under the sanitizers). */
static uint8_t *sample_encoding(shapedb_ctx *ctx, size_t *len, int tetra)
{
    static const double TV[] = {0, 0, 0, 1.3, 0, 0, 0.2, 0.9, 0, 0.4, 0.3, 0.8};
    static const int64_t TF[] = {0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2};
    shapedb_descriptor *d = NULL;
    uint8_t *b = NULL;
    shapedb_options opt;
    shapedb_options_default(&opt);
    if (tetra)
        CHECK(shapedb_describe(ctx, TV, 4, TF, 4, &opt, &d) == SHAPEDB_OK, "describe");
    else
        CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, &opt, &d) == SHAPEDB_OK, "describe");
    CHECK(shapedb_descriptor_encode(ctx, d, &b, len) == SHAPEDB_OK, "encode");
    shapedb_descriptor_free(d);
    return b;
}

static void truncations(shapedb_ctx *ctx, const uint8_t *b, size_t n)
{
    size_t i, errs = 0;
    for (i = 0; i < n; i++) {
        uint8_t *copy = malloc(i ? i : 1); /* exact-size copy: ASan sees any over-read */
        memcpy(copy, b, i);
        if (decode_any(ctx, copy, i) != SHAPEDB_OK)
            errs++;
        free(copy);
    }
    CHECK(errs == n, "%zu of %zu truncations decoded", n - errs, n);
    fprintf(stderr, "truncations: %zu prefixes, all rejected\n", n);
}

static void mutations(shapedb_ctx *ctx, const uint8_t *b, size_t n, int rounds)
{
    uint64_t st = 12345;
    int r, ok = 0;
    uint8_t *copy = malloc(n);
    for (r = 0; r < rounds; r++) {
        int k, flips = 1 + (int)(tu_rand(&st) % 4);
        memcpy(copy, b, n);
        for (k = 0; k < flips; k++) {
            size_t at = (size_t)(tu_rand(&st) % n);
            uint64_t how = tu_rand(&st) % 4;
            copy[at] = how == 0 ? (uint8_t)tu_rand(&st) : how == 1 ? 0xff : how == 2 ? 0xdd : (uint8_t)(copy[at] ^ 1);
        }
        if (decode_any(ctx, copy, n) == SHAPEDB_OK)
            ok++;
    }
    free(copy);
    fprintf(stderr, "mutations: %d mutated encodings, %d still valid descriptors\n", rounds, ok);
}

static void random_bytes(shapedb_ctx *ctx, int rounds)
{
    uint64_t st = 99;
    int r;
    for (r = 0; r < rounds; r++) {
        size_t n = 1 + (size_t)(tu_rand(&st) % 200), i;
        uint8_t *buf = malloc(n);
        shapedb_array_view v;
        shapedb_result *res = NULL;
        double x;
        for (i = 0; i < n; i++)
            buf[i] = (uint8_t)tu_rand(&st);
        if (r % 3 == 0)
            buf[0] = (uint8_t)(0x80 | (buf[0] & 0x0f)); /* start with a map */
        decode_any(ctx, buf, n);
        (void)shapedb_blob_array(ctx, buf, n, "a.b", &v);
        (void)shapedb_blob_number(ctx, buf, n, "x", &x);
        (void)shapedb_match_response_parse(ctx, 200, buf, n, &res);
        shapedb_result_free(res);
        res = NULL;
        (void)shapedb_match_response_parse(ctx, 422, buf, n, &res);
        CHECK(res == NULL, "an error status gave a result");
        free(buf);
    }
}

static void expect_fail(shapedb_ctx *ctx, const char *what, const uint8_t *buf, size_t n, int want)
{
    int rc = decode_any(ctx, buf, n);
    CHECK(rc != SHAPEDB_OK && (want == 0 || rc == want), "%s: got %d (%s), wanted %d", what, rc,
          shapedb_errstr(ctx), want);
}

static void hostile_lengths(shapedb_ctx *ctx)
{
    static const struct {
        const char *what;
        const char *bytes;
        size_t n;
    } cases[] = {
        {"array32 of 2^32-1", "\xdd\xff\xff\xff\xff", 5},
        {"map32 of 2^32-1", "\xdf\xff\xff\xff\xff", 5},
        {"array16 of 65535", "\xdc\xff\xff", 3},
        {"bin32 of 4 GiB", "\xc6\xff\xff\xff\xff\x00", 6},
        {"str32 of 4 GiB", "\xdb\xff\xff\xff\xff\x00", 6},
        {"ext32 of 4 GiB", "\xc9\xff\xff\xff\xff\x01\x00", 7},
        {"map with a huge key", "\x81\xdb\x7f\xff\xff\xff", 6},
        {"reserved byte 0xc1", "\xc1", 1},
        {"nil", "\xc0", 1},
        {"an integer", "\x05", 1},
        {"trailing bytes", "\x80\x80", 2},
        {"empty", "", 0},
        {"fixmap truncated", "\x85\xa1x", 3},
        {"float64 truncated", "\xcb\x00\x00", 3},
    };
    size_t i;
    for (i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        uint8_t *copy = malloc(cases[i].n ? cases[i].n : 1);
        memcpy(copy, cases[i].bytes, cases[i].n);
        expect_fail(ctx, cases[i].what, copy, cases[i].n, 0);
        free(copy);
    }
    /* 100000 nested arrays: the walker passes it (each level is one byte),
     * msgpack-c's fixed stack refuses it. */
    {
        size_t n = 100001, k;
        uint8_t *deep = malloc(n);
        for (k = 0; k + 1 < n; k++)
            deep[k] = 0x91;
        deep[n - 1] = 0xc0;
        expect_fail(ctx, "deeply nested arrays", deep, n, SHAPEDB_ERR_ENCODING);
        free(deep);
    }
    /* A million-element array of nils exceeds max_objects. */
    {
        size_t n = 5 + 2000000, k;
        uint8_t *big = malloc(n);
        big[0] = 0xdd;
        big[1] = 0x00; big[2] = 0x1e; big[3] = 0x84; big[4] = 0x80; /* 2,000,000 */
        for (k = 5; k < n; k++)
            big[k] = 0xc0;
        expect_fail(ctx, "2e6 objects", big, n, SHAPEDB_ERR_LIMIT);
        free(big);
    }
}

/* ---- structured mutations of a valid descriptor ---- */

typedef void (*mutator)(msgpack_object *root, msgpack_zone *z);

static msgpack_object *get(msgpack_object *map, const char *key)
{
    return (msgpack_object *)sdb_map_get(map, key, NULL);
}

static msgpack_object *frame0(msgpack_object *root)
{
    return &get(root, "frames")->via.array.ptr[0];
}

static msgpack_object mk_str(const char *s)
{
    msgpack_object o;
    o.type = MSGPACK_OBJECT_STR;
    o.via.str.ptr = s;
    o.via.str.size = (uint32_t)strlen(s);
    return o;
}

static msgpack_object mk_int(int64_t v)
{
    msgpack_object o;
    if (v >= 0) {
        o.type = MSGPACK_OBJECT_POSITIVE_INTEGER;
        o.via.u64 = (uint64_t)v;
    } else {
        o.type = MSGPACK_OBJECT_NEGATIVE_INTEGER;
        o.via.i64 = v;
    }
    return o;
}

static msgpack_object mk_f64(double v)
{
    msgpack_object o;
    o.type = MSGPACK_OBJECT_FLOAT64;
    o.via.f64 = v;
    return o;
}

static void m_grid_str(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "grid") = mk_str("10"); }
static void m_grid_float(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "grid") = mk_f64(10.0); }
static void m_grid_big(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "grid") = mk_int(33); }
static void m_grid_neg(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "grid") = mk_int(-10); }
static void m_protocol(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "protocol") = mk_int(2); }
static void m_kind(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "kind") = mk_str("voxels"); }
static void m_occ(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "occupancy") = mk_int(1); }
static void m_vol_nan(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "volume") = mk_f64(NAN); }
static void m_vol_zero(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "volume") = mk_f64(0.0); }
static void m_scale_inf(msgpack_object *r, msgpack_zone *z) { (void)z; *get(r, "scale") = mk_f64(INFINITY); }
static void m_center_short(msgpack_object *r, msgpack_zone *z) { (void)z; get(r, "center")->via.array.size = 2; }
static void m_center_str(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(r, "center")->via.array.ptr[1] = mk_str("0");
}
static void m_moments_unsorted(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(r, "moments")->via.array.ptr[0] = mk_f64(1e9);
}
static void m_moments_neg(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(r, "moments")->via.array.ptr[0] = mk_f64(-1.0);
}
static void m_frames_map(msgpack_object *r, msgpack_zone *z) { (void)z; get(r, "frames")->type = MSGPACK_OBJECT_MAP; get(r, "frames")->via.map.size = 0; }
static void m_frames_empty(msgpack_object *r, msgpack_zone *z) { (void)z; get(r, "frames")->via.array.size = 0; }
static void m_frames_17(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *f = get(r, "frames");
    msgpack_object *many = msgpack_zone_malloc(z, 17 * sizeof *many);
    int i;
    for (i = 0; i < 17; i++)
        many[i] = f->via.array.ptr[0];
    f->via.array.ptr = many;
    f->via.array.size = 17;
}
static void m_frame_not_map(msgpack_object *r, msgpack_zone *z) { (void)z; *frame0(r) = mk_int(0); }
static void m_no_T(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(frame0(r), "T")[-1] = mk_str("t"); /* rename the key (key precedes value) */
}
static void m_T_dtype(msgpack_object *r, msgpack_zone *z) { (void)z; *get(get(frame0(r), "T"), "dtype") = mk_str("<f4"); }
static void m_T_dtype_bad(msgpack_object *r, msgpack_zone *z) { (void)z; *get(get(frame0(r), "T"), "dtype") = mk_str("float"); }
static void m_T_shape(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(get(frame0(r), "T"), "shape")->via.array.ptr[0] = mk_int(3);
}
static void m_T_shape5(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *s = get(get(frame0(r), "T"), "shape");
    msgpack_object *five = msgpack_zone_malloc(z, 5 * sizeof *five);
    int i;
    for (i = 0; i < 5; i++)
        five[i] = mk_int(4);
    s->via.array.ptr = five;
    s->via.array.size = 5;
}
static void m_T_shape_huge(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *s = get(get(frame0(r), "T"), "shape");
    (void)z;
    s->via.array.ptr[0] = mk_int((int64_t)1 << 39);
    s->via.array.ptr[1] = mk_int((int64_t)1 << 39);
}
static void m_T_shape_neg(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(get(frame0(r), "T"), "shape")->via.array.ptr[0] = mk_int(-4);
}
static void m_T_short(msgpack_object *r, msgpack_zone *z) { (void)z; get(get(frame0(r), "T"), "data")->via.bin.size -= 1; }
static void m_T_data_str(msgpack_object *r, msgpack_zone *z) { (void)z; get(get(frame0(r), "T"), "data")->type = MSGPACK_OBJECT_STR; }
static void m_T_nan(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *d = get(get(frame0(r), "T"), "data");
    char *copy = msgpack_zone_malloc(z, d->via.bin.size);
    memcpy(copy, d->via.bin.ptr, d->via.bin.size);
    sdb_store_f64((uint8_t *)copy + 40, NAN);
    d->via.bin.ptr = copy;
}
/* T[k] += delta (row-major), in frame 0. */
static void t_add(msgpack_object *r, msgpack_zone *z, int k, double delta)
{
    msgpack_object *d = get(get(frame0(r), "T"), "data");
    char *copy = msgpack_zone_malloc(z, d->via.bin.size);
    memcpy(copy, d->via.bin.ptr, d->via.bin.size);
    sdb_store_f64((uint8_t *)copy + 8 * k, sdb_load_f64((const uint8_t *)copy + 8 * k) + delta);
    d->via.bin.ptr = copy;
}
static void m_T_shear(msgpack_object *r, msgpack_zone *z) { t_add(r, z, 1, 1e-3); }
static void m_T_last_row(msgpack_object *r, msgpack_zone *z) { t_add(r, z, 14, 1e-9); }
static void m_T_scale_row(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *d = get(get(frame0(r), "T"), "data");
    char *copy = msgpack_zone_malloc(z, d->via.bin.size);
    int k;
    memcpy(copy, d->via.bin.ptr, d->via.bin.size);
    for (k = 8; k < 11; k++) /* row 2 of the 3x3 block, 0.1 % longer */
        sdb_store_f64((uint8_t *)copy + 8 * k, 1.001 * sdb_load_f64((const uint8_t *)copy + 8 * k));
    d->via.bin.ptr = copy;
}
static void m_T_zero(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *d = get(get(frame0(r), "T"), "data");
    char *copy = msgpack_zone_malloc(z, d->via.bin.size);
    memcpy(copy, d->via.bin.ptr, d->via.bin.size);
    memset(copy, 0, 8 * 11); /* the 3x3 block and the translation */
    d->via.bin.ptr = copy;
}
static void m_T_extra_key(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *t = get(frame0(r), "T");
    msgpack_object_kv *kv = msgpack_zone_malloc(z, 4 * sizeof *kv);
    memcpy(kv, t->via.map.ptr, 3 * sizeof *kv);
    kv[3].key = mk_str("order");
    kv[3].val = mk_str("F");
    t->via.map.ptr = kv;
    t->via.map.size = 4;
}
static void m_bits_missing(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(frame0(r), "bits")[-1] = mk_str("bots");
}
static void m_bits_zero(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *d = get(get(frame0(r), "bits"), "data");
    char *copy = msgpack_zone_malloc(z, d->via.bin.size);
    memset(copy, 0, d->via.bin.size);
    d->via.bin.ptr = copy;
}
static void m_bits_padding(msgpack_object *r, msgpack_zone *z)
{
    /* grid 10: 1000 cells, 125 bytes, no padding -> use a grid whose n^3 % 8 != 0:
     * set grid 9 and give 92 bytes with the last bit set. */
    msgpack_object *b = get(frame0(r), "bits");
    msgpack_object *d = get(b, "data");
    static char copy[92];
    (void)z;
    memset(copy, 0, 92);
    copy[0] = 1;
    copy[91] = (char)0x80;
    d->via.bin.ptr = copy;
    d->via.bin.size = 92;
    get(b, "shape")->via.array.ptr[0] = mk_int(92);
    *get(r, "grid") = mk_int(9);
}
static void m_cent_out(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *d = get(get(frame0(r), "centroids"), "data");
    char *copy = msgpack_zone_malloc(z, d->via.bin.size);
    memcpy(copy, d->via.bin.ptr, d->via.bin.size);
    sdb_store_f64((uint8_t *)copy, 1.5);
    d->via.bin.ptr = copy;
}
static void m_cent_count(msgpack_object *r, msgpack_zone *z)
{
    msgpack_object *c = get(frame0(r), "centroids");
    (void)z;
    get(c, "shape")->via.array.ptr[0].via.u64 -= 1;
    get(c, "data")->via.bin.size -= 24;
}
static void m_dup_key(msgpack_object *r, msgpack_zone *z)
{
    (void)z;
    get(r, "volume")[-1] = mk_str("grid"); /* "grid" twice */
}
static void m_flags_list(msgpack_object *r, msgpack_zone *z) { (void)z; get(r, "flags")->type = MSGPACK_OBJECT_ARRAY; get(r, "flags")->via.array.size = 0; }
static void m_nested_garbage(msgpack_object *r, msgpack_zone *z)
{
    /* frames[0].T = [[[[...]]]] 20 levels */
    msgpack_object *o = get(frame0(r), "T");
    int i;
    for (i = 0; i < 20; i++) {
        msgpack_object *inner = msgpack_zone_malloc(z, sizeof *inner);
        *inner = mk_int(i);
        o->type = MSGPACK_OBJECT_ARRAY;
        o->via.array.size = 1;
        o->via.array.ptr = inner;
        o = inner;
    }
}

static void structured(shapedb_ctx *ctx, const uint8_t *b, size_t n)
{
    static const struct {
        const char *what;
        mutator fn;
        int want;
    } cases[] = {
        {"grid as str", m_grid_str, SHAPEDB_ERR_DESCRIPTOR},
        {"grid as float", m_grid_float, SHAPEDB_ERR_DESCRIPTOR},
        {"grid 33", m_grid_big, SHAPEDB_ERR_DESCRIPTOR},
        {"grid -10", m_grid_neg, SHAPEDB_ERR_DESCRIPTOR},
        {"protocol 2", m_protocol, SHAPEDB_ERR_DESCRIPTOR},
        {"unknown kind", m_kind, SHAPEDB_ERR_DESCRIPTOR},
        {"occupancy as int", m_occ, SHAPEDB_ERR_DESCRIPTOR},
        {"volume NaN", m_vol_nan, SHAPEDB_ERR_DESCRIPTOR},
        {"volume 0", m_vol_zero, SHAPEDB_ERR_DESCRIPTOR},
        {"scale inf", m_scale_inf, SHAPEDB_ERR_DESCRIPTOR},
        {"center of 2", m_center_short, 0},
        {"center with a str", m_center_str, SHAPEDB_ERR_DESCRIPTOR},
        {"moments unsorted", m_moments_unsorted, SHAPEDB_ERR_DESCRIPTOR},
        {"moments negative", m_moments_neg, SHAPEDB_ERR_DESCRIPTOR},
        {"frames as map", m_frames_map, SHAPEDB_ERR_DESCRIPTOR},
        {"frames empty", m_frames_empty, 0},
        {"17 frames", m_frames_17, SHAPEDB_ERR_DESCRIPTOR},
        {"frame not a map", m_frame_not_map, SHAPEDB_ERR_DESCRIPTOR},
        {"frame without T", m_no_T, SHAPEDB_ERR_DESCRIPTOR},
        {"T as <f4", m_T_dtype, SHAPEDB_ERR_ENCODING},
        {"T unknown dtype", m_T_dtype_bad, SHAPEDB_ERR_ENCODING},
        {"T shape (3, 4)", m_T_shape, SHAPEDB_ERR_ENCODING},
        {"T 5 dimensions", m_T_shape5, SHAPEDB_ERR_ENCODING},
        {"T shape 2^39 x 2^39", m_T_shape_huge, SHAPEDB_ERR_ENCODING},
        {"T negative dimension", m_T_shape_neg, SHAPEDB_ERR_ENCODING},
        {"T data short", m_T_short, 0},
        {"T data as str", m_T_data_str, SHAPEDB_ERR_ENCODING},
        {"T with NaN", m_T_nan, SHAPEDB_ERR_DESCRIPTOR},
        {"T sheared", m_T_shear, SHAPEDB_ERR_DESCRIPTOR},
        {"T last row not 0 0 0 1", m_T_last_row, SHAPEDB_ERR_DESCRIPTOR},
        {"T scaled along one row", m_T_scale_row, SHAPEDB_ERR_DESCRIPTOR},
        {"T 3x3 block zero", m_T_zero, SHAPEDB_ERR_DESCRIPTOR},
        {"T extra key", m_T_extra_key, SHAPEDB_ERR_ENCODING},
        {"bits missing", m_bits_missing, SHAPEDB_ERR_DESCRIPTOR},
        {"bits empty", m_bits_zero, SHAPEDB_ERR_DESCRIPTOR},
        {"bits padding set", m_bits_padding, SHAPEDB_ERR_DESCRIPTOR},
        {"centroid 1.5", m_cent_out, SHAPEDB_ERR_DESCRIPTOR},
        {"centroid count", m_cent_count, SHAPEDB_ERR_ENCODING},
        {"duplicate key", m_dup_key, SHAPEDB_ERR_DESCRIPTOR},
        {"flags as list", m_flags_list, SHAPEDB_ERR_DESCRIPTOR},
        {"nested garbage", m_nested_garbage, SHAPEDB_ERR_ENCODING},
    };
    size_t i;
    for (i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        msgpack_unpacked u;
        msgpack_sbuffer sb;
        msgpack_packer pk;
        CHECK(sdb_unpack(ctx, b, n, &u) == SHAPEDB_OK, "unpack");
        cases[i].fn(&u.data, u.zone);
        msgpack_sbuffer_init(&sb);
        msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
        msgpack_pack_object(&pk, u.data);
        expect_fail(ctx, cases[i].what, (const uint8_t *)sb.data, sb.size, cases[i].want);
        msgpack_sbuffer_destroy(&sb);
        msgpack_unpacked_destroy(&u);
    }
    fprintf(stderr, "structured: %zu hostile descriptors, all rejected\n", sizeof cases / sizeof cases[0]);
}

/* Typed-array views of a blob. */
static void blob_views(shapedb_ctx *ctx)
{
    msgpack_sbuffer sb;
    msgpack_packer pk;
    shapedb_array_view v;
    double f[6], x;
    int64_t iv[6];
    static const double freqs[3] = {110.5, 220.25, 880.0};
    uint64_t shape[2] = {3, 0};
    msgpack_sbuffer_init(&sb);
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 4);
    sdb_pack_str(&pk, "mass");
    msgpack_pack_double(&pk, 2.5);
    sdb_pack_str(&pk, "modal");
    msgpack_pack_map(&pk, 2);
    sdb_pack_str(&pk, "frequencies");
    sdb_pack_array_f64(&pk, freqs, 3, shape, 1);
    sdb_pack_str(&pk, "count");
    msgpack_pack_int(&pk, 3);
    sdb_pack_str(&pk, "pieces");
    msgpack_pack_array(&pk, 2);
    msgpack_pack_nil(&pk);
    msgpack_pack_map(&pk, 1);
    sdb_pack_str(&pk, "vertices");
    sdb_pack_array_f64(&pk, freqs, 3, shape, 1);
    sdb_pack_str(&pk, "ids");
    {
        static const int64_t ids[6] = {1, -2, 3, 4, 5, 6};
        uint64_t s2[2] = {2, 3};
        sdb_pack_array_i64(&pk, ids, 6, s2, 2);
    }
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "modal.frequencies", &v) == SHAPEDB_OK, "view: %s",
          shapedb_errstr(ctx));
    CHECK(v.dtype == SHAPEDB_F8 && v.ndim == 1 && v.shape[0] == 3 && v.count == 3 && v.nbytes == 24, "view fields");
    CHECK(v.data >= (const uint8_t *)sb.data && v.data + v.nbytes <= (const uint8_t *)sb.data + sb.size,
          "the view points into the blob");
    CHECK(shapedb_array_to_f64(&v, f, 6) == SHAPEDB_OK && f[0] == 110.5 && f[2] == 880.0, "f64 values");
    CHECK(shapedb_array_to_f64(&v, f, 2) == SHAPEDB_ERR_ARG, "too small a destination");
    CHECK(shapedb_array_to_i64(&v, iv, 6) == SHAPEDB_ERR_ARG, "no float->int conversion");
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "ids", &v) == SHAPEDB_OK && v.ndim == 2
              && v.shape[1] == 3,
          "ids view");
    CHECK(shapedb_array_to_i64(&v, iv, 6) == SHAPEDB_OK && iv[1] == -2 && iv[5] == 6, "i64 values");
    CHECK(shapedb_blob_number(ctx, (uint8_t *)sb.data, sb.size, "mass", &x) == SHAPEDB_OK && x == 2.5, "number");
    CHECK(shapedb_blob_number(ctx, (uint8_t *)sb.data, sb.size, "ids.0", &x) == SHAPEDB_ERR_NOT_FOUND,
          "an index into a map");
    CHECK(shapedb_blob_number(ctx, (uint8_t *)sb.data, sb.size, "modal.count", &x) == SHAPEDB_OK && x == 3, "int");
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "pieces.1.vertices", &v) == SHAPEDB_OK
              && v.count == 3,
          "list index: %s", shapedb_errstr(ctx));
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "pieces.2.vertices", &v) == SHAPEDB_ERR_NOT_FOUND,
          "list index out of range");
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "modal.missing", &v) == SHAPEDB_ERR_NOT_FOUND,
          "missing key");
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "mass", &v) == SHAPEDB_ERR_ENCODING,
          "a number is not an array");
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size, "mass.x", &v) == SHAPEDB_ERR_NOT_FOUND,
          "path through a number");
    CHECK(shapedb_blob_array(ctx, (uint8_t *)sb.data, sb.size - 1, "mass", &v) == SHAPEDB_ERR_ENCODING,
          "truncated blob");
    msgpack_sbuffer_destroy(&sb);
}

int main(int argc, char **argv)
{
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    size_t n;
    uint8_t *b;
    round_trips(ctx, argc > 1 ? argv[1] : ".");
    b = sample_encoding(ctx, &n, 1);
    truncations(ctx, b, n);
    mutations(ctx, b, n, 20000);
    shapedb_free(b);
    b = sample_encoding(ctx, &n, 0);
    mutations(ctx, b, n, 2000);
    hostile_lengths(ctx);
    structured(ctx, b, n);
    random_bytes(ctx, 20000);
    blob_views(ctx);
    shapedb_free(b);
    shapedb_ctx_free(ctx);
    return tu_finish("test_wire");
}
