/* Occupancy grids and cell centroids (docs/descriptors.md section 4;
 * shapedb/geometry/grid.py). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "grid.h"
#include "sampling.h"
#include "simd.h"
#include "workspace.h"
#include "tolerances.h"

size_t shapedb_grid_bytes(int grid)
{
    size_t n = grid > 0 ? (size_t)grid : 0;
    return (n * n * n + 7) / 8;
}

size_t sdb_popcount(const uint8_t *bits, size_t nbytes)
{
    size_t i, c = 0;
    for (i = 0; i < nbytes; i++) {
        unsigned b = bits[i];
        while (b) {
            b &= b - 1;
            c++;
        }
    }
    return c;
}

#define BLOCK 256

/* The mirror shortcut (frames that are sign flips of a canonical frame).
 *
 * Let frame f have rows sign_a r_a of frame 0's rows r_a. The projection
 * d_a = (r_a . q) / half is computed once; frame f uses sign_a d_a, which is
 * bitwise the value that (sign_a r_a) . q / half would give (negation is
 * exact and commutes with rounding). For a flipped axis the computed cell
 * coordinate is t' = fl(fl(1 - d) n/2), against t = fl(fl(1 + d) n/2) in the
 * canonical frame. Both roundings are relative errors of at most 2^-53 on
 * values <= 2 and <= n <= 32, so |t + t' - n| <= 2^-46. The quantization
 * fl(t 2^20 + 0.5) has an absolute error of at most 2^-27 quanta (the
 * product is exact, the sum is below 2^26), and floor(floor(x) / 2^20) =
 * floor(x / 2^20), so cell = clamp(floor(t + 2^-21 + e)) with |e| <= 2^-47.
 *
 * Claim: if t lies at least 2^-20 away from every interior cell boundary
 * k = 1..n-1, the flipped cell is exactly n - 1 - cell. Proof: let
 * k = floor(t) clamped to [0, n-1]. Then t + 2^-21 + e lies in
 * [k + 2^-20, k + 1 - 2^-21] up to 2^-47 (or below 1 / above n - 1 at the
 * clamped ends), so cell = k. And t' + 2^-21 + e' = n - t + 2^-21 + e'' lies
 * in [n - k - 1 + 2^-20, n - k - 2^-21] up to 2^-45, so cell' = n - k - 1.
 * The clamps are symmetric (t < 0 <-> t' > n). Then the local coordinate
 * u' = t' - cell' equals 1 - u to within 2^-45, and clip(1 - u) =
 * 1 - clip(u): the flipped frame's cell sums are the canonical ones with
 * sum w u' = sum w - sum w u up to rounding, and its bits are exactly the
 * mirrored bits.
 *
 * The canonical pass tests every sample: u = t - cell is exact (Sterbenz),
 * and a sample is "unsafe" when, on an axis that some frame of the group
 * flips, u < MARGIN with cell > 0 or u > 1 - MARGIN with cell < n - 1.
 * MARGIN = 2^-18 covers 2^-20 with room to spare. Safe samples are summed
 * once, into shared sums that every frame of the group reads mirrored;
 * unsafe ones (a box's samples sit exactly on its mid-planes) are
 * classified and summed separately in every frame of the group, exactly as
 * the full computation would. Bits are therefore identical to the full
 * per-frame computation; centroids agree within rounding (the order of
 * summation differs, ~1e-16). */
#define MIRROR_MARGIN SDB_MIRROR_MARGIN /* 2^-18 */

/* d = (R q) / half per axis for a block of points (structure of arrays). */
SDB_INLINE void project(const double *px, const double *py, const double *pz, const double *rot, size_t s,
                        double half, double *d)
{
    const double r0 = rot[0], r1 = rot[1], r2 = rot[2], r3 = rot[3], r4 = rot[4], r5 = rot[5];
    const double r6 = rot[6], r7 = rot[7], r8 = rot[8];
    size_t i;
    for (i = 0; i < s; i++) {
        const double x = px[i], y = py[i], z = pz[i];
        d[i] = (r0 * x + r1 * y + r2 * z) / half;
        d[BLOCK + i] = (r3 * x + r4 * y + r5 * z) / half;
        d[2 * BLOCK + i] = (r6 * x + r7 * y + r8 * z) / half;
    }
}

/* The rest of the classification, written so that it vectorizes:
 * t = (sign d + 1) n / 2; tq = floor(t 2^20 + 0.5) (a truncating conversion
 * is floor for the non-negative values that occur; negative ones clamp to
 * cell 0 either way); cell = min(n - 1, tq >> 20); local = clip(t - cell, 0, 1).
 * The operations and their order are grid.py's. With flag != NULL, the axes
 * in flagmask also mark unsafe samples (see the mirror shortcut). */
SDB_INLINE void classify(const double *d, const double *sign, size_t s, int grid, double n2, int32_t *idx,
                         double *loc, int flagmask, int32_t *flag, double mm)
{
    const double q20 = (double)(1L << QUANT_BITS);
    const int32_t top = grid - 1;
    int32_t c[3][BLOCK];
    size_t i;
    int a;
    if (flag)
        for (i = 0; i < s; i++)
            flag[i] = 0;
    for (a = 0; a < 3; a++) {
        const double sg = sign[a], *da = d + a * BLOCK;
        double *la = loc + a * BLOCK;
        int32_t *ca = c[a];
        if (flag && (flagmask >> a & 1)) {
            for (i = 0; i < s; i++) {
                double t = (sg * da[i] + 1.0) * n2;
                double v = t * q20 + 0.5, u;
                int32_t tq = v > 0.0 ? (int32_t)v : 0;
                int32_t cc = tq >> QUANT_BITS;
                cc = cc > top ? top : cc;
                ca[i] = cc;
                u = t - (double)cc;
                flag[i] |= ((cc > 0) & (u < mm)) | ((cc < top) & (u > 1.0 - mm));
                la[i] = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
            }
        } else {
            for (i = 0; i < s; i++) {
                double t = (sg * da[i] + 1.0) * n2;
                double v = t * q20 + 0.5, u;
                int32_t tq = v > 0.0 ? (int32_t)v : 0; /* t <= n (+rounding): no overflow */
                int32_t cc = tq >> QUANT_BITS;
                cc = cc > top ? top : cc;
                ca[i] = cc;
                u = t - (double)cc;
                la[i] = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
            }
        }
    }
    for (i = 0; i < s; i++)
        idx[i] = (c[0][i] * grid + c[1][i]) * grid + c[2][i];
}

/* Signs s (+-1 per row) with rot_f = diag(s) rot_0 exactly, or 0. */
static int sign_of(const double *rot0, const double *rot, double *sign)
{
    int a;
    for (a = 0; a < 3; a++) {
        const double *r = rot + 3 * a, *r0 = rot0 + 3 * a;
        if (r[0] == r0[0] && r[1] == r0[1] && r[2] == r0[2])
            sign[a] = 1.0;
        else if (r[0] == -r0[0] && r[1] == -r0[1] && r[2] == -r0[2])
            sign[a] = -1.0;
        else
            return 0; /* (the sign of a zero entry cannot change t) */
    }
    return 1;
}

/* Sequential sums per cell, in sample order (numpy's bincount order). Runs
 * of samples in the same cell are summed in registers: the same additions in
 * the same order, without a store-to-load dependency per sample. Samples
 * with flag[i] != 0 are skipped (flag may be NULL). */
SDB_INLINE void accumulate(const int32_t *idx, const double *loc, const double *w, size_t nb,
                           const int32_t *flag, uint8_t *bits, double *scratch)
{
    size_t i = 0;
    while (i < nb) {
        int32_t id;
        double *acc, s0, s1, s2, s3;
        if (flag && flag[i]) {
            i++;
            continue;
        }
        id = idx[i];
        acc = scratch + 4 * (size_t)id;
        s0 = acc[0], s1 = acc[1], s2 = acc[2], s3 = acc[3];
        bits[id >> 3] |= (uint8_t)(1u << (id & 7));
        do {
            const double wi = w ? w[i] : 1.0;
            s0 += wi;
            s1 += wi * loc[i];
            s2 += wi * loc[BLOCK + i];
            s3 += wi * loc[2 * BLOCK + i];
            i++;
        } while (i < nb && idx[i] == id && !(flag && flag[i]));
        acc[0] = s0;
        acc[1] = s1;
        acc[2] = s2;
        acc[3] = s3;
    }
}

/* One group of frames, frame 0 of the group canonical and the others its
 * sign flips (signs[g]); flagmask: the axes some frame flips (0: a single
 * frame). Sums: slot 0 of scratch receives the safe samples (all of them
 * when flagmask is 0) with bits in safe_bits; slot 1 + g the unsafe ones
 * classified in frame g, with bits in bits[g]. unsafe counts the unsafe
 * samples. */
typedef struct occ_group {
    const double *rot;
    double half;
    const double (*signs)[3];
    size_t ng;
    int flagmask, grid;
    uint8_t *safe_bits, **bits;
    double *scratch;
    size_t unsafe;
    double mm;               /* the mirror margin (MIRROR_MARGIN; tests may break it) */
    struct sdb_fused *store; /* not NULL: keep the unsafe samples there (frames not known yet) */
} occ_group;

static void fused_keep(struct sdb_fused *F, const double *xd, const double *xw, size_t ne);

/* One block of at most BLOCK points (w may be NULL: weight 1). */
SDB_CLONES
static void occ_block(void *arg, const double *px, const double *py, const double *pz, const double *w, size_t nb)
{
    occ_group *G = arg;
    const int grid = G->grid, flagmask = G->flagmask;
    const size_t ncell = (size_t)grid * grid * grid;
    const double n2 = (double)grid / 2.0, one[3] = {1.0, 1.0, 1.0};
    double d[3 * BLOCK], loc[3 * BLOCK], xd[3 * BLOCK], xw[BLOCK];
    int32_t idx[BLOCK], flag[BLOCK];
    size_t g, i, ne = 0;
    project(px, py, pz, G->rot, nb, G->half, d);
    classify(d, one, nb, grid, n2, idx, loc, flagmask, flagmask ? flag : NULL, G->mm);
    accumulate(idx, loc, w, nb, flagmask ? flag : NULL, G->safe_bits, G->scratch);
    if (!flagmask)
        return;
    for (i = 0; i < nb; i++)
        if (flag[i]) {
            xd[ne] = d[i];
            xd[BLOCK + ne] = d[BLOCK + i];
            xd[2 * BLOCK + ne] = d[2 * BLOCK + i];
            xw[ne] = w ? w[i] : 1.0;
            ne++;
        }
    if (!ne)
        return;
    G->unsafe += ne;
    if (G->store) {
        fused_keep(G->store, xd, xw, ne);
        return;
    }
    for (g = 0; g < G->ng; g++) {
        classify(xd, G->signs[g], ne, grid, n2, idx, loc, 0, NULL, 0.0);
        accumulate(idx, loc, xw, ne, NULL, G->bits[g], G->scratch + 4 * ncell * (1 + g));
    }
}

/* The face shortcut (surface rule, samples from a plan).
 *
 * A face whose three vertices lie in one cell c, each at least SDB_LUMP_MARGIN
 * inside it on every axis (u in [SDB_LUMP_MARGIN, 1 - SDB_LUMP_MARGIN], u = t - cell
 * as classify computes it), puts every one of its samples in c, safe for
 * the mirror shortcut: its k^2 samples add (area, area * u(centroid)) to the
 * shared sums of c in one step instead of one by one.
 *
 * Proof. The exact cell coordinate t is an affine function of the point, and
 * a sample is, up to the rounding of its own computation, a convex
 * combination of the three vertices, so its exact t lies between the
 * vertices' exact t on every axis. The computed t of a vertex or of a
 * sample differs from the exact one by the rounding of a few operations:
 * the sample (two products, two sums, on coordinates <= r_max), the
 * projection (three products, two sums, a division by half >= r_max / sqrt 3)
 * and t = (d + 1) n / 2 with n <= 32: together below 2^-44 cell. So a
 * sample's computed t lies in [c + SDB_LUMP_MARGIN - 2^-43, c + 1 - SDB_LUMP_MARGIN
 * + 2^-43] on every axis. With SDB_LUMP_MARGIN = 2^-16, the quantization
 * (cell = floor(t + 2^-21 + e), |e| <= 2^-47, see above) gives cell c, and u
 * stays above 2^-17 from both faces of c: more than MIRROR_MARGIN, so every
 * sample is safe and the flipped frames read c mirrored, exactly as the
 * per-sample computation would. Bits are therefore identical. The sums: the
 * k^2 weights area / k^2 add to area, and the samples (centroids of the k^2
 * equal sub-triangles) average to the face centroid, whose local coordinate
 * is the mean of the vertices' (t is affine, no clipping occurs inside the
 * margin): equal within rounding, ~1e-16 relative. */

/* Per vertex: the cell when the vertex is SDB_LUMP_MARGIN inside it (else -1),
 * and its local coordinates. */
SDB_CLONES
static void vertex_cells(const double *q, size_t n, const double *rot, double half, int grid, double margin,
                         int32_t *cell, double *vu)
{
    const double q20 = (double)(1L << QUANT_BITS), n2 = (double)grid / 2.0;
    const int32_t top = grid - 1;
    size_t i;
    int a;
    for (i = 0; i < n; i++) {
        const double x = q[3 * i], y = q[3 * i + 1], z = q[3 * i + 2];
        int32_t c[3], ok = 1;
        for (a = 0; a < 3; a++) {
            /* the operations of project and classify (sign +1) */
            const double da = (rot[3 * a] * x + rot[3 * a + 1] * y + rot[3 * a + 2] * z) / half;
            const double t = (1.0 * da + 1.0) * n2, v = t * q20 + 0.5;
            int32_t tq = v > 0.0 ? (int32_t)v : 0, cc = tq >> QUANT_BITS;
            double u;
            cc = cc > top ? top : cc;
            u = t - (double)cc;
            ok &= (u >= margin) & (u <= 1.0 - margin);
            c[a] = cc;
            vu[3 * i + a] = u;
        }
        cell[i] = ok ? (c[0] * grid + c[1]) * grid + c[2] : -1;
    }
}

/* The face shortcut for one group (base frame rot, half side half): marks
 * skip[b] for the faces added in one step to the shared sums (slot 0 of
 * scratch, safe_bits). */
static void lump_faces(const sdb_plan *plan, const double *rot, double half, int grid, double margin, uint8_t *skip,
                       int32_t *vcell, double *vu, double *scratch, uint8_t *safe_bits, sdb_occ_stats *st)
{
    const int64_t *fc = plan->f;
    const size_t m = plan->m;
    uint32_t *list = sdb_ws_get(plan->ws, (m ? m : 1) * sizeof *list); /* (without it: the same sums, with a branch) */
    size_t b, nl = 0, nf = 0, j;
    int a;
    vertex_cells(plan->v, plan->n, rot, half, grid, margin, vcell, vu);
    /* The test, branch-free (a face of one sample gains nothing from the
     * shortcut), with the list of the faces that pass it; then their sums,
     * in face order. */
    for (b = 0; b < m; b++) {
        const int32_t c = vcell[fc[3 * b]];
        const int ok = (plan->k[b] > 1) & (c >= 0) & (c == vcell[fc[3 * b + 1]]) & (c == vcell[fc[3 * b + 2]]);
        skip[b] = (uint8_t)ok;
        if (list) {
            list[nf] = (uint32_t)b;
            nf += (size_t)ok;
        }
    }
    for (j = 0, b = 0; list ? j < nf : b < m; list ? j++ : b++) {
        size_t bb;
        int32_t c;
        const double *u0, *u1, *u2;
        double A, *acc;
        if (list)
            bb = list[j];
        else if (skip[b])
            bb = b;
        else
            continue;
        c = vcell[fc[3 * bb]];
        A = plan->area[bb];
        u0 = vu + 3 * fc[3 * bb];
        u1 = vu + 3 * fc[3 * bb + 1];
        u2 = vu + 3 * fc[3 * bb + 2];
        acc = scratch + 4 * (size_t)c;
        acc[0] += A;
        for (a = 0; a < 3; a++)
            acc[1 + a] += A * ((u0[a] + u1[a] + u2[a]) * (1.0 / 3.0));
        safe_bits[c >> 3] |= (uint8_t)(1u << (c & 7));
        nl += (size_t)plan->k[bb] * plan->k[bb];
        st->lumped_faces++;
    }
    sdb_ws_put(plan->ws, list);
    st->lumped_samples += nl;
}

/* Frame g of a group: cell (i, j, k) reads the shared sums of the mirrored
 * cell (flipped axes: n - 1 - i) plus its own unsafe sums. */
static size_t combine(const double *scratch, int grid, const double *sign, const uint8_t *safe_bits, uint8_t *bits,
                      const double *extra, double *centroids)
{
    const int n = grid;
    size_t k = 0;
    int i, j, l;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++)
            for (l = 0; l < n; l++) {
                const int mi = sign[0] < 0 ? n - 1 - i : i, mj = sign[1] < 0 ? n - 1 - j : j,
                          ml = sign[2] < 0 ? n - 1 - l : l;
                const size_t id = ((size_t)i * n + j) * n + l, m = ((size_t)mi * n + mj) * n + ml;
                const int hs = (safe_bits[m >> 3] >> (m & 7)) & 1, he = (bits[id >> 3] >> (id & 7)) & 1;
                const double *sa = scratch + 4 * m, *ex = extra + 4 * id;
                double s0, sx[3];
                int a;
                if (!hs && !he)
                    continue;
                bits[id >> 3] |= (uint8_t)(1u << (id & 7));
                if (centroids) {
                    s0 = 0.0;
                    sx[0] = sx[1] = sx[2] = 0.0;
                    if (hs) {
                        s0 = sa[0];
                        for (a = 0; a < 3; a++)
                            sx[a] = sign[a] < 0 ? sa[0] - sa[1 + a] : sa[1 + a];
                    }
                    if (he) {
                        s0 = hs ? s0 + ex[0] : ex[0];
                        for (a = 0; a < 3; a++)
                            sx[a] = hs ? sx[a] + ex[1 + a] : ex[1 + a];
                    }
                    if (s0 > 0.0) {
                        for (a = 0; a < 3; a++)
                            centroids[3 * k + a] = sx[a] / s0;
                    } else {
                        /* Only zero-area faces sampled here: Python divides 0 by 0
                         * (NaN); the cell centre keeps the descriptor valid. */
                        centroids[3 * k] = centroids[3 * k + 1] = centroids[3 * k + 2] = 0.5;
                    }
                }
                k++;
            }
    return k;
}

/* The frame groups of sdb_occupancy_frames_ex, with points from arrays or
 * from a plan (then the face shortcut applies when margin > 0). */
static int occupancy_frames(const double *px, const double *py, const double *pz, const double *w, size_t s,
                            const sdb_plan *plan, int lump, double margin, const double (*rot)[9], const double *half,
                            size_t nf, int grid, uint8_t **bits, double **centroids, size_t *count,
                            double *scratch, int mirror, sdb_occ_stats *st)
{
    const size_t ncell = (size_t)grid * grid * grid, nbytes = shapedb_grid_bytes(grid);
    double signs[SHAPEDB_MAX_FRAMES][3];
    uint8_t safe_bits[(GRID_MAX * GRID_MAX * GRID_MAX + 7) / 8];
    uint8_t *skip = NULL;
    int32_t *vcell = NULL;
    double *vu = NULL;
    size_t f, first = 0, b;
    memset(st, 0, sizeof *st);
    /* Faces of one sample gain nothing from the shortcut: when most of the
     * samples are in such faces, the vertex cells are not worth computing. */
    if (plan && lump && plan->total >= 2 * plan->m) {
        const size_t nv = plan->n;
        skip = sdb_ws_get(plan->ws, plan->m ? plan->m : 1);
        vcell = sdb_ws_get(plan->ws, (nv ? nv : 1) * sizeof *vcell);
        vu = sdb_ws_get(plan->ws, 3 * (nv ? nv : 1) * sizeof *vu);
        if (!skip || !vcell || !vu) {
            sdb_ws_put(plan->ws, skip);
            sdb_ws_put(plan->ws, vcell);
            sdb_ws_put(plan->ws, vu);
            return SHAPEDB_ERR_NOMEM;
        }
        st->nv = nv;
    }
    while (first < nf) {
        /* Frames first..last-1 are sign flips of frame `first` with its half side. */
        size_t last = first + 1;
        occ_group G;
        int a;
        signs[first][0] = signs[first][1] = signs[first][2] = 1.0;
        while (mirror && last < nf && last - first < SDB_GROUP && half[last] == half[first]
               && sign_of(rot[first], rot[last], signs[last]))
            last++;
        G.rot = rot[first];
        G.half = half[first];
        G.signs = (const double(*)[3])signs + first;
        G.ng = last - first;
        G.flagmask = 0;
        G.grid = grid;
        G.safe_bits = safe_bits;
        G.bits = bits + first;
        G.scratch = scratch;
        G.unsafe = 0;
        G.mm = MIRROR_MARGIN;
        G.store = NULL;
        for (f = first + 1; f < last; f++)
            for (a = 0; a < 3; a++)
                if (signs[f][a] < 0)
                    G.flagmask |= 1 << a;
        memset(scratch, 0, 4 * ncell * (G.ng + 1) * sizeof *scratch);
        memset(safe_bits, 0, nbytes);
        for (f = first; f < last; f++)
            memset(bits[f], 0, nbytes);
        if (!plan) {
            for (b = 0; b < s; b += BLOCK)
                occ_block(&G, px + b, py + b, pz + b, w ? w + b : NULL, s - b < BLOCK ? s - b : BLOCK);
        } else {
            if (skip)
                lump_faces(plan, G.rot, G.half, grid, margin, skip, vcell, vu, scratch, safe_bits, st);
            sdb_plan_run(plan, skip, occ_block, &G);
        }
        st->unsafe += G.unsafe;
        for (f = first; f < last; f++)
            count[f] = combine(scratch, grid, signs[f], safe_bits, bits[f], scratch + 4 * ncell * (1 + f - first),
                               centroids ? centroids[f] : NULL);
        st->groups++;
        first = last;
    }
    if (skip) {
        sdb_ws_put(plan->ws, skip);
        sdb_ws_put(plan->ws, vcell);
        sdb_ws_put(plan->ws, vu);
    }
    return SHAPEDB_OK;
}

size_t sdb_occupancy_frames_ex(const double *px, const double *py, const double *pz, const double *w, size_t s,
                               const double (*rot)[9], const double *half, size_t nf, int grid, uint8_t **bits,
                               double **centroids, size_t *count, double *scratch, int mirror, size_t *unsafe)
{
    sdb_occ_stats st;
    occupancy_frames(px, py, pz, w, s, NULL, 0, 0.0, rot, half, nf, grid, bits, centroids, count, scratch, mirror, &st);
    if (unsafe)
        *unsafe = st.unsafe;
    return st.groups;
}

void sdb_occupancy_frames(const double *px, const double *py, const double *pz, const double *w, size_t s,
                          const double (*rot)[9], const double *half, size_t nf, int grid, uint8_t **bits,
                          double **centroids, size_t *count, double *scratch)
{
    sdb_occupancy_frames_ex(px, py, pz, w, s, rot, half, nf, grid, bits, centroids, count, scratch, 1, NULL);
}

int sdb_occupancy_plan(const sdb_plan *plan, int lump, double margin, const double (*rot)[9], const double *half,
                       size_t nf, int grid, uint8_t **bits, double **centroids, size_t *count, double *scratch,
                       int mirror, sdb_occ_stats *st)
{
    return occupancy_frames(NULL, NULL, NULL, NULL, 0, plan, lump, margin, rot, half, nf, grid, bits, centroids,
                            count, scratch, mirror, st);
}

/* The fused pass (descriptor.c, distinct principal moments, surface rule).
 *
 * With distinct moments every admissible frame is diag(D) E for one of the
 * four proper flips D and the g1-signed eigen frame E (rows e1, e2,
 * e1 x e2; rule 3a), and E is known from the mass properties, before any
 * sample exists. So the samples are classified once, in E, while they are
 * generated (sdb_plan_stream), as the group of a mirror shortcut whose base
 * frame is E and whose members are all the flips; the frames are only
 * chosen after the pass (the skewness sums are taken in the same pass).
 * Exactness, point by point, against the full computation of frame
 * R = diag(D) E:
 * - centre and scale: the samples are the same points q = s (p - c) with
 *   the same operations (sdb_plan_stream generates what sdb_plan_init
 *   stores), and the grid is centred on the centre of mass in every frame;
 * - the half side: max |(D_a e_a) . q| over vertices and axes; negating a
 *   row negates each product and hence the sum exactly, and |.| removes the
 *   sign, so it is bitwise E's (descriptor.c computes it once, from E);
 * - the projection: d_a = (D_a e_a . q) / half is bitwise D_a times E's
 *   d_a, for the same reason; the full computation's t = (1 d + 1) n / 2 and
 *   this one's (D_a d_a^E + 1) n / 2 are then the same operations on the
 *   same values, so unsafe samples classified with sign D (fused_finish)
 *   get exactly the full computation's cell and local coordinate;
 * - the quantization (2^-20) and the clamp to [0, n - 1] on both sides:
 *   the mirror proof above covers them, whichever frame of the group is the
 *   base: it relates the base's computed t to a flipped frame's, and does
 *   not need the base to be admissible. Near the outer faces (cell 0 with
 *   u < margin, t possibly below 0; or cell n - 1 with u > 1 - margin) no
 *   sample is flagged, and none needs to be: the flipped t' = n - t (within
 *   2^-45) lies within 2^-18 of the far face, on either side, so its
 *   quantized cell is >= n - 1 and clamps to n - 1 (resp. t' < 2^-18 gives
 *   floor(t' 2^20 + 0.5) < 5, cell 0): the mirrored cell. The local
 *   coordinate u' = t' - cell' then clips to 1 - clip(u) within rounding
 *   (an exact 1 - 0 where u clips to 0 and u' to 1);
 * - safety: a sample is unsafe when it is near an interior boundary on any
 *   axis (flagmask 7: every axis may be flipped), a superset of what the
 *   per-group shortcut flags, so every sample that is mirrored is safe for
 *   the flips that the chosen frames actually use;
 * - the face shortcut: its proof (above) puts every sample of a lumped face
 *   in one cell, 2^-17 from its faces on every axis, so safe for every
 *   flip; the vertex cells are computed in E with E's half side.
 * The unsafe samples are kept (their d and weight, in sample order) and
 * classified per frame once the frames are known; each frame then reads
 * the shared sums mirrored by D (combine) plus its own unsafe sums. Bits
 * are identical to the full computation, centroids equal within rounding
 * (sum w (1 - u) against sum w - sum w u, and the order of the sums). */
struct sdb_fused {
    occ_group G;
    double axes[9];
    int grid;
    uint8_t safe_bits[(GRID_MAX * GRID_MAX * GRID_MAX + 7) / 8];
    uint8_t *skip;
    int32_t *vcell;
    double *vu;
    int borrowed;    /* skip, vcell, vu live in the caller's block */
    double *ub;      /* unsafe samples: blocks of BLOCK (d0, d1, d2, w) */
    size_t un, ucap; /* samples kept, capacity (in samples) */
    int nomem;
    sdb_occ_stats st;
};

static void fused_keep(struct sdb_fused *F, const double *xd, const double *xw, size_t ne)
{
    size_t i;
    if (F->nomem)
        return;
    if (F->un + ne > F->ucap) {
        size_t cap = F->ucap ? 2 * F->ucap : 4 * BLOCK;
        double *nb;
        while (cap < F->un + ne)
            cap *= 2;
        nb = realloc(F->ub, 4 * cap * sizeof *nb); /* cap: a multiple of BLOCK */
        if (!nb) {
            F->nomem = 1;
            return;
        }
        F->ub = nb;
        F->ucap = cap;
    }
    for (i = 0; i < ne; i++) {
        const size_t e = F->un + i;
        double *blk = F->ub + 4 * BLOCK * (e / BLOCK);
        const size_t j = e % BLOCK;
        blk[j] = xd[i];
        blk[BLOCK + j] = xd[BLOCK + i];
        blk[2 * BLOCK + j] = xd[2 * BLOCK + i];
        blk[3 * BLOCK + j] = xw[i];
    }
    F->un += ne;
}

void sdb_fused_free(sdb_fused *F)
{
    if (F) {
        if (!F->borrowed) {
            free(F->skip);
            free(F->vcell);
            free(F->vu);
        }
        free(F->ub);
        free(F);
    }
}

size_t sdb_fused_bytes(size_t n, size_t m)
{
    const size_t nv = n ? n : 1;
    return 3 * nv * sizeof(double) + nv * sizeof(int32_t) + (m ? m : 1);
}

int sdb_fused_begin(sdb_fused **out, const sdb_plan *plan, int lump, double margin, double mirror_margin,
                    const double axes[9], double half, int grid, double *scratch)
{
    return sdb_fused_begin_mem(out, plan, lump, margin, mirror_margin, axes, half, grid, scratch, NULL);
}

int sdb_fused_begin_mem(sdb_fused **out, const sdb_plan *plan, int lump, double margin, double mirror_margin,
                        const double axes[9], double half, int grid, double *scratch, void *mem)
{
    const size_t ncell = (size_t)grid * grid * grid;
    sdb_fused *F = calloc(1, sizeof *F);
    *out = NULL;
    if (!F)
        return SHAPEDB_ERR_NOMEM;
    memcpy(F->axes, axes, sizeof F->axes);
    F->grid = grid;
    F->G.rot = F->axes;
    F->G.half = half;
    F->G.signs = NULL;
    F->G.ng = 0;
    F->G.flagmask = 7;
    F->G.grid = grid;
    F->G.safe_bits = F->safe_bits;
    F->G.bits = NULL;
    F->G.scratch = scratch;
    F->G.mm = mirror_margin;
    F->G.store = F;
    memset(scratch, 0, 4 * ncell * sizeof *scratch);
    if (plan && lump && plan->total >= 2 * plan->m) { /* as occupancy_frames */
        const size_t nv = plan->n;
        if (mem) {
            F->vu = mem;
            F->vcell = (int32_t *)(void *)(F->vu + 3 * (nv ? nv : 1));
            F->skip = (uint8_t *)(F->vcell + (nv ? nv : 1));
            F->borrowed = 1;
        } else {
            F->skip = malloc(plan->m ? plan->m : 1);
            F->vcell = malloc((nv ? nv : 1) * sizeof *F->vcell);
            F->vu = malloc(3 * (nv ? nv : 1) * sizeof *F->vu);
        }
        if (!F->skip || !F->vcell || !F->vu) {
            sdb_fused_free(F);
            return SHAPEDB_ERR_NOMEM;
        }
        F->st.nv = nv;
        lump_faces(plan, F->axes, half, grid, margin, F->skip, F->vcell, F->vu, scratch, F->safe_bits, &F->st);
    }
    *out = F;
    return SHAPEDB_OK;
}

const uint8_t *sdb_fused_skip(const sdb_fused *F)
{
    return F->skip;
}

void sdb_fused_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n)
{
    sdb_fused *F = arg;
    occ_block(&F->G, x, y, z, w, n);
}

SDB_CLONES
static void fused_unsafe(const sdb_fused *F, const double *sign, uint8_t *bits, double *extra)
{
    const int grid = F->grid;
    const double n2 = (double)grid / 2.0;
    double loc[3 * BLOCK];
    int32_t idx[BLOCK];
    size_t b;
    for (b = 0; b < F->un; b += BLOCK) {
        const double *blk = F->ub + 4 * b; /* block b / BLOCK */
        const size_t ne = F->un - b < BLOCK ? F->un - b : BLOCK;
        classify(blk, sign, ne, grid, n2, idx, loc, 0, NULL, 0.0);
        accumulate(idx, loc, blk + 3 * BLOCK, ne, NULL, bits, extra);
    }
}

int sdb_fused_finish(sdb_fused *F, const double (*rot)[9], size_t nf, uint8_t **bits, double **centroids,
                     size_t *count, sdb_occ_stats *st)
{
    const size_t ncell = (size_t)F->grid * F->grid * F->grid, nbytes = shapedb_grid_bytes(F->grid);
    double *extra = F->G.scratch + 4 * ncell;
    size_t f;
    if (F->nomem)
        return SHAPEDB_ERR_NOMEM;
    for (f = 0; f < nf; f++) {
        double sign[3];
        if (!sign_of(F->axes, rot[f], sign))
            return SHAPEDB_ERR_ARG; /* not a flip of the eigen frame: cannot happen (rule 3a) */
        memset(bits[f], 0, nbytes);
        memset(extra, 0, 4 * ncell * sizeof *extra);
        fused_unsafe(F, sign, bits[f], extra);
        count[f] = combine(F->G.scratch, F->grid, sign, F->safe_bits, bits[f], extra,
                           centroids ? centroids[f] : NULL);
    }
    *st = F->st;
    st->groups = 1;
    st->unsafe = F->G.unsafe;
    return SHAPEDB_OK;
}
