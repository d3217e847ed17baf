/* The transport: the service's base URL and one libcurl easy handle, created
 * on the first request. Nothing here knows the message format; api.c builds
 * and parses the bodies. From the context it needs only the error calls and
 * the limits (ctx.h). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <curl/curl.h>

#include "ctx.h"
#include "http.h"

struct sdb_transport {
    char *base_url;
    CURL *curl; /* created on the first request */
};

sdb_transport *sdb_transport_new(const char *base_url)
{
    sdb_transport *t = calloc(1, sizeof *t);
    size_t n = strlen(base_url);
    if (!t)
        return NULL;
    while (n > 0 && base_url[n - 1] == '/')
        n--;
    t->base_url = malloc(n + 1);
    if (!t->base_url) {
        free(t);
        return NULL;
    }
    memcpy(t->base_url, base_url, n);
    t->base_url[n] = '\0';
    return t;
}

void sdb_transport_free(sdb_transport *t)
{
    if (!t)
        return;
    if (t->curl)
        curl_easy_cleanup(t->curl);
    free(t->base_url);
    free(t);
}

static size_t on_data(char *ptr, size_t size, size_t nmemb, void *user)
{
    sdb_buf *b = user;
    size_t n = size * nmemb;
    if (n > b->max - b->len) {
        b->overflow = 1;
        return 0; /* aborts the transfer */
    }
    if (b->len + n > b->cap) {
        size_t cap = b->cap ? b->cap : 16384;
        uint8_t *p;
        while (cap < b->len + n)
            cap = cap > b->max / 2 ? b->max : 2 * cap;
        p = realloc(b->data, cap);
        if (!p)
            return 0;
        b->data = p;
        b->cap = cap;
    }
    memcpy(b->data + b->len, ptr, n);
    b->len += n;
    return n;
}

int sdb_http(shapedb_ctx *ctx, sdb_transport *t, const char *method, const char *path, const uint8_t *body,
             size_t len, long *status, sdb_buf *resp)
{
    const shapedb_limits *lim = sdb_limits(ctx);
    struct curl_slist *headers = NULL;
    char *url;
    CURL *h;
    CURLcode cc;
    size_t n;

    memset(resp, 0, sizeof *resp);
    *status = 0;
    if (!ctx || !t || !*t->base_url)
        return sdb_error(ctx, SHAPEDB_ERR_ARG, "the context has no base URL (shapedb_ctx_new(url))");
    if (!t->curl && !(t->curl = curl_easy_init()))
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "curl_easy_init failed");
    h = t->curl;
    curl_easy_reset(h);
    n = strlen(t->base_url) + strlen(path) + 1;
    if (!(url = malloc(n)))
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    snprintf(url, n, "%s%s", t->base_url, path);
    resp->max = lim->max_response_bytes;

    headers = curl_slist_append(headers, "Accept: application/msgpack");
    if (body)
        headers = curl_slist_append(headers, "Content-Type: application/msgpack");
    headers = curl_slist_append(headers, "Expect:"); /* no 100-continue round trip */
    if (!headers) {
        free(url);
        return sdb_error(ctx, SHAPEDB_ERR_NOMEM, "out of memory");
    }
    curl_easy_setopt(h, CURLOPT_URL, url);
    curl_easy_setopt(h, CURLOPT_HTTPHEADER, headers);
    curl_easy_setopt(h, CURLOPT_USERAGENT, "shapedb-c/" SHAPEDB_VERSION);
    curl_easy_setopt(h, CURLOPT_NOSIGNAL, 1L);
    curl_easy_setopt(h, CURLOPT_TIMEOUT_MS, lim->timeout_ms);
    curl_easy_setopt(h, CURLOPT_CONNECTTIMEOUT_MS, lim->connect_timeout_ms);
    curl_easy_setopt(h, CURLOPT_MAXFILESIZE_LARGE, (curl_off_t)lim->max_response_bytes);
#if LIBCURL_VERSION_NUM >= 0x075500
    curl_easy_setopt(h, CURLOPT_PROTOCOLS_STR, "http,https");
#endif
    curl_easy_setopt(h, CURLOPT_WRITEFUNCTION, on_data);
    curl_easy_setopt(h, CURLOPT_WRITEDATA, resp);
    if (strcmp(method, "POST") == 0) {
        curl_easy_setopt(h, CURLOPT_POST, 1L);
        curl_easy_setopt(h, CURLOPT_POSTFIELDS, body ? (const char *)body : "");
        curl_easy_setopt(h, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)(body ? len : 0));
    } else {
        curl_easy_setopt(h, CURLOPT_HTTPGET, 1L);
    }
    cc = curl_easy_perform(h);
    curl_slist_free_all(headers);
    if (cc == CURLE_OK)
        curl_easy_getinfo(h, CURLINFO_RESPONSE_CODE, status);
    /* The handle must not keep pointers to our stack or freed buffers. */
    curl_easy_setopt(h, CURLOPT_HTTPHEADER, NULL);
    curl_easy_setopt(h, CURLOPT_WRITEDATA, NULL);
    if (cc != CURLE_OK) {
        int rc;
        if (resp->overflow || cc == CURLE_FILESIZE_EXCEEDED)
            rc = sdb_error(ctx, SHAPEDB_ERR_LIMIT, "%s %s: the response exceeds max_response_bytes (%zu)", method,
                           url, lim->max_response_bytes);
        else
            rc = sdb_error(ctx, SHAPEDB_ERR_IO, "%s %s: %s", method, url, curl_easy_strerror(cc));
        free(resp->data);
        memset(resp, 0, sizeof *resp);
        free(url);
        return rc;
    }
    free(url);
    return SHAPEDB_OK;
}
