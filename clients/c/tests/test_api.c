/* The service messages offline (request bodies, response parsing, error
 * mapping) and the transport against a scripted local HTTP server (a forked
 * child on 127.0.0.1): success, 4xx error bodies, 404, oversized responses,
 * malformed bodies, a timeout and a refused connection. */
#define _POSIX_C_SOURCE 200809L
#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "mpk.h"
#include "testutil.h"
#include "wire.h"

static const double CUBE_V[] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 1, 1, 1, 0, 1, 1};
static const int64_t CUBE_F[] = {0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                                 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};

/* ---- canned bodies ---- */

static void pack_physics(msgpack_packer *pk)
{
    static const double freqs[4] = {100.0, 200.0, 300.0, 400.0};
    uint64_t shape[1] = {4};
    msgpack_pack_map(pk, 2);
    sdb_pack_str(pk, "mass");
    msgpack_pack_double(pk, 7.8);
    sdb_pack_str(pk, "frequencies");
    sdb_pack_array_f64(pk, freqs, 4, shape, 1);
}

static void physics_blob(msgpack_sbuffer *sb)
{
    msgpack_packer pk;
    msgpack_sbuffer_init(sb);
    msgpack_packer_init(&pk, sb, msgpack_sbuffer_write);
    pack_physics(&pk);
}

static void match_body(msgpack_sbuffer *sb, int lists, int with_physics)
{
    static const uint64_t shape[2] = {4, 4};
    double T[16] = {2, 0, 0, -1, 0, 2, 0, -2, 0, 0, 2, -3, 0, 0, 0, 1}, Ti[16];
    msgpack_packer pk;
    msgpack_sbuffer phys;
    int r, c;
    shapedb_invert_transform(T, Ti);
    msgpack_sbuffer_init(sb);
    msgpack_packer_init(&pk, sb, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 8 + 2 * (with_physics != 0));
    sdb_pack_str(&pk, "entry_id");
    msgpack_pack_int64(&pk, 42);
    sdb_pack_str(&pk, "distance");
    msgpack_pack_double(&pk, 0.125);
    sdb_pack_str(&pk, "kind");
    sdb_pack_str(&pk, "improved_voxel");
    sdb_pack_str(&pk, "frame");
    msgpack_pack_int(&pk, 1);
    sdb_pack_str(&pk, "T");
    if (lists) {
        msgpack_pack_array(&pk, 4);
        for (r = 0; r < 4; r++) {
            msgpack_pack_array(&pk, 4);
            for (c = 0; c < 4; c++)
                msgpack_pack_double(&pk, T[4 * r + c]);
        }
    } else {
        sdb_pack_array_f64(&pk, T, 16, shape, 2);
    }
    sdb_pack_str(&pk, "T_inv");
    sdb_pack_array_f64(&pk, Ti, 16, shape, 2);
    sdb_pack_str(&pk, "scale");
    msgpack_pack_double(&pk, 0.5);
    sdb_pack_str(&pk, "database");
    msgpack_pack_map(&pk, 2);
    sdb_pack_str(&pk, "name");
    sdb_pack_str(&pk, "demo");
    sdb_pack_str(&pk, "version");
    msgpack_pack_int(&pk, 3);
    if (with_physics) { /* (and query_mass: a response without it is an older service's) */
        static const uint64_t c_shape[1] = {3}, j_shape[2] = {3, 3};
        static const double center[3] = {1.0, -2.0, 0.25}, inertia[9] = {2, 0.5, 0, 0.5, 3, 0, 0, 0, 4};
        sdb_pack_str(&pk, "query_mass");
        msgpack_pack_map(&pk, 3);
        sdb_pack_str(&pk, "volume");
        msgpack_pack_double(&pk, 6.5);
        sdb_pack_str(&pk, "center");
        sdb_pack_array_f64(&pk, center, 3, c_shape, 1);
        sdb_pack_str(&pk, "inertia");
        sdb_pack_array_f64(&pk, inertia, 9, j_shape, 2);
        physics_blob(&phys);
        sdb_pack_str(&pk, "physics");
        msgpack_pack_bin(&pk, phys.size);
        msgpack_pack_bin_body(&pk, phys.data, phys.size);
        msgpack_sbuffer_destroy(&phys);
    }
}

static void error_body(msgpack_sbuffer *sb, const char *code, const char *message)
{
    msgpack_packer pk;
    msgpack_sbuffer_init(sb);
    msgpack_packer_init(&pk, sb, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 1);
    sdb_pack_str(&pk, "error");
    msgpack_pack_map(&pk, 2);
    sdb_pack_str(&pk, "code");
    sdb_pack_str(&pk, code);
    sdb_pack_str(&pk, "message");
    sdb_pack_str(&pk, message);
}

/* ---- offline ---- */

static void offline(void)
{
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    shapedb_descriptor *d = NULL, *back = NULL;
    shapedb_match_options opt;
    shapedb_result *res = NULL;
    msgpack_sbuffer sb;
    msgpack_unpacked u;
    uint8_t *body = NULL;
    size_t len = 0, i;

    CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, NULL, &d) == SHAPEDB_OK, "describe");
    shapedb_match_options_default(&opt);
    opt.mode = "best";
    opt.include_physics = 0;
    CHECK(shapedb_match_request_descriptor(ctx, d, &opt, &body, &len) == SHAPEDB_OK, "request");
    CHECK(sdb_unpack(ctx, body, len, &u) == SHAPEDB_OK, "request is msgpack");
    {
        const msgpack_object *x = sdb_map_get(&u.data, "descriptor", NULL), *m, *ip;
        CHECK(x && sdb_descriptor_from_object(ctx, x, &back) == SHAPEDB_OK && back->n_frames == d->n_frames,
              "request carries the descriptor with all frames");
        m = sdb_map_get(&u.data, "mode", NULL);
        ip = sdb_map_get(&u.data, "include_physics", NULL);
        CHECK(m && sdb_str_eq(m, "best"), "mode");
        CHECK(ip && ip->type == MSGPACK_OBJECT_BOOLEAN && !ip->via.boolean, "include_physics false");
        CHECK(!sdb_map_get(&u.data, "kind", NULL), "kind not sent");
    }
    msgpack_unpacked_destroy(&u);
    shapedb_descriptor_free(back);
    shapedb_free(body);

    CHECK(shapedb_match_request_mesh(ctx, CUBE_V, 8, CUBE_F, 12, NULL, &body, &len) == SHAPEDB_OK, "mesh request");
    CHECK(sdb_unpack(ctx, body, len, &u) == SHAPEDB_OK, "mesh request is msgpack");
    {
        const msgpack_object *m = sdb_map_get(&u.data, "mesh", NULL);
        size_t nv = 0, nf = 0;
        double *v = m ? tu_f64(m, "vertices", &nv) : NULL;
        int64_t *f = m ? tu_i64(m, "faces", &nf) : NULL;
        CHECK(v && f && nv == 24 && nf == 36 && memcmp(v, CUBE_V, sizeof CUBE_V) == 0
                  && memcmp(f, CUBE_F, sizeof CUBE_F) == 0,
              "mesh arrays");
        free(v);
        free(f);
    }
    msgpack_unpacked_destroy(&u);
    shapedb_free(body);
    CHECK(shapedb_match_request_mesh(ctx, CUBE_V, 0, CUBE_F, 12, NULL, &body, &len) == SHAPEDB_ERR_EMPTY && !body,
          "empty mesh request");

    /* Responses. */
    for (i = 0; i < 2; i++) {
        match_body(&sb, (int)i, 1);
        CHECK(shapedb_match_response_parse(ctx, 200, (uint8_t *)sb.data, sb.size, &res) == SHAPEDB_OK, "parse: %s",
              shapedb_errstr(ctx));
        if (res) {
            shapedb_array_view v;
            double f4[4];
            CHECK(res->entry_id == 42 && res->distance == 0.125 && res->frame == 1 && res->scale == 0.5, "fields");
            CHECK(strcmp(res->kind, "improved_voxel") == 0 && strcmp(res->database_name, "demo") == 0
                      && strcmp(res->database_version, "3") == 0,
                  "strings");
            CHECK(res->T[0] == 2 && res->T[3] == -1 && res->T[11] == -3 && res->T[15] == 1, "T row-major");
            CHECK(fabs(res->T_inv[0] - 0.5) < 1e-15 && fabs(res->T_inv[3] - 0.5) < 1e-15, "T_inv");
            CHECK(res->physics && res->physics_len > 0, "physics");
            CHECK(res->has_query_mass && res->query_mass.volume == 6.5 && res->query_mass.center[1] == -2.0
                      && res->query_mass.inertia[1] == 0.5 && res->query_mass.inertia[3] == 0.5
                      && res->query_mass.inertia[8] == 4.0,
                  "query_mass");
            CHECK(shapedb_blob_array(ctx, res->physics, res->physics_len, "frequencies", &v) == SHAPEDB_OK
                      && shapedb_array_to_f64(&v, f4, 4) == SHAPEDB_OK && f4[3] == 400.0,
                  "physics array");
        }
        shapedb_result_free(res);
        res = NULL;
        msgpack_sbuffer_destroy(&sb);
    }
    match_body(&sb, 0, 0);
    CHECK(shapedb_match_response_parse(ctx, 200, (uint8_t *)sb.data, sb.size, &res) == SHAPEDB_OK && res
              && res->physics == NULL && res->physics_len == 0 && !res->has_query_mass,
          "no physics, no query_mass");
    shapedb_result_free(res);
    res = NULL;
    CHECK(shapedb_match_response_parse(ctx, 200, (uint8_t *)sb.data, sb.size - 3, &res) == SHAPEDB_ERR_PROTOCOL
              && !res,
          "truncated response");
    /* the message carries the decoder's reason once, after one prefix */
    CHECK(strncmp(shapedb_errstr(ctx), "response: msgpack: ", 19) == 0
              && strstr(shapedb_errstr(ctx), "response: response") == NULL && strstr(shapedb_errstr(ctx), "remain"),
          "truncated response message: %s", shapedb_errstr(ctx));
    msgpack_sbuffer_destroy(&sb);

    {
        static const struct {
            const char *code;
            long status;
            int want;
        } errs[] = {
            {"not_watertight", 422, SHAPEDB_ERR_NOT_WATERTIGHT}, {"empty_mesh", 422, SHAPEDB_ERR_EMPTY},
            {"non_finite", 422, SHAPEDB_ERR_NONFINITE},          {"face_index", 422, SHAPEDB_ERR_INDEX},
            {"degenerate_mesh", 422, SHAPEDB_ERR_DEGENERATE},    {"mesh_shape", 422, SHAPEDB_ERR_SHAPE},
            {"invalid_descriptor", 422, SHAPEDB_ERR_DESCRIPTOR}, {"invalid_encoding", 400, SHAPEDB_ERR_ENCODING},
            {"no_database", 503, SHAPEDB_ERR_HTTP},              {"whatever", 404, SHAPEDB_ERR_NOT_FOUND},
        };
        for (i = 0; i < sizeof errs / sizeof errs[0]; i++) {
            int rc;
            error_body(&sb, errs[i].code, "details here");
            rc = shapedb_match_response_parse(ctx, errs[i].status, (uint8_t *)sb.data, sb.size, &res);
            CHECK(rc == errs[i].want && !res, "error %s: got %d", errs[i].code, rc);
            CHECK(shapedb_http_status(ctx) == errs[i].status && strcmp(shapedb_server_code(ctx), errs[i].code) == 0,
                  "error %s: status/code kept", errs[i].code);
            CHECK(strstr(shapedb_errstr(ctx), "details here") != NULL, "error message: %s", shapedb_errstr(ctx));
            msgpack_sbuffer_destroy(&sb);
        }
        CHECK(shapedb_match_response_parse(ctx, 500, (const uint8_t *)"Internal Server Error", 21, &res)
                      == SHAPEDB_ERR_HTTP
                  && strstr(shapedb_errstr(ctx), "Internal Server Error"),
              "non-msgpack error body: %s", shapedb_errstr(ctx));
    }
    shapedb_descriptor_free(d);
    shapedb_ctx_free(ctx);
}

/* ---- a scripted HTTP server in a child process ---- */

typedef struct canned {
    int status;
    const char *ctype;
    msgpack_sbuffer body;
    int delay_ms;
    const char *expect_path;
} canned;

static void sleep_ms(int ms)
{
    struct timespec ts;
    ts.tv_sec = ms / 1000;
    ts.tv_nsec = (long)(ms % 1000) * 1000000L;
    nanosleep(&ts, NULL);
}

static int read_request(int fd, char *path, size_t path_len, char **body, size_t *body_len)
{
    char buf[1 << 16];
    size_t n = 0, content_length = 0, head;
    char *end, *cl;
    *body = NULL;
    for (;;) {
        ssize_t k = read(fd, buf + n, sizeof buf - 1 - n);
        if (k <= 0)
            return -1;
        n += (size_t)k;
        buf[n] = '\0';
        if ((end = strstr(buf, "\r\n\r\n")))
            break;
        if (n >= sizeof buf - 1)
            return -1;
    }
    head = (size_t)(end - buf) + 4;
    sscanf(buf, "%*s %1023s", path);
    (void)path_len;
    if ((cl = strstr(buf, "Content-Length:")) && cl < end)
        content_length = (size_t)strtoul(cl + 15, NULL, 10);
    *body = malloc(content_length + 1);
    memcpy(*body, buf + head, n - head);
    *body_len = n - head;
    while (*body_len < content_length) {
        ssize_t k = read(fd, *body + *body_len, content_length - *body_len);
        if (k <= 0)
            return -1;
        *body_len += (size_t)k;
    }
    return strstr(buf, "Accept: application/msgpack") ? 0 : 1;
}

static void serve(int lfd, canned *script, size_t n)
{
    size_t i;
    signal(SIGPIPE, SIG_IGN);
    for (i = 0; i < n; i++) {
        char path[1024] = "", head[256], *body = NULL;
        size_t blen = 0;
        int fd = accept(lfd, NULL, NULL), bad;
        canned *c = &script[i];
        if (fd < 0)
            _exit(3);
        bad = read_request(fd, path, sizeof path, &body, &blen);
        if (bad || (c->expect_path && strcmp(path, c->expect_path) != 0)) {
            snprintf(head, sizeof head, "HTTP/1.1 418 Wrong\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
            if (write(fd, head, strlen(head)) < 0) { /* ignore */ }
        } else {
            if (c->delay_ms)
                sleep_ms(c->delay_ms);
            snprintf(head, sizeof head, "HTTP/1.1 %d X\r\nContent-Type: %s\r\nContent-Length: %zu\r\n"
                     "Connection: close\r\n\r\n", c->status, c->ctype, c->body.size);
            if (write(fd, head, strlen(head)) < 0 || (c->body.size && write(fd, c->body.data, c->body.size) < 0)) {
                /* the client may have given up (timeout case) */
            }
        }
        free(body);
        close(fd);
    }
    _exit(0);
}

static void live_transport(void)
{
    canned script[8];
    size_t n = 0, i;
    int lfd = socket(AF_INET, SOCK_STREAM, 0), one = 1, rc, status;
    struct sockaddr_in addr;
    socklen_t alen = sizeof addr;
    char url[64];
    pid_t pid;
    shapedb_ctx *ctx;
    shapedb_descriptor *d = NULL;
    shapedb_result *res = NULL;
    shapedb_blob *blob = NULL;
    shapedb_limits lim;

    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    setsockopt(lfd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (lfd < 0 || bind(lfd, (struct sockaddr *)&addr, sizeof addr) != 0 || listen(lfd, 8) != 0
        || getsockname(lfd, (struct sockaddr *)&addr, &alen) != 0) {
        fprintf(stderr, "cannot listen on 127.0.0.1 (%s): transport tests skipped\n", strerror(errno));
        return;
    }
    snprintf(url, sizeof url, "http://127.0.0.1:%d/", (int)ntohs(addr.sin_port));

    memset(script, 0, sizeof script);
    script[n].status = 200; script[n].ctype = "application/msgpack"; script[n].expect_path = "/v1/match";
    match_body(&script[n++].body, 0, 1);
    script[n].status = 422; script[n].ctype = "application/msgpack"; script[n].expect_path = "/v1/match";
    error_body(&script[n++].body, "not_watertight", "the mesh is not closed");
    script[n].status = 200; script[n].ctype = "application/msgpack"; script[n].expect_path = "/v1/entries/42/physics";
    physics_blob(&script[n++].body);
    script[n].status = 404; script[n].ctype = "application/msgpack"; script[n].expect_path = "/v1/entries/7/physics";
    error_body(&script[n++].body, "entry_not_found", "no entry 7");
    script[n].status = 200; script[n].ctype = "application/msgpack"; /* too big for the limit below */
    match_body(&script[n++].body, 0, 1);
    script[n].status = 200; script[n].ctype = "application/msgpack"; /* garbage */
    msgpack_sbuffer_init(&script[n].body);
    msgpack_sbuffer_write(&script[n++].body, "\xdd\xff\xff\xff\xff", 5);
    script[n].status = 200; script[n].ctype = "application/msgpack"; script[n].delay_ms = 1500; /* timeout */
    match_body(&script[n++].body, 0, 0);

    fflush(NULL);
    pid = fork();
    if (pid == 0)
        serve(lfd, script, n);
    close(lfd);

    ctx = shapedb_ctx_new(url);
    CHECK(shapedb_describe(ctx, CUBE_V, 8, CUBE_F, 12, NULL, &d) == SHAPEDB_OK, "describe");
    rc = shapedb_match_descriptor(ctx, d, NULL, &res);
    CHECK(rc == SHAPEDB_OK && res && res->entry_id == 42 && res->physics_len > 0, "match over HTTP: %d %s", rc,
          shapedb_errstr(ctx));
    shapedb_result_free(res);
    res = NULL;
    rc = shapedb_match_mesh(ctx, CUBE_V, 8, CUBE_F, 11, NULL, &res);
    CHECK(rc == SHAPEDB_ERR_NOT_WATERTIGHT && !res && shapedb_http_status(ctx) == 422, "422 mapped: %d %s", rc,
          shapedb_errstr(ctx));
    rc = shapedb_get_physics(ctx, 42, &blob);
    CHECK(rc == SHAPEDB_OK && blob && blob->len == script[2].body.size
              && memcmp(blob->data, script[2].body.data, blob->len) == 0,
          "physics blob: %d %s", rc, shapedb_errstr(ctx));
    shapedb_blob_free(blob);
    blob = NULL;
    rc = shapedb_get_physics(ctx, 7, &blob);
    CHECK(rc == SHAPEDB_ERR_NOT_FOUND && !blob && shapedb_http_status(ctx) == 404, "404: %d %s", rc,
          shapedb_errstr(ctx));
    shapedb_ctx_get_limits(ctx, &lim);
    lim.max_response_bytes = 100;
    shapedb_ctx_set_limits(ctx, &lim);
    rc = shapedb_match_descriptor(ctx, d, NULL, &res);
    CHECK(rc == SHAPEDB_ERR_LIMIT && !res, "max_response_bytes: %d %s", rc, shapedb_errstr(ctx));
    shapedb_limits_default(&lim);
    lim.timeout_ms = 400;
    shapedb_ctx_set_limits(ctx, &lim);
    rc = shapedb_match_descriptor(ctx, d, NULL, &res);
    CHECK(rc == SHAPEDB_ERR_PROTOCOL && !res, "garbage body: %d %s", rc, shapedb_errstr(ctx));
    rc = shapedb_match_descriptor(ctx, d, NULL, &res);
    CHECK(rc == SHAPEDB_ERR_IO && !res, "timeout: %d %s", rc, shapedb_errstr(ctx));
    fprintf(stderr, "transport: timeout -> %s\n", shapedb_errstr(ctx));

    waitpid(pid, &status, 0);
    CHECK(WIFEXITED(status) && WEXITSTATUS(status) == 0, "server child exit status %d", status);
    /* Now nobody listens on that port. */
    rc = shapedb_get_physics(ctx, 42, &blob);
    CHECK(rc == SHAPEDB_ERR_IO && !blob, "refused: %d %s", rc, shapedb_errstr(ctx));
    fprintf(stderr, "transport: refused -> %s\n", shapedb_errstr(ctx));
    shapedb_ctx_free(ctx);
    {
        shapedb_ctx *off = shapedb_ctx_new(NULL);
        CHECK(shapedb_match_descriptor(off, d, NULL, &res) == SHAPEDB_ERR_ARG, "no URL");
        shapedb_ctx_free(off);
    }
    shapedb_descriptor_free(d);
    for (i = 0; i < n; i++)
        msgpack_sbuffer_destroy(&script[i].body);
}

int main(void)
{
    offline();
    live_transport();
    return tu_finish("test_api");
}
