/* The context's internal interface (ctx.c): error state, limits, and the
 * workspace and transport it owns. The struct itself is private to ctx.c;
 * the other units reach it only through these functions and the public
 * accessors of shapedb.h. */
#ifndef SHAPEDB_CTX_H
#define SHAPEDB_CTX_H

#include "shapedb.h"

#if defined(__GNUC__)
#define SHAPEDB_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define SHAPEDB_PRINTF(a, b)
#endif

/* Record an error in ctx (may be NULL) and return code. */
int sdb_error(shapedb_ctx *ctx, int code, const char *fmt, ...) SHAPEDB_PRINTF(3, 4);
/* Attach the HTTP status and the service's error code (may be "") to the
 * error just recorded (ctx may be NULL): shapedb_http_status and
 * shapedb_server_code read them. */
void sdb_error_http(shapedb_ctx *ctx, long http_status, const char *server_code);
/* Clear the error state (code, message, HTTP status, service code). */
void sdb_ok(shapedb_ctx *ctx);
/* The context's limits, or the defaults when ctx is NULL. */
const shapedb_limits *sdb_limits(const shapedb_ctx *ctx);

/* The context's workspace (workspace.h) during a call: NULL outside one, or
 * without ctx. sdb_ws_begin and sdb_ws_end start and end a call's use of it
 * (ctx may be NULL). */
struct sdb_ws;
struct sdb_ws *sdb_ctx_ws(shapedb_ctx *ctx);
void sdb_ws_begin(shapedb_ctx *ctx);
void sdb_ws_end(shapedb_ctx *ctx);

/* The context's transport (http.h), opaque here: NULL without ctx or when
 * the context was created without a base URL. */
struct sdb_transport;
struct sdb_transport *sdb_ctx_transport(shapedb_ctx *ctx);

#endif
