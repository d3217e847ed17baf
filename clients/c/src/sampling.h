/* The deterministic surface samples (sampling.c). */
#ifndef SHAPEDB_SAMPLING_H
#define SHAPEDB_SAMPLING_H

#include <stddef.h>
#include <stdint.h>

#include "shapedb.h"
#include "workspace.h"

/* The samples are generated once and stored (structure of arrays, protocol
 * order); face i owns the contiguous range off[i] .. off[i + 1]. The plan
 * also keeps what is per face (k, weight area / k^2, area) for the face
 * shortcut. sdb_plan_run hands the samples, in protocol order, to a sink in
 * chunks of at most SDB_CHUNK; without skip every chunk is full but the last
 * (SDB_CHUNK is a multiple of SDB_LANES, so sample i sits in lane
 * i mod SDB_LANES of its chunk). */
#define SDB_CHUNK 256
#define SDB_LAT_K 16 /* faces with k <= SDB_LAT_K read a precomputed lattice */
typedef struct sdb_plan {
    const double *v;   /* the vertices (n x 3, q = s (p - c)) and faces */
    const int64_t *f;
    size_t n, m;       /* vertices, faces */
    uint32_t *k;       /* per face: k */
    double *wk;        /* per face: area / k^2 (the sample weight) */
    double *area;      /* per face: area */
    size_t *off;       /* m + 1 sample offsets */
    double *x, *y, *z, *w; /* the samples (one allocation with lat and rows, owned by x) */
    double *lat, *rows; /* lattice tables (alpha, beta of k at lat + lat_off[k]); 2 kmax scratch */
    size_t lat_off[SDB_LAT_K + 1];
    size_t total;      /* samples */
    uint32_t kmax;
    int stored;        /* x, y, z, w hold the samples (else only sdb_plan_stream applies) */
    int borrowed;      /* k, wk, area, off live in the caller's block */
    sdb_ws *ws;        /* the call's workspace (NULL: malloc), from the context */
} sdb_plan;
typedef void (*sdb_sink)(void *arg, const double *x, const double *y, const double *z, const double *w,
                         size_t n);

double sdb_spacing(double r_max, int grid);
int sdb_plan_init(shapedb_ctx *ctx, const double *v, size_t n, const int64_t *f, size_t m, double delta,
                  sdb_plan *p);
/* store = 0: the per-face plan only (k, weights, offsets, the limit check);
 * the samples are then only available through sdb_plan_stream. */
int sdb_plan_init_ex(shapedb_ctx *ctx, const double *v, size_t n, const int64_t *f, size_t m, double delta,
                     int store, void *mem, sdb_plan *p);
/* mem (may be NULL): a block of sdb_plan_face_bytes(m), aligned for double,
 * that holds the per-face arrays (k, wk, area, off); it must outlive p. */
size_t sdb_plan_face_bytes(size_t m);
void sdb_plan_free(sdb_plan *p);
/* Generate the samples on the fly, in protocol order: `all` receives every
 * sample in the chunks sdb_plan_run(p, NULL, ...) would hand out (SDB_CHUNK
 * each, the last one shorter: the same lanes), `sel` the samples of the
 * faces with !skip[i] (skip may be NULL), in order, in blocks of at most
 * SDB_CHUNK. Returns SHAPEDB_OK or SHAPEDB_ERR_NOMEM. */
int sdb_plan_stream(const sdb_plan *p, const uint8_t *skip, sdb_sink all, void *aarg, sdb_sink sel, void *sarg);
/* Faces with skip[i] != 0 are left out (skip may be NULL; then chunks are
 * SDB_CHUNK samples, the last one shorter). */
void sdb_plan_run(const sdb_plan *p, const uint8_t *skip, sdb_sink sink, void *arg);

#endif
