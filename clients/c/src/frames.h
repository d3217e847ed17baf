/* Normalization: scale, centre, moments and the admissible frames (frames.c). */
#ifndef SHAPEDB_FRAMES_H
#define SHAPEDB_FRAMES_H

#include "shapedb.h"
#include "sampling.h"
#include "simd.h"

typedef struct sdb_norm {
    double scale;
    double center[3];
    double moments[3];
    double rot[SHAPEDB_MAX_FRAMES][9];
    size_t n_frames;
    shapedb_degenerate degenerate;
} sdb_norm;

/* q: the sample plan of grid N_REF on the vertices mapped to s (p - c). */
void sdb_normalize(const shapedb_mass *mass, const sdb_plan *q, sdb_norm *out);
void sdb_make_transform(const double rot[9], double scale, const double center[3],
                        double T[16]);
/* 1 if the finite T (row-major) is a similarity within SIMILARITY_TOL: its last
 * row 0 0 0 1, the rows of its 3x3 block orthogonal and of equal nonzero squared
 * norm s2 (docs/descriptors.md, section 5; the SDK's similarity_mask). */
int sdb_is_similarity(const double T[16]);
/* The normalization in two steps, for distinct principal moments (the fused
 * pass of descriptor.c): sdb_normalize_begin fills scale, centre and moments
 * and returns 1 with the axes (e1, e2 signed by g1, e3 = e1 x e2: rows) when
 * no gap is below DEGENERATE_GAP, else 0 (use sdb_normalize). The skewness
 * sums of the samples (sdb_skew_sink: the lanes and operations of
 * sdb_normalize's pass) then give the frames: sdb_normalize_flips. */
typedef struct sdb_skew {
    double axes[9];
    double m2[3][SDB_LANES], m3[3][SDB_LANES];
} sdb_skew;
int sdb_normalize_begin(const shapedb_mass *mass, sdb_norm *out, double axes[9]);
void sdb_skew_init(sdb_skew *sk, const double axes[9]);
void sdb_skew_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n);
void sdb_normalize_flips(const double axes[9], const sdb_skew *sk, sdb_norm *out);

#endif
