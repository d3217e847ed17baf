/* Bounded msgpack decoding on top of msgpack-c, typed arrays, packing helpers.
 *
 * msgpack-c allocates an array's or map's element storage from its declared
 * length before reading the elements, so a 5-byte message declaring 2^32
 * elements asks for ~100 GiB. sdb_unpack therefore walks the headers first:
 * every declared length must fit in the bytes that remain (each element needs
 * at least one byte), the object must end exactly at the end of the buffer,
 * and the number of objects is capped (limits.max_objects). Only then does
 * msgpack-c build the object tree, whose size is then bounded by the input. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "mpk.h"

static uint64_t be(const uint8_t *p, int n)
{
    uint64_t x = 0;
    int i;
    for (i = 0; i < n; i++)
        x = (x << 8) | p[i];
    return x;
}

/* Header walk: 0 when buf[0..len) is exactly one well-formed object. */
static int walk(shapedb_ctx *ctx, const uint8_t *buf, size_t len)
{
    const size_t max_objects = sdb_limits(ctx)->max_objects;
    size_t off = 0, objects = 0;
    uint64_t pending = 1;
    while (pending > 0) {
        uint8_t b;
        uint64_t skip = 0, children = 0;
        int lenbytes = 0;
        if (off >= len)
            return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: truncated at byte %zu", off);
        b = buf[off++];
        if (b <= 0x7f || b >= 0xe0 || b == 0xc0 || b == 0xc2 || b == 0xc3) {
            /* fixint, nil, bool */
        } else if (b <= 0x8f) {
            children = 2u * (uint64_t)(b & 0x0f);
        } else if (b <= 0x9f) {
            children = b & 0x0f;
        } else if (b <= 0xbf) {
            skip = b & 0x1f;
        } else {
            switch (b) {
            case 0xc4: case 0xd9: lenbytes = 1; break;
            case 0xc5: case 0xda: lenbytes = 2; break;
            case 0xc6: case 0xdb: lenbytes = 4; break;
            case 0xc7: lenbytes = 1; skip = 1; break; /* ext: + type byte */
            case 0xc8: lenbytes = 2; skip = 1; break;
            case 0xc9: lenbytes = 4; skip = 1; break;
            case 0xca: skip = 4; break;
            case 0xcb: skip = 8; break;
            case 0xcc: case 0xd0: skip = 1; break;
            case 0xcd: case 0xd1: skip = 2; break;
            case 0xce: case 0xd2: skip = 4; break;
            case 0xcf: case 0xd3: skip = 8; break;
            case 0xd4: skip = 2; break;
            case 0xd5: skip = 3; break;
            case 0xd6: skip = 5; break;
            case 0xd7: skip = 9; break;
            case 0xd8: skip = 17; break;
            case 0xdc: case 0xdd: case 0xde: case 0xdf: {
                int n = (b == 0xdc || b == 0xde) ? 2 : 4;
                if (len - off < (size_t)n)
                    return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: truncated at byte %zu", off);
                children = be(buf + off, n);
                if (b >= 0xde)
                    children *= 2;
                off += (size_t)n;
                break;
            }
            default: /* 0xc1 */
                return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: invalid byte 0x%02x at %zu", b, off - 1);
            }
        }
        if (lenbytes) {
            if (len - off < (size_t)lenbytes)
                return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: truncated at byte %zu", off);
            skip += be(buf + off, lenbytes);
            off += (size_t)lenbytes;
        }
        if (skip > len - off)
            return sdb_error(ctx, SHAPEDB_ERR_ENCODING,
                             "msgpack: a value at byte %zu declares %llu bytes, %zu remain", off,
                             (unsigned long long)skip, len - off);
        off += (size_t)skip;
        pending = pending - 1 + children;
        if (pending > len - off)
            return sdb_error(ctx, SHAPEDB_ERR_ENCODING,
                             "msgpack: %llu elements declared, only %zu bytes remain",
                             (unsigned long long)pending, len - off);
        if (++objects > max_objects)
            return sdb_error(ctx, SHAPEDB_ERR_LIMIT, "msgpack: more than %zu objects (max_objects)", max_objects);
    }
    if (off != len)
        return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: %zu trailing bytes after the object", len - off);
    return SHAPEDB_OK;
}

int sdb_unpack(shapedb_ctx *ctx, const uint8_t *buf, size_t len, msgpack_unpacked *out)
{
    size_t off = 0;
    int rc;
    msgpack_unpacked_init(out);
    if (!buf || len == 0)
        return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: empty input");
    rc = walk(ctx, buf, len);
    if (rc != SHAPEDB_OK)
        return rc;
    rc = msgpack_unpack_next(out, (const char *)buf, len, &off);
    if (rc != MSGPACK_UNPACK_SUCCESS || off != len) {
        msgpack_unpacked_destroy(out);
        msgpack_unpacked_init(out);
        return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "msgpack: malformed input (%s)",
                         rc == MSGPACK_UNPACK_NOMEM_ERROR ? "nested too deeply or out of memory" : "parse error");
    }
    return SHAPEDB_OK;
}

int sdb_str_eq(const msgpack_object *o, const char *s)
{
    size_t n = strlen(s);
    return o->type == MSGPACK_OBJECT_STR && o->via.str.size == n && memcmp(o->via.str.ptr, s, n) == 0;
}

const msgpack_object *sdb_map_get(const msgpack_object *map, const char *key, int *dup)
{
    const msgpack_object *found = NULL;
    uint32_t i;
    if (dup)
        *dup = 0;
    if (map->type != MSGPACK_OBJECT_MAP)
        return NULL;
    for (i = 0; i < map->via.map.size; i++)
        if (sdb_str_eq(&map->via.map.ptr[i].key, key)) {
            if (found) {
                if (dup)
                    *dup = 1;
            } else {
                found = &map->via.map.ptr[i].val;
            }
        }
    return found;
}

int sdb_as_double(const msgpack_object *o, double *out)
{
    switch (o->type) {
    case MSGPACK_OBJECT_POSITIVE_INTEGER: *out = (double)o->via.u64; return 0;
    case MSGPACK_OBJECT_NEGATIVE_INTEGER: *out = (double)o->via.i64; return 0;
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64: *out = o->via.f64; return 0;
    default: return -1;
    }
}

int sdb_as_int64(const msgpack_object *o, int64_t *out)
{
    if (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER && o->via.u64 <= (uint64_t)INT64_MAX) {
        *out = (int64_t)o->via.u64;
        return 0;
    }
    if (o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER) {
        *out = o->via.i64;
        return 0;
    }
    return -1;
}

/* ---- typed arrays ---- */

static const char *const DTYPE_NAMES[] = {"<f8", "<f4", "<i8", "<i4", "<u4", "|u1"};
static const size_t DTYPE_SIZES[] = {8, 4, 8, 4, 4, 1};

const char *shapedb_dtype_name(int dtype)
{
    return dtype >= 0 && dtype < 6 ? DTYPE_NAMES[dtype] : NULL;
}

size_t shapedb_dtype_size(int dtype)
{
    return dtype >= 0 && dtype < 6 ? DTYPE_SIZES[dtype] : 0;
}

int sdb_dtype_from_name(const char *s, size_t n)
{
    int i;
    for (i = 0; i < 6; i++)
        if (n == 3 && memcmp(s, DTYPE_NAMES[i], 3) == 0)
            return i;
    return -1;
}

/* Largest array accepted, as wire.py's MAX_ARRAY_BYTES. */
#define SDB_MAX_ARRAY_BYTES ((uint64_t)256 << 20)

int sdb_decode_array(shapedb_ctx *ctx, int code, const msgpack_object *o, const char *name,
                     int want_dtype, int want_ndim, const int64_t *want_shape, shapedb_array_view *out)
{
    const msgpack_object *dt, *sh, *data;
    uint64_t expected;
    uint32_t i;
    int dup1, dup2, dup3, dtype;
    memset(out, 0, sizeof *out);
    if (o->type != MSGPACK_OBJECT_MAP || o->via.map.size != 3)
        return sdb_error(ctx, code, "%s must be an object with exactly dtype, shape and data", name);
    dt = sdb_map_get(o, "dtype", &dup1);
    sh = sdb_map_get(o, "shape", &dup2);
    data = sdb_map_get(o, "data", &dup3);
    if (!dt || !sh || !data || dup1 || dup2 || dup3)
        return sdb_error(ctx, code, "%s must be an object with exactly dtype, shape and data", name);
    dtype = dt->type == MSGPACK_OBJECT_STR ? sdb_dtype_from_name(dt->via.str.ptr, dt->via.str.size) : -1;
    if (dtype < 0)
        return sdb_error(ctx, code, "%s: dtype must be one of <f4 <f8 <i4 <i8 <u4 |u1", name);
    if (want_dtype >= 0 && dtype != want_dtype)
        return sdb_error(ctx, code, "%s: dtype must be %s, got %s", name, DTYPE_NAMES[want_dtype], DTYPE_NAMES[dtype]);
    if (sh->type != MSGPACK_OBJECT_ARRAY || sh->via.array.size > 4)
        return sdb_error(ctx, code, "%s: shape must be a list of at most 4 non-negative integers", name);
    out->ndim = (int)sh->via.array.size;
    expected = DTYPE_SIZES[dtype];
    out->count = 1;
    for (i = 0; i < sh->via.array.size; i++) {
        const msgpack_object *d = &sh->via.array.ptr[i];
        if (d->type != MSGPACK_OBJECT_POSITIVE_INTEGER || d->via.u64 >= ((uint64_t)1 << 40))
            return sdb_error(ctx, code, "%s: shape must be a list of at most 4 non-negative integers", name);
        out->shape[i] = d->via.u64;
        if (expected != 0 && d->via.u64 > SDB_MAX_ARRAY_BYTES) /* no overflow below */
            expected = SDB_MAX_ARRAY_BYTES + 1;
        else
            expected *= d->via.u64;
        if (expected > SDB_MAX_ARRAY_BYTES)
            expected = SDB_MAX_ARRAY_BYTES + 1;
    }
    if (want_ndim >= 0) {
        int ok = out->ndim == want_ndim;
        for (i = 0; ok && i < (uint32_t)want_ndim; i++)
            if (want_shape[i] >= 0 && (uint64_t)want_shape[i] != out->shape[i])
                ok = 0;
        if (!ok)
            return sdb_error(ctx, code, "%s: wrong shape (%d dimensions)", name, out->ndim);
    }
    if (expected > SDB_MAX_ARRAY_BYTES)
        return sdb_error(ctx, code, "%s: exceeds the limit of %llu bytes", name,
                         (unsigned long long)SDB_MAX_ARRAY_BYTES);
    if (data->type != MSGPACK_OBJECT_BIN)
        return sdb_error(ctx, code, "%s: data must be bytes (msgpack bin)", name);
    if ((uint64_t)data->via.bin.size != expected)
        return sdb_error(ctx, code, "%s: data has %u bytes, the shape needs %llu", name,
                         (unsigned)data->via.bin.size, (unsigned long long)expected);
    for (i = 0; i < sh->via.array.size; i++)
        out->count *= (size_t)out->shape[i];
    out->dtype = (shapedb_dtype)dtype;
    out->data = (const uint8_t *)data->via.bin.ptr;
    out->nbytes = (size_t)expected;
    return SHAPEDB_OK;
}

/* ---- little-endian loads/stores ---- */

double sdb_load_f64(const uint8_t *p)
{
    uint64_t u = 0;
    double x;
    int i;
    for (i = 7; i >= 0; i--)
        u = (u << 8) | p[i];
    memcpy(&x, &u, sizeof x);
    return x;
}

int64_t sdb_load_i64(const uint8_t *p)
{
    uint64_t u = 0;
    int i;
    for (i = 7; i >= 0; i--)
        u = (u << 8) | p[i];
    return (int64_t)u;
}

static uint32_t load_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

void sdb_store_f64(uint8_t *p, double x)
{
    uint64_t u;
    int i;
    memcpy(&u, &x, sizeof u);
    for (i = 0; i < 8; i++, u >>= 8)
        p[i] = (uint8_t)(u & 0xff);
}

static void store_u64(uint8_t *p, uint64_t u)
{
    int i;
    for (i = 0; i < 8; i++, u >>= 8)
        p[i] = (uint8_t)(u & 0xff);
}

int shapedb_array_to_f64(const shapedb_array_view *v, double *dst, size_t n)
{
    size_t i, sz;
    if (!v || !dst || n < v->count || (!v->data && v->count))
        return SHAPEDB_ERR_ARG;
    sz = shapedb_dtype_size(v->dtype);
    if (!sz || v->nbytes != v->count * sz)
        return SHAPEDB_ERR_ARG;
    for (i = 0; i < v->count; i++) {
        const uint8_t *p = v->data + i * sz;
        switch (v->dtype) {
        case SHAPEDB_F8: dst[i] = sdb_load_f64(p); break;
        case SHAPEDB_F4: {
            uint32_t u = load_u32(p);
            float f;
            memcpy(&f, &u, sizeof f);
            dst[i] = (double)f;
            break;
        }
        case SHAPEDB_I8: dst[i] = (double)sdb_load_i64(p); break;
        case SHAPEDB_I4: dst[i] = (double)(int32_t)load_u32(p); break;
        case SHAPEDB_U4: dst[i] = (double)load_u32(p); break;
        case SHAPEDB_U1: dst[i] = (double)p[0]; break;
        }
    }
    return SHAPEDB_OK;
}

int shapedb_array_to_i64(const shapedb_array_view *v, int64_t *dst, size_t n)
{
    size_t i, sz;
    if (!v || !dst || n < v->count || (!v->data && v->count))
        return SHAPEDB_ERR_ARG;
    sz = shapedb_dtype_size(v->dtype);
    if (!sz || v->nbytes != v->count * sz)
        return SHAPEDB_ERR_ARG;
    if (v->dtype == SHAPEDB_F8 || v->dtype == SHAPEDB_F4)
        return SHAPEDB_ERR_ARG; /* no silent float -> int conversion */
    for (i = 0; i < v->count; i++) {
        const uint8_t *p = v->data + i * sz;
        switch (v->dtype) {
        case SHAPEDB_I8: dst[i] = sdb_load_i64(p); break;
        case SHAPEDB_I4: dst[i] = (int32_t)load_u32(p); break;
        case SHAPEDB_U4: dst[i] = (int64_t)load_u32(p); break;
        case SHAPEDB_U1: dst[i] = p[0]; break;
        default: return SHAPEDB_ERR_ARG;
        }
    }
    return SHAPEDB_OK;
}

/* ---- packing ---- */

void sdb_pack_str(msgpack_packer *pk, const char *s)
{
    size_t n = strlen(s);
    msgpack_pack_str(pk, n);
    msgpack_pack_str_body(pk, s, n);
}

static void pack_header(msgpack_packer *pk, const char *dtype, const uint64_t *shape, int ndim, size_t nbytes)
{
    int i;
    msgpack_pack_map(pk, 3);
    sdb_pack_str(pk, "dtype");
    sdb_pack_str(pk, dtype);
    sdb_pack_str(pk, "shape");
    msgpack_pack_array(pk, (size_t)ndim);
    for (i = 0; i < ndim; i++)
        msgpack_pack_uint64(pk, shape[i]);
    sdb_pack_str(pk, "data");
    msgpack_pack_bin(pk, nbytes);
}

/* Body of 8-byte elements in little-endian order, in chunks. */
static void pack_body8(msgpack_packer *pk, const void *x, size_t count, int is_double)
{
    uint8_t tmp[512];
    size_t i = 0;
    while (i < count) {
        size_t k, n = count - i < 64 ? count - i : 64;
        for (k = 0; k < n; k++) {
            if (is_double)
                sdb_store_f64(tmp + 8 * k, ((const double *)x)[i + k]);
            else
                store_u64(tmp + 8 * k, (uint64_t)((const int64_t *)x)[i + k]);
        }
        msgpack_pack_bin_body(pk, tmp, 8 * n);
        i += n;
    }
}

void sdb_pack_array_f64(msgpack_packer *pk, const double *x, size_t count, const uint64_t *shape, int ndim)
{
    pack_header(pk, "<f8", shape, ndim, 8 * count);
    pack_body8(pk, x, count, 1);
}

void sdb_pack_array_i64(msgpack_packer *pk, const int64_t *x, size_t count, const uint64_t *shape, int ndim)
{
    pack_header(pk, "<i8", shape, ndim, 8 * count);
    pack_body8(pk, x, count, 0);
}

void sdb_pack_array_u8(msgpack_packer *pk, const uint8_t *x, size_t count)
{
    uint64_t shape[1];
    shape[0] = count;
    pack_header(pk, "|u1", shape, 1, count);
    msgpack_pack_bin_body(pk, x, count);
}

int sdb_out_write(void *data, const char *buf, size_t len)
{
    sdb_out *o = data;
    if (o->failed || msgpack_sbuffer_write(&o->sb, buf, len) != 0) {
        o->failed = 1;
        return -1;
    }
    return 0;
}

void sdb_out_init(sdb_out *o, msgpack_packer *pk)
{
    msgpack_sbuffer_init(&o->sb);
    o->failed = 0;
    msgpack_packer_init(pk, o, sdb_out_write);
}

int sdb_out_finish(shapedb_ctx *ctx, sdb_out *o, uint8_t **buf, size_t *len)
{
    if (o->failed) {
        msgpack_sbuffer_destroy(&o->sb);
        *buf = NULL;
        *len = 0;
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory while encoding");
    }
    *len = o->sb.size;
    *buf = (uint8_t *)msgpack_sbuffer_release(&o->sb);
    if (!*buf) { /* an empty buffer is never produced; be safe */
        *buf = malloc(1);
        if (!*buf)
            return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory while encoding");
    }
    return SHAPEDB_OK;
}
