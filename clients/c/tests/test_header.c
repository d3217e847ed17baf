/* The public header alone, linked against the shared library. */
#include "shapedb.h"
#include "shapedb.h" /* include guard */

#include <stdio.h>
#include <string.h>

int main(void)
{
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    shapedb_limits lim;
    int ok = ctx != NULL;
    shapedb_ctx_get_limits(ctx, &lim);
    ok = ok && lim.max_vertices > 0 && lim.timeout_ms > 0;
    ok = ok && strcmp(shapedb_status_name(SHAPEDB_ERR_NOT_WATERTIGHT), "not_watertight") == 0;
    ok = ok && shapedb_errcode(ctx) == SHAPEDB_OK && shapedb_errstr(ctx)[0] == '\0';
    shapedb_ctx_free(ctx);
    printf("header: %s (shapedb %s, protocol %d)\n", ok ? "ok" : "FAILED", SHAPEDB_VERSION, SHAPEDB_PROTOCOL);
    return ok ? 0 : 1;
}
