/*
 * shapedb.h -- the C client of shapedb: the geometry protocol (version 1,
 * docs/descriptors.md) and a thin HTTP client of the lookup service.
 *
 * One header, C99. Link with -lshapedb (pkg-config: shapedb).
 *
 * Conventions
 * -----------
 * - Every function that can fail returns a shapedb_status (SHAPEDB_OK == 0).
 *   When a context is passed, the context also records the code and a message
 *   (shapedb_errcode / shapedb_errstr), like hiredis' err / errstr. A NULL
 *   context is allowed for the offline (protocol) functions; only the code is
 *   returned then.
 * - The caller owns every buffer it passes in; the library never keeps a
 *   pointer to it after the call returns.
 * - Everything the library returns through an out-pointer is owned by the
 *   caller and freed with the matching function:
 *     shapedb_descriptor *  -> shapedb_descriptor_free
 *     shapedb_result *      -> shapedb_result_free (frees its physics blob and
 *                              strings; its query_mass is inline)
 *     shapedb_blob *        -> shapedb_blob_free
 *     uint8_t * from shapedb_descriptor_encode -> shapedb_free
 *   On failure the out-pointer is set to NULL (nothing to free).
 * - A shapedb_array_view is a read-only view INTO a blob: valid as long as
 *   the blob is, never freed by itself, and its data may be unaligned (use
 *   shapedb_array_to_f64 / shapedb_array_to_i64 to copy out).
 * - Matrices are 4x4 doubles, row-major: T[4 * row + col].
 * - A context is not thread-safe; use one per thread. Calls on one
 *   context must not overlap.
 * - The context keeps a scratch workspace between calls: shapedb_describe
 *   and shapedb_mass_properties take their temporary buffers from it (one
 *   block, grown to what the last call needed, at most 64 MiB; what a call
 *   needs beyond that is allocated and freed within the call).
 *   shapedb_ctx_free releases it. Nothing returned to the caller lives in
 *   it. With a NULL context every call allocates and frees its own scratch.
 */
#ifndef SHAPEDB_H
#define SHAPEDB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(SHAPEDB_BUILDING) && defined(__GNUC__)
#define SHAPEDB_API __attribute__((visibility("default")))
#else
#define SHAPEDB_API
#endif

#define SHAPEDB_VERSION_MAJOR 0
#define SHAPEDB_VERSION_MINOR 1
#define SHAPEDB_VERSION_PATCH 0
#define SHAPEDB_VERSION "0.1.0"
/* The geometry protocol version this library implements. */
#define SHAPEDB_PROTOCOL 1
/* Most admissible frames of a descriptor. */
#define SHAPEDB_MAX_FRAMES 16
#define SHAPEDB_GRID_MIN 4
#define SHAPEDB_GRID_MAX 32
#define SHAPEDB_DEFAULT_GRID 10

/* ------------------------------------------------------------------ */
/* Status codes                                                        */
/* ------------------------------------------------------------------ */

typedef enum shapedb_status {
    SHAPEDB_OK = 0,
    /* Mesh validation (docs/descriptors.md section 1), in check order. */
    SHAPEDB_ERR_SHAPE = 1,          /* mesh_shape: NULL arrays, bad counts   */
    SHAPEDB_ERR_EMPTY = 2,          /* empty_mesh: no vertex or no face      */
    SHAPEDB_ERR_NONFINITE = 3,      /* non_finite: NaN, infinite, |x| > 1e40  */
    SHAPEDB_ERR_INDEX = 4,          /* face_index: index < 0 or >= n          */
    SHAPEDB_ERR_DEGENERATE = 5,     /* degenerate_mesh: box side < 1e-40,
                                     * < 4 faces, no volume                   */
    SHAPEDB_ERR_NOT_WATERTIGHT = 6, /* not_watertight: open (policy reject)   */
    /* Descriptors and encodings. */
    SHAPEDB_ERR_DESCRIPTOR = 7,     /* invalid_descriptor: bad field/value    */
    SHAPEDB_ERR_ENCODING = 8,       /* invalid_encoding: malformed msgpack    */
    /* Caller and resources. */
    SHAPEDB_ERR_ARG = 9,            /* invalid argument (NULL, kind, grid)    */
    SHAPEDB_ERR_LIMIT = 10,         /* a context limit was exceeded           */
    SHAPEDB_ERR_NOMEM = 11,         /* allocation failed                      */
    SHAPEDB_ERR_NOT_FOUND = 12,     /* no such array / entry (HTTP 404)       */
    /* Transport and service. */
    SHAPEDB_ERR_IO = 13,            /* connection, timeout, TLS, ...          */
    SHAPEDB_ERR_HTTP = 14,          /* the service answered an error status   */
    SHAPEDB_ERR_PROTOCOL = 15       /* the service's answer is malformed      */
} shapedb_status;

/* Stable name of a status: the Python SDK's error code where there is one
 * ("mesh_shape", "not_watertight", "invalid_descriptor", ...), else a
 * lower-case name ("ok", "io", "http", ...). Never NULL. */
SHAPEDB_API const char *shapedb_status_name(int status);

/* ------------------------------------------------------------------ */
/* Context                                                             */
/* ------------------------------------------------------------------ */

typedef struct shapedb_ctx shapedb_ctx;

/* Safe defaults (see shapedb_limits_default); 0 in a field means "default". */
typedef struct shapedb_limits {
    size_t max_vertices;       /* default 10,000,000                        */
    size_t max_faces;          /* default 20,000,000                        */
    size_t max_samples;        /* surface samples per grid, default 2^24     */
    size_t max_response_bytes; /* HTTP response body, default 256 MiB        */
    size_t max_objects;        /* msgpack objects per decoded message,
                                  default 1,000,000                          */
    long timeout_ms;           /* whole request, default 30000               */
    long connect_timeout_ms;   /* default 5000                               */
} shapedb_limits;

SHAPEDB_API void shapedb_limits_default(shapedb_limits *limits);

/* A new context. base_url ("http://host:port", no trailing path) may be NULL
 * for offline use (describe, distance, encode/decode). Returns NULL only when
 * out of memory. Call curl_global_init() yourself first in a multithreaded
 * program; otherwise libcurl initialises itself on first use. */
SHAPEDB_API shapedb_ctx *shapedb_ctx_new(const char *base_url);
SHAPEDB_API void shapedb_ctx_free(shapedb_ctx *ctx);

/* Replace the limits (zero fields take the defaults). */
SHAPEDB_API int shapedb_ctx_set_limits(shapedb_ctx *ctx, const shapedb_limits *limits);
SHAPEDB_API void shapedb_ctx_get_limits(const shapedb_ctx *ctx, shapedb_limits *limits);

/* The last error: code (SHAPEDB_OK when none) and message ("" when none).
 * The string lives in the context until the next call on it. */
SHAPEDB_API int shapedb_errcode(const shapedb_ctx *ctx);
SHAPEDB_API const char *shapedb_errstr(const shapedb_ctx *ctx);
/* After SHAPEDB_ERR_HTTP (or a mapped service error): the HTTP status and the
 * service's error code string ("" when the body carried none). */
SHAPEDB_API long shapedb_http_status(const shapedb_ctx *ctx);
SHAPEDB_API const char *shapedb_server_code(const shapedb_ctx *ctx);
SHAPEDB_API void shapedb_clear_error(shapedb_ctx *ctx);

/* Free memory the library returned as a raw buffer (encode output). */
SHAPEDB_API void shapedb_free(void *p);

/* ------------------------------------------------------------------ */
/* Descriptors (docs/descriptors.md sections 2-5)                      */
/* ------------------------------------------------------------------ */

typedef enum shapedb_kind {
    SHAPEDB_MOMENT = 0,
    SHAPEDB_VOXEL = 1,
    SHAPEDB_IMPROVED_VOXEL = 2
} shapedb_kind;

typedef enum shapedb_occupancy {
    SHAPEDB_OCC_SURFACE = 0, /* tessellation-invariant (default) */
    SHAPEDB_OCC_NODES = 1    /* the paper's vertex occupancy     */
} shapedb_occupancy;

typedef enum shapedb_degenerate {
    SHAPEDB_DEGEN_NONE = 0,
    SHAPEDB_DEGEN_XY = 1,
    SHAPEDB_DEGEN_YZ = 2,
    SHAPEDB_DEGEN_XYZ = 3
} shapedb_degenerate;

/* Wire names: "moment", "improved_voxel", "surface", "yz", ... (NULL if out
 * of range) and back (-1 if unknown). */
SHAPEDB_API const char *shapedb_kind_name(int kind);
SHAPEDB_API const char *shapedb_occupancy_name(int occupancy);
SHAPEDB_API const char *shapedb_degenerate_name(int degenerate);
SHAPEDB_API int shapedb_kind_from_name(const char *name);
SHAPEDB_API int shapedb_occupancy_from_name(const char *name);

typedef struct shapedb_options {
    shapedb_kind kind;           /* default SHAPEDB_IMPROVED_VOXEL */
    int grid;                    /* default 10, allowed 4..32      */
    shapedb_occupancy occupancy; /* default SHAPEDB_OCC_SURFACE    */
} shapedb_options;

SHAPEDB_API void shapedb_options_default(shapedb_options *opt);

/* One admissible frame. */
typedef struct shapedb_frame {
    double T[16];        /* query frame -> normalized frame, row-major    */
    uint8_t *bits;       /* ceil(grid^3 / 8) bytes, little-endian bit
                            order; NULL for the moment kind               */
    size_t n_occupied;   /* set bits (0 for the moment kind)              */
    double *centroids;   /* n_occupied x 3, cell-local, in cell order;
                            NULL unless kind is improved_voxel            */
} shapedb_frame;

/* A descriptor with all its admissible frames, canonical first. Owned by the
 * caller, freed (with its frames' arrays) by shapedb_descriptor_free. */
typedef struct shapedb_descriptor {
    shapedb_kind kind;
    int grid;
    shapedb_occupancy occupancy;
    double volume;       /* of the query solid, in its units              */
    double center[3];    /* centre of mass                                */
    double scale;        /* L = volume^(1/3)                              */
    double moments[3];   /* principal moments of the unit-volume solid,
                            ascending                                     */
    int closed, hull_fallback, inverted; /* flags (0/1)                   */
    shapedb_degenerate degenerate;
    size_t n_frames;     /* 1..SHAPEDB_MAX_FRAMES                         */
    shapedb_frame *frames;
    /* Optional fields (protocol 1 wire keys "inertia" and "genus"); 0 in
     * has_* means absent, so a zeroed struct carries neither.             */
    int has_inertia;     /* shapedb_describe sets 1                        */
    double inertia[9];   /* exact inertia tensor at unit density about the
                            centre, in the query's frame, row-major        */
    int has_genus;       /* shapedb_describe sets 1; 0 = unknown           */
    int64_t genus;       /* genus of the closed cleaned surface (>= 0)     */
} shapedb_descriptor;

SHAPEDB_API void shapedb_descriptor_free(shapedb_descriptor *d);

/* Bytes of a packed occupancy of grid n: ceil(n^3 / 8). */
SHAPEDB_API size_t shapedb_grid_bytes(int grid);

/* Mass properties at unit density of the cleaned, outward-oriented solid. */
typedef struct shapedb_mass {
    double volume;
    double center[3];
    double inertia[9];   /* about the centre of mass, row-major */
} shapedb_mass;

/* Validate a triangle mesh (policy "reject": an open mesh is an error) and
 * compute its mass properties. vertices: n_vertices x 3 doubles; faces:
 * n_faces x 3 indices into vertices. */
SHAPEDB_API int shapedb_mass_properties(shapedb_ctx *ctx,
                            const double *vertices, size_t n_vertices,
                            const int64_t *faces, size_t n_faces,
                            shapedb_mass *out);

/* Validate a triangle mesh and compute its descriptor with all admissible
 * frames. opt may be NULL (defaults). *out is owned by the caller. */
SHAPEDB_API int shapedb_describe(shapedb_ctx *ctx,
                     const double *vertices, size_t n_vertices,
                     const int64_t *faces, size_t n_faces,
                     const shapedb_options *opt, shapedb_descriptor **out);

/* Distance of a query to an entry: the minimum over the query's frames
 * against the entry's canonical (first) frame; *frame is the query frame
 * that achieved it (may be NULL). Kinds, grids and occupancies must match. */
SHAPEDB_API int shapedb_distance(shapedb_ctx *ctx, const shapedb_descriptor *query,
                     const shapedb_descriptor *entry,
                     double *distance, size_t *frame);

/* Frame-level distances (paper eqs. 4, 5, 6). */
SHAPEDB_API double shapedb_moment_distance(const double d1[3], const double d2[3]);
SHAPEDB_API int shapedb_voxel_distance(const uint8_t *bits1, const uint8_t *bits2,
                           int grid, double *distance);
SHAPEDB_API int shapedb_improved_voxel_distance(const uint8_t *bits1,
                                    const double *centroids1,
                                    const uint8_t *bits2,
                                    const double *centroids2,
                                    int grid, double *distance);

/* The msgpack wire form (docs/descriptors.md section 5). encode: *buf is
 * allocated by the library, free it with shapedb_free. decode: fully
 * validated; the descriptor copies what it needs (buf may be freed after). */
SHAPEDB_API int shapedb_descriptor_encode(shapedb_ctx *ctx, const shapedb_descriptor *d,
                              uint8_t **buf, size_t *len);
SHAPEDB_API int shapedb_descriptor_decode(shapedb_ctx *ctx, const uint8_t *buf,
                              size_t len, shapedb_descriptor **out);

/* T^-1 of a similarity T = [[s R, b], [0, 1]] (row-major 4x4). */
SHAPEDB_API void shapedb_invert_transform(const double T[16], double T_inv[16]);

/* ------------------------------------------------------------------ */
/* Typed arrays inside msgpack blobs (the physics payload)             */
/* ------------------------------------------------------------------ */

typedef enum shapedb_dtype {
    SHAPEDB_F8 = 0, /* "<f8" */
    SHAPEDB_F4 = 1, /* "<f4" */
    SHAPEDB_I8 = 2, /* "<i8" */
    SHAPEDB_I4 = 3, /* "<i4" */
    SHAPEDB_U4 = 4, /* "<u4" */
    SHAPEDB_U1 = 5  /* "|u1" */
} shapedb_dtype;

SHAPEDB_API const char *shapedb_dtype_name(int dtype);
SHAPEDB_API size_t shapedb_dtype_size(int dtype);

/* A read-only view of an {dtype, shape, data} array inside a blob. data
 * points into the blob (little-endian, possibly unaligned). */
typedef struct shapedb_array_view {
    shapedb_dtype dtype;
    int ndim;            /* 0..4 */
    uint64_t shape[4];
    size_t count;        /* product of shape (1 when ndim == 0) */
    const uint8_t *data; /* count * itemsize bytes, inside the blob */
    size_t nbytes;
} shapedb_array_view;

/* Look up the typed array stored under `path` in a msgpack map blob. A path
 * is a key, or keys separated by '.' for nested maps, with decimal indices
 * for lists: "modes.frequencies_hz", "mass.inertia",
 * "collision.pieces.0.vertices" (the payload layout of docs/api.md).
 * SHAPEDB_ERR_NOT_FOUND when absent, SHAPEDB_ERR_ENCODING when the blob or
 * the array is malformed. */
SHAPEDB_API int shapedb_blob_array(shapedb_ctx *ctx, const uint8_t *blob, size_t len,
                       const char *path, shapedb_array_view *out);
/* A number (int or float) stored under `path`. */
SHAPEDB_API int shapedb_blob_number(shapedb_ctx *ctx, const uint8_t *blob, size_t len,
                        const char *path, double *out);
/* The keys of the top-level map (or of the map at `path`, NULL = top):
 * calls fn(key, key_len, user) for each; keys point into the blob. */
SHAPEDB_API int shapedb_blob_keys(shapedb_ctx *ctx, const uint8_t *blob, size_t len,
                      const char *path,
                      void (*fn)(const char *key, size_t key_len, void *user),
                      void *user);
/* Copy a view's elements, converted, into dst (capacity n >= view->count). */
SHAPEDB_API int shapedb_array_to_f64(const shapedb_array_view *v, double *dst, size_t n);
SHAPEDB_API int shapedb_array_to_i64(const shapedb_array_view *v, int64_t *dst, size_t n);

/* ------------------------------------------------------------------ */
/* The service (HTTP, libcurl)                                         */
/* ------------------------------------------------------------------ */

typedef struct shapedb_match_options {
    const char *kind;    /* NULL: the service's default (or the
                            descriptor's kind for match_descriptor)      */
    const char *occupancy; /* "surface" | "nodes"; NULL: not sent          */
    const char *mode;    /* "exact" | "paper"; NULL: not sent             */
    int include_physics; /* default 1                                     */
} shapedb_match_options;

SHAPEDB_API void shapedb_match_options_default(shapedb_match_options *opt);

/* A raw msgpack blob owned by the caller (shapedb_blob_free). */
typedef struct shapedb_blob {
    uint8_t *data;
    size_t len;
} shapedb_blob;

SHAPEDB_API void shapedb_blob_free(shapedb_blob *b);

/* The best match. Owned by the caller, freed by shapedb_result_free, which
 * frees the strings and the physics blob too. */
typedef struct shapedb_result {
    int64_t entry_id;
    double distance;
    char *kind;             /* as the service named it                     */
    int64_t frame;          /* query frame that won                        */
    double T[16];           /* query frame -> entry's normalized frame     */
    double T_inv[16];
    double scale;           /* query length scale L                        */
    char *database_name;    /* "" when not sent                            */
    char *database_version; /* "" when not sent                            */
    uint8_t *physics;       /* msgpack blob, NULL when not included        */
    size_t physics_len;
    int has_query_mass;     /* 1 when the service sent query_mass          */
    shapedb_mass query_mass; /* the query's own volume, centre and inertia
                               (unit density, query frame): inline, nothing
                               to free                                      */
} shapedb_result;

SHAPEDB_API void shapedb_result_free(shapedb_result *r);

/* POST /v1/match with the descriptor (all its frames). opt may be NULL. */
SHAPEDB_API int shapedb_match_descriptor(shapedb_ctx *ctx, const shapedb_descriptor *d,
                             const shapedb_match_options *opt,
                             shapedb_result **out);

/* POST /v1/match with the raw mesh: the service validates it (and applies
 * its open-mesh policy). */
SHAPEDB_API int shapedb_match_mesh(shapedb_ctx *ctx,
                       const double *vertices, size_t n_vertices,
                       const int64_t *faces, size_t n_faces,
                       const shapedb_match_options *opt, shapedb_result **out);

/* GET /v1/entries/{id}/physics: the raw blob. */
SHAPEDB_API int shapedb_get_physics(shapedb_ctx *ctx, int64_t entry_id,
                        shapedb_blob **out);

/* Offline halves of the HTTP calls, for tests and custom transports:
 * build a request body (free with shapedb_free) and parse a response body
 * (HTTP status and body as received). */
SHAPEDB_API int shapedb_match_request_descriptor(shapedb_ctx *ctx,
                                     const shapedb_descriptor *d,
                                     const shapedb_match_options *opt,
                                     uint8_t **body, size_t *len);
SHAPEDB_API int shapedb_match_request_mesh(shapedb_ctx *ctx,
                               const double *vertices, size_t n_vertices,
                               const int64_t *faces, size_t n_faces,
                               const shapedb_match_options *opt,
                               uint8_t **body, size_t *len);
SHAPEDB_API int shapedb_match_response_parse(shapedb_ctx *ctx, long http_status,
                                 const uint8_t *body, size_t len,
                                 shapedb_result **out);

#ifdef __cplusplus
}
#endif

#endif /* SHAPEDB_H */
