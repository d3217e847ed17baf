/* The workspace (workspace.c; each context keeps one, ctx.h): scratch of
 * one describe call, handed out by bumping a pointer through one block that
 * the context keeps between calls. What does not fit is malloc'ed separately
 * for this call; at the end of the call those blocks are freed and the kept
 * block is regrown to the call's total, up to SDB_WS_KEEP. Nothing in it
 * outlives the call. */
#ifndef SHAPEDB_WORKSPACE_H
#define SHAPEDB_WORKSPACE_H

#include <stddef.h>

#define SDB_WS_KEEP ((size_t)64 << 20)
typedef struct sdb_ws {
    unsigned char *base;
    size_t cap, used;
    void *extra;  /* this call's overflow blocks, linked through their first word */
    size_t want;  /* bytes asked for in this call (with alignment) */
    size_t grow;  /* the kept block's size from the next call on */
    int on;       /* between sdb_ws_open and sdb_ws_close */
} sdb_ws;

/* w NULL: plain malloc / free. Otherwise sdb_ws_put does nothing (the
 * memory returns at sdb_ws_close). Blocks are aligned to 64 bytes. */
void *sdb_ws_get(sdb_ws *w, size_t bytes);
void sdb_ws_put(sdb_ws *w, void *p);
/* Start and end one call's use of w; sdb_ws_release frees the kept block
 * (the owner's end). */
void sdb_ws_open(sdb_ws *w);
void sdb_ws_close(sdb_ws *w);
void sdb_ws_release(sdb_ws *w);

#endif
