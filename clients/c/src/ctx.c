/* The context: error state and limits. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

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
    if (base_url) {
        size_t n = strlen(base_url);
        while (n > 0 && base_url[n - 1] == '/')
            n--;
        ctx->base_url = malloc(n + 1);
        if (!ctx->base_url) {
            free(ctx);
            return NULL;
        }
        memcpy(ctx->base_url, base_url, n);
        ctx->base_url[n] = '\0';
    }
    return ctx;
}

void sdb_http_cleanup(shapedb_ctx *ctx); /* http.c */
static void ws_release(sdb_ws *w);

void shapedb_ctx_free(shapedb_ctx *ctx)
{
    if (!ctx)
        return;
    sdb_http_cleanup(ctx);
    ws_release(&ctx->ws);
    free(ctx->base_url);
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

/* ---- the workspace ---- */
#if defined(__SANITIZE_ADDRESS__)
#include <sanitizer/asan_interface.h>
#define WS_POISON(p, n) ASAN_POISON_MEMORY_REGION(p, n)
#define WS_UNPOISON(p, n) ASAN_UNPOISON_MEMORY_REGION(p, n)
#define WS_REDZONE 64 /* between blocks, poisoned: overruns stay visible to ASan */
#else
#define WS_POISON(p, n) ((void)(p), (void)(n))
#define WS_UNPOISON(p, n) ((void)(p), (void)(n))
#define WS_REDZONE 0
#endif
#define WS_ALIGN 64

sdb_ws *sdb_ctx_ws(shapedb_ctx *ctx)
{
    return ctx && ctx->ws_on ? &ctx->ws : NULL;
}

void *sdb_ws_get(sdb_ws *w, size_t bytes)
{
    size_t need;
    if (!w)
        return malloc(bytes ? bytes : 1);
    if (bytes > SIZE_MAX / 2)
        return NULL;
    need = (bytes + WS_REDZONE + WS_ALIGN - 1) / WS_ALIGN * WS_ALIGN;
    w->want += need;
    if (w->base && need <= w->cap - w->used) {
        unsigned char *p = w->base + w->used;
        w->used += need;
        WS_UNPOISON(p, bytes);
        return p;
    }
    {
        /* the link word, padded to the alignment */
        unsigned char *b = malloc(WS_ALIGN + (bytes ? bytes : 1));
        if (!b)
            return NULL;
        memcpy(b, &w->extra, sizeof w->extra);
        w->extra = b;
        return b + WS_ALIGN;
    }
}

void sdb_ws_put(sdb_ws *w, void *p)
{
    if (!w)
        free(p);
}

void sdb_ws_begin(shapedb_ctx *ctx)
{
    sdb_ws *w;
    if (!ctx)
        return;
    w = &ctx->ws;
    if (w->grow > w->cap) {
        /* a larger block (the last call needed more); malloc'ed memory is
         * aligned to 16, the bump pointer keeps WS_ALIGN multiples of it */
        free(w->base);
        w->base = malloc(w->grow);
        w->cap = w->base ? w->grow : 0;
        if (w->base)
            WS_POISON(w->base, w->cap);
    }
    w->used = 0;
    w->want = 0;
    w->extra = NULL;
    ctx->ws_on = 1;
}

void sdb_ws_end(shapedb_ctx *ctx)
{
    sdb_ws *w;
    if (!ctx || !ctx->ws_on)
        return;
    w = &ctx->ws;
    while (w->extra) {
        void *next;
        memcpy(&next, w->extra, sizeof next);
        free(w->extra);
        w->extra = next;
    }
    if (w->want > w->cap && w->want <= SDB_WS_KEEP)
        w->grow = w->want;
    if (w->base)
        WS_POISON(w->base, w->cap);
    w->used = 0;
    ctx->ws_on = 0;
}

static void ws_release(sdb_ws *w)
{
    if (w->base)
        WS_UNPOISON(w->base, w->cap);
    free(w->base);
    memset(w, 0, sizeof *w);
}
