/*
 * The C interface of service.index._scan (_scan.c: the index scans,
 * VoxelScan and MomentScan), for the compiled match path
 * service.fastpath._fastmatch, a separate extension that runs the same scans.
 *
 * _scan exports its functions and types as one capsule, SCAN_CAPSULE,
 * holding a ScanAPI (the way numpy and datetime export theirs): the fast path
 * then type-checks the very scan objects the indexes built and calls the one
 * compiled copy of the scans. A second copy compiled into the fast path could
 * not recognize the index's objects, nor be sure to compute the same bits.
 * The structs below are the layout both extensions read (setup.py builds
 * both from this header); the fast path refuses, at import, a ScanAPI whose
 * recorded sizes are not its own (a stale build of one of the two).
 *
 * Nothing in ScanAPI touches Python objects or raises: its functions may run
 * without the GIL. They return 0, or -1 when memory ran out (the caller
 * raises MemoryError once it holds the GIL again).
 */
#ifndef SHAPEDB_SCAN_H
#define SHAPEDB_SCAN_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdint.h>

/* Limits, the same as service/index/validate.py (checked again in
 * VoxelScan_new: grid 4..32, frames 1..MAX_FRAMES, k 1..MAX_K). */
#define MAX_FRAMES 16
#define MAX_K 100000

enum { B_WORDS, B_COUNTS, B_IDS, B_BCOUNTS, B_BSTARTS, B_CENTS, B_ROWOFF, B_GENUS, N_BUFS };

typedef struct {
    PyObject_HEAD
    Py_buffer view[N_BUFS];
    int held[N_BUFS];
    int grid, n_cells, n_bytes, n_words, improved;
    Py_ssize_t n, n_buckets;
    double sqrt3, slack;
    const uint64_t *words;      /* (n, n_words) entry-major, bucket order */
    const int64_t *counts;      /* (n,) occupied cells of each entry */
    const int64_t *ids;         /* (n,) entry id of each position */
    const int64_t *bcounts;     /* (K,) occupied-cell count of each bucket, increasing */
    const int64_t *bstarts;     /* (K + 1,) first position of each bucket */
    const float *cents;         /* (T, 3) improved: cell-local centroids, each entry's rows in increasing
                                 * cell order: row r0 + i of an entry is its i-th set bit (no cell array) */
    const int64_t *row_off;     /* (n + 1,) improved: rows of position j */
    const int32_t *genus;       /* (n,) genus of each position, -1 unknown; or NULL (all unknown) */
} VoxelScan;

typedef struct {
    int k, m;
    double *d;
    int64_t *id;
    int *frame;
} TopK;

typedef struct {
    int n_frames;
    uint64_t *words;  /* (F, W) */
    int64_t qa[MAX_FRAMES];
    int32_t *row;     /* improved: (F, n_cells) row of the frame's centroid at a cell, or -1 */
    double *coords;   /* improved: (sum qa, 3) */
} Query;

typedef struct {
    Py_ssize_t visited, scanned, terms;
} Stats;

typedef struct {
    PyObject_HEAD
    Py_buffer vm, vx, vids, vgenus;
    int held;
    Py_ssize_t n;
    double slack;
    const double *m, *x;
    const int64_t *ids;
    const int32_t *genus; /* (n,) genus of each sorted position, -1 unknown; or NULL */
} MomentScan;

/* Topology ranking (docs/api.md, "Topology"): an entry matches a query of
 * genus g >= 0 when its genus is g or unknown (-1); every entry matches a
 * query of unknown genus. The searches below rank by (mismatch, distance,
 * entry id): the k best matching entries first, then, only if fewer than k
 * match, the best of the others (a second search over them alone). */
typedef struct {
    size_t api_size, voxel_scan_size, moment_scan_size, query_size; /* sizeof of each, as _scan was built */
    PyTypeObject *voxel_scan_type, *moment_scan_type;
    /* Room for min(k, n) candidates (at least 1). */
    int (*topk_alloc)(TopK *t, int k, Py_ssize_t n);
    void (*topk_free)(TopK *t);
    /* A query of nf frames (1..MAX_FRAMES) for x: query_begin allocates; then
     * query_bits packs frame f's bits (x->n_bytes bytes, padding bits already
     * checked clear) and counts them; then, improved only, query_rows allocates
     * the centroid rows (q->coords, sum of the counts x 3 doubles, frame after
     * frame, for the caller to fill) and maps each frame's cells to them.
     * query_free releases what was allocated (also after a failure). */
    int (*query_begin)(const VoxelScan *x, int nf, Query *q);
    void (*query_bits)(const VoxelScan *x, Query *q, int f, const unsigned char *bits);
    int (*query_rows)(const VoxelScan *x, Query *q);
    void (*query_free)(Query *q);
    /* The exact (or paper-window, radius r) search of q (genus qgenus, -1 unknown); hits in top, counts in st. */
    int (*run_search)(const VoxelScan *x, const Query *q, int exact, long radius, int32_t qgenus, TopK *top,
                      Stats *st);
    /* Moment search of nf query rows q (nf x 3), genus qgenus; seen: n bytes of scratch. -1 when out of memory. */
    int (*moment_run)(const MomentScan *x, const double *q, int nf, int32_t qgenus, TopK *top, unsigned char *seen,
                      Py_ssize_t *scanned);
} ScanAPI;

/* The capsule's name: PyCapsule_Import finds it as the attribute _C_API of service.index._scan. */
#define SCAN_CAPSULE "service.index._scan._C_API"

#endif
