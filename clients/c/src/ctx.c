/* The context: error state, limits, and the owner of its workspace and
 * transport (which it knows only through workspace.h and http.h).
 * SHAPEDB_NO_TRANSPORT builds it without http.c (the Python SDK's compiled
 * describe, clients/python/setup.py): a context is then offline only. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ctx.h"
#ifndef SHAPEDB_NO_TRANSPORT
#include "http.h"
#endif
#include "workspace.h"

#define SHAPEDB_ERRSTR_LEN 256

struct shapedb_ctx {
    int err;
    char errstr[SHAPEDB_ERRSTR_LEN];
    long http_status;
    char server_code[64];
    shapedb_limits limits;
    struct sdb_transport *transport; /* NULL: no base URL */
    sdb_ws ws;
};

static const shapedb_limits DEFAULT_LIMITS = {
    10000000u,           /* max_vertices */
    20000000u,           /* max_faces */
    (size_t)1 << 24,     /* max_samples */
    (size_t)256 << 20,   /* max_response_bytes */
    1000000u,            /* max_objects */
    30000L,              /* timeout_ms */
    5000L                /* connect_timeout_ms */
};

void shapedb_limits_default(shapedb_limits *limits)
{
    if (limits)
        *limits = DEFAULT_LIMITS;
}

static void fill_defaults(shapedb_limits *l)
{
    if (!l->max_vertices) l->max_vertices = DEFAULT_LIMITS.max_vertices;
    if (!l->max_faces) l->max_faces = DEFAULT_LIMITS.max_faces;
    if (!l->max_samples) l->max_samples = DEFAULT_LIMITS.max_samples;
    if (!l->max_response_bytes) l->max_response_bytes = DEFAULT_LIMITS.max_response_bytes;
    if (!l->max_objects) l->max_objects = DEFAULT_LIMITS.max_objects;
    if (l->timeout_ms <= 0) l->timeout_ms = DEFAULT_LIMITS.timeout_ms;
    if (l->connect_timeout_ms <= 0) l->connect_timeout_ms = DEFAULT_LIMITS.connect_timeout_ms;
}

shapedb_ctx *shapedb_ctx_new(const char *base_url)
{
    shapedb_ctx *ctx = calloc(1, sizeof *ctx);
    if (!ctx)
        return NULL;
    ctx->limits = DEFAULT_LIMITS;
#ifdef SHAPEDB_NO_TRANSPORT
    if (base_url) { /* built without a transport */
        free(ctx);
        return NULL;
    }
#else
    if (base_url && !(ctx->transport = sdb_transport_new(base_url))) {
        free(ctx);
        return NULL;
    }
#endif
    return ctx;
}

void shapedb_ctx_free(shapedb_ctx *ctx)
{
    if (!ctx)
        return;
#ifndef SHAPEDB_NO_TRANSPORT
    sdb_transport_free(ctx->transport);
#endif
    sdb_ws_release(&ctx->ws);
    free(ctx);
}

int shapedb_ctx_set_limits(shapedb_ctx *ctx, const shapedb_limits *limits)
{
    if (!ctx || !limits)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "shapedb_ctx_set_limits: NULL argument");
    ctx->limits = *limits;
    fill_defaults(&ctx->limits);
    sdb_ok(ctx);
    return SHAPEDB_OK;
}

void shapedb_ctx_get_limits(const shapedb_ctx *ctx, shapedb_limits *limits)
{
    if (limits)
        *limits = *sdb_limits(ctx);
}

const shapedb_limits *sdb_limits(const shapedb_ctx *ctx)
{
    return ctx ? &ctx->limits : &DEFAULT_LIMITS;
}

struct sdb_transport *sdb_ctx_transport(shapedb_ctx *ctx)
{
    return ctx ? ctx->transport : NULL;
}

int shapedb_errcode(const shapedb_ctx *ctx) { return ctx ? ctx->err : SHAPEDB_ERR_ARG; }
const char *shapedb_errstr(const shapedb_ctx *ctx) { return ctx ? ctx->errstr : "no context"; }
long shapedb_http_status(const shapedb_ctx *ctx) { return ctx ? ctx->http_status : 0; }
const char *shapedb_server_code(const shapedb_ctx *ctx) { return ctx ? ctx->server_code : ""; }

void sdb_ok(shapedb_ctx *ctx)
{
    if (ctx) {
        ctx->err = SHAPEDB_OK;
        ctx->errstr[0] = '\0';
        ctx->http_status = 0;
        ctx->server_code[0] = '\0';
    }
}

void shapedb_clear_error(shapedb_ctx *ctx) { sdb_ok(ctx); }

int sdb_error(shapedb_ctx *ctx, int code, const char *fmt, ...)
{
    if (ctx) {
        va_list ap;
        ctx->err = code;
        va_start(ap, fmt);
        vsnprintf(ctx->errstr, sizeof ctx->errstr, fmt, ap);
        va_end(ap);
    }
    return code;
}

void sdb_error_http(shapedb_ctx *ctx, long http_status, const char *server_code)
{
    if (ctx) {
        ctx->http_status = http_status;
        snprintf(ctx->server_code, sizeof ctx->server_code, "%s", server_code);
    }
}

void shapedb_free(void *p) { free(p); }

const char *shapedb_status_name(int status)
{
    switch (status) {
    case SHAPEDB_OK: return "ok";
    case SHAPEDB_ERR_SHAPE: return "mesh_shape";
    case SHAPEDB_ERR_EMPTY: return "empty_mesh";
    case SHAPEDB_ERR_NONFINITE: return "non_finite";
    case SHAPEDB_ERR_INDEX: return "face_index";
    case SHAPEDB_ERR_DEGENERATE: return "degenerate_mesh";
    case SHAPEDB_ERR_NOT_WATERTIGHT: return "not_watertight";
    case SHAPEDB_ERR_DESCRIPTOR: return "invalid_descriptor";
    case SHAPEDB_ERR_ENCODING: return "invalid_encoding";
    case SHAPEDB_ERR_ARG: return "invalid_argument";
    case SHAPEDB_ERR_LIMIT: return "limit_exceeded";
    case SHAPEDB_ERR_NOMEM: return "out_of_memory";
    case SHAPEDB_ERR_NOT_FOUND: return "not_found";
    case SHAPEDB_ERR_IO: return "io";
    case SHAPEDB_ERR_HTTP: return "http";
    case SHAPEDB_ERR_PROTOCOL: return "protocol";
    default: return "unknown";
    }
}

/* ---- the workspace's owner (workspace.c holds the allocator) ---- */
sdb_ws *sdb_ctx_ws(shapedb_ctx *ctx)
{
    return ctx && ctx->ws.on ? &ctx->ws : NULL;
}

void sdb_ws_begin(shapedb_ctx *ctx)
{
    if (ctx)
        sdb_ws_open(&ctx->ws);
}

void sdb_ws_end(shapedb_ctx *ctx)
{
    if (ctx)
        sdb_ws_close(&ctx->ws);
}
