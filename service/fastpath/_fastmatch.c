/*
 * service.fastpath._fastmatch, FastMatch: the compiled path of POST /v1/match
 * for its common request, a precomputed descriptor in a msgpack body,
 * answered in the normalized frame in msgpack. service/fastpath/__init__.py
 * decides when it may be tried.
 *
 * It only ever accepts. match(body, max_k, radius) returns None unless the
 * Python path (service.matching.parse_request -> run -> codecs.dumps: the
 * MatchRequest model, the SDK's descriptor_from_wire, the index search)
 * answers the body with a 200; then it returns the response the Python path
 * builds, byte for byte, up to its last field (see below), with the same
 * search (the scans of service/index/_scan.c, called through its
 * capsule, service/index/_scan.h). None is also the answer to
 * anything unusual that Python may accept (extra keys, base64 text, nested
 * flags, a str8 header where a fixstr would do is fine, ...): the caller then
 * runs the Python path, which answers or raises its typed error. Accepted:
 *
 *   request map, each key at most once: descriptor (map, required), kind,
 *     occupancy (nil or a name), mode ("exact" | "paper"), radius (nil or
 *     0..32768), k (1..max_k), include_physics (bool), frame ("normalized"),
 *     open_mesh ("hull" | "reject"); nothing after it;
 *   descriptor map: protocol 1, kind, grid (the database's), occupancy
 *     (default "surface"), volume and scale (numbers in the SDK's VOLUME_RANGE,
 *     SCALE_RANGE), center and moments (3 numbers in CENTER_RANGE, MOMENT_RANGE;
 *     m0 <= m1 <= m2), inertia (optional: <f8 [3, 3]
 *     finite, exactly symmetric), genus (optional: 0..2^31-1), flags (at most 15 ASCII keys
 *     to nil, bool, integer, float or ASCII string), frames (1..16 maps of T
 *     and, by kind, bits and centroids, as typed arrays {dtype, shape, data}
 *     with bin data: T <f8 [4, 4] finite, a similarity scaling by 1 / scale, its origin
 *     within FRAME_ORIGIN_MAX / scale; bits |u1 [B], padding clear, at
 *     least one cell; centroids <f8 [count, 3] in [0, 1]).
 *
 * The response: the 15-entry map of matching.run(), in its order, with
 * msgpack-python's encodings (smallest int form, float64, fixstr/str8..,
 * bin); with include_physics it ends with the key "physics", and the caller
 * appends the payload (a bin) read from the store. T_inv is shapedb.geometry.invert_transform's
 * arithmetic, operation for operation (compiled with -ffp-contract=off).
 * tests/service/test_fastmatch.py checks the equality against the Python path.
 *
 * match_batch(body, max_k, radius, max_batch) does the same for each query of
 * a {"queries": [...]} body (None for the whole body if it is not exactly
 * that, within max_batch; None in a query's slot for a query declined).
 *
 * Buffers: the body is read in place (the caller's bytes object, kept alive
 * by the call) without the GIL; the scans, row ids and strings given to the
 * constructor are referenced until the object is freed.
 */
#include "../index/_scan.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "FastMatch reads little-endian typed-array data in place"
#endif

#define N_KINDS 3
#define N_OCCS 2
#define MAX_FLAGS 15
#define MAX_DEPTH 8
#define MAX_RADIUS 32768
#define NAME_MAX_LEN 31

enum { K_MOMENT, K_VOXEL, K_IMPROVED };

/* The index's scans (service.index._scan's capsule), set once at import. */
static const ScanAPI *api;

typedef struct {
    PyObject *scan; /* VoxelScan or MomentScan, or NULL: no index for this (kind, occupancy) */
    PyObject *name; /* the variant's name (str), as the metrics label it */
    Py_buffer rows; /* (n,) int64: index row -> entry id */
    int kind;       /* the variant's kind (K_*) */
} Variant;

/* A closed range [lo, hi] of a descriptor's number (NaN is in none). */
typedef struct {
    double lo, hi;
} Range;

typedef struct {
    PyObject_HEAD
    int grid, n_bytes, surface;
    char kinds[N_KINDS][NAME_MAX_LEN + 1];
    char occs[N_OCCS][NAME_MAX_LEN + 1];
    Variant var[N_KINDS * N_OCCS]; /* by the descriptor's (kind, occupancy) */
    PyObject *dbref;               /* bytes: the msgpack of {"name", "version"} */
    char ref_head[64], ref_tail[64]; /* physics_ref = head + entry id + tail */
    double sim_tol;                  /* the SDK's SIMILARITY_TOL */
    Range volume, scale, center, moment; /* the SDK's VOLUME_RANGE, SCALE_RANGE, ... (shapedb.wire) */
    double origin_max;                   /* the SDK's FRAME_ORIGIN_MAX */
    PyObject *mode_name[2];        /* "paper", "exact" */
} FastMatch;

/* ------------------------------------------------------------ field tables
 *
 * Every key this file reads or writes, in one place. The module exposes them
 * (DESCRIPTOR_FIELDS, ...), and tests/service/test_fastmatch.py compares them
 * with the Python field lists: shapedb.wire.DESCRIPTOR_FIELDS and
 * FRAME_FIELDS, service.schemas.MatchRequest and MatchResponse (with its
 * nested models). A field added on one side only fails that test. */

/* The request's fields this path accepts (a subset of MatchRequest's). */
enum { Q_DESCRIPTOR, Q_KIND, Q_OCC, Q_MODE, Q_RADIUS, Q_K, Q_PHYSICS, Q_FRAME, Q_OPEN_MESH, N_REQUEST };
static const char *const REQUEST_FIELDS[N_REQUEST] = {"descriptor", "kind", "occupancy", "mode", "radius", "k",
                                                      "include_physics", "frame", "open_mesh"};

/* The descriptor's wire fields (shapedb.wire.DESCRIPTOR_FIELDS, in its order) and which are required. */
enum { D_PROTOCOL, D_KIND, D_GRID, D_OCC, D_VOLUME, D_CENTER, D_SCALE, D_MOMENTS, D_INERTIA, D_GENUS, D_FLAGS,
       D_FRAMES, N_DESCRIPTOR };
static const char *const DESCRIPTOR_FIELDS[N_DESCRIPTOR] = {"protocol", "kind",    "grid",    "occupancy",
                                                            "volume",   "center",  "scale",   "moments",
                                                            "inertia",  "genus",   "flags",   "frames"};
static const int DESCRIPTOR_REQUIRED[N_DESCRIPTOR] = {1, 1, 1, 0, 1, 1, 1, 1, 0, 0, 0, 1};

/* A frame's fields (shapedb.wire.FRAME_FIELDS): T always; bits and centroids by kind. */
enum { F_T, F_BITS, F_CENTROIDS, N_FRAME };
static const char *const FRAME_FIELDS[N_FRAME] = {"T", "bits", "centroids"};

/* A typed array (service.schemas.TypedArray; shapedb.wire.encode_array). */
enum { A_DTYPE, A_SHAPE, A_DATA, N_ARRAY };
static const char *const TYPED_ARRAY_KEYS[N_ARRAY] = {"dtype", "shape", "data"};

/* The response (service.schemas.MatchResponse, in field order; its last, link, is never
 * sent here: this path answers no mesh query), then its nested maps. */
enum { R_ENTRY_ID, R_DISTANCE, R_KIND, R_OCC, R_FRAME, R_T, R_T_INV, R_SCALE, R_QUERY_MASS, R_FLAGS, R_DATABASE,
       R_SEARCH, R_HITS, R_PHYSICS_FRAME, R_PHYSICS, R_PHYSICS_REF, N_RESPONSE };
static const char *const RESPONSE_KEYS[N_RESPONSE] = {
    "entry_id", "distance", "kind",   "occupancy", "frame", "T",             "T_inv",   "scale",
    "query_mass", "flags",  "database", "search",  "hits",  "physics_frame", "physics", "physics_ref"};
enum { M_VOLUME, M_CENTER, M_INERTIA, N_QUERY_MASS };
static const char *const QUERY_MASS_KEYS[N_QUERY_MASS] = {"volume", "center", "inertia"};
enum { S_MODE, S_VISITED, S_SCANNED, S_MICROS, N_SEARCH };
static const char *const SEARCH_KEYS[N_SEARCH] = {"mode", "buckets_visited", "entries_scanned", "micros"};
enum { H_ENTRY_ID, H_DISTANCE, H_FRAME, H_PHYSICS_REF, N_HIT };
static const char *const HIT_KEYS[N_HIT] = {"entry_id", "distance", "frame", "physics_ref"};

/* ------------------------------------------------------------ msgpack reader */

typedef struct {
    const uint8_t *p, *e;
} Rd;

enum { V_NIL, V_FALSE, V_TRUE, V_UINT, V_NINT, V_FLOAT, V_STR, V_BIN, V_ARR, V_MAP };

typedef struct {
    int t;
    uint64_t u;       /* V_UINT */
    int64_t i;        /* V_NINT (< 0) */
    double f;         /* V_FLOAT (float32 widened) */
    const uint8_t *s; /* V_STR, V_BIN */
    uint32_t n;       /* V_STR, V_BIN bytes; V_ARR, V_MAP elements */
} Val;

static uint64_t be(const uint8_t *p, int n)
{
    uint64_t x = 0;
    for (int i = 0; i < n; i++)
        x = (x << 8) | p[i];
    return x;
}

/* One header (and a str's or bin's bytes); -1 on truncation or an ext type. */
static int rd(Rd *r, Val *v)
{
    if (r->p >= r->e)
        return -1;
    const uint8_t b = *r->p++;
    int len = 0; /* bytes of a length or value that follow */
    if (b <= 0x7f) {
        v->t = V_UINT;
        v->u = b;
        return 0;
    }
    if (b >= 0xe0) {
        v->t = V_NINT;
        v->i = (int8_t)b;
        return 0;
    }
    if ((b & 0xf0) == 0x80 || (b & 0xf0) == 0x90) {
        v->t = (b & 0xf0) == 0x80 ? V_MAP : V_ARR;
        v->n = b & 0x0f;
        goto count;
    }
    if ((b & 0xe0) == 0xa0) {
        v->t = V_STR;
        v->n = b & 0x1f;
        goto bytes;
    }
    switch (b) {
    case 0xc0: v->t = V_NIL; return 0;
    case 0xc2: v->t = V_FALSE; return 0;
    case 0xc3: v->t = V_TRUE; return 0;
    case 0xc4: case 0xc5: case 0xc6: v->t = V_BIN; len = 1 << (b - 0xc4); break;
    case 0xd9: case 0xda: case 0xdb: v->t = V_STR; len = 1 << (b - 0xd9); break;
    case 0xdc: case 0xdd: v->t = V_ARR; len = 2 << (b - 0xdc); break;
    case 0xde: case 0xdf: v->t = V_MAP; len = 2 << (b - 0xde); break;
    case 0xca: case 0xcb: {
        const int w = b == 0xca ? 4 : 8;
        if (r->e - r->p < w)
            return -1;
        const uint64_t x = be(r->p, w);
        r->p += w;
        v->t = V_FLOAT;
        if (w == 4) {
            const uint32_t x32 = (uint32_t)x;
            float f;
            memcpy(&f, &x32, 4);
            v->f = f;
        } else {
            memcpy(&v->f, &x, 8);
        }
        return 0;
    }
    case 0xcc: case 0xcd: case 0xce: case 0xcf: {
        const int w = 1 << (b - 0xcc);
        if (r->e - r->p < w)
            return -1;
        v->t = V_UINT;
        v->u = be(r->p, w);
        r->p += w;
        return 0;
    }
    case 0xd0: case 0xd1: case 0xd2: case 0xd3: {
        const int w = 1 << (b - 0xd0);
        if (r->e - r->p < w)
            return -1;
        uint64_t x = be(r->p, w);
        r->p += w;
        if (w < 8 && (x >> (8 * w - 1)) & 1)
            x |= ~(uint64_t)0 << (8 * w); /* sign-extend */
        const int64_t s = (int64_t)x;
        if (s >= 0) {
            v->t = V_UINT;
            v->u = (uint64_t)s;
        } else {
            v->t = V_NINT;
            v->i = s;
        }
        return 0;
    }
    default:
        return -1; /* 0xc1 (never used), ext types */
    }
    if (r->e - r->p < len)
        return -1;
    v->n = (uint32_t)be(r->p, len);
    r->p += len;
    if (v->t == V_ARR || v->t == V_MAP)
        goto count;
bytes:
    if ((uint64_t)(r->e - r->p) < v->n)
        return -1;
    v->s = r->p;
    r->p += v->n;
    return 0;
count: /* every element needs at least one byte */
    if ((uint64_t)(r->e - r->p) < (uint64_t)v->n * (v->t == V_MAP ? 2 : 1))
        return -1;
    return 0;
}

/* Skip one whole value (nesting at most MAX_DEPTH); -1 on malformed input. */
static int skip(Rd *r, int depth)
{
    Val v;
    if (depth > MAX_DEPTH || rd(r, &v) < 0)
        return -1;
    if (v.t == V_ARR || v.t == V_MAP) {
        const uint64_t n = (uint64_t)v.n * (v.t == V_MAP ? 2 : 1);
        for (uint64_t i = 0; i < n; i++)
            if (skip(r, depth + 1) < 0)
                return -1;
    }
    return 0;
}

/* Set bits of each byte value (no popcnt instruction is assumed here). */
static const uint8_t POPCOUNT8[256] = {
#define B2(n) n, n + 1, n + 1, n + 2
#define B4(n) B2(n), B2(n + 1), B2(n + 1), B2(n + 2)
#define B6(n) B4(n), B4(n + 1), B4(n + 1), B4(n + 2)
    B6(0), B6(1), B6(1), B6(2)
#undef B2
#undef B4
#undef B6
};

static int str_is(const Val *v, const char *lit)
{
    const size_t n = strlen(lit);
    return v->t == V_STR && v->n == n && memcmp(v->s, lit, n) == 0;
}

static int ascii(const Val *v)
{
    for (uint32_t i = 0; i < v->n; i++)
        if (v->s[i] >= 0x80)
            return 0;
    return 1;
}

/* The value of a map at r (n pairs, keys among names[0..m)): pos[i] is where
 * names[i]'s value starts (NULL if absent). -1 on an unknown, non-str or
 * repeated key, or malformed input. */
static int fields(Rd *r, uint32_t n, const char *const *names, int m, const uint8_t **pos)
{
    for (int i = 0; i < m; i++)
        pos[i] = NULL;
    for (uint32_t j = 0; j < n; j++) {
        Val key;
        if (rd(r, &key) < 0 || key.t != V_STR)
            return -1;
        int i = 0;
        while (i < m && !str_is(&key, names[i]))
            i++;
        if (i == m || pos[i] != NULL)
            return -1;
        pos[i] = r->p;
        if (skip(r, 1) < 0)
            return -1;
    }
    return 0;
}

/* The value at pos (within [.., e)): a reader positioned there, and its header. */
static int at(const uint8_t *pos, const uint8_t *e, Rd *r, Val *v)
{
    r->p = pos;
    r->e = e;
    return rd(r, v);
}

static int number(const Val *v, double *x)
{
    switch (v->t) {
    case V_UINT: *x = (double)v->u; return 0;
    case V_NINT: *x = (double)v->i; return 0;
    case V_FLOAT: *x = v->f; return 0;
    default: return -1;
    }
}

static int integer(const Val *v, int64_t lo, int64_t hi, int64_t *x)
{
    if (v->t == V_UINT && v->u <= (uint64_t)INT64_MAX)
        *x = (int64_t)v->u;
    else if (v->t == V_NINT)
        *x = v->i;
    else
        return -1;
    return *x >= lo && *x <= hi ? 0 : -1;
}

/* A number in the range b (shapedb.wire._number). */
static int in_range(const Val *v, Range b, double *x)
{
    return number(v, x) < 0 || !(b.lo <= *x && *x <= b.hi) ? -1 : 0;
}

/* A list of 3 numbers in the range b. */
static int vector3(const uint8_t *pos, const uint8_t *e, Range b, double out[3])
{
    Rd r;
    Val v;
    if (at(pos, e, &r, &v) < 0 || v.t != V_ARR || v.n != 3)
        return -1;
    for (int i = 0; i < 3; i++)
        if (rd(&r, &v) < 0 || in_range(&v, b, &out[i]) < 0)
            return -1;
    return 0;
}

/* A typed array {dtype, shape, data} of exactly this dtype, shape (ndim dims)
 * and nbytes of bin data: its data, or NULL. */
static const uint8_t *typed(const uint8_t *pos, const uint8_t *e, const char *dtype, int ndim,
                            const int64_t *shape, uint64_t nbytes)
{
    const uint8_t *p[N_ARRAY];
    Rd r;
    Val v;
    if (at(pos, e, &r, &v) < 0 || v.t != V_MAP || v.n != N_ARRAY
        || fields(&r, N_ARRAY, TYPED_ARRAY_KEYS, N_ARRAY, p) < 0)
        return NULL;
    if (at(p[A_DTYPE], e, &r, &v) < 0 || !str_is(&v, dtype))
        return NULL;
    if (at(p[A_SHAPE], e, &r, &v) < 0 || v.t != V_ARR || v.n != (uint32_t)ndim)
        return NULL;
    for (int i = 0; i < ndim; i++) {
        int64_t d;
        if (rd(&r, &v) < 0 || integer(&v, shape[i], shape[i], &d) < 0)
            return NULL;
    }
    if (at(p[A_DATA], e, &r, &v) < 0 || v.t != V_BIN || v.n != nbytes)
        return NULL;
    return v.s;
}

/* ------------------------------------------------------------------ request */

typedef struct {
    int kind, occ, nf, exact, include_physics;
    int64_t k, radius;
    int64_t genus; /* the descriptor's genus, -1 when absent (unknown) */
    double scale, moments[3], volume, center[3];
    const uint8_t *inertia; /* the descriptor's exact inertia (72 bytes, <f8 3x3), or NULL */
    const uint8_t *T[MAX_FRAMES], *bits[MAX_FRAMES], *cents[MAX_FRAMES];
    int64_t count[MAX_FRAMES];
    int nflags;
    Val fkey[MAX_FLAGS], fval[MAX_FLAGS];
} Req;

static int name_of(const Val *v, const char (*names)[NAME_MAX_LEN + 1], int m)
{
    for (int i = 0; i < m; i++)
        if (str_is(v, names[i]))
            return i;
    return -1;
}

static int parse_flags(const uint8_t *pos, const uint8_t *e, Req *q)
{
    Rd r;
    Val m;
    if (at(pos, e, &r, &m) < 0 || m.t != V_MAP || m.n > MAX_FLAGS)
        return -1;
    q->nflags = (int)m.n;
    for (int i = 0; i < q->nflags; i++) {
        Val *key = &q->fkey[i], *val = &q->fval[i];
        if (rd(&r, key) < 0 || key->t != V_STR || !ascii(key) || rd(&r, val) < 0)
            return -1;
        for (int j = 0; j < i; j++)
            if (q->fkey[j].n == key->n && memcmp(q->fkey[j].s, key->s, key->n) == 0)
                return -1;
        if (val->t == V_STR ? !ascii(val) : (val->t == V_BIN || val->t == V_ARR || val->t == V_MAP))
            return -1;
    }
    return 0;
}

/* Whether the finite T (row-major) is a similarity: the SDK's similarity_mask
 * (shapedb/geometry/frames.py), the same IEEE operations in the same order. */
static int is_similarity(const double t[16], double tol)
{
    const double s2 = (t[0] * t[0] + t[1] * t[1]) + t[2] * t[2];
    if (!(s2 > 0.0 && s2 < INFINITY) || t[12] != 0.0 || t[13] != 0.0 || t[14] != 0.0 || t[15] != 1.0)
        return 0;
    const double limit = tol * s2;
    for (int i = 0; i < 3; i++)
        for (int j = i; j < 3; j++) {
            const double *a = t + 4 * i, *b = t + 4 * j;
            const double g = (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2];
            if (!(fabs(i == j ? g - s2 : g) <= limit))
                return 0;
        }
    return 1;
}

/* Whether the similarity t scales by 1 / scale (its rows' squared norm times scale^2 within tol
 * of 1) and moves the origin within origin_max / scale (shapedb.wire._frame_in_range). */
static int frame_in_range(const double t[16], double scale, double tol, double origin_max)
{
    const double s2 = (t[0] * t[0] + t[1] * t[1]) + t[2] * t[2];
    const double b = fmax(fmax(fabs(t[3]), fabs(t[7])), fabs(t[11]));
    return fabs(s2 * (scale * scale) - 1.0) <= tol && b * scale <= origin_max;
}

static int parse_frames(const FastMatch *fm, const uint8_t *pos, const uint8_t *e, Req *q)
{
    static const int64_t shape_t[2] = {4, 4};
    const int cells = fm->grid * fm->grid * fm->grid, nb = fm->n_bytes;
    const unsigned pad = cells % 8 ? (0xFFu << (cells % 8)) & 0xFFu : 0u;
    const int64_t shape_b[1] = {nb};
    Rd r;
    Val a;
    if (at(pos, e, &r, &a) < 0 || a.t != V_ARR || a.n < 1 || a.n > MAX_FRAMES)
        return -1;
    q->nf = (int)a.n;
    for (int f = 0; f < q->nf; f++) {
        const uint8_t *p[N_FRAME];
        Val m;
        if (rd(&r, &m) < 0 || m.t != V_MAP || fields(&r, m.n, FRAME_FIELDS, N_FRAME, p) < 0 || p[F_T] == NULL)
            return -1;
        const uint8_t *t = typed(p[F_T], e, "<f8", 2, shape_t, 128);
        if (t == NULL)
            return -1;
        double T[16];
        memcpy(T, t, sizeof T);
        for (int i = 0; i < 16; i++)
            if (!isfinite(T[i]))
                return -1;
        if (!is_similarity(T, fm->sim_tol) || !frame_in_range(T, q->scale, fm->sim_tol, fm->origin_max))
            return -1;
        q->T[f] = t;
        if (q->kind == K_MOMENT) {
            if (p[F_BITS] != NULL || p[F_CENTROIDS] != NULL)
                return -1;
            continue;
        }
        const uint8_t *b = p[F_BITS] ? typed(p[F_BITS], e, "|u1", 1, shape_b, (uint64_t)nb) : NULL;
        if (b == NULL || (pad && (b[nb - 1] & pad)))
            return -1;
        int64_t count = 0;
        for (int i = 0; i < nb; i++)
            count += POPCOUNT8[b[i]];
        if (count == 0)
            return -1;
        q->bits[f] = b;
        q->count[f] = count;
        if (q->kind == K_VOXEL) {
            if (p[F_CENTROIDS] != NULL)
                return -1;
            continue;
        }
        const int64_t shape_c[2] = {count, 3};
        const uint8_t *c = p[F_CENTROIDS] ? typed(p[F_CENTROIDS], e, "<f8", 2, shape_c, 24 * (uint64_t)count) : NULL;
        if (c == NULL)
            return -1;
        for (int64_t i = 0; i < 3 * count; i++) {
            double x;
            memcpy(&x, c + 8 * i, 8);
            if (!(x >= 0.0 && x <= 1.0)) /* NaN fails too */
                return -1;
        }
        q->cents[f] = c;
    }
    return 0;
}

/* The optional exact inertia: <f8 [3, 3], finite and exactly symmetric (the SDK's wire._inertia). */
static const uint8_t *parse_inertia(const uint8_t *pos, const uint8_t *e)
{
    static const int64_t shape[2] = {3, 3};
    const uint8_t *data = typed(pos, e, "<f8", 2, shape, 72);
    double j[9];
    if (data == NULL)
        return NULL;
    memcpy(j, data, sizeof j);
    for (int i = 0; i < 9; i++)
        if (!isfinite(j[i]))
            return NULL;
    return j[1] == j[3] && j[2] == j[6] && j[5] == j[7] ? data : NULL;
}

static int parse_descriptor(const FastMatch *fm, const uint8_t *pos, const uint8_t *e, Req *q)
{
    const uint8_t *p[N_DESCRIPTOR];
    Rd r;
    Val v;
    int64_t x;
    if (at(pos, e, &r, &v) < 0 || v.t != V_MAP || fields(&r, v.n, DESCRIPTOR_FIELDS, N_DESCRIPTOR, p) < 0)
        return -1;
    for (int i = 0; i < N_DESCRIPTOR; i++)
        if (DESCRIPTOR_REQUIRED[i] && p[i] == NULL)
            return -1;
    if (at(p[D_PROTOCOL], e, &r, &v) < 0 || integer(&v, 1, 1, &x) < 0)
        return -1;
    if (at(p[D_KIND], e, &r, &v) < 0 || (q->kind = name_of(&v, fm->kinds, N_KINDS)) < 0)
        return -1;
    if (at(p[D_GRID], e, &r, &v) < 0 || integer(&v, fm->grid, fm->grid, &x) < 0)
        return -1;
    q->occ = fm->surface;
    if (p[D_OCC] && (at(p[D_OCC], e, &r, &v) < 0 || (q->occ = name_of(&v, fm->occs, N_OCCS)) < 0))
        return -1;
    if (at(p[D_VOLUME], e, &r, &v) < 0 || in_range(&v, fm->volume, &q->volume) < 0)
        return -1;
    if (at(p[D_SCALE], e, &r, &v) < 0 || in_range(&v, fm->scale, &q->scale) < 0)
        return -1;
    if (vector3(p[D_CENTER], e, fm->center, q->center) < 0 || vector3(p[D_MOMENTS], e, fm->moment, q->moments) < 0)
        return -1;
    q->inertia = NULL;
    if (p[D_INERTIA] && (q->inertia = parse_inertia(p[D_INERTIA], e)) == NULL)
        return -1;
    q->genus = -1;
    if (p[D_GENUS] && (at(p[D_GENUS], e, &r, &v) < 0 || integer(&v, 0, INT32_MAX, &q->genus) < 0))
        return -1;
    if (!(q->moments[0] <= q->moments[1] && q->moments[1] <= q->moments[2]))
        return -1;
    q->nflags = 0;
    if (p[D_FLAGS] && parse_flags(p[D_FLAGS], e, q) < 0)
        return -1;
    return parse_frames(fm, p[D_FRAMES], e, q);
}

/* 0 and q filled: a request the Python path answers (up to the search); -1: not shown here. */
static int parse_request(const FastMatch *fm, const uint8_t *buf, Py_ssize_t len, int64_t max_k,
                         int64_t default_radius, Req *q)
{
    const uint8_t *p[N_REQUEST], *e = buf + len;
    Rd r = {buf, e};
    Val v;
    if (rd(&r, &v) < 0 || v.t != V_MAP || fields(&r, v.n, REQUEST_FIELDS, N_REQUEST, p) < 0 || r.p != e)
        return -1;
    int kind = -1, occ = -1;
    if (p[Q_KIND] && (at(p[Q_KIND], e, &r, &v) < 0 || (v.t != V_NIL && (kind = name_of(&v, fm->kinds, N_KINDS)) < 0)))
        return -1;
    if (p[Q_OCC] && (at(p[Q_OCC], e, &r, &v) < 0 || (v.t != V_NIL && (occ = name_of(&v, fm->occs, N_OCCS)) < 0)))
        return -1;
    q->exact = 1;
    if (p[Q_MODE]) {
        if (at(p[Q_MODE], e, &r, &v) < 0 || !(str_is(&v, "exact") || str_is(&v, "paper")))
            return -1;
        q->exact = str_is(&v, "exact");
    }
    q->radius = default_radius;
    if (p[Q_RADIUS] && (at(p[Q_RADIUS], e, &r, &v) < 0 || (v.t != V_NIL && integer(&v, 0, MAX_RADIUS, &q->radius) < 0)))
        return -1;
    q->k = 1;
    if (p[Q_K] && (at(p[Q_K], e, &r, &v) < 0 || integer(&v, 1, max_k < MAX_K ? max_k : MAX_K, &q->k) < 0))
        return -1;
    q->include_physics = 1;
    if (p[Q_PHYSICS]) {
        if (at(p[Q_PHYSICS], e, &r, &v) < 0 || (v.t != V_TRUE && v.t != V_FALSE))
            return -1;
        q->include_physics = v.t == V_TRUE;
    }
    if (p[Q_FRAME] && (at(p[Q_FRAME], e, &r, &v) < 0 || !str_is(&v, "normalized")))
        return -1;
    if (p[Q_OPEN_MESH] && (at(p[Q_OPEN_MESH], e, &r, &v) < 0 || !(str_is(&v, "hull") || str_is(&v, "reject"))))
        return -1;
    if (!p[Q_DESCRIPTOR] || parse_descriptor(fm, p[Q_DESCRIPTOR], e, q) < 0)
        return -1;
    return (kind >= 0 && kind != q->kind) || (occ >= 0 && occ != q->occ) ? -1 : 0;
}

/* ------------------------------------------------------------ msgpack writer */

typedef struct {
    uint8_t *b;
    size_t n, cap;
    int oom;
} Wr;

static uint8_t *w_room(Wr *w, size_t k)
{
    if (w->oom)
        return NULL;
    if (w->n + k > w->cap) {
        size_t cap = w->cap ? w->cap : 1024;
        while (cap < w->n + k)
            cap *= 2;
        uint8_t *nb = realloc(w->b, cap);
        if (nb == NULL) {
            w->oom = 1;
            return NULL;
        }
        w->b = nb;
        w->cap = cap;
    }
    uint8_t *at = w->b + w->n;
    w->n += k;
    return at;
}

static void w_be(Wr *w, uint8_t head, uint64_t x, int bytes)
{
    uint8_t *p = w_room(w, 1 + (size_t)bytes);
    if (p == NULL)
        return;
    p[0] = head;
    for (int i = 0; i < bytes; i++)
        p[1 + i] = (uint8_t)(x >> (8 * (bytes - 1 - i)));
}

/* Headers as msgpack-python writes them (use_bin_type=True). */
static void w_len(Wr *w, uint64_t n, uint8_t fix, uint64_t fixmax, uint8_t h8, uint8_t h16, uint8_t h32)
{
    if (n <= fixmax)
        w_be(w, (uint8_t)(fix | n), 0, 0);
    else if (h8 && n < 0x100)
        w_be(w, h8, n, 1);
    else if (n < 0x10000)
        w_be(w, h16, n, 2);
    else
        w_be(w, h32, n, 4);
}

static void w_map(Wr *w, uint64_t n) { w_len(w, n, 0x80, 15, 0, 0xde, 0xdf); }
static void w_arr(Wr *w, uint64_t n) { w_len(w, n, 0x90, 15, 0, 0xdc, 0xdd); }

static void w_strn(Wr *w, const uint8_t *s, size_t n)
{
    w_len(w, n, 0xa0, 31, 0xd9, 0xda, 0xdb);
    uint8_t *p = w_room(w, n);
    if (p != NULL)
        memcpy(p, s, n);
}

static void w_str(Wr *w, const char *s) { w_strn(w, (const uint8_t *)s, strlen(s)); }

static void w_bin(Wr *w, const uint8_t *s, size_t n)
{
    if (n < 0x100)
        w_be(w, 0xc4, n, 1);
    else if (n < 0x10000)
        w_be(w, 0xc5, n, 2);
    else
        w_be(w, 0xc6, n, 4);
    uint8_t *p = w_room(w, n);
    if (p != NULL)
        memcpy(p, s, n);
}

static void w_uint(Wr *w, uint64_t x)
{
    if (x < 0x80)
        w_be(w, (uint8_t)x, 0, 0);
    else if (x < 0x100)
        w_be(w, 0xcc, x, 1);
    else if (x < 0x10000)
        w_be(w, 0xcd, x, 2);
    else if (x < 0x100000000ull)
        w_be(w, 0xce, x, 4);
    else
        w_be(w, 0xcf, x, 8);
}

static void w_int(Wr *w, int64_t x)
{
    if (x >= 0)
        w_uint(w, (uint64_t)x);
    else if (x >= -32)
        w_be(w, (uint8_t)x, 0, 0);
    else if (x >= -128)
        w_be(w, 0xd0, (uint64_t)x & 0xff, 1);
    else if (x >= -32768)
        w_be(w, 0xd1, (uint64_t)x & 0xffff, 2);
    else if (x >= -2147483648ll)
        w_be(w, 0xd2, (uint64_t)x & 0xffffffffu, 4);
    else
        w_be(w, 0xd3, (uint64_t)x, 8);
}

static void w_f64(Wr *w, double d)
{
    uint64_t x;
    memcpy(&x, &d, 8);
    w_be(w, 0xcb, x, 8);
}

static void w_val(Wr *w, const Val *v)
{
    switch (v->t) {
    case V_NIL: w_be(w, 0xc0, 0, 0); break;
    case V_FALSE: w_be(w, 0xc2, 0, 0); break;
    case V_TRUE: w_be(w, 0xc3, 0, 0); break;
    case V_UINT: w_uint(w, v->u); break;
    case V_NINT: w_int(w, v->i); break;
    case V_FLOAT: w_f64(w, v->f); break;
    case V_STR: w_strn(w, v->s, v->n); break;
    default: w->oom = 1; /* not reached: parse_flags admits scalars only */
    }
}

/* {"dtype": "<f8", "shape": [n] or [n, n], "data": 8 n^ndim bytes} */
static void w_f8(Wr *w, const uint8_t *data, int ndim, int n)
{
    w_map(w, N_ARRAY);
    w_str(w, TYPED_ARRAY_KEYS[A_DTYPE]);
    w_str(w, "<f8");
    w_str(w, TYPED_ARRAY_KEYS[A_SHAPE]);
    w_arr(w, (uint64_t)ndim);
    for (int i = 0; i < ndim; i++)
        w_uint(w, (uint64_t)n);
    w_str(w, TYPED_ARRAY_KEYS[A_DATA]);
    w_bin(w, data, (size_t)(ndim == 1 ? 8 * n : 8 * n * n));
}

/* {"dtype": "<f8", "shape": [4, 4], "data": 128 bytes} */
static void w_matrix(Wr *w, const uint8_t *data) { w_f8(w, data, 2, 4); }

/* shapedb.geometry.moments_inertia, operation for operation: the inertia that
 * the moments and the frame T (row-major 4x4) imply, L the descriptor's scale. */
static void moments_inertia(const double m[3], const double t[16], double scale, double out[9])
{
    const double sc2 = scale * scale, sc7 = sc2 * sc2 * sc2 * scale;
    for (int i = 0; i < 3; i++)
        for (int j = i; j < 3; j++) {
            const double v = (t[i] * m[0] * t[j] + t[4 + i] * m[1] * t[4 + j] + t[8 + i] * m[2] * t[8 + j]) * sc7;
            out[3 * i + j] = out[3 * j + i] = v;
        }
}

/* "query_mass": {"volume", "center" <f8 [3], "inertia" <f8 [3, 3]} (matching.query_mass_tree). */
static void w_query_mass(Wr *w, const Req *q)
{
    double j[9], T0[16];
    if (q->inertia != NULL) {
        memcpy(j, q->inertia, sizeof j);
    } else {
        memcpy(T0, q->T[0], sizeof T0);
        moments_inertia(q->moments, T0, q->scale, j);
    }
    w_str(w, RESPONSE_KEYS[R_QUERY_MASS]);
    w_map(w, N_QUERY_MASS);
    w_str(w, QUERY_MASS_KEYS[M_VOLUME]);
    w_f64(w, q->volume);
    w_str(w, QUERY_MASS_KEYS[M_CENTER]);
    w_f8(w, (const uint8_t *)q->center, 1, 3);
    w_str(w, QUERY_MASS_KEYS[M_INERTIA]);
    w_f8(w, (const uint8_t *)j, 2, 3);
}

/* shapedb.geometry.invert_transform, operation for operation. */
static void invert_similarity(const double t[16], double inv[16])
{
    const double a = t[0], b = t[1], c = t[2];
    const double s2 = a * a + b * b + c * c;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            inv[4 * i + j] = t[4 * j + i] / s2;
        const double acc = t[i] * t[3] + t[4 + i] * t[7] + t[8 + i] * t[11];
        inv[4 * i + 3] = -acc / s2;
    }
    inv[12] = inv[13] = inv[14] = 0.0;
    inv[15] = 1.0;
}

/* ------------------------------------------------------------------- match */

typedef struct {
    Wr out;
    int64_t entry_id;
    int64_t micros;
    int mode_exact, variant;
} Answer;

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

enum { DECLINE = 1, NOMEM = -1 };

/* Search and encode an accepted request (no Python calls: runs without the GIL). */
static int answer(const FastMatch *fm, const Req *q, const uint8_t *dbref, size_t dbref_len, Answer *ans)
{
    const int vi = q->kind * N_OCCS + q->occ;
    const Variant *var = &fm->var[vi];
    TopK top = {0, 0, NULL, NULL, NULL};
    Stats st = {0, 0, 0};
    Query qu = {0};
    int rc = 0;
    int64_t t0 = 0, t1 = 0;
    Py_ssize_t n_index;
    if (var->scan == NULL)
        return DECLINE;
    if (var->kind == K_MOMENT) {
        const MomentScan *ms = (const MomentScan *)var->scan;
        unsigned char *seen = calloc((size_t)(ms->n > 0 ? ms->n : 1), 1);
        n_index = ms->n;
        if (seen == NULL || api->topk_alloc(&top, (int)q->k, n_index) < 0) {
            free(seen);
            rc = NOMEM;
            goto done;
        }
        t0 = now_ns();
        const int mrc = api->moment_run(ms, q->moments, 1, (int32_t)q->genus, &top, seen, &st.scanned);
        t1 = now_ns();
        if (mrc < 0) {
            free(seen);
            rc = NOMEM;
            goto done;
        }
        st.visited = 1;
        free(seen);
    } else {
        const VoxelScan *vs = (const VoxelScan *)var->scan;
        n_index = vs->n;
        t0 = now_ns();
        if (api->query_begin(vs, q->nf, &qu) < 0 || api->topk_alloc(&top, (int)q->k, n_index) < 0) {
            rc = NOMEM;
            goto done;
        }
        for (int f = 0; f < q->nf; f++)
            api->query_bits(vs, &qu, f, q->bits[f]);
        if (vs->improved) {
            if (api->query_rows(vs, &qu) < 0) {
                rc = NOMEM;
                goto done;
            }
            int64_t o = 0;
            for (int f = 0; f < q->nf; f++) {
                memcpy(qu.coords + 3 * o, q->cents[f], 24 * (size_t)q->count[f]);
                o += q->count[f];
            }
        }
        if (api->run_search(vs, &qu, q->exact, (long)q->radius, (int32_t)q->genus, &top, &st) < 0) {
            rc = NOMEM;
            goto done;
        }
        t1 = now_ns();
    }
    if (top.m == 0) { /* paper mode, empty window: the Python path's NoMatch */
        rc = DECLINE;
        goto done;
    }
    const int64_t *rows = var->rows.buf;
    const Py_ssize_t n_rows = var->rows.len / 8;
    for (int i = 0; i < top.m; i++)
        if (top.id[i] < 0 || top.id[i] >= n_rows) {
            rc = DECLINE;
            goto done;
        }
    ans->entry_id = rows[top.id[0]];
    ans->micros = (t1 - t0) / 1000;
    ans->mode_exact = var->kind == K_MOMENT ? 1 : q->exact;
    ans->variant = vi;

    Wr *w = &ans->out;
    const int frame = top.frame[0];
    double T[16], inv[16];
    memcpy(T, q->T[frame], sizeof T);
    invert_similarity(T, inv);
    char ref[160];
    w_map(w, N_RESPONSE - 1); /* physics or physics_ref */
    w_str(w, RESPONSE_KEYS[R_ENTRY_ID]);
    w_int(w, ans->entry_id);
    w_str(w, RESPONSE_KEYS[R_DISTANCE]);
    w_f64(w, top.d[0]);
    w_str(w, RESPONSE_KEYS[R_KIND]);
    w_str(w, fm->kinds[var->kind]);
    w_str(w, RESPONSE_KEYS[R_OCC]);
    w_str(w, fm->occs[q->occ]);
    w_str(w, RESPONSE_KEYS[R_FRAME]);
    w_int(w, frame);
    w_str(w, RESPONSE_KEYS[R_T]);
    w_matrix(w, q->T[frame]);
    w_str(w, RESPONSE_KEYS[R_T_INV]);
    w_matrix(w, (const uint8_t *)inv);
    w_str(w, RESPONSE_KEYS[R_SCALE]);
    w_f64(w, q->scale);
    w_query_mass(w, q);
    w_str(w, RESPONSE_KEYS[R_FLAGS]);
    w_map(w, (uint64_t)q->nflags);
    for (int i = 0; i < q->nflags; i++) {
        w_val(w, &q->fkey[i]);
        w_val(w, &q->fval[i]);
    }
    w_str(w, RESPONSE_KEYS[R_DATABASE]);
    uint8_t *p = w_room(w, dbref_len);
    if (p != NULL)
        memcpy(p, dbref, dbref_len);
    w_str(w, RESPONSE_KEYS[R_SEARCH]);
    w_map(w, N_SEARCH);
    w_str(w, SEARCH_KEYS[S_MODE]);
    w_str(w, ans->mode_exact ? "exact" : "paper");
    w_str(w, SEARCH_KEYS[S_VISITED]);
    w_int(w, st.visited);
    w_str(w, SEARCH_KEYS[S_SCANNED]);
    w_int(w, st.scanned);
    w_str(w, SEARCH_KEYS[S_MICROS]);
    w_int(w, ans->micros);
    w_str(w, RESPONSE_KEYS[R_HITS]);
    w_arr(w, (uint64_t)top.m);
    for (int i = 0; i < top.m; i++) {
        const int64_t eid = rows[top.id[i]];
        w_map(w, N_HIT);
        w_str(w, HIT_KEYS[H_ENTRY_ID]);
        w_int(w, eid);
        w_str(w, HIT_KEYS[H_DISTANCE]);
        w_f64(w, top.d[i]);
        w_str(w, HIT_KEYS[H_FRAME]);
        w_int(w, top.frame[i]);
        w_str(w, HIT_KEYS[H_PHYSICS_REF]);
        snprintf(ref, sizeof ref, "%s%lld%s", fm->ref_head, (long long)eid, fm->ref_tail);
        w_str(w, ref);
    }
    w_str(w, RESPONSE_KEYS[R_PHYSICS_FRAME]);
    w_str(w, "normalized");
    if (q->include_physics) {
        w_str(w, RESPONSE_KEYS[R_PHYSICS]); /* the caller appends the payload (bin) */
    } else {
        w_str(w, RESPONSE_KEYS[R_PHYSICS_REF]);
        snprintf(ref, sizeof ref, "%s%lld%s", fm->ref_head, (long long)ans->entry_id, fm->ref_tail);
        w_str(w, ref);
    }
    if (w->oom)
        rc = NOMEM;
done:
    api->query_free(&qu);
    api->topk_free(&top);
    return rc;
}

PyDoc_STRVAR(match_doc,
             "match(body, max_k, radius) -> None | (entry_id, head, variant, mode, micros, include_physics)\n\n"
             "body: bytes, a msgpack POST /v1/match body; max_k: the largest k served; radius: the paper\n"
             "mode's default radius. None: not a request answered here (run the Python path). head: the\n"
             "response's msgpack; with include_physics it ends with the key \"physics\", and the caller\n"
             "appends the payload blob as a msgpack bin. variant: its name; mode: the search mode\n"
             "reported; micros: the search time.");

/* One request at buf[0..len): its answer tuple, None (declined), or NULL (MemoryError). */
static PyObject *match_one(FastMatch *self, const uint8_t *buf, Py_ssize_t len, int64_t max_k, int64_t radius)
{
    const uint8_t *dbref = (const uint8_t *)PyBytes_AS_STRING(self->dbref);
    const size_t dbref_len = (size_t)PyBytes_GET_SIZE(self->dbref);
    Req q;
    Answer ans = {{NULL, 0, 0, 0}, 0, 0, 0, 0};
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = parse_request(self, buf, len, max_k, radius, &q) < 0 ? DECLINE : answer(self, &q, dbref, dbref_len, &ans);
    Py_END_ALLOW_THREADS
    PyObject *result = NULL;
    if (rc == DECLINE) {
        result = Py_None;
        Py_INCREF(result);
    } else if (rc == NOMEM) {
        PyErr_NoMemory();
    } else {
        result = Py_BuildValue("(Ly#OOLO)", (long long)ans.entry_id, (const char *)ans.out.b,
                               (Py_ssize_t)ans.out.n, self->var[ans.variant].name, self->mode_name[ans.mode_exact],
                               (long long)ans.micros, q.include_physics ? Py_True : Py_False);
    }
    free(ans.out.b);
    return result;
}

static int limits(PyObject *const *args, long long *max_k, long long *radius)
{
    *max_k = PyLong_AsLongLong(args[1]);
    *radius = PyLong_AsLongLong(args[2]);
    return PyErr_Occurred() ? -1 : 0;
}

static PyObject *FastMatch_match(FastMatch *self, PyObject *const *args, Py_ssize_t nargs)
{
    long long max_k, radius;
    if (nargs != 3 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "match(body: bytes, max_k: int, radius: int)");
        return NULL;
    }
    if (limits(args, &max_k, &radius) < 0)
        return NULL;
    return match_one(self, (const uint8_t *)PyBytes_AS_STRING(args[0]), PyBytes_GET_SIZE(args[0]), max_k, radius);
}

PyDoc_STRVAR(match_batch_doc,
             "match_batch(body, max_k, radius, max_batch) -> None | list\n\n"
             "body: a msgpack POST /v1/match/batch body, {\"queries\": [...]} with at most max_batch\n"
             "queries. None: not a batch answered here (run the Python path). Otherwise one item per\n"
             "query, in order: what match() returns for that query's bytes (its tuple, or None: answer\n"
             "that query with the Python path).");

static PyObject *FastMatch_match_batch(FastMatch *self, PyObject *const *args, Py_ssize_t nargs)
{
    static const char *const names[] = {"queries"};
    long long max_k, radius, max_batch;
    if (nargs != 4 || !PyBytes_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "match_batch(body: bytes, max_k: int, radius: int, max_batch: int)");
        return NULL;
    }
    if (limits(args, &max_k, &radius) < 0)
        return NULL;
    max_batch = PyLong_AsLongLong(args[3]);
    if (PyErr_Occurred())
        return NULL;
    const uint8_t *buf = (const uint8_t *)PyBytes_AS_STRING(args[0]), *e = buf + PyBytes_GET_SIZE(args[0]);
    const uint8_t *pos[1];
    Rd r = {buf, e};
    Val v;
    if (rd(&r, &v) < 0 || v.t != V_MAP || v.n != 1 || fields(&r, 1, names, 1, pos) < 0 || r.p != e
        || at(pos[0], e, &r, &v) < 0 || v.t != V_ARR || (long long)v.n > max_batch)
        Py_RETURN_NONE;
    PyObject *out = PyList_New(v.n);
    if (out == NULL)
        return NULL;
    for (uint32_t i = 0; i < v.n; i++) {
        const uint8_t *start = r.p;
        if (skip(&r, 1) < 0) { /* not reached: fields() has skipped the whole array */
            Py_DECREF(out);
            Py_RETURN_NONE;
        }
        PyObject *item = match_one(self, start, r.p - start, max_k, radius);
        if (item == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i, item);
    }
    return out;
}

/* ------------------------------------------------------------ construction */

static int copy_names(PyObject *seq, int m, char (*out)[NAME_MAX_LEN + 1], const char *what)
{
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) != m) {
        PyErr_Format(PyExc_ValueError, "%s must be a tuple of %d names", what, m);
        return -1;
    }
    for (int i = 0; i < m; i++) {
        Py_ssize_t n;
        const char *s = PyUnicode_Check(PyTuple_GET_ITEM(seq, i))
                            ? PyUnicode_AsUTF8AndSize(PyTuple_GET_ITEM(seq, i), &n) : NULL;
        if (s == NULL || n < 1 || n > NAME_MAX_LEN || (Py_ssize_t)strlen(s) != n) {
            PyErr_Clear();
            PyErr_Format(PyExc_ValueError, "%s[%d] must be a name of 1..%d ASCII characters", what, i,
                         NAME_MAX_LEN);
            return -1;
        }
        for (Py_ssize_t j = 0; j < n; j++)
            if ((unsigned char)s[j] >= 0x80) {
                PyErr_Format(PyExc_ValueError, "%s[%d] must be ASCII", what, i);
                return -1;
            }
        memcpy(out[i], s, (size_t)n + 1);
    }
    return 0;
}

static void FastMatch_dealloc(FastMatch *self)
{
    for (int i = 0; i < N_KINDS * N_OCCS; i++) {
        Variant *v = &self->var[i];
        if (v->scan != NULL)
            PyBuffer_Release(&v->rows);
        Py_XDECREF(v->scan);
        Py_XDECREF(v->name);
    }
    Py_XDECREF(self->dbref);
    Py_XDECREF(self->mode_name[0]);
    Py_XDECREF(self->mode_name[1]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* variants[kind * 2 + occupancy]: None, or (scan, row_ids, variant kind index, name). */
static int set_variant(FastMatch *self, int slot, PyObject *item)
{
    PyObject *scan, *rows, *name;
    int kind;
    if (item == Py_None)
        return 0;
    if (!PyArg_ParseTuple(item, "OOiU", &scan, &rows, &kind, &name))
        return -1;
    const int is_moment = PyObject_TypeCheck(scan, api->moment_scan_type);
    if (kind < 0 || kind >= N_KINDS || (kind == K_MOMENT) != is_moment
        || (!is_moment && (!PyObject_TypeCheck(scan, api->voxel_scan_type)
                           || ((const VoxelScan *)scan)->improved != (kind == K_IMPROVED)
                           || ((const VoxelScan *)scan)->grid != self->grid))) {
        PyErr_Format(PyExc_ValueError, "variants[%d]: a scan of its kind on grid %d expected", slot, self->grid);
        return -1;
    }
    Variant *v = &self->var[slot];
    if (PyObject_GetBuffer(rows, &v->rows, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    v->scan = scan;
    Py_INCREF(scan);
    v->name = name;
    Py_INCREF(name);
    v->kind = kind;
    const Py_ssize_t n = is_moment ? ((const MomentScan *)scan)->n : ((const VoxelScan *)scan)->n;
    const int64_t *ids = is_moment ? ((const MomentScan *)scan)->ids : ((const VoxelScan *)scan)->ids;
    if (v->rows.itemsize != 8 || v->rows.len != 8 * n) {
        PyErr_Format(PyExc_ValueError, "variants[%d]: row_ids must be (%zd,) int64", slot, n);
        return -1;
    }
    for (Py_ssize_t j = 0; j < n; j++)
        if (ids[j] < 0 || ids[j] >= n) {
            PyErr_Format(PyExc_ValueError, "variants[%d]: the scan's ids are not rows 0..%zd", slot, n - 1);
            return -1;
        }
    return 0;
}

static PyObject *FastMatch_new(PyTypeObject *type, PyObject *args, PyObject *kw)
{
    static char *kwlist[] = {"grid", "kinds", "occupancies", "variants", "database", "physics_ref",
                             "similarity_tol", "volume_range", "scale_range", "center_range", "moment_range",
                             "frame_origin_max", NULL};
    int grid;
    PyObject *kinds, *occs, *variants, *dbref;
    const char *ref;
    Py_ssize_t ref_len;
    double sim_tol, origin_max;
    Range rg[4];
    if (!PyArg_ParseTupleAndKeywords(args, kw, "iOOOSy#d(dd)(dd)(dd)(dd)d", kwlist, &grid, &kinds, &occs, &variants,
                                     &dbref, &ref, &ref_len, &sim_tol, &rg[0].lo, &rg[0].hi, &rg[1].lo, &rg[1].hi,
                                     &rg[2].lo, &rg[2].hi, &rg[3].lo, &rg[3].hi, &origin_max))
        return NULL;
    if (!(isfinite(origin_max) && origin_max > 0.0))
        return PyErr_Format(PyExc_ValueError, "frame_origin_max must be a finite number > 0");
    for (int i = 0; i < 4; i++)
        if (!(isfinite(rg[i].lo) && isfinite(rg[i].hi) && rg[i].lo <= rg[i].hi))
            return PyErr_Format(PyExc_ValueError, "%s must be (lo, hi), finite, lo <= hi", kwlist[7 + i]);
    if (grid < 4 || grid > 32)
        return PyErr_Format(PyExc_ValueError, "grid must be in 4..32, got %d", grid);
    if (!(sim_tol >= 0.0 && sim_tol < 1.0))
        return PyErr_Format(PyExc_ValueError, "similarity_tol must be a number in [0, 1)");
    const char *hole = strstr(ref, "{}");
    if (hole == NULL || (Py_ssize_t)strlen(ref) != ref_len || hole - ref >= 64 || strlen(hole + 2) >= 64
        || strstr(hole + 2, "{}") != NULL)
        return PyErr_Format(PyExc_ValueError, "physics_ref must be an ASCII pattern with one {} (under 64 bytes "
                            "each side), got %s", ref);
    for (Py_ssize_t i = 0; i < ref_len; i++)
        if ((unsigned char)ref[i] >= 0x80)
            return PyErr_Format(PyExc_ValueError, "physics_ref must be ASCII");
    FastMatch *self = (FastMatch *)type->tp_alloc(type, 0);
    if (self == NULL)
        return NULL;
    self->grid = grid;
    self->n_bytes = (grid * grid * grid + 7) / 8;
    self->sim_tol = sim_tol;
    self->volume = rg[0];
    self->scale = rg[1];
    self->center = rg[2];
    self->moment = rg[3];
    self->origin_max = origin_max;
    memcpy(self->ref_head, ref, (size_t)(hole - ref));
    self->ref_head[hole - ref] = '\0';
    strcpy(self->ref_tail, hole + 2);
    self->dbref = dbref;
    Py_INCREF(dbref);
    self->mode_name[0] = PyUnicode_InternFromString("paper");
    self->mode_name[1] = PyUnicode_InternFromString("exact");
    if (self->mode_name[0] == NULL || self->mode_name[1] == NULL)
        goto fail;
    if (copy_names(kinds, N_KINDS, self->kinds, "kinds") < 0 || copy_names(occs, N_OCCS, self->occs, "occupancies") < 0)
        goto fail;
    if (strcmp(self->kinds[K_MOMENT], "moment") || strcmp(self->kinds[K_VOXEL], "voxel")
        || strcmp(self->kinds[K_IMPROVED], "improved_voxel")) {
        PyErr_SetString(PyExc_ValueError, "kinds must be (moment, voxel, improved_voxel)");
        goto fail;
    }
    self->surface = -1;
    for (int i = 0; i < N_OCCS; i++)
        if (strcmp(self->occs[i], "surface") == 0)
            self->surface = i;
    if (self->surface < 0) {
        PyErr_SetString(PyExc_ValueError, "occupancies must include surface (the descriptor's default)");
        goto fail;
    }
    if (!PyTuple_Check(variants) || PyTuple_GET_SIZE(variants) != N_KINDS * N_OCCS) {
        PyErr_Format(PyExc_ValueError, "variants must be a tuple of %d items", N_KINDS * N_OCCS);
        goto fail;
    }
    for (int i = 0; i < N_KINDS * N_OCCS; i++)
        if (set_variant(self, i, PyTuple_GET_ITEM(variants, i)) < 0)
            goto fail;
    return (PyObject *)self;
fail:
    Py_DECREF(self);
    return NULL;
}

static PyMethodDef FastMatch_methods[] = {
    {"match", (PyCFunction)(void (*)(void))FastMatch_match, METH_FASTCALL, match_doc},
    {"match_batch", (PyCFunction)(void (*)(void))FastMatch_match_batch, METH_FASTCALL, match_batch_doc},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject FastMatchType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "service.fastpath._fastmatch.FastMatch",
    .tp_basicsize = sizeof(FastMatch),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "FastMatch(grid, kinds, occupancies, variants, database, physics_ref, similarity_tol,\n"
              "volume_range, scale_range, center_range, moment_range, frame_origin_max): the compiled\n"
              "path of a msgpack descriptor query (see service/fastpath/__init__.py).",
    .tp_new = FastMatch_new,
    .tp_dealloc = (destructor)FastMatch_dealloc,
    .tp_methods = FastMatch_methods,
};

/* ------------------------------------------------------------------ module */

static struct PyModuleDef fastmatch_module = {
    PyModuleDef_HEAD_INIT, "_fastmatch", "The compiled path of msgpack descriptor queries (service/fastpath).", -1,
    NULL,
};

/* The field table names[0..n) as a tuple of str, or with required, of (str, bool) pairs. */
static PyObject *table(const char *const *names, const int *required, int n)
{
    PyObject *t = PyTuple_New(n);
    for (int i = 0; t != NULL && i < n; i++) {
        PyObject *item = required ? Py_BuildValue("(sO)", names[i], required[i] ? Py_True : Py_False)
                                  : PyUnicode_FromString(names[i]);
        if (item == NULL) {
            Py_CLEAR(t);
            break;
        }
        PyTuple_SET_ITEM(t, i, item);
    }
    return t;
}

/* Add obj to m as name; on failure the reference is dropped. */
static int add(PyObject *m, const char *name, PyObject *obj)
{
    if (obj == NULL)
        return -1;
    if (PyModule_AddObject(m, name, obj) < 0) {
        Py_DECREF(obj);
        return -1;
    }
    return 0;
}

PyMODINIT_FUNC PyInit__fastmatch(void)
{
    api = PyCapsule_Import(SCAN_CAPSULE, 0);
    if (api == NULL)
        return NULL;
    if (api->api_size != sizeof(ScanAPI) || api->voxel_scan_size != sizeof(VoxelScan)
        || api->moment_scan_size != sizeof(MomentScan) || api->query_size != sizeof(Query)) {
        PyErr_SetString(PyExc_ImportError, "service.index._scan was built from another _scan.h than "
                        "service.fastpath._fastmatch: rebuild both (setup.py build_ext --inplace)");
        return NULL;
    }
    if (PyType_Ready(&FastMatchType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&fastmatch_module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&FastMatchType);
    if (add(m, "FastMatch", (PyObject *)&FastMatchType) < 0
        || add(m, "REQUEST_FIELDS", table(REQUEST_FIELDS, NULL, N_REQUEST)) < 0
        || add(m, "DESCRIPTOR_FIELDS", table(DESCRIPTOR_FIELDS, DESCRIPTOR_REQUIRED, N_DESCRIPTOR)) < 0
        || add(m, "FRAME_FIELDS", table(FRAME_FIELDS, NULL, N_FRAME)) < 0
        || add(m, "TYPED_ARRAY_KEYS", table(TYPED_ARRAY_KEYS, NULL, N_ARRAY)) < 0
        || add(m, "RESPONSE_KEYS", table(RESPONSE_KEYS, NULL, N_RESPONSE)) < 0
        || add(m, "QUERY_MASS_KEYS", table(QUERY_MASS_KEYS, NULL, N_QUERY_MASS)) < 0
        || add(m, "SEARCH_KEYS", table(SEARCH_KEYS, NULL, N_SEARCH)) < 0
        || add(m, "HIT_KEYS", table(HIT_KEYS, NULL, N_HIT)) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
