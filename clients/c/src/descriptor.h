/* shapedb_describe with its fast paths switchable (descriptor.c). */
#ifndef SHAPEDB_DESCRIPTOR_H
#define SHAPEDB_DESCRIPTOR_H

#include <stddef.h>
#include <stdint.h>

#include "shapedb.h"

/* shapedb_describe with fast paths switchable (for the tests): flags
 * SDB_NO_MIRROR computes every frame in full. stats (may be NULL) receives
 * what the fast paths did. */
#define SDB_NO_MIRROR 1u
#define SDB_NO_LUMP 2u     /* every sample one by one (no face shortcut) */
#define SDB_LUMP_BROKEN 4u /* tests only: the face shortcut with margin 0 (unsound) */
#define SDB_NO_FUSED 8u    /* the stored path even for distinct moments (samples stored, then read) */
#define SDB_MIRROR_BROKEN 16u /* tests only: the fused pass with mirror margin 0 (unsound) */
typedef struct sdb_describe_stats {
    size_t groups;  /* frame groups computed (frames - groups were mirrored) */
    size_t unsafe;  /* samples the mirror shortcut classified one by one */
    size_t lumped_faces, lumped_samples; /* faces (and their samples) added in one step, over the groups */
    int fused;      /* the fused pass ran (distinct moments: generation, skewness, occupancy at once) */
} sdb_describe_stats;
int sdb_describe_ex(shapedb_ctx *ctx, const double *vertices, size_t n_vertices, const int64_t *faces,
                    size_t n_faces, const shapedb_options *opt, unsigned flags, sdb_describe_stats *stats,
                    shapedb_descriptor **out);

#endif
