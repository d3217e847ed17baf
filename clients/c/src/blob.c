/* Read-only access to typed arrays inside a msgpack blob (the physics payload). */
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "mpk.h"

/* Follow a '.'-separated path of string keys from the top-level map. */
static int follow(shapedb_ctx *ctx, const msgpack_object *root, const char *path, const msgpack_object **out)
{
    const msgpack_object *cur = root;
    const char *p = path;
    *out = NULL;
    if (!path || !*path) {
        *out = root;
        return SHAPEDB_OK;
    }
    while (*p) {
        const char *dot = strchr(p, '.');
        size_t n = dot ? (size_t)(dot - p) : strlen(p);
        const msgpack_object *next = NULL;
        uint32_t i;
        if (cur->type == MSGPACK_OBJECT_ARRAY && n > 0 && n < 10 && strspn(p, "0123456789") >= n) {
            /* a list index: "collision.pieces.0.vertices" */
            unsigned long k = strtoul(p, NULL, 10);
            if (k >= cur->via.array.size)
                return sdb_error(ctx, SHAPEDB_ERR_NOT_FOUND, "%s: index %lu out of range", path, k);
            cur = &cur->via.array.ptr[k];
            p += n;
            if (*p == '.')
                p++;
            continue;
        }
        if (cur->type != MSGPACK_OBJECT_MAP)
            return sdb_error(ctx, SHAPEDB_ERR_NOT_FOUND, "%s: %.*s is not inside a map", path, (int)n, p);
        for (i = 0; i < cur->via.map.size; i++) {
            const msgpack_object *k = &cur->via.map.ptr[i].key;
            if (k->type == MSGPACK_OBJECT_STR && k->via.str.size == n && memcmp(k->via.str.ptr, p, n) == 0) {
                if (next)
                    return sdb_error(ctx, SHAPEDB_ERR_ENCODING, "%s: key %.*s occurs twice", path, (int)n, p);
                next = &cur->via.map.ptr[i].val;
            }
        }
        if (!next)
            return sdb_error(ctx, SHAPEDB_ERR_NOT_FOUND, "%s: no key %.*s", path, (int)n, p);
        cur = next;
        p += n;
        if (*p == '.')
            p++;
    }
    *out = cur;
    return SHAPEDB_OK;
}

int shapedb_blob_array(shapedb_ctx *ctx, const uint8_t *blob, size_t len, const char *path,
                       shapedb_array_view *out)
{
    msgpack_unpacked u;
    const msgpack_object *o;
    int rc;
    if (!out || !path)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_blob_array: NULL argument");
    memset(out, 0, sizeof *out);
    rc = sdb_unpack(ctx, blob, len, &u);
    if (rc == SHAPEDB_OK && (rc = follow(ctx, &u.data, path, &o)) == SHAPEDB_OK)
        rc = sdb_decode_array(ctx, SHAPEDB_ERR_ENCODING, o, path, -1, -1, NULL, out);
    /* The view points into blob (msgpack-c references bin bodies in place). */
    msgpack_unpacked_destroy(&u);
    if (rc == SHAPEDB_OK)
        sdb_ok(ctx);
    else
        memset(out, 0, sizeof *out);
    return rc;
}

int shapedb_blob_number(shapedb_ctx *ctx, const uint8_t *blob, size_t len, const char *path, double *out)
{
    msgpack_unpacked u;
    const msgpack_object *o;
    int rc;
    if (!out || !path)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_blob_number: NULL argument");
    rc = sdb_unpack(ctx, blob, len, &u);
    if (rc == SHAPEDB_OK && (rc = follow(ctx, &u.data, path, &o)) == SHAPEDB_OK && sdb_as_double(o, out) != 0)
        rc = sdb_error(ctx, SHAPEDB_ERR_ENCODING, "%s is not a number", path);
    msgpack_unpacked_destroy(&u);
    if (rc == SHAPEDB_OK)
        sdb_ok(ctx);
    return rc;
}

int shapedb_blob_keys(shapedb_ctx *ctx, const uint8_t *blob, size_t len, const char *path,
                      void (*fn)(const char *key, size_t key_len, void *user), void *user)
{
    msgpack_unpacked u;
    const msgpack_object *o;
    int rc;
    if (!fn)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_blob_keys: NULL callback");
    rc = sdb_unpack(ctx, blob, len, &u);
    if (rc == SHAPEDB_OK && (rc = follow(ctx, &u.data, path, &o)) == SHAPEDB_OK) {
        if (o->type != MSGPACK_OBJECT_MAP) {
            rc = sdb_error(ctx, SHAPEDB_ERR_ENCODING, "%s is not a map", path ? path : "the blob");
        } else {
            uint32_t i;
            for (i = 0; i < o->via.map.size; i++) {
                const msgpack_object *k = &o->via.map.ptr[i].key;
                if (k->type == MSGPACK_OBJECT_STR)
                    fn(k->via.str.ptr, k->via.str.size, user);
            }
        }
    }
    msgpack_unpacked_destroy(&u);
    if (rc == SHAPEDB_OK)
        sdb_ok(ctx);
    return rc;
}

void shapedb_blob_free(shapedb_blob *b)
{
    if (b) {
        free(b->data);
        free(b);
    }
}
