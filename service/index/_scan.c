/*
 * service.index._scan: the compiled scans of VoxelIndex (voxel.py) and
 * MomentIndex (moment.py).
 *
 * VoxelScan holds read-only views of the index arrays that voxel.py lays out
 * (entries in bucket order); its search() runs the whole exact (or
 * paper-window) search of one query in one call, without the GIL. MomentScan
 * (at the end) does the same for moment descriptors.
 *
 * Arithmetic is exactly that of service/index/distance.py, so that distances
 * are bit-identical to the numpy brute force (BruteForceVoxel) and ties break
 * the same way:
 *   voxel (eq. 5):     (double)(a + b - 2c) / (double)max(a + b - c, 1)
 *   improved (eq. 6):  ((double)(a + b - 2c) + S / sqrt3) / (double)max(a + b, 1)
 *   S = left-to-right double sum, in increasing cell order of the entry's rows,
 *       of sqrt((dx*dx + dy*dy) + dz*dz) over common cells, with
 *       d = query centroid (double) - entry centroid (float widened to double).
 * The module is compiled with -ffp-contract=off (setup.py): no fused
 * multiply-add may change a rounding.
 *
 * Ranking: (distance, entry id), and per entry the lowest frame achieving its
 * minimum; exact mode visits buckets in non-decreasing order of the count-only
 * lower bound (min over frames, see run_search) and stops at the first bucket
 * whose bound exceeds the k-th best + slack. A (frame, entry) pair whose
 * occupancy-only bound (a + b - 2c) / (a + b) already exceeds the k-th best +
 * slack, or is not below the entry's best frame so far, skips its centroid
 * term (it cannot change the ranking).
 *
 * The compiled match path (service/fastpath/_fastmatch.c, its own extension)
 * calls these scans through the capsule _C_API (_scan.h).
 *
 * Buffers: the arrays passed to VoxelScan() are kept referenced (Py_buffer
 * views) until the object is freed; the caller must not write to them. The
 * query buffers are read (copied) before the GIL is released.
 */
#include "_scan.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>


#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
/* x86-64-v3 (AVX2, POPCNT) for the popcounts and whatever the compiler
 * vectorizes; no FMA is ever formed (-ffp-contract=off), so every clone
 * computes the same bits. */
#define SCAN_CLONES __attribute__((target_clones("arch=x86-64-v3", "popcnt", "default")))
#else
#define SCAN_CLONES
#endif



/* ---------------------------------------------------------------- helpers */

static int get_view(VoxelScan *self, int slot, PyObject *obj, Py_ssize_t itemsize, Py_ssize_t expect_len,
                    const char *name)
{
    Py_buffer *v = &self->view[slot];
    if (PyObject_GetBuffer(obj, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    self->held[slot] = 1;
    if (v->itemsize != itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: items must be %zd bytes, got %zd", name, itemsize, v->itemsize);
        return -1;
    }
    if (expect_len >= 0 && v->len != expect_len * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items, got %zd", name, expect_len, v->len / itemsize);
        return -1;
    }
    return 0;
}

static void VoxelScan_dealloc(VoxelScan *self)
{
    for (int i = 0; i < N_BUFS; i++)
        if (self->held[i])
            PyBuffer_Release(&self->view[i]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *VoxelScan_new(PyTypeObject *type, PyObject *args, PyObject *kw)
{
    static char *kwlist[] = {"grid", "words", "counts", "ids", "bucket_counts", "bucket_starts",
                             "cents", "row_off", "sqrt3", "slack", "genus", NULL};
    int grid;
    PyObject *o[N_BUFS];
    double sqrt3, slack;
    o[B_GENUS] = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "iOOOOOOOdd|O", kwlist, &grid, &o[B_WORDS], &o[B_COUNTS],
                                     &o[B_IDS], &o[B_BCOUNTS], &o[B_BSTARTS], &o[B_CENTS], &o[B_ROWOFF], &sqrt3,
                                     &slack, &o[B_GENUS]))
        return NULL;
    if (grid < 4 || grid > 32) {
        PyErr_Format(PyExc_ValueError, "grid must be in 4..32, got %d", grid);
        return NULL;
    }
    VoxelScan *self = (VoxelScan *)type->tp_alloc(type, 0);
    if (self == NULL)
        return NULL;
    self->grid = grid;
    self->n_cells = grid * grid * grid;
    self->n_bytes = (self->n_cells + 7) / 8;
    self->n_words = (self->n_bytes + 7) / 8;
    self->sqrt3 = sqrt3;
    self->slack = slack;
    self->improved = o[B_CENTS] != Py_None;
    if (get_view(self, B_COUNTS, o[B_COUNTS], 8, -1, "counts") < 0)
        goto fail;
    self->n = self->view[B_COUNTS].len / 8;
    if (get_view(self, B_WORDS, o[B_WORDS], 8, self->n * self->n_words, "words") < 0
        || get_view(self, B_IDS, o[B_IDS], 8, self->n, "ids") < 0
        || get_view(self, B_BCOUNTS, o[B_BCOUNTS], 8, -1, "bucket_counts") < 0)
        goto fail;
    self->n_buckets = self->view[B_BCOUNTS].len / 8;
    if (get_view(self, B_BSTARTS, o[B_BSTARTS], 8, self->n_buckets + 1, "bucket_starts") < 0)
        goto fail;
    if (o[B_GENUS] != Py_None) {
        if (get_view(self, B_GENUS, o[B_GENUS], 4, self->n, "genus") < 0)
            goto fail;
        self->genus = self->view[B_GENUS].buf;
        for (Py_ssize_t e = 0; e < self->n; e++)
            if (self->genus[e] < -1) {
                PyErr_SetString(PyExc_ValueError, "genus must be -1 (unknown) or >= 0");
                goto fail;
            }
    }
    self->words = self->view[B_WORDS].buf;
    self->counts = self->view[B_COUNTS].buf;
    self->ids = self->view[B_IDS].buf;
    self->bcounts = self->view[B_BCOUNTS].buf;
    self->bstarts = self->view[B_BSTARTS].buf;
    if (self->bstarts[0] != 0 || self->bstarts[self->n_buckets] != self->n) {
        PyErr_SetString(PyExc_ValueError, "bucket_starts must run from 0 to the number of entries");
        goto fail;
    }
    for (Py_ssize_t j = 0; j < self->n_buckets; j++) {
        if (self->bstarts[j + 1] < self->bstarts[j]) {
            PyErr_SetString(PyExc_ValueError, "bucket_starts must be non-decreasing");
            goto fail;
        }
        for (int64_t e = self->bstarts[j]; e < self->bstarts[j + 1]; e++)
            if (self->counts[e] != self->bcounts[j]) {
                PyErr_SetString(PyExc_ValueError, "counts disagree with the bucket counts");
                goto fail;
            }
    }
    if (self->improved) {
        if (get_view(self, B_ROWOFF, o[B_ROWOFF], 8, self->n + 1, "row_off") < 0)
            goto fail;
        self->row_off = self->view[B_ROWOFF].buf;
        int64_t total = self->row_off[self->n];
        if (get_view(self, B_CENTS, o[B_CENTS], 4, 3 * total, "cents") < 0)
            goto fail;
        self->cents = self->view[B_CENTS].buf;
        if (self->row_off[0] != 0) {
            PyErr_SetString(PyExc_ValueError, "row_off must start at 0");
            goto fail;
        }
        for (Py_ssize_t e = 0; e < self->n; e++)
            if (self->row_off[e + 1] - self->row_off[e] != self->counts[e]) {
                PyErr_SetString(PyExc_ValueError, "row_off disagrees with the counts");
                goto fail;
            }
    }
    /* An entry's centroid rows are found by the rank of a cell among its set bits: the
     * counts must be the popcounts of the words (then every row read is one of its own). */
    for (Py_ssize_t e = 0; e < self->n; e++) {
        int64_t c = 0;
        for (int i = 0; i < self->n_words; i++)
            c += __builtin_popcountll(self->words[(size_t)e * self->n_words + i]);
        if (c != self->counts[e]) {
            PyErr_SetString(PyExc_ValueError, "counts disagree with the popcounts of the words");
            goto fail;
        }
    }
    return (PyObject *)self;
fail:
    Py_DECREF(self);
    return NULL;
}

/* ------------------------------------------------------------------ top k */


static inline double topk_threshold(const TopK *t)
{
    return t->m < t->k ? INFINITY : t->d[t->k - 1];
}

/* Offer one entry (its best frame already chosen); entry ids are distinct. */
static inline void topk_offer(TopK *t, double d, int64_t id, int frame)
{
    int i = t->m;
    if (i == t->k) {
        double kd = t->d[i - 1];
        if (d > kd || (d == kd && id > t->id[i - 1]))
            return;
        i--;
    } else {
        t->m++;
    }
    while (i > 0 && (t->d[i - 1] > d || (t->d[i - 1] == d && t->id[i - 1] > id))) {
        t->d[i] = t->d[i - 1];
        t->id[i] = t->id[i - 1];
        t->frame[i] = t->frame[i - 1];
        i--;
    }
    t->d[i] = d;
    t->id[i] = id;
    t->frame[i] = frame;
}

static int topk_alloc(TopK *t, int k, Py_ssize_t n)
{
    const Py_ssize_t cap = k < n ? k : (n > 0 ? n : 1);
    t->k = (int)cap;
    t->m = 0;
    t->d = malloc(sizeof(double) * (size_t)cap);
    t->id = malloc(sizeof(int64_t) * (size_t)cap);
    t->frame = malloc(sizeof(int) * (size_t)cap);
    return t->d == NULL || t->id == NULL || t->frame == NULL ? -1 : 0;
}

static void topk_free(TopK *t)
{
    free(t->d);
    free(t->id);
    free(t->frame);
}

/* The held candidates as a new list of (entry_id, distance, frame), or NULL. */
static PyObject *topk_hits(const TopK *t)
{
    PyObject *hits = PyList_New(t->m);
    if (hits == NULL)
        return NULL;
    for (int i = 0; i < t->m; i++) {
        PyObject *h = Py_BuildValue("(Ldi)", (long long)t->id[i], t->d[i], t->frame[i]);
        if (h == NULL) {
            Py_DECREF(hits);
            return NULL;
        }
        PyList_SET_ITEM(hits, i, h);
    }
    return hits;
}

/* ----------------------------------------------------------------- search */



static inline int64_t and_count(const uint64_t *a, const uint64_t *b, int w)
{
    int64_t c = 0;
    for (int i = 0; i < w; i++)
        c += __builtin_popcountll(a[i] & b[i]);
    return c;
}

/* Rows of a pair's centroid sum between two early-abandon tests. */
#define CHUNK 16

/* Most entries evaluated per round (the scratch arrays are ROUND x frames). */
#define ROUND 256

/* Eq. 6 for the pairs of entry p not ruled out; offers the entry's best frame.
 * low[f], com[f]: the occupancy bound and |A and Q_f| of each frame.
 * The centroid sum runs over the entry's rows in increasing cell order; the cell of
 * row r is the r-th set bit of the entry's words (no cell array is held). */
static inline void eval_improved(const VoxelScan *x, const Query *q, Py_ssize_t p, const double *low,
                                 const int64_t *com, TopK *top, Stats *st)
{
    const int nf = q->n_frames, nc = x->n_cells, w = x->n_words;
    const double thr = topk_threshold(top) + x->slack, sqrt3 = x->sqrt3;
    const int64_t b = x->counts[p];
    const uint64_t *ew = x->words + (size_t)p * w;
    const float *ec0 = x->cents + 3 * (size_t)x->row_off[p];
    double best = INFINITY;
    int best_f = -1;
    for (int f = 0; f < nf; f++) {
        /* d >= low[f]: a pair above the k-th best + slack cannot enter the top; one not
         * below this entry's best so far cannot replace it (an earlier frame wins ties). */
        if (low[f] > thr || low[f] >= best)
            continue;
        const int64_t ab = q->qa[f] + b;
        const double xr = (double)(ab - 2 * com[f]), den = (double)(ab > 1 ? ab : 1);
        const int32_t *row = q->row + (size_t)f * nc;
        double sum = 0.0;
        int abandoned = 0, since = 0;
        if (com[f] > 0) {
            int64_t r = 0; /* the entry's row: the rank of its cell among the entry's set bits */
            for (int i = 0; i < w && !abandoned; i++) {
                for (uint64_t e = ew[i]; e; e &= e - 1, r++) {
                    /* Branch-free: a cell the query lacks reads the query's row 0 (there is one:
                     * com[f] > 0) and adds +0.0, which leaves the sum's bits as they are. */
                    const int32_t qr = row[64 * i + __builtin_ctzll(e)];
                    const double *qc = q->coords + 3 * (size_t)(qr & ~(qr >> 31));
                    const float *ec = ec0 + 3 * (size_t)r;
                    const double dx = qc[0] - (double)ec[0];
                    const double dy = qc[1] - (double)ec[1];
                    const double dz = qc[2] - (double)ec[2];
                    sum += sqrt(dx * dx + dy * dy + dz * dz) * (double)(qr >= 0);
                    if (++since == CHUNK) {
                        /* Early abandon: the terms are >= 0, and a rounded sum of non-negative
                         * terms never decreases, nor does d as a function of it (every step is
                         * a correctly rounded, monotone operation): once d of the partial sum
                         * rules the pair out, so does the full d. */
                        since = 0;
                        const double partial = (xr + sum / sqrt3) / den;
                        if (partial > thr || partial >= best) {
                            abandoned = 1;
                            break;
                        }
                    }
                }
            }
        }
        st->terms++;
        if (abandoned)
            continue;
        const double d = (xr + sum / sqrt3) / den;
        if (d < best) {
            best = d;
            best_f = f;
        }
    }
    if (best_f >= 0)
        topk_offer(top, best, x->ids[p], best_f);
}

/* Evaluate the m entries at positions pos[] against every frame; offer each to top.
 * Voxel kind: eq. 5 from the popcounts. Improved kind: first every pair's
 * |A and Q_f| and occupancy bound (low, com: ROUND * frames scratch), then the
 * entry holding the least bound (typically the best match: it tightens the
 * k-th best before the others are evaluated), then the others.
 * Cloned for x86-64-v3 (AVX2) and for POPCNT CPUs (and_count inlines into each clone). */
SCAN_CLONES
static void scan_round(const VoxelScan *x, const Query *q, const Py_ssize_t *pos, int m, TopK *top, Stats *st,
                       double *low, int64_t *com)
{
    const int w = x->n_words, nf = q->n_frames;
    double least = INFINITY;
    int probe = -1;
    for (int i = 0; i < m; i++) {
        const Py_ssize_t p = pos[i];
        const uint64_t *ew = x->words + (size_t)p * w;
        const int64_t b = x->counts[p];
        double best = INFINITY;
        int best_f = -1;
        for (int f = 0; f < nf; f++) {
            const int64_t a = q->qa[f];
            const int64_t c = and_count(ew, q->words + (size_t)f * w, w);
            if (!x->improved) {
                const int64_t uni = a + b - c;
                const double d = (double)(a + b - 2 * c) / (double)(uni > 1 ? uni : 1);
                if (d < best) {
                    best = d;
                    best_f = f;
                }
            } else {
                const int64_t ab = a + b;
                const double v = (double)(ab - 2 * c) / (double)(ab > 1 ? ab : 1);
                low[(size_t)i * nf + f] = v;
                com[(size_t)i * nf + f] = c;
                if (v < least) {
                    least = v;
                    probe = i;
                }
            }
        }
        if (!x->improved)
            topk_offer(top, best, x->ids[p], best_f);
    }
    if (!x->improved || probe < 0)
        return;
    eval_improved(x, q, pos[probe], low + (size_t)probe * nf, com + (size_t)probe * nf, top, st);
    for (int i = 0; i < m; i++)
        if (i != probe)
            eval_improved(x, q, pos[i], low + (size_t)i * nf, com + (size_t)i * nf, top, st);
}

static inline double count_bound(int improved, int64_t a, int64_t b)
{
    const int64_t diff = a > b ? a - b : b - a;
    if (improved)
        return (double)diff / (double)(a + b > 1 ? a + b : 1);
    const int64_t mx = a > b ? a : b;
    return (double)diff / (double)(mx > 1 ? mx : 1);
}

/* First bucket whose count is >= a (buckets are in increasing count). */
static Py_ssize_t lower_bucket(const VoxelScan *x, int64_t a)
{
    Py_ssize_t lo = 0, hi = x->n_buckets;
    while (lo < hi) {
        Py_ssize_t mid = lo + (hi - lo) / 2;
        if (x->bcounts[mid] < a)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* Which buckets to visit, in order.
 *
 * Exact mode: non-decreasing count bound (min over frames), without sorting:
 * for one frame the bound grows with |count - a| on either side of the
 * frame's count a (|a - b| / (a + b) and |a - b| / max(a, b) are monotone in
 * b on each side), so each frame keeps a left and a right cursor and the next
 * bucket is the one under the cursor of least bound. A bucket first reached
 * by some cursor is reached at its least bound over frames (every other
 * cursor's bound is at least as large). The visit stops when the least cursor
 * bound exceeds the k-th best + slack: every bucket not visited has at least
 * that bound.
 * Paper mode: the buckets whose count is within radius of a frame's, in order. */
typedef struct {
    const VoxelScan *x;
    const Query *q;
    int exact;
    long radius;
    Py_ssize_t left[MAX_FRAMES], right[MAX_FRAMES], next;
    unsigned char *seen;
} Visitor;

/* The next bucket to visit, or -1. */
static Py_ssize_t next_bucket(Visitor *v, const TopK *top)
{
    const VoxelScan *x = v->x;
    const Query *q = v->q;
    const Py_ssize_t K = x->n_buckets;
    const int nf = q->n_frames;
    if (!v->exact) {
        for (; v->next < K; v->next++)
            for (int f = 0; f < nf; f++) {
                const int64_t dd = x->bcounts[v->next] - q->qa[f];
                if (dd <= v->radius && -dd <= v->radius)
                    return v->next++;
            }
        return -1;
    }
    double best = INFINITY;
    int best_f = -1, best_side = 0;
    for (int f = 0; f < nf; f++) {
        while (v->left[f] >= 0 && v->seen[v->left[f]])
            v->left[f]--;
        while (v->right[f] < K && v->seen[v->right[f]])
            v->right[f]++;
        if (v->left[f] >= 0) {
            const double b = count_bound(x->improved, q->qa[f], x->bcounts[v->left[f]]);
            if (b < best) {
                best = b;
                best_f = f;
                best_side = -1;
            }
        }
        if (v->right[f] < K) {
            const double b = count_bound(x->improved, q->qa[f], x->bcounts[v->right[f]]);
            if (b < best) {
                best = b;
                best_f = f;
                best_side = 1;
            }
        }
    }
    if (best_f < 0 || best > topk_threshold(top) + x->slack)
        return -1;
    const Py_ssize_t j = best_side < 0 ? v->left[best_f]-- : v->right[best_f]++;
    v->seen[j] = 1;
    return j;
}

/* Whether the entry at position p takes part in pass `pass` (0: the entries
 * matching the query's genus qg, 1: the others); see _scan.h. */
static inline int topo_accepts(const int32_t *genus, Py_ssize_t p, int32_t qg, int pass)
{
    if (genus == NULL || qg < 0)
        return pass == 0;
    const int match = genus[p] < 0 || genus[p] == qg;
    return pass == 0 ? match : !match;
}

/* top += rest (rest ranks after everything in top; room for it is there). */
static void topk_append(TopK *top, const TopK *rest)
{
    for (int i = 0; i < rest->m && top->m < top->k; i++, top->m++) {
        top->d[top->m] = rest->d[i];
        top->id[top->m] = rest->id[i];
        top->frame[top->m] = rest->frame[i];
    }
}

static int run_pass(const VoxelScan *x, const Query *q, int exact, long radius, int32_t qg, int pass, TopK *top,
                    Stats *st);

/* Both passes of the topology ranking: the matching entries, then, if fewer
 * than k matched, the others. */
static int run_search(const VoxelScan *x, const Query *q, int exact, long radius, int32_t qgenus, TopK *top, Stats *st)
{
    if (run_pass(x, q, exact, radius, qgenus, 0, top, st) < 0)
        return -1;
    if (x->genus == NULL || qgenus < 0 || top->m >= top->k)
        return 0;
    TopK rest = {0, 0, NULL, NULL, NULL};
    int rc = topk_alloc(&rest, top->k - top->m, x->n);
    if (rc == 0)
        rc = run_pass(x, q, exact, radius, qgenus, 1, &rest, st);
    if (rc == 0)
        topk_append(top, &rest);
    topk_free(&rest);
    return rc;
}

/* One pass of the search; returns 0, or -1 when out of memory (the GIL is not held).
 * Each round is one bucket, or a slice of ROUND entries of a larger one, so
 * that every bound test sees the k-th best of all the buckets before it. */
static int run_pass(const VoxelScan *x, const Query *q, int exact, long radius, int32_t qg, int pass, TopK *top,
                    Stats *st)
{
    const Py_ssize_t K = x->n_buckets;
    const int nf = q->n_frames;
    if (K == 0)
        return 0;
    double *low = malloc(sizeof(double) * ROUND * nf);
    int64_t *com = malloc(sizeof(int64_t) * ROUND * nf);
    Py_ssize_t *pos = malloc(sizeof(Py_ssize_t) * ROUND);
    Visitor v = {x, q, exact, radius, {0}, {0}, 0, exact ? calloc((size_t)K, 1) : NULL};
    if (low == NULL || com == NULL || pos == NULL || (exact && v.seen == NULL)) {
        free(low);
        free(com);
        free(pos);
        free(v.seen);
        return -1;
    }
    for (int f = 0; exact && f < nf; f++) {
        v.right[f] = lower_bucket(x, q->qa[f]);
        v.left[f] = v.right[f] - 1;
    }
    Py_ssize_t p = 0, e = 0;
    for (;;) {
        int m = 0;
        while (m < ROUND) {
            if (p < e) {
                if (topo_accepts(x->genus, p, qg, pass)) {
                    pos[m++] = p;
                    st->scanned++; /* the entries of this pass in the buckets visited */
                }
                p++;
                continue;
            }
            if (m > 0)
                break; /* a round ends with its bucket: the next bound test sees its k-th best */
            const Py_ssize_t j = next_bucket(&v, top);
            if (j < 0)
                break;
            st->visited++;
            p = x->bstarts[j];
            e = x->bstarts[j + 1];
        }
        if (m == 0)
            break;
        scan_round(x, q, pos, m, top, st, low, com);
    }
    free(low);
    free(com);
    free(pos);
    free(v.seen);
    return 0;
}

static int query_begin(const VoxelScan *x, int nf, Query *q)
{
    q->n_frames = nf;
    q->words = calloc((size_t)nf * x->n_words, sizeof(uint64_t));
    return q->words == NULL ? -1 : 0;
}

static void query_bits(const VoxelScan *x, Query *q, int f, const unsigned char *by)
{
    const int nb = x->n_bytes, w = x->n_words;
    uint64_t *qw = q->words + (size_t)f * w;
    for (int i = 0; i < nb; i++)
        qw[i / 8] |= (uint64_t)by[i] << (8 * (i % 8));
    int64_t a = 0;
    for (int i = 0; i < w; i++)
        a += __builtin_popcountll(qw[i]);
    q->qa[f] = a;
}

static int query_rows(const VoxelScan *x, Query *q)
{
    const int nf = q->n_frames, nc = x->n_cells, w = x->n_words;
    int64_t total = 0;
    for (int f = 0; f < nf; f++)
        total += q->qa[f];
    q->row = malloc(sizeof(int32_t) * (size_t)nf * nc);
    q->coords = malloc(sizeof(double) * 3 * (size_t)(total > 0 ? total : 1));
    if (q->row == NULL || q->coords == NULL)
        return -1;
    int32_t o = 0;
    memset(q->row, 0xff, sizeof(int32_t) * (size_t)nf * nc); /* -1: no centroid at the cell */
    for (int f = 0; f < nf; f++) {
        int32_t *row = q->row + (size_t)f * nc;
        const uint64_t *qw = q->words + (size_t)f * w;
        for (int i = 0; i < w; i++)
            for (uint64_t bits = qw[i]; bits; bits &= bits - 1) /* set cells, increasing */
                row[64 * i + __builtin_ctzll(bits)] = o++;
    }
    return 0;
}

static void query_free(Query *q)
{
    free(q->words);
    free(q->row);
    free(q->coords);
    q->words = NULL;
    q->row = NULL;
    q->coords = NULL;
}

/* Read the query frames (bits; improved: centroids) into q; -1 with an exception set. */
static int read_query(const VoxelScan *x, PyObject *bits_seq, PyObject *cents_seq, Query *q)
{
    const int nb = x->n_bytes, nc = x->n_cells;
    const int used = nc % 8;
    const unsigned pad = used ? (0xFFu << used) & 0xFFu : 0u;
    Py_ssize_t nf = PySequence_Fast_GET_SIZE(bits_seq);
    if (query_begin(x, (int)nf, q) < 0) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t f = 0; f < nf; f++) {
        Py_buffer v;
        if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(bits_seq, f), &v, PyBUF_C_CONTIGUOUS) < 0)
            return -1;
        if (v.len != nb) {
            PyErr_Format(PyExc_ValueError, "frame %zd: bits must be (%d,) uint8 for grid %d, got %zd bytes", f,
                         nb, x->grid, v.len);
            PyBuffer_Release(&v);
            return -1;
        }
        const unsigned char *by = v.buf;
        if (pad && (by[nb - 1] & pad)) {
            PyErr_Format(PyExc_ValueError, "frame %zd: bits set padding bits past cell %d", f, nc - 1);
            PyBuffer_Release(&v);
            return -1;
        }
        query_bits(x, q, (int)f, by);
        PyBuffer_Release(&v);
    }
    if (!x->improved)
        return 0;
    if (query_rows(x, q) < 0) {
        PyErr_NoMemory();
        return -1;
    }
    int64_t o = 0;
    for (Py_ssize_t f = 0; f < nf; f++) {
        Py_buffer v;
        const int64_t a = q->qa[f];
        if (PyObject_GetBuffer(PySequence_Fast_GET_ITEM(cents_seq, f), &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
            return -1;
        const char *fmt = v.format ? v.format : "B";
        if (*fmt == '<' || *fmt == '=' || *fmt == '@')
            fmt++;
        const int is_f8 = strcmp(fmt, "d") == 0, is_f4 = strcmp(fmt, "f") == 0;
        if ((!is_f8 && !is_f4) || v.ndim != 2 || v.shape[0] != a || v.shape[1] != 3) {
            PyErr_Format(PyExc_ValueError,
                         "frame %zd: centroids must be (%lld, 3) float64 (one row per occupied cell)", f,
                         (long long)a);
            PyBuffer_Release(&v);
            return -1;
        }
        for (int64_t i = 0; i < 3 * a; i++)
            q->coords[3 * o + i] = is_f8 ? ((const double *)v.buf)[i] : (double)((const float *)v.buf)[i];
        o += a;
        PyBuffer_Release(&v);
    }
    return 0;
}

PyDoc_STRVAR(search_doc,
             "search(bits, centroids, k, exact, radius, genus=-1) -> (hits, visited, scanned, terms)\n\n"
             "bits: sequence of 1..16 bytes-like (B,) uint8, one per query frame; centroids: None (voxel)\n"
             "or a sequence of (a_f, 3) float64/float32 arrays; hits: list of (entry_id, distance, frame)\n"
             "sorted by (genus mismatch, distance, entry_id) (genus: the query's, -1 unknown; see _scan.h).\n"
             "Raises ValueError on a malformed query.");

static PyObject *VoxelScan_search(VoxelScan *self, PyObject *args)
{
    PyObject *bits_obj, *cents_obj;
    int k, exact, genus = -1;
    long radius;
    if (!PyArg_ParseTuple(args, "OOipl|i", &bits_obj, &cents_obj, &k, &exact, &radius, &genus))
        return NULL;
    if (genus < -1)
        return PyErr_Format(PyExc_ValueError, "genus must be -1 (unknown) or >= 0, got %d", genus);
    if (k < 1 || k > MAX_K)
        return PyErr_Format(PyExc_ValueError, "k must be in 1..%d, got %d", MAX_K, k);
    PyObject *bits_seq = PySequence_Fast(bits_obj, "bits must be a sequence of frames");
    if (bits_seq == NULL)
        return NULL;
    PyObject *cents_seq = NULL, *result = NULL;
    Query q = {0};
    TopK top = {k, 0, NULL, NULL, NULL};
    Stats st = {0, 0, 0};
    Py_ssize_t nf = PySequence_Fast_GET_SIZE(bits_seq);
    if (nf < 1 || nf > MAX_FRAMES) {
        PyErr_Format(PyExc_ValueError, "a query must carry 1..%d frames, got %zd", MAX_FRAMES, nf);
        goto done;
    }
    if (self->improved) {
        if (cents_obj == Py_None) {
            PyErr_SetString(PyExc_ValueError, "an improved-voxel query needs centroids");
            goto done;
        }
        cents_seq = PySequence_Fast(cents_obj, "centroids must be a sequence of frames");
        if (cents_seq == NULL)
            goto done;
        if (PySequence_Fast_GET_SIZE(cents_seq) != nf) {
            PyErr_SetString(PyExc_ValueError, "one centroid array per frame");
            goto done;
        }
    }
    if (read_query(self, bits_seq, cents_seq, &q) < 0)
        goto done;
    if (topk_alloc(&top, k, self->n) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = run_search(self, &q, exact, radius, genus, &top, &st);
    Py_END_ALLOW_THREADS
    if (rc < 0) {
        PyErr_NoMemory();
        goto done;
    }
    PyObject *hits = topk_hits(&top);
    if (hits == NULL)
        goto done;
    result = Py_BuildValue("(Nnnn)", hits, st.visited, st.scanned, st.terms);
done:
    Py_DECREF(bits_seq);
    Py_XDECREF(cents_seq);
    query_free(&q);
    topk_free(&top);
    return result;
}

static PyMethodDef VoxelScan_methods[] = {
    {"search", (PyCFunction)VoxelScan_search, METH_VARARGS, search_doc},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject VoxelScanType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "service.index._scan.VoxelScan",
    .tp_basicsize = sizeof(VoxelScan),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Read-only compiled scan over a VoxelIndex's arrays (see voxel.py).",
    .tp_new = VoxelScan_new,
    .tp_dealloc = (destructor)VoxelScan_dealloc,
    .tp_methods = VoxelScan_methods,
};

/* ------------------------------------------------------------ moments */

/* MomentScan: entries sorted by their first moment x; eq. 4 as
 * ((d0*d0 + d1*d1) + d2*d2), d = entry - query (service/index/moment.py).
 * v >= (x - x_q)^2, so a cursor stops once its next entry's gap^2 exceeds the
 * k-th best + slack. Frames: 2F cursors, the next entry is the one under the
 * cursor of least gap^2; a visited entry is evaluated for every frame (its
 * minimum, lowest frame on ties) and offered once. */

static void MomentScan_dealloc(MomentScan *self)
{
    if (self->held & 1)
        PyBuffer_Release(&self->vm);
    if (self->held & 2)
        PyBuffer_Release(&self->vx);
    if (self->held & 4)
        PyBuffer_Release(&self->vids);
    if (self->held & 8)
        PyBuffer_Release(&self->vgenus);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *MomentScan_new(PyTypeObject *type, PyObject *args, PyObject *kw)
{
    static char *kwlist[] = {"moments", "x", "ids", "slack", "genus", NULL};
    PyObject *om, *ox, *oi, *og = Py_None;
    double slack;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OOOd|O", kwlist, &om, &ox, &oi, &slack, &og))
        return NULL;
    MomentScan *self = (MomentScan *)type->tp_alloc(type, 0);
    if (self == NULL)
        return NULL;
    self->slack = slack;
    if (PyObject_GetBuffer(ox, &self->vx, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto fail;
    self->held |= 2;
    self->n = self->vx.len / 8;
    if (PyObject_GetBuffer(om, &self->vm, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto fail;
    self->held |= 1;
    if (PyObject_GetBuffer(oi, &self->vids, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto fail;
    self->held |= 4;
    if (self->vx.itemsize != 8 || self->vm.itemsize != 8 || self->vids.itemsize != 8
        || self->vm.len != 3 * self->vx.len || self->vids.len != self->vx.len) {
        PyErr_SetString(PyExc_ValueError, "moments (N, 3) float64, x (N,) float64 and ids (N,) int64 expected");
        goto fail;
    }
    self->m = self->vm.buf;
    self->x = self->vx.buf;
    self->ids = self->vids.buf;
    if (og != Py_None) {
        if (PyObject_GetBuffer(og, &self->vgenus, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
            goto fail;
        self->held |= 8;
        if (self->vgenus.itemsize != 4 || self->vgenus.len != 4 * self->n) {
            PyErr_SetString(PyExc_ValueError, "genus must be (N,) int32");
            goto fail;
        }
        self->genus = self->vgenus.buf;
        for (Py_ssize_t i = 0; i < self->n; i++)
            if (self->genus[i] < -1) {
                PyErr_SetString(PyExc_ValueError, "genus must be -1 (unknown) or >= 0");
                goto fail;
            }
    }
    for (Py_ssize_t i = 1; i < self->n; i++)
        if (!(self->x[i - 1] <= self->x[i])) {
            PyErr_SetString(PyExc_ValueError, "x must be sorted ascending");
            goto fail;
        }
    return (PyObject *)self;
fail:
    Py_DECREF(self);
    return NULL;
}

static void moment_pass(const MomentScan *x, const double *q, int nf, int32_t qg, int pass, TopK *top,
                        unsigned char *seen, Py_ssize_t *scanned);

static int moment_run(const MomentScan *x, const double *q, int nf, int32_t qgenus, TopK *top, unsigned char *seen,
                      Py_ssize_t *scanned)
{
    memset(seen, 0, (size_t)(x->n > 0 ? x->n : 1));
    moment_pass(x, q, nf, qgenus, 0, top, seen, scanned);
    if (x->genus == NULL || qgenus < 0 || top->m >= top->k)
        return 0;
    TopK rest = {0, 0, NULL, NULL, NULL};
    if (topk_alloc(&rest, top->k - top->m, x->n) < 0) {
        topk_free(&rest);
        return -1;
    }
    memset(seen, 0, (size_t)(x->n > 0 ? x->n : 1));
    moment_pass(x, q, nf, qgenus, 1, &rest, seen, scanned);
    topk_append(top, &rest);
    topk_free(&rest);
    return 0;
}

static void moment_pass(const MomentScan *x, const double *q, int nf, int32_t qg, int pass, TopK *top,
                        unsigned char *seen, Py_ssize_t *scanned)
{
    const Py_ssize_t n = x->n;
    Py_ssize_t left[MAX_FRAMES], right[MAX_FRAMES];
    for (int f = 0; f < nf; f++) {
        Py_ssize_t lo = 0, hi = n; /* first entry with x >= q_x */
        while (lo < hi) {
            Py_ssize_t mid = lo + (hi - lo) / 2;
            if (x->x[mid] < q[3 * f])
                lo = mid + 1;
            else
                hi = mid;
        }
        right[f] = lo;
        left[f] = lo - 1;
    }
    for (;;) {
        double best = INFINITY;
        int best_f = -1, side = 0;
        for (int f = 0; f < nf; f++) {
            while (left[f] >= 0 && seen[left[f]])
                left[f]--;
            while (right[f] < n && seen[right[f]])
                right[f]++;
            const double qx = q[3 * f];
            if (left[f] >= 0) {
                const double g = x->x[left[f]] - qx, b = g * g;
                if (b < best) {
                    best = b;
                    best_f = f;
                    side = -1;
                }
            }
            if (right[f] < n) {
                const double g = x->x[right[f]] - qx, b = g * g;
                if (b < best) {
                    best = b;
                    best_f = f;
                    side = 1;
                }
            }
        }
        if (best_f < 0 || best > topk_threshold(top) + x->slack)
            return;
        const Py_ssize_t j = side < 0 ? left[best_f]-- : right[best_f]++;
        seen[j] = 1;
        if (!topo_accepts(x->genus, j, qg, pass))
            continue;
        (*scanned)++;
        const double *mj = x->m + 3 * (size_t)j;
        double dmin = INFINITY;
        int fmin = 0;
        for (int f = 0; f < nf; f++) {
            const double d0 = mj[0] - q[3 * f], d1 = mj[1] - q[3 * f + 1], d2 = mj[2] - q[3 * f + 2];
            const double d = d0 * d0 + d1 * d1 + d2 * d2;
            if (d < dmin) {
                dmin = d;
                fmin = f;
            }
        }
        topk_offer(top, dmin, x->ids[j], fmin);
    }
}

PyDoc_STRVAR(moment_search_doc,
             "search(q, k, genus=-1) -> (hits, scanned)\n\n"
             "q: (F, 3) float64 C-contiguous, 1..16 rows; hits: list of (entry_id, distance, frame)\n"
             "sorted by (genus mismatch, distance, entry_id) (genus: the query's, -1 unknown; see _scan.h).");

static PyObject *MomentScan_search(MomentScan *self, PyObject *args)
{
    PyObject *qobj;
    int k, genus = -1;
    if (!PyArg_ParseTuple(args, "Oi|i", &qobj, &k, &genus))
        return NULL;
    if (genus < -1)
        return PyErr_Format(PyExc_ValueError, "genus must be -1 (unknown) or >= 0, got %d", genus);
    if (k < 1 || k > MAX_K)
        return PyErr_Format(PyExc_ValueError, "k must be in 1..%d, got %d", MAX_K, k);
    Py_buffer qv;
    if (PyObject_GetBuffer(qobj, &qv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t nf = qv.len / 24;
    double q[3 * MAX_FRAMES];
    Py_ssize_t scanned = 0;
    TopK top = {0, 0, NULL, NULL, NULL};
    unsigned char *seen = NULL;
    if (qv.itemsize != 8 || qv.len != nf * 24 || nf < 1 || nf > MAX_FRAMES) {
        PyErr_Format(PyExc_ValueError, "a moment query must be (F, 3) float64 with 1..%d rows", MAX_FRAMES);
        goto done;
    }
    memcpy(q, qv.buf, (size_t)qv.len);
    if (topk_alloc(&top, k, self->n) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    seen = calloc((size_t)(self->n > 0 ? self->n : 1), 1);
    if (seen == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = moment_run(self, q, (int)nf, genus, &top, seen, &scanned);
    Py_END_ALLOW_THREADS
    if (rc < 0) {
        PyErr_NoMemory();
        goto done;
    }
    PyObject *hits = topk_hits(&top);
    if (hits == NULL)
        goto done;
    result = Py_BuildValue("(Nn)", hits, scanned);
done:
    PyBuffer_Release(&qv);
    topk_free(&top);
    free(seen);
    return result;
}

static PyMethodDef MomentScan_methods[] = {
    {"search", (PyCFunction)MomentScan_search, METH_VARARGS, moment_search_doc},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject MomentScanType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "service.index._scan.MomentScan",
    .tp_basicsize = sizeof(MomentScan),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Read-only compiled exact scan over a MomentIndex's sorted arrays (see moment.py).",
    .tp_new = MomentScan_new,
    .tp_dealloc = (destructor)MomentScan_dealloc,
    .tp_methods = MomentScan_methods,
};

/* What service.fastpath._fastmatch calls (_scan.h, SCAN_CAPSULE). */
static ScanAPI scan_api = {
    sizeof(ScanAPI), sizeof(VoxelScan), sizeof(MomentScan), sizeof(Query),
    &VoxelScanType, &MomentScanType,
    topk_alloc, topk_free, query_begin, query_bits, query_rows, query_free, run_search, moment_run,
};

static struct PyModuleDef scan_module = {
    PyModuleDef_HEAD_INIT, "_scan", "Compiled exact scan of the voxel indexes.", -1, NULL,
};

PyMODINIT_FUNC PyInit__scan(void)
{
    if (PyType_Ready(&VoxelScanType) < 0 || PyType_Ready(&MomentScanType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&scan_module);
    PyObject *api = PyCapsule_New(&scan_api, SCAN_CAPSULE, NULL);
    if (m == NULL || api == NULL || PyModule_AddObjectRef(m, "VoxelScan", (PyObject *)&VoxelScanType) < 0
        || PyModule_AddObjectRef(m, "MomentScan", (PyObject *)&MomentScanType) < 0
        || PyModule_AddObjectRef(m, "_C_API", api) < 0 || PyModule_AddIntConstant(m, "MAX_FRAMES", MAX_FRAMES) < 0
        || PyModule_AddIntConstant(m, "MAX_K", MAX_K) < 0) {
        Py_XDECREF(api);
        Py_XDECREF(m);
        return NULL;
    }
    Py_DECREF(api);
    return m;
}
