/* The transport (http.c): the service's base URL and one libcurl easy
 * handle, created on the first request. Its state is private to http.c; the
 * context holds it as an opaque sdb_transport (sdb_ctx_transport, ctx.h) and
 * frees it with the context. Nothing here knows the message format (api.c). */
#ifndef SHAPEDB_HTTP_H
#define SHAPEDB_HTTP_H

#include <stddef.h>
#include <stdint.h>

#include "shapedb.h"

typedef struct sdb_transport sdb_transport;

/* A transport to base_url (trailing slashes dropped); NULL when out of
 * memory. No connection or curl handle yet. */
sdb_transport *sdb_transport_new(const char *base_url);
void sdb_transport_free(sdb_transport *t);

/* A response body, bounded by max (the context's max_response_bytes). */
typedef struct sdb_buf {
    uint8_t *data;
    size_t len, cap, max;
    int overflow;
} sdb_buf;

/* method "GET" or "POST"; body may be NULL. On return *status is the HTTP
 * status; resp owns the body (free resp->data). Non-2xx is not an error here.
 * t NULL (no base URL) is SHAPEDB_ERR_ARG; errors and limits are ctx's. */
int sdb_http(shapedb_ctx *ctx, sdb_transport *t, const char *method, const char *path,
             const uint8_t *body, size_t len, long *status, sdb_buf *resp);

#endif
