/* The wire form of a descriptor, msgpack (docs/descriptors.md section 5;
 * shapedb/wire.py: descriptor_to_wire / descriptor_from_wire). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "frames.h"
#include "grid.h"
#include "mpk.h"
#include "wire.h"
#include "tolerances.h"

static void sdb_pack_descriptor(msgpack_packer *pk, const shapedb_descriptor *d)
{
    static const uint64_t T_SHAPE[2] = {4, 4}, J_SHAPE[2] = {3, 3};
    size_t i;
    int r;
    msgpack_pack_map(pk, 10 + (d->has_inertia != 0) + (d->has_genus != 0));
    sdb_pack_str(pk, "protocol");
    msgpack_pack_int(pk, SHAPEDB_PROTOCOL);
    sdb_pack_str(pk, "kind");
    sdb_pack_str(pk, shapedb_kind_name(d->kind));
    sdb_pack_str(pk, "grid");
    msgpack_pack_int(pk, d->grid);
    sdb_pack_str(pk, "occupancy");
    sdb_pack_str(pk, shapedb_occupancy_name(d->occupancy));
    sdb_pack_str(pk, "volume");
    msgpack_pack_double(pk, d->volume);
    sdb_pack_str(pk, "center");
    msgpack_pack_array(pk, 3);
    for (r = 0; r < 3; r++)
        msgpack_pack_double(pk, d->center[r]);
    sdb_pack_str(pk, "scale");
    msgpack_pack_double(pk, d->scale);
    sdb_pack_str(pk, "moments");
    msgpack_pack_array(pk, 3);
    for (r = 0; r < 3; r++)
        msgpack_pack_double(pk, d->moments[r]);
    if (d->has_inertia) {
        sdb_pack_str(pk, "inertia");
        sdb_pack_array_f64(pk, d->inertia, 9, J_SHAPE, 2);
    }
    if (d->has_genus) {
        sdb_pack_str(pk, "genus");
        msgpack_pack_int64(pk, d->genus);
    }
    sdb_pack_str(pk, "flags");
    msgpack_pack_map(pk, 4);
    sdb_pack_str(pk, "closed");
    if (d->closed) msgpack_pack_true(pk); else msgpack_pack_false(pk);
    sdb_pack_str(pk, "hull_fallback");
    if (d->hull_fallback) msgpack_pack_true(pk); else msgpack_pack_false(pk);
    sdb_pack_str(pk, "inverted");
    if (d->inverted) msgpack_pack_true(pk); else msgpack_pack_false(pk);
    sdb_pack_str(pk, "degenerate");
    sdb_pack_str(pk, shapedb_degenerate_name(d->degenerate));
    sdb_pack_str(pk, "frames");
    msgpack_pack_array(pk, d->n_frames);
    for (i = 0; i < d->n_frames; i++) {
        const shapedb_frame *f = &d->frames[i];
        int n = 1 + (d->kind != SHAPEDB_MOMENT) + (d->kind == SHAPEDB_IMPROVED_VOXEL);
        msgpack_pack_map(pk, (size_t)n);
        sdb_pack_str(pk, "T");
        sdb_pack_array_f64(pk, f->T, 16, T_SHAPE, 2);
        if (d->kind != SHAPEDB_MOMENT) {
            sdb_pack_str(pk, "bits");
            sdb_pack_array_u8(pk, f->bits, shapedb_grid_bytes(d->grid));
        }
        if (d->kind == SHAPEDB_IMPROVED_VOXEL) {
            uint64_t shape[2];
            shape[0] = f->n_occupied;
            shape[1] = 3;
            sdb_pack_str(pk, "centroids");
            sdb_pack_array_f64(pk, f->centroids, 3 * f->n_occupied, shape, 2);
        }
    }
}

/* Checks that a descriptor struct handed to encode is self-consistent. */
static int check_descriptor(shapedb_ctx *ctx, const shapedb_descriptor *d)
{
    size_t i;
    if (!shapedb_kind_name(d->kind) || !shapedb_occupancy_name(d->occupancy)
        || !shapedb_degenerate_name(d->degenerate))
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: unknown kind, occupancy or degeneracy");
    if (d->grid < GRID_MIN || d->grid > GRID_MAX)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: grid %d out of [%d, %d]", d->grid, GRID_MIN, GRID_MAX);
    if (d->n_frames < 1 || d->n_frames > MAX_FRAMES || !d->frames)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: needs 1 to %d frames", MAX_FRAMES);
    if (d->has_genus && (d->genus < 0 || d->genus > GENUS_MAX))
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: genus %lld out of [0, %lld]", (long long)d->genus,
                         (long long)GENUS_MAX);
    if (d->has_inertia) {
        for (i = 0; i < 9; i++)
            if (!isfinite(d->inertia[i]))
                return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: inertia holds NaN or infinite values");
        if (d->inertia[1] != d->inertia[3] || d->inertia[2] != d->inertia[6] || d->inertia[5] != d->inertia[7])
            return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: inertia must be symmetric");
    }
    for (i = 0; i < d->n_frames; i++) {
        const shapedb_frame *f = &d->frames[i];
        if (d->kind != SHAPEDB_MOMENT && !f->bits)
            return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: frame %zu has no bits", i);
        if (d->kind == SHAPEDB_IMPROVED_VOXEL
            && (!f->centroids || f->n_occupied != sdb_popcount(f->bits, shapedb_grid_bytes(d->grid))))
            return sdb_error(ctx, SHAPEDB_ERR_ARG, "descriptor: frame %zu centroids do not match its bits", i);
    }
    return SHAPEDB_OK;
}

int shapedb_descriptor_encode(shapedb_ctx *ctx, const shapedb_descriptor *d, uint8_t **buf, size_t *len)
{
    sdb_out o;
    msgpack_packer pk;
    int rc;
    if (!buf || !len)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_descriptor_encode: NULL output");
    *buf = NULL;
    *len = 0;
    if (!d)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_descriptor_encode: NULL descriptor");
    rc = check_descriptor(ctx, d);
    if (rc != SHAPEDB_OK)
        return rc;
    sdb_out_init(&o, &pk);
    sdb_pack_descriptor(&pk, d);
    rc = sdb_out_finish(ctx, &o, buf, len);
    if (rc == SHAPEDB_OK)
        sdb_ok(ctx);
    return rc;
}

/* ---- decoding ---- */

#define DERR(...) sdb_error(ctx, SHAPEDB_ERR_DESCRIPTOR, __VA_ARGS__)

static const msgpack_object *field(shapedb_ctx *ctx, const msgpack_object *map, const char *key, int *rc)
{
    int dup;
    const msgpack_object *o = sdb_map_get(map, key, &dup);
    if (dup)
        *rc = DERR("key %s occurs twice", key);
    return o;
}

/* The admissible closed range of each number of a descriptor (docs/descriptors.md,
 * section 5; shapedb/wire.py VOLUME_RANGE, SCALE_RANGE, CENTER_RANGE, MOMENT_RANGE,
 * FRAME_ORIGIN_MAX), computed with the same IEEE operations as the SDK. */
typedef struct {
    double volume[2], scale[2], center[2], moment[2], frame_origin_max;
} wire_ranges;

static void ranges_of(wire_ranges *r)
{
    int i;
    r->volume[0] = VOLUME_MIN_REL * pow(EXTENT_MIN, 3.0);
    r->volume[1] = pow(2.0 * COORD_MAX, 3.0);
    for (i = 0; i < 2; i++)
        r->scale[i] = 1.0 / pow(r->volume[i], -1.0 / 3.0);
    r->center[0] = -COORD_MAX;
    r->center[1] = COORD_MAX;
    r->moment[0] = 0.0;
    r->moment[1] = pow(VOLUME_MIN_REL, -2.0 / 3.0);
    r->frame_origin_max = pow(3.0, 0.5) * COORD_MAX * (1.0 + SIMILARITY_TOL);
}

/* A number (integer or float) within the closed range [lo, hi]; NaN fails. */
static int number(shapedb_ctx *ctx, const msgpack_object *o, const char *key, const double range[2], double *out)
{
    if (!o || sdb_as_double(o, out) != 0 || !(range[0] <= *out && *out <= range[1]))
        return DERR("%s must be a number in [%.17g, %.17g]", key, range[0], range[1]);
    return SHAPEDB_OK;
}

static int vector3(shapedb_ctx *ctx, const msgpack_object *o, const char *key, const double range[2], double out[3])
{
    uint32_t i;
    if (!o || o->type != MSGPACK_OBJECT_ARRAY || o->via.array.size != 3)
        return DERR("%s must be a list of 3 numbers", key);
    for (i = 0; i < 3; i++)
        if (number(ctx, &o->via.array.ptr[i], key, range, &out[i]) != SHAPEDB_OK)
            return SHAPEDB_ERR_DESCRIPTOR;
    return SHAPEDB_OK;
}

/* A frame's T scales by 1 / scale (its rows' squared norm s2 times scale^2 within
 * SIMILARITY_TOL of 1) and moves the origin within frame_origin_max / scale
 * (shapedb/wire.py _frame_in_range: the same operations). */
static int frame_in_range(shapedb_ctx *ctx, const double T[16], double scale, double origin_max, const char *name)
{
    const double s2 = (T[0] * T[0] + T[1] * T[1]) + T[2] * T[2];
    const double e = s2 * (scale * scale);
    double b = fabs(T[3]);
    if (fabs(T[7]) > b)
        b = fabs(T[7]);
    if (fabs(T[11]) > b)
        b = fabs(T[11]);
    if (!(fabs(e - 1.0) <= SIMILARITY_TOL))
        return DERR("%s must scale by 1 / scale: the squared norm of its rows times scale^2 is %.17g, "
                    "not 1 within SIMILARITY_TOL", name, e);
    if (!(b * scale <= origin_max))
        return DERR("%s moves the origin beyond sqrt(3) COORD_MAX / scale", name);
    return SHAPEDB_OK;
}

static int name_of(const msgpack_object *o, const char *const *names, int n)
{
    int i;
    if (!o || o->type != MSGPACK_OBJECT_STR)
        return -1;
    for (i = 0; i < n; i++)
        if (sdb_str_eq(o, names[i]))
            return i;
    return -1;
}

static const char *const KINDS[] = {"moment", "voxel", "improved_voxel"};
static const char *const OCCS[] = {"surface", "nodes"};
static const char *const DEGENS[] = {"none", "xy", "yz", "xyz"};

static int decode_frame(shapedb_ctx *ctx, const msgpack_object *fo, size_t i, shapedb_descriptor *d,
                        const wire_ranges *r)
{
    static const int64_t T_SHAPE[2] = {4, 4};
    shapedb_frame *fr = &d->frames[i];
    const msgpack_object *t, *b, *c;
    shapedb_array_view v;
    char name[48];
    size_t k, nb = shapedb_grid_bytes(d->grid), ncell = (size_t)d->grid * d->grid * d->grid;
    int rc = SHAPEDB_OK;
    if (fo->type != MSGPACK_OBJECT_MAP || !(t = field(ctx, fo, "T", &rc)))
        return DERR("frames[%zu] must be an object with T", i);
    if (rc != SHAPEDB_OK)
        return rc;
    snprintf(name, sizeof name, "frames[%zu].T", i);
    if ((rc = sdb_decode_array(ctx, SHAPEDB_ERR_ENCODING, t, name, SHAPEDB_F8, 2, T_SHAPE, &v)) != SHAPEDB_OK)
        return rc;
    for (k = 0; k < 16; k++) {
        fr->T[k] = sdb_load_f64(v.data + 8 * k);
        if (!isfinite(fr->T[k]))
            return DERR("%s holds NaN or infinite values", name);
    }
    if (!sdb_is_similarity(fr->T))
        return DERR("%s is not a similarity: the rows of its 3x3 block must be orthogonal and of equal nonzero "
                    "norm, its last row 0 0 0 1", name);
    if ((rc = frame_in_range(ctx, fr->T, d->scale, r->frame_origin_max, name)) != SHAPEDB_OK)
        return rc;
    if (d->kind == SHAPEDB_MOMENT)
        return SHAPEDB_OK;
    snprintf(name, sizeof name, "frames[%zu].bits", i);
    if (!(b = field(ctx, fo, "bits", &rc)))
        return DERR("%s is required for kind %s", name, KINDS[d->kind]);
    if (rc != SHAPEDB_OK)
        return rc;
    {
        int64_t want[1];
        want[0] = (int64_t)nb;
        if ((rc = sdb_decode_array(ctx, SHAPEDB_ERR_ENCODING, b, name, SHAPEDB_U1, 1, want, &v)) != SHAPEDB_OK)
            return rc;
    }
    if (!(fr->bits = malloc(nb)))
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    memcpy(fr->bits, v.data, nb);
    if (ncell % 8 && (fr->bits[nb - 1] >> (ncell % 8)))
        return DERR("%s has padding bits set", name);
    fr->n_occupied = sdb_popcount(fr->bits, nb);
    if (fr->n_occupied == 0)
        return DERR("%s has no occupied cell", name);
    if (d->kind != SHAPEDB_IMPROVED_VOXEL)
        return SHAPEDB_OK;
    snprintf(name, sizeof name, "frames[%zu].centroids", i);
    if (!(c = field(ctx, fo, "centroids", &rc)))
        return DERR("%s is required for kind improved_voxel", name);
    if (rc != SHAPEDB_OK)
        return rc;
    {
        int64_t want[2];
        want[0] = (int64_t)fr->n_occupied;
        want[1] = 3;
        if ((rc = sdb_decode_array(ctx, SHAPEDB_ERR_ENCODING, c, name, SHAPEDB_F8, 2, want, &v)) != SHAPEDB_OK)
            return rc;
    }
    if (!(fr->centroids = malloc(3 * fr->n_occupied * sizeof(double))))
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    for (k = 0; k < 3 * fr->n_occupied; k++) {
        double x = sdb_load_f64(v.data + 8 * k);
        if (!isfinite(x))
            return DERR("%s holds NaN or infinite values", name);
        if (x < 0 || x > 1)
            return DERR("%s must lie in [0, 1]", name);
        fr->centroids[k] = x;
    }
    return SHAPEDB_OK;
}

/* Decode a descriptor object (already unpacked); used by the API layer too. */
int sdb_descriptor_from_object(shapedb_ctx *ctx, const msgpack_object *o, shapedb_descriptor **out)
{
    const msgpack_object *x, *frames;
    shapedb_descriptor *d;
    int64_t iv;
    int rc = SHAPEDB_OK, k;
    uint32_t i;
    wire_ranges r;

    *out = NULL;
    ranges_of(&r);
    if (o->type != MSGPACK_OBJECT_MAP)
        return DERR("a descriptor must be an object");
    if (!(d = calloc(1, sizeof *d)))
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    x = field(ctx, o, "protocol", &rc);
    if (rc) goto fail;
    if (!x || sdb_as_int64(x, &iv) != 0 || iv != SHAPEDB_PROTOCOL) {
        rc = DERR("protocol must be %d", SHAPEDB_PROTOCOL);
        goto fail;
    }
    x = field(ctx, o, "kind", &rc);
    if (rc) goto fail;
    if ((k = name_of(x, KINDS, 3)) < 0) {
        rc = DERR("kind must be one of moment, voxel, improved_voxel");
        goto fail;
    }
    d->kind = (shapedb_kind)k;
    x = field(ctx, o, "occupancy", &rc);
    if (rc) goto fail;
    if ((k = x ? name_of(x, OCCS, 2) : 0) < 0) {
        rc = DERR("occupancy must be one of surface, nodes");
        goto fail;
    }
    d->occupancy = (shapedb_occupancy)k;
    x = field(ctx, o, "grid", &rc);
    if (rc) goto fail;
    if (!x || sdb_as_int64(x, &iv) != 0 || iv < GRID_MIN || iv > GRID_MAX) {
        rc = DERR("grid must be an integer in [%d, %d]", GRID_MIN, GRID_MAX);
        goto fail;
    }
    d->grid = (int)iv;
    x = field(ctx, o, "volume", &rc);
    if (rc || (rc = number(ctx, x, "volume", r.volume, &d->volume))) goto fail;
    x = field(ctx, o, "scale", &rc);
    if (rc || (rc = number(ctx, x, "scale", r.scale, &d->scale))) goto fail;
    x = field(ctx, o, "center", &rc);
    if (rc || (rc = vector3(ctx, x, "center", r.center, d->center))) goto fail;
    x = field(ctx, o, "moments", &rc);
    if (rc || (rc = vector3(ctx, x, "moments", r.moment, d->moments))) goto fail;
    if (d->moments[1] < d->moments[0] || d->moments[2] < d->moments[1]) {
        rc = DERR("moments must be sorted ascending");
        goto fail;
    }
    x = field(ctx, o, "inertia", &rc);
    if (rc) goto fail;
    if (x) {
        static const int64_t J_SHAPE[2] = {3, 3};
        shapedb_array_view v;
        if ((rc = sdb_decode_array(ctx, SHAPEDB_ERR_ENCODING, x, "inertia", SHAPEDB_F8, 2, J_SHAPE, &v)) != SHAPEDB_OK)
            goto fail;
        for (i = 0; i < 9; i++) {
            d->inertia[i] = sdb_load_f64(v.data + 8 * i);
            if (!isfinite(d->inertia[i])) {
                rc = DERR("inertia holds NaN or infinite values");
                goto fail;
            }
        }
        if (d->inertia[1] != d->inertia[3] || d->inertia[2] != d->inertia[6] || d->inertia[5] != d->inertia[7]) {
            rc = DERR("inertia must be a symmetric (3, 3) tensor");
            goto fail;
        }
        d->has_inertia = 1;
    }
    x = field(ctx, o, "genus", &rc);
    if (rc) goto fail;
    if (x) {
        if (x->type != MSGPACK_OBJECT_POSITIVE_INTEGER || x->via.u64 > (uint64_t)GENUS_MAX) {
            rc = DERR("genus must be an integer in [0, %lld] (omit it when unknown)", (long long)GENUS_MAX);
            goto fail;
        }
        d->genus = (int64_t)x->via.u64;
        d->has_genus = 1;
    }
    frames = field(ctx, o, "frames", &rc);
    if (rc) goto fail;
    if (!frames || frames->type != MSGPACK_OBJECT_ARRAY || frames->via.array.size < 1
        || frames->via.array.size > MAX_FRAMES) {
        rc = DERR("frames must be a list of 1 to %d frames", MAX_FRAMES);
        goto fail;
    }
    if (!(d->frames = calloc(frames->via.array.size, sizeof *d->frames))) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        goto fail;
    }
    d->n_frames = frames->via.array.size;
    for (i = 0; i < frames->via.array.size; i++)
        if ((rc = decode_frame(ctx, &frames->via.array.ptr[i], i, d, &r)) != SHAPEDB_OK)
            goto fail;
    x = field(ctx, o, "flags", &rc);
    if (rc) goto fail;
    if (x) {
        const msgpack_object *y;
        if (x->type != MSGPACK_OBJECT_MAP) {
            rc = DERR("flags must be an object");
            goto fail;
        }
        /* Known flags are read when well-typed; other keys are ignored. */
        if ((y = sdb_map_get(x, "closed", NULL)) && y->type == MSGPACK_OBJECT_BOOLEAN)
            d->closed = y->via.boolean;
        if ((y = sdb_map_get(x, "hull_fallback", NULL)) && y->type == MSGPACK_OBJECT_BOOLEAN)
            d->hull_fallback = y->via.boolean;
        if ((y = sdb_map_get(x, "inverted", NULL)) && y->type == MSGPACK_OBJECT_BOOLEAN)
            d->inverted = y->via.boolean;
        if ((y = sdb_map_get(x, "degenerate", NULL)) && (k = name_of(y, DEGENS, 4)) >= 0)
            d->degenerate = (shapedb_degenerate)k;
    }
    *out = d;
    return SHAPEDB_OK;
fail:
    shapedb_descriptor_free(d);
    return rc;
}

int shapedb_descriptor_decode(shapedb_ctx *ctx, const uint8_t *buf, size_t len, shapedb_descriptor **out)
{
    msgpack_unpacked u;
    int rc;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_descriptor_decode: out is NULL");
    *out = NULL;
    rc = sdb_unpack(ctx, buf, len, &u);
    if (rc == SHAPEDB_OK)
        rc = sdb_descriptor_from_object(ctx, &u.data, out);
    msgpack_unpacked_destroy(&u);
    if (rc == SHAPEDB_OK)
        sdb_ok(ctx);
    return rc;
}
