/* Internal declarations shared by the library's translation units. */
#ifndef SHAPEDB_INTERNAL_H
#define SHAPEDB_INTERNAL_H

#include <stddef.h>
#include <stdint.h>

#include "shapedb.h"

#define SHAPEDB_ERRSTR_LEN 256

/* The context's workspace (ctx.c): scratch of one describe call, handed out
 * by bumping a pointer through one block that the context keeps between
 * calls. What does not fit is malloc'ed separately for this call; at the end
 * of the call those blocks are freed and the kept block is regrown to the
 * call's total, up to SDB_WS_KEEP. Nothing in it outlives the call. */
#define SDB_WS_KEEP ((size_t)64 << 20)
typedef struct sdb_ws {
    unsigned char *base;
    size_t cap, used;
    void *extra;  /* this call's overflow blocks, linked through their first word */
    size_t want;  /* bytes asked for in this call (with alignment) */
    size_t grow;  /* the kept block's size from the next call on */
} sdb_ws;
/* w NULL: plain malloc / free. Otherwise sdb_ws_put does nothing (the
 * memory returns at sdb_ws_end). Blocks are aligned to 64 bytes. */
void *sdb_ws_get(sdb_ws *w, size_t bytes);
void sdb_ws_put(sdb_ws *w, void *p);

struct shapedb_ctx {
    int err;
    char errstr[SHAPEDB_ERRSTR_LEN];
    long http_status;
    char server_code[64];
    shapedb_limits limits;
    char *base_url;
    void *curl; /* CURL *, created on first request */
    sdb_ws ws;
    int ws_on;  /* between sdb_ws_begin and sdb_ws_end */
};

/* The context's workspace during a call (NULL outside one, or without ctx). */
sdb_ws *sdb_ctx_ws(shapedb_ctx *ctx);
/* Start and end a call's use of the workspace (ctx may be NULL). */
void sdb_ws_begin(shapedb_ctx *ctx);
void sdb_ws_end(shapedb_ctx *ctx);

#if defined(__GNUC__)
#define SHAPEDB_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define SHAPEDB_PRINTF(a, b)
#endif

/* Record an error in ctx (may be NULL) and return code. */
int sdb_error(shapedb_ctx *ctx, int code, const char *fmt, ...) SHAPEDB_PRINTF(3, 4);
/* The context's limits, or the defaults when ctx is NULL. */
const shapedb_limits *sdb_limits(const shapedb_ctx *ctx);
void sdb_ok(shapedb_ctx *ctx);

/* Hot loops are compiled for several instruction sets (GCC function
 * multiversioning, chosen at load time). Every variant performs the same
 * IEEE operations in the same order (no FMA: -ffp-contract=off; reductions
 * use a fixed number of lanes whatever the vector width), so the results
 * are identical on every path; only the speed differs. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && __GNUC__ >= 8 \
    && !defined(SHAPEDB_NO_CLONES)
#define SDB_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define SDB_CLONES
#endif
#if defined(__GNUC__)
#define SDB_INLINE static inline __attribute__((always_inline))
#else
#define SDB_INLINE static inline
#endif
/* Lanes of the partial sums of sample statistics (fixed: results do not
 * depend on the vector width). */
#define SDB_LANES 8

/* ---- mesh.c ---- */
/* A cleaned, closed, outward-oriented solid. */
typedef struct sdb_solid {
    double *v;     /* n x 3 */
    size_t n;
    int64_t *f;    /* m x 3 */
    size_t m;
    shapedb_mass mass;
    int closed, hull_fallback, inverted;
    sdb_ws *ws;    /* v and f come from it (NULL: malloc) */
    int v_borrowed; /* v is the caller's vertex array (nothing was merged or dropped): read only */
    int f_borrowed; /* f is the caller's face array (nothing merged, no face dropped, not inverted): read only */
} sdb_solid;

int sdb_prepare_solid(shapedb_ctx *ctx, const double *vertices, size_t nv,
                      const int64_t *faces, size_t nf, sdb_solid *out);
void sdb_solid_free(sdb_solid *s);
/* Mass properties; volume signed. */
void sdb_surface_mass(const double *v, const int64_t *f, size_t m, shapedb_mass *out);

/* ---- topology.c ---- */
/* Edge-connected components and genus of a closed, consistently oriented,
 * edge-manifold surface (m faces, n vertices): genus = C - chi / 2 with
 * chi = (vertex fans) - E + F. SHAPEDB_ERR_NOT_WATERTIGHT if it is not one,
 * SHAPEDB_ERR_NOMEM. */
int sdb_surface_topology(const int64_t *f, size_t m, size_t n, int64_t *components, int64_t *genus);

/* ---- eig.c ---- */
/* Symmetric 3x3 eigen-decomposition, eigenvalues ascending, eigenvectors as
 * columns of vecs (row-major: vecs[3*i + j] = component i of vector j). */
void sdb_eigh3(const double a[9], double w[3], double vecs[9]);

/* ---- sampling.c ---- */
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

/* ---- frames.c ---- */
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

/* ---- grid.c ---- */
/* Occupancy of points (x, y, z: s coordinates each) with weights (NULL: plain mean) in nf frames:
 * frame f rotates by rot[f] (rows = axes) and has half side half[f]. For each
 * frame, bits[f] (shapedb_grid_bytes) and, when centroids is not NULL,
 * centroids[f] (grid^3 x 3 capacity) receive the result, count[f] the number
 * of occupied cells. scratch: SDB_SCRATCH_SLOTS x grid^3 x 4 doubles.
 * Frames that are sign flips of an earlier frame (up to SDB_GROUP in a group)
 * are derived from it by the mirror shortcut (grid.c), with bits identical
 * to the full computation and centroids equal within rounding. */
#define SDB_GROUP 4
#define SDB_SCRATCH_SLOTS (SDB_GROUP + 1)
void sdb_occupancy_frames(const double *px, const double *py, const double *pz, const double *w, size_t s, const double (*rot)[9],
                          const double *half, size_t nf, int grid, uint8_t **bits, double **centroids,
                          size_t *count, double *scratch);
/* The same with the shortcut switchable (mirror = 0: every frame computed in
 * full) and, when unsafe is not NULL, the number of samples it had to treat
 * one by one. Returns the number of frame groups. */
size_t sdb_occupancy_frames_ex(const double *px, const double *py, const double *pz, const double *w, size_t s, const double (*rot)[9],
                               const double *half, size_t nf, int grid, uint8_t **bits, double **centroids,
                               size_t *count, double *scratch, int mirror, size_t *unsafe);
/* The surface rule on generated samples: the same result, frames grouped as
 * above. With lump, a face whose vertices lie in one cell, margin (cell
 * units) inside it on every axis, is added in one step (the face shortcut,
 * grid.c; margin SDB_LUMP_MARGIN: bits identical to the per-sample
 * computation, centroids within rounding). Returns SHAPEDB_OK or
 * SHAPEDB_ERR_NOMEM. */
#define SDB_LUMP_MARGIN (1.0 / 65536.0)
typedef struct sdb_occ_stats {
    size_t groups, unsafe, nv;
    size_t lumped_faces, lumped_samples; /* summed over the frame groups */
} sdb_occ_stats;
int sdb_occupancy_plan(const sdb_plan *plan, int lump, double margin, const double (*rot)[9], const double *half,
                       size_t nf, int grid, uint8_t **bits, double **centroids, size_t *count, double *scratch,
                       int mirror, sdb_occ_stats *st);
size_t sdb_popcount(const uint8_t *bits, size_t nbytes);
/* The fused pass (grid.c: proof there): occupancy in the eigen frame axes
 * (half side half) as the mirror group of all its flips, fed by
 * sdb_plan_stream (sink sdb_fused_sink, faces sdb_fused_skip left out: the
 * face shortcut, applied by sdb_fused_begin when lump); sdb_fused_finish
 * then gives each frame (a sign flip of axes) its bits, centroids and
 * count. scratch: 2 x grid^3 x 4 doubles. mirror_margin: MIRROR_MARGIN
 * (SDB_MIRROR_MARGIN; tests break it to show that the tests notice). */
#define SDB_MIRROR_MARGIN (1.0 / 262144.0)
typedef struct sdb_fused sdb_fused;
int sdb_fused_begin(sdb_fused **out, const sdb_plan *plan, int lump, double margin, double mirror_margin,
                    const double axes[9], double half, int grid, double *scratch);
/* The same with the per-vertex and per-face arrays of the face shortcut in
 * mem (sdb_fused_bytes(vertices, faces), aligned for double; may be NULL). */
size_t sdb_fused_bytes(size_t n, size_t m);
int sdb_fused_begin_mem(sdb_fused **out, const sdb_plan *plan, int lump, double margin, double mirror_margin,
                        const double axes[9], double half, int grid, double *scratch, void *mem);
const uint8_t *sdb_fused_skip(const sdb_fused *F);
void sdb_fused_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n);
int sdb_fused_finish(sdb_fused *F, const double (*rot)[9], size_t nf, uint8_t **bits, double **centroids,
                     size_t *count, sdb_occ_stats *st);
void sdb_fused_free(sdb_fused *F);

/* ---- descriptor.c ---- */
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

/* ---- mpk.c: bounded msgpack decoding on top of msgpack-c ---- */
#include <msgpack.h>

/* Parse exactly one object filling buf[0..len) (no trailing bytes), after a
 * bounds check of every declared length. The object references buf (str and
 * bin are not copied). Free with msgpack_unpacked_destroy. */
int sdb_unpack(shapedb_ctx *ctx, const uint8_t *buf, size_t len,
               msgpack_unpacked *out);
/* Value under a string key of a map object; NULL when absent. *dup set to 1
 * when the key occurs more than once (the caller rejects it). */
const msgpack_object *sdb_map_get(const msgpack_object *map, const char *key, int *dup);
int sdb_str_eq(const msgpack_object *o, const char *s);
/* Number (int or float) to double; 0 on success. */
int sdb_as_double(const msgpack_object *o, double *out);
int sdb_as_int64(const msgpack_object *o, int64_t *out);

/* A decoded typed array. */
int sdb_decode_array(shapedb_ctx *ctx, int errcode, const msgpack_object *o,
                     const char *name, int want_dtype, int want_ndim,
                     const int64_t *want_shape, shapedb_array_view *out);
int sdb_dtype_from_name(const char *s, size_t n);

/* Packing into a growing buffer; allocation failures are remembered. */
typedef struct sdb_out {
    msgpack_sbuffer sb;
    int failed;
} sdb_out;
int sdb_out_write(void *data, const char *buf, size_t len);
void sdb_out_init(sdb_out *o, msgpack_packer *pk);
/* Hand the bytes to the caller (free with free()) or report NOMEM. */
int sdb_out_finish(shapedb_ctx *ctx, sdb_out *o, uint8_t **buf, size_t *len);

/* Packing helpers. */
void sdb_pack_str(msgpack_packer *pk, const char *s);
void sdb_pack_array_f64(msgpack_packer *pk, const double *x, size_t count,
                        const uint64_t *shape, int ndim);
void sdb_pack_array_i64(msgpack_packer *pk, const int64_t *x, size_t count,
                        const uint64_t *shape, int ndim);
void sdb_pack_array_u8(msgpack_packer *pk, const uint8_t *x, size_t count);
void sdb_pack_descriptor(msgpack_packer *pk, const shapedb_descriptor *d);
int sdb_descriptor_from_object(shapedb_ctx *ctx, const msgpack_object *o, shapedb_descriptor **out);

/* Little-endian loads and stores. */
double sdb_load_f64(const uint8_t *p);
void sdb_store_f64(uint8_t *p, double x);
int64_t sdb_load_i64(const uint8_t *p);

/* ---- http.c: the transport ---- */
typedef struct sdb_buf {
    uint8_t *data;
    size_t len, cap, max;
    int overflow;
} sdb_buf;

/* method "GET" or "POST"; body may be NULL. On return *status is the HTTP
 * status; resp owns the body (free resp->data). Non-2xx is not an error here. */
int sdb_http(shapedb_ctx *ctx, const char *method, const char *path,
             const uint8_t *body, size_t len, long *status, sdb_buf *resp);
/* Map an HTTP error answer (status, body) to a status code and message. */
int sdb_http_error(shapedb_ctx *ctx, long status, const uint8_t *body, size_t len);

#endif
