/* The workspace: one kept block, bumped through during a call (workspace.h). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "workspace.h"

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

void sdb_ws_open(sdb_ws *w)
{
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
    w->on = 1;
}

void sdb_ws_close(sdb_ws *w)
{
    if (!w->on)
        return;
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
    w->on = 0;
}

void sdb_ws_release(sdb_ws *w)
{
    if (w->base)
        WS_UNPOISON(w->base, w->cap);
    free(w->base);
    memset(w, 0, sizeof *w);
}
