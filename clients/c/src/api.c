/* The service's HTTP API, message side: request bodies and response parsing.
 *
 * Field names of docs/api.md (version 1) live here and only here:
 *   POST /v1/match  {"descriptor": <wire>} | {"mesh": {"vertices", "faces"}}
 *                   + optional "kind", "mode", "include_physics"
 *   -> {"entry_id", "distance", "kind", "frame", "T", "T_inv", "scale",
 *       "query_mass": {"volume", "center", "inertia"},
 *       "database": {"name", "version"}, "physics": <bin>}
 *   GET /v1/entries/{id}/physics -> the raw blob
 *   errors: 4xx/5xx {"error": {"code", "message"}}
 * The transport (libcurl) is in http.c. */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#include "http.h"
#include "mpk.h"

#define PATH_MATCH "/v1/match"
#define PATH_PHYSICS_FMT "/v1/entries/%" PRId64 "/physics"

void shapedb_match_options_default(shapedb_match_options *opt)
{
    if (opt) {
        opt->kind = NULL;
        opt->occupancy = NULL;
        opt->mode = NULL;
        opt->include_physics = 1;
    }
}

static void pack_options(msgpack_packer *pk, const shapedb_match_options *opt)
{
    if (opt->kind) {
        sdb_pack_str(pk, "kind");
        sdb_pack_str(pk, opt->kind);
    }
    if (opt->occupancy) {
        sdb_pack_str(pk, "occupancy");
        sdb_pack_str(pk, opt->occupancy);
    }
    if (opt->mode) {
        sdb_pack_str(pk, "mode");
        sdb_pack_str(pk, opt->mode);
    }
    if (!opt->include_physics) {
        sdb_pack_str(pk, "include_physics");
        msgpack_pack_false(pk);
    }
}

static size_t n_options(const shapedb_match_options *opt)
{
    return (opt->kind != NULL) + (opt->occupancy != NULL) + (opt->mode != NULL) + (opt->include_physics == 0);
}

int shapedb_match_request_descriptor(shapedb_ctx *ctx, const shapedb_descriptor *d,
                                     const shapedb_match_options *opt_in, uint8_t **body, size_t *len)
{
    shapedb_match_options opt;
    uint8_t *enc = NULL;
    size_t enc_len = 0;
    sdb_out o;
    msgpack_packer pk;
    int rc;
    if (!body || !len)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "NULL output");
    *body = NULL;
    *len = 0;
    if (opt_in)
        opt = *opt_in;
    else
        shapedb_match_options_default(&opt);
    /* Encode (and check) the descriptor first, then embed its bytes. */
    rc = shapedb_descriptor_encode(ctx, d, &enc, &enc_len);
    if (rc != SHAPEDB_OK)
        return rc;
    sdb_out_init(&o, &pk);
    msgpack_pack_map(&pk, 1 + n_options(&opt));
    sdb_pack_str(&pk, "descriptor");
    sdb_out_write(&o, (const char *)enc, enc_len); /* already msgpack */
    pack_options(&pk, &opt);
    free(enc);
    return sdb_out_finish(ctx, &o, body, len);
}

int shapedb_match_request_mesh(shapedb_ctx *ctx, const double *vertices, size_t nv, const int64_t *faces,
                               size_t nf, const shapedb_match_options *opt_in, uint8_t **body, size_t *len)
{
    const shapedb_limits *lim = sdb_limits(ctx);
    shapedb_match_options opt;
    sdb_out o;
    msgpack_packer pk;
    uint64_t shape[2];
    if (!body || !len)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "NULL output");
    *body = NULL;
    *len = 0;
    if (nv == 0 || nf == 0)
        return sdb_error(ctx, SHAPEDB_ERR_EMPTY, "the mesh is empty: %zu vertices, %zu faces", nv, nf);
    if (!vertices || !faces)
        return sdb_error(ctx, SHAPEDB_ERR_SHAPE, "vertices and faces must not be NULL");
    if (nv > lim->max_vertices || nf > lim->max_faces)
        return sdb_error(ctx, SHAPEDB_ERR_LIMIT, "the mesh exceeds the limits (%zu vertices, %zu faces)",
                         lim->max_vertices, lim->max_faces);
    if (opt_in)
        opt = *opt_in;
    else
        shapedb_match_options_default(&opt);
    sdb_out_init(&o, &pk);
    msgpack_pack_map(&pk, 1 + n_options(&opt));
    sdb_pack_str(&pk, "mesh");
    msgpack_pack_map(&pk, 2);
    sdb_pack_str(&pk, "vertices");
    shape[0] = nv;
    shape[1] = 3;
    sdb_pack_array_f64(&pk, vertices, 3 * nv, shape, 2);
    sdb_pack_str(&pk, "faces");
    shape[0] = nf;
    sdb_pack_array_i64(&pk, faces, 3 * nf, shape, 2);
    pack_options(&pk, &opt);
    return sdb_out_finish(ctx, &o, body, len);
}

void shapedb_result_free(shapedb_result *r)
{
    if (r) {
        free(r->kind);
        free(r->database_name);
        free(r->database_version);
        free(r->physics);
        free(r);
    }
}

static char *dup_str(const msgpack_object *o)
{
    char *s;
    size_t n = 0;
    char num[32];
    const char *src = "";
    if (o && o->type == MSGPACK_OBJECT_STR) {
        src = o->via.str.ptr;
        n = o->via.str.size;
    } else if (o && (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER || o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER)) {
        int64_t v;
        if (sdb_as_int64(o, &v) == 0) {
            snprintf(num, sizeof num, "%" PRId64, v);
            src = num;
            n = strlen(num);
        }
    }
    s = malloc(n + 1);
    if (s) {
        memcpy(s, src, n);
        s[n] = '\0';
    }
    return s;
}

/* A 4x4 matrix as a typed array <f8 (4, 4), or as a list of 4 lists of 4 numbers. */
/* "query_mass": {"volume": number, "center": <f8 [3], "inertia": <f8 [3, 3]}, all finite. */
static int query_mass(shapedb_ctx *ctx, const msgpack_object *o, shapedb_mass *out)
{
    static const int64_t C_SHAPE[1] = {3}, J_SHAPE[2] = {3, 3};
    const msgpack_object *c, *j, *vol;
    shapedb_array_view v;
    int k;
    if (o->type != MSGPACK_OBJECT_MAP || !(vol = sdb_map_get(o, "volume", NULL)) || !(c = sdb_map_get(o, "center", NULL))
        || !(j = sdb_map_get(o, "inertia", NULL)) || sdb_as_double(vol, &out->volume) != 0)
        return sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: query_mass must hold volume, center and inertia");
    if (sdb_decode_array(ctx, SHAPEDB_ERR_PROTOCOL, c, "query_mass.center", SHAPEDB_F8, 1, C_SHAPE, &v) != SHAPEDB_OK)
        return SHAPEDB_ERR_PROTOCOL;
    for (k = 0; k < 3; k++)
        out->center[k] = sdb_load_f64(v.data + 8 * k);
    if (sdb_decode_array(ctx, SHAPEDB_ERR_PROTOCOL, j, "query_mass.inertia", SHAPEDB_F8, 2, J_SHAPE, &v) != SHAPEDB_OK)
        return SHAPEDB_ERR_PROTOCOL;
    for (k = 0; k < 9; k++)
        out->inertia[k] = sdb_load_f64(v.data + 8 * k);
    for (k = 0; k < 9; k++)
        if (!isfinite(out->inertia[k]) || (k < 3 && !isfinite(out->center[k])) || !isfinite(out->volume))
            return sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: query_mass holds a non-finite number");
    return SHAPEDB_OK;
}

static int matrix4(shapedb_ctx *ctx, const msgpack_object *o, const char *name, double out[16])
{
    static const int64_t SHAPE[2] = {4, 4};
    shapedb_array_view v;
    int k;
    if (o->type == MSGPACK_OBJECT_ARRAY && o->via.array.size == 4) {
        uint32_t r, c;
        for (r = 0; r < 4; r++) {
            const msgpack_object *row = &o->via.array.ptr[r];
            if (row->type != MSGPACK_OBJECT_ARRAY || row->via.array.size != 4)
                return sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: %s must be 4 x 4", name);
            for (c = 0; c < 4; c++)
                if (sdb_as_double(&row->via.array.ptr[c], &out[4 * r + c]) != 0)
                    return sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: %s holds a non-number", name);
        }
    } else {
        if (sdb_decode_array(ctx, SHAPEDB_ERR_PROTOCOL, o, name, SHAPEDB_F8, 2, SHAPE, &v) != SHAPEDB_OK)
            return SHAPEDB_ERR_PROTOCOL;
        for (k = 0; k < 16; k++)
            out[k] = sdb_load_f64(v.data + 8 * k);
    }
    for (k = 0; k < 16; k++)
        if (!isfinite(out[k]))
            return sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: %s holds NaN or infinite values", name);
    return SHAPEDB_OK;
}

static const struct {
    const char *code;
    int status;
} CODE_MAP[] = {
    /* docs/api.md, Errors */
    {"mesh_shape", SHAPEDB_ERR_SHAPE},
    {"mesh_file", SHAPEDB_ERR_SHAPE},
    {"empty_mesh", SHAPEDB_ERR_EMPTY},
    {"non_finite", SHAPEDB_ERR_NONFINITE},
    {"face_index", SHAPEDB_ERR_INDEX},
    {"degenerate_mesh", SHAPEDB_ERR_DEGENERATE},
    {"not_watertight", SHAPEDB_ERR_NOT_WATERTIGHT},
    {"invalid_mesh", SHAPEDB_ERR_SHAPE},
    {"invalid_descriptor", SHAPEDB_ERR_DESCRIPTOR},
    {"invalid_encoding", SHAPEDB_ERR_ENCODING},
    {"grid_mismatch", SHAPEDB_ERR_DESCRIPTOR},
    {"malformed_body", SHAPEDB_ERR_ENCODING},
    {"mesh_too_large", SHAPEDB_ERR_LIMIT},
    {"body_too_large", SHAPEDB_ERR_LIMIT},
    {"not_found", SHAPEDB_ERR_NOT_FOUND},
    {"entry_not_found", SHAPEDB_ERR_NOT_FOUND},
    {"no_match", SHAPEDB_ERR_NOT_FOUND},
    /* others (invalid_request, variant_unavailable, not_ready, ...) stay SHAPEDB_ERR_HTTP */
};

/* Map an HTTP error answer (status, body) to a status code and message. */
static int http_error(shapedb_ctx *ctx, long status, const uint8_t *body, size_t len)
{
    msgpack_unpacked u;
    char code[64] = "", message[160] = "";
    int rc = status == 404 ? SHAPEDB_ERR_NOT_FOUND : SHAPEDB_ERR_HTTP;
    size_t i;
    if (body && len && sdb_unpack(NULL, body, len, &u) == SHAPEDB_OK) {
        const msgpack_object *e = sdb_map_get(&u.data, "error", NULL), *c, *m;
        if (e && e->type == MSGPACK_OBJECT_MAP) {
            c = sdb_map_get(e, "code", NULL);
            m = sdb_map_get(e, "message", NULL);
            if (c && c->type == MSGPACK_OBJECT_STR)
                snprintf(code, sizeof code, "%.*s", (int)c->via.str.size, c->via.str.ptr);
            if (m && m->type == MSGPACK_OBJECT_STR)
                snprintf(message, sizeof message, "%.*s", (int)m->via.str.size, m->via.str.ptr);
        }
        msgpack_unpacked_destroy(&u);
    } else if (body && len) {
        /* Not msgpack (a proxy, or a JSON error): keep a printable prefix. */
        size_t n = len < sizeof message - 1 ? len : sizeof message - 1;
        for (i = 0; i < n; i++)
            message[i] = (body[i] >= 0x20 && body[i] < 0x7f) ? (char)body[i] : '?';
        message[n] = '\0';
    }
    for (i = 0; i < sizeof CODE_MAP / sizeof CODE_MAP[0]; i++)
        if (strcmp(code, CODE_MAP[i].code) == 0)
            rc = CODE_MAP[i].status;
    rc = sdb_error(ctx, rc, "HTTP %ld%s%s%s: %s", status, code[0] ? " (" : "", code, code[0] ? ")" : "",
                   message[0] ? message : "no message");
    sdb_error_http(ctx, status, code);
    return rc;
}

int shapedb_match_response_parse(shapedb_ctx *ctx, long status, const uint8_t *body, size_t len,
                                 shapedb_result **out)
{
    msgpack_unpacked u;
    const msgpack_object *root, *x;
    shapedb_result *r = NULL;
    int rc;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "NULL output");
    *out = NULL;
    if (status < 200 || status >= 300)
        return http_error(ctx, status, body, len);
    rc = sdb_unpack(ctx, body, len, &u);
    if (rc != SHAPEDB_OK) {
        char why[256]; /* the decoder's message, copied: sdb_error rewrites it */
        snprintf(why, sizeof why, "%s", ctx ? shapedb_errstr(ctx) : "malformed msgpack");
        msgpack_unpacked_destroy(&u);
        return sdb_error(ctx, rc == SHAPEDB_ERR_LIMIT ? rc : SHAPEDB_ERR_PROTOCOL, "response: %s", why);
    }
    root = &u.data;
    if (root->type != MSGPACK_OBJECT_MAP) {
        rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: not a map");
        goto done;
    }
    if (!(r = calloc(1, sizeof *r))) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        goto done;
    }
    if (!(x = sdb_map_get(root, "entry_id", NULL)) || sdb_as_int64(x, &r->entry_id) != 0) {
        rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: entry_id must be an integer");
        goto done;
    }
    if (!(x = sdb_map_get(root, "distance", NULL)) || sdb_as_double(x, &r->distance) != 0) {
        rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: distance must be a number");
        goto done;
    }
    if ((x = sdb_map_get(root, "frame", NULL)) && sdb_as_int64(x, &r->frame) != 0) {
        rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: frame must be an integer");
        goto done;
    }
    if (!(x = sdb_map_get(root, "T", NULL))) {
        rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: T is missing");
        goto done;
    }
    if ((rc = matrix4(ctx, x, "T", r->T)) != SHAPEDB_OK)
        goto done;
    if ((x = sdb_map_get(root, "T_inv", NULL))) {
        if ((rc = matrix4(ctx, x, "T_inv", r->T_inv)) != SHAPEDB_OK)
            goto done;
    } else {
        shapedb_invert_transform(r->T, r->T_inv);
    }
    if ((x = sdb_map_get(root, "scale", NULL)) && sdb_as_double(x, &r->scale) != 0) {
        rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: scale must be a number");
        goto done;
    }
    if ((x = sdb_map_get(root, "query_mass", NULL)) && (rc = query_mass(ctx, x, &r->query_mass)) != SHAPEDB_OK)
        goto done;
    r->has_query_mass = x != NULL;
    r->kind = dup_str(sdb_map_get(root, "kind", NULL));
    x = sdb_map_get(root, "database", NULL);
    if (x && x->type != MSGPACK_OBJECT_MAP)
        x = NULL;
    r->database_name = dup_str(x ? sdb_map_get(x, "name", NULL) : NULL);
    r->database_version = dup_str(x ? sdb_map_get(x, "version", NULL) : NULL);
    if (!r->kind || !r->database_name || !r->database_version) {
        rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        goto done;
    }
    if ((x = sdb_map_get(root, "physics", NULL)) && x->type != MSGPACK_OBJECT_NIL) {
        if (x->type != MSGPACK_OBJECT_BIN) {
            rc = sdb_error(ctx, SHAPEDB_ERR_PROTOCOL, "response: physics must be bytes (msgpack bin)");
            goto done;
        }
        if (!(r->physics = malloc(x->via.bin.size ? x->via.bin.size : 1))) {
            rc = sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
            goto done;
        }
        memcpy(r->physics, x->via.bin.ptr, x->via.bin.size);
        r->physics_len = x->via.bin.size;
    }
    *out = r;
    r = NULL;
    sdb_ok(ctx);
    rc = SHAPEDB_OK;
done:
    shapedb_result_free(r);
    msgpack_unpacked_destroy(&u);
    return rc;
}

/* ---- the calls ---- */

static int post_match(shapedb_ctx *ctx, uint8_t *body, size_t len, shapedb_result **out)
{
    sdb_buf resp;
    long status = 0;
    int rc = sdb_http(ctx, sdb_ctx_transport(ctx), "POST", PATH_MATCH, body, len, &status, &resp);
    free(body);
    if (rc != SHAPEDB_OK)
        return rc;
    rc = shapedb_match_response_parse(ctx, status, resp.data, resp.len, out);
    free(resp.data);
    return rc;
}

int shapedb_match_descriptor(shapedb_ctx *ctx, const shapedb_descriptor *d, const shapedb_match_options *opt,
                             shapedb_result **out)
{
    uint8_t *body;
    size_t len;
    int rc;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "NULL output");
    *out = NULL;
    rc = shapedb_match_request_descriptor(ctx, d, opt, &body, &len);
    return rc != SHAPEDB_OK ? rc : post_match(ctx, body, len, out);
}

int shapedb_match_mesh(shapedb_ctx *ctx, const double *vertices, size_t nv, const int64_t *faces, size_t nf,
                       const shapedb_match_options *opt, shapedb_result **out)
{
    uint8_t *body;
    size_t len;
    int rc;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "NULL output");
    *out = NULL;
    rc = shapedb_match_request_mesh(ctx, vertices, nv, faces, nf, opt, &body, &len);
    return rc != SHAPEDB_OK ? rc : post_match(ctx, body, len, out);
}

int shapedb_get_physics(shapedb_ctx *ctx, int64_t entry_id, shapedb_blob **out)
{
    char path[64];
    sdb_buf resp;
    long status = 0;
    int rc;
    if (!out)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "NULL output");
    *out = NULL;
    if (entry_id < 0)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "entry id %" PRId64 " is negative", entry_id);
    snprintf(path, sizeof path, PATH_PHYSICS_FMT, entry_id);
    rc = sdb_http(ctx, sdb_ctx_transport(ctx), "GET", path, NULL, 0, &status, &resp);
    if (rc != SHAPEDB_OK)
        return rc;
    if (status < 200 || status >= 300) {
        rc = http_error(ctx, status, resp.data, resp.len);
        free(resp.data);
        return rc;
    }
    if (!(*out = malloc(sizeof **out))) {
        free(resp.data);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    }
    (*out)->data = resp.data;
    (*out)->len = resp.len;
    if (!(*out)->data) { /* empty body */
        (*out)->data = malloc(1);
        if (!(*out)->data) {
            free(*out);
            *out = NULL;
            return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
        }
    }
    sdb_ok(ctx);
    return SHAPEDB_OK;
}
