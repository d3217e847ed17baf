/* Normalization: scale, centre, principal axes and admissible frames
 * (docs/descriptors.md section 3, incl. the axis-sign rule 3a and the
 * equal-moment rule 3b; shapedb/geometry/frames.py). */
#include <math.h>
#include <string.h>

#include "eig.h"
#include "frames.h"
#include "sampling.h"
#include "simd.h"
#include "tolerances.h"

static const double FLIPS[4][3] = {{1, 1, 1}, {1, -1, -1}, {-1, 1, -1}, {-1, -1, 1}};
static const double G1[3] = {G1_X, G1_Y, G1_Z};
static const double G2[3] = {G2_X, G2_Y, G2_Z};

static double dot3(const double *a, const double *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross3(const double *a, const double *b, double *out)
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void signed_to(double *v, const double *g)
{
    if (dot3(v, g) < 0) {
        v[0] = -v[0];
        v[1] = -v[1];
        v[2] = -v[2];
    }
}

static double skew_value(double m2, double m3)
{
    double d = m2 > 1e-300 ? m2 : 1e-300;
    return m3 / pow(d, 1.5);
}

/* Lane sums in a fixed order (pairwise over the SDB_LANES lanes). */
static double lane_sum(const double *x)
{
    double t[SDB_LANES];
    int l, w;
    for (l = 0; l < SDB_LANES; l++)
        t[l] = x[l];
    for (w = SDB_LANES / 2; w >= 1; w /= 2)
        for (l = 0; l < w; l++)
            t[l] = t[l] + t[l + w];
    return t[0];
}

/* One chunk of samples handed over by sdb_plan_run. */
typedef struct chunkv {
    const double *x, *y, *z, *w;
    size_t s;
} chunkv;

/* Sample i of a chunk of SDB_LANES (a short last chunk repeats its last
 * sample with weight 0): coordinates and weight per lane. */
static void load_chunk(const chunkv *q, size_t i, double *px, double *py, double *pz, double *w)
{
    const size_t nl = q->s - i < SDB_LANES ? q->s - i : SDB_LANES;
    size_t l;
    if (nl == SDB_LANES) {
        memcpy(px, q->x + i, SDB_LANES * sizeof *px);
        memcpy(py, q->y + i, SDB_LANES * sizeof *py);
        memcpy(pz, q->z + i, SDB_LANES * sizeof *pz);
        memcpy(w, q->w + i, SDB_LANES * sizeof *w);
        return;
    }
    for (l = 0; l < SDB_LANES; l++) {
        const size_t j = i + (l < nl ? l : nl - 1);
        px[l] = q->x[j];
        py[l] = q->y[j];
        pz[l] = q->z[j];
        w[l] = l < nl ? q->w[j] : 0.0;
    }
}

#if defined(__GNUC__) && SDB_LANES == 8
/* Lane-wise vectors (GCC/clang extension): the same IEEE operations per
 * lane as the scalar loops below, kept in registers. */
typedef double sdb_vec __attribute__((vector_size(8 * SDB_LANES)));
#define VEC_OPS 1
SDB_INLINE void load_vec(const chunkv *q, size_t i, sdb_vec *X, sdb_vec *Y, sdb_vec *Z, sdb_vec *W)
{
    if (q->s - i >= SDB_LANES) {
        memcpy(X, q->x + i, sizeof *X);
        memcpy(Y, q->y + i, sizeof *Y);
        memcpy(Z, q->z + i, sizeof *Z);
        memcpy(W, q->w + i, sizeof *W);
    } else {
        double px[SDB_LANES], py[SDB_LANES], pz[SDB_LANES], w[SDB_LANES];
        load_chunk(q, i, px, py, pz, w);
        memcpy(X, px, sizeof *X);
        memcpy(Y, py, sizeof *Y);
        memcpy(Z, pz, sizeof *Z);
        memcpy(W, w, sizeof *W);
    }
}
#else
#define VEC_OPS 0
#endif

#define NH (HARMONIC_ORDER_MAX - HARMONIC_ORDER_MIN + 1)

typedef struct harmonics {
    double mr[HARMONIC_ORDER_MAX + 1], mi[HARMONIC_ORDER_MAX + 1], rs[HARMONIC_ORDER_MAX + 1];
} harmonics;

/* The sample statistics of one pass over the samples, as lane partial sums:
 * skewness sums m2, m3 along na axes, and (harm) the harmonic sums in the
 * plane (a, b). Sample i goes to lane i mod SDB_LANES (chunks are multiples
 * of SDB_LANES), lanes are combined pairwise at the end: a different order
 * than numpy's pairwise sum, equal within rounding like any summation order. */
typedef struct stats {
    int na, harm;
    double axes[9], a[3], b[3];
    double m2[3][SDB_LANES], m3[3][SDB_LANES];
    double sr[NH][SDB_LANES], si[NH][SDB_LANES], ss[NH][SDB_LANES];
} stats;

static void stats_init(stats *st, const double *axes, int na, const double *a, const double *b)
{
    memset(st, 0, sizeof *st);
    st->na = na;
    memcpy(st->axes, axes, 3 * (size_t)na * sizeof *axes);
    if (a) {
        st->harm = 1;
        memcpy(st->a, a, sizeof st->a);
        memcpy(st->b, b, sizeof st->b);
    }
}

/* Skewness sums of q . axis for the na axes (rows of axes). */
SDB_INLINE void skew_chunk(const chunkv *q, const double *axes, int na, double (*m2)[SDB_LANES],
                           double (*m3)[SDB_LANES])
{
    size_t i;
    int a, l;
#if VEC_OPS
    sdb_vec S2[3], S3[3];
    for (a = 0; a < na; a++) {
        memcpy(&S2[a], m2[a], sizeof S2[a]);
        memcpy(&S3[a], m3[a], sizeof S3[a]);
    }
    for (i = 0; i < q->s; i += SDB_LANES) {
        sdb_vec X, Y, Z, Wv;
        load_vec(q, i, &X, &Y, &Z, &Wv);
        for (a = 0; a < na; a++) {
            const sdb_vec x = X * axes[3 * a] + Y * axes[3 * a + 1] + Z * axes[3 * a + 2], wx2 = Wv * x * x;
            S2[a] += wx2;
            S3[a] += wx2 * x;
        }
    }
    for (a = 0; a < na; a++) {
        memcpy(m2[a], &S2[a], sizeof m2[a]);
        memcpy(m3[a], &S3[a], sizeof m3[a]);
    }
    (void)l;
#else
    for (i = 0; i < q->s; i += SDB_LANES) {
        double px[SDB_LANES], py[SDB_LANES], pz[SDB_LANES], w[SDB_LANES];
        load_chunk(q, i, px, py, pz, w);
        for (a = 0; a < na; a++)
            for (l = 0; l < SDB_LANES; l++) {
                const double x = px[l] * axes[3 * a] + py[l] * axes[3 * a + 1] + pz[l] * axes[3 * a + 2];
                const double wx2 = w[l] * x * x;
                m2[a][l] += wx2;
                m3[a][l] += wx2 * x;
            }
    }
#endif
}

/* m_h = sum w z^h and sum w |z|^h for z = q.a + i q.b, h = 3..8. z^3 = z (z z)
 * and r^3 as numpy forms them, then one factor per order (equal to numpy's
 * binary powering within rounding); |z| = sqrt(x^2 + y^2), within an ulp of
 * np.abs. */
SDB_INLINE void harmonic_chunk(const chunkv *q, stats *st)
{
    const double *a = st->a, *b = st->b;
    size_t i;
    int h, l;
#if VEC_OPS
    sdb_vec AR[NH], AI[NH], AS[NH];
    for (h = 0; h < NH; h++) {
        memcpy(&AR[h], st->sr[h], sizeof AR[h]);
        memcpy(&AI[h], st->si[h], sizeof AI[h]);
        memcpy(&AS[h], st->ss[h], sizeof AS[h]);
    }
    for (i = 0; i < q->s; i += SDB_LANES) {
        double r2[SDB_LANES], rad[SDB_LANES];
        sdb_vec X, Y, Z, Wv, x, y, R, ZR, ZI, RH, T;
        load_vec(q, i, &X, &Y, &Z, &Wv);
        x = X * a[0] + Y * a[1] + Z * a[2];
        y = X * b[0] + Y * b[1] + Z * b[2];
        T = x * x + y * y;
        memcpy(r2, &T, sizeof r2);
        for (l = 0; l < SDB_LANES; l++)
            rad[l] = sqrt(r2[l]);
        memcpy(&R, rad, sizeof R);
        ZR = x * x - y * y;
        ZI = x * y + y * x;
        T = x * ZR - y * ZI;
        ZI = x * ZI + y * ZR;
        ZR = T;
        RH = R * R * R;
        for (h = 0; h < NH; h++) {
            AR[h] += Wv * ZR;
            AI[h] += Wv * ZI;
            AS[h] += Wv * RH;
            T = ZR * x - ZI * y;
            ZI = ZR * y + ZI * x;
            ZR = T;
            RH = RH * R;
        }
    }
    for (h = 0; h < NH; h++) {
        memcpy(st->sr[h], &AR[h], sizeof st->sr[h]);
        memcpy(st->si[h], &AI[h], sizeof st->si[h]);
        memcpy(st->ss[h], &AS[h], sizeof st->ss[h]);
    }
#else
    for (i = 0; i < q->s; i += SDB_LANES) {
        double px[SDB_LANES], py[SDB_LANES], pz[SDB_LANES], w[SDB_LANES];
        load_chunk(q, i, px, py, pz, w);
        for (l = 0; l < SDB_LANES; l++) {
            const double x = px[l] * a[0] + py[l] * a[1] + pz[l] * a[2];
            const double y = px[l] * b[0] + py[l] * b[1] + pz[l] * b[2];
            const double rad = sqrt(x * x + y * y);
            double zr = x * x - y * y, zi = x * y + y * x, t, rh;
            t = x * zr - y * zi;
            zi = x * zi + y * zr;
            zr = t;
            rh = rad * rad * rad;
            for (h = 0; h < NH; h++) {
                st->sr[h][l] += w[l] * zr;
                st->si[h][l] += w[l] * zi;
                st->ss[h][l] += w[l] * rh;
                t = zr * x - zi * y;
                zi = zr * y + zi * x;
                zr = t;
                rh = rh * rad;
            }
        }
    }
#endif
}

SDB_CLONES
static void stats_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n)
{
    stats *st = arg;
    const chunkv q = {x, y, z, w, n};
    if (st->na)
        skew_chunk(&q, st->axes, st->na, st->m2, st->m3);
    if (st->harm)
        harmonic_chunk(&q, st);
}

void sdb_skew_init(sdb_skew *sk, const double axes[9])
{
    memset(sk, 0, sizeof *sk);
    memcpy(sk->axes, axes, sizeof sk->axes);
}

/* The skewness sums of stats_sink with na = 3: the same operations, lanes
 * and order. */
SDB_CLONES
void sdb_skew_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n)
{
    sdb_skew *sk = arg;
    const chunkv q = {x, y, z, w, n};
    skew_chunk(&q, sk->axes, 3, sk->m2, sk->m3);
}

/* One pass: skewness k[a] along the na axes; with a != NULL also the
 * harmonic sums of the plane (a, b). */
static void sample_stats(const sdb_plan *q, const double *axes, int na, double *k, const double *a, const double *b,
                         harmonics *hs)
{
    stats st;
    int i, h;
    stats_init(&st, axes, na, a, b);
    sdb_plan_run(q, NULL, stats_sink, &st);
    for (i = 0; i < na; i++)
        k[i] = skew_value(lane_sum(st.m2[i]), lane_sum(st.m3[i]));
    if (a) {
        for (h = 0; h <= HARMONIC_ORDER_MAX; h++)
            hs->mr[h] = hs->mi[h] = hs->rs[h] = 0.0;
        for (h = 0; h < NH; h++) {
            hs->mr[HARMONIC_ORDER_MIN + h] = lane_sum(st.sr[h]);
            hs->mi[HARMONIC_ORDER_MIN + h] = lane_sum(st.si[h]);
            hs->rs[HARMONIC_ORDER_MIN + h] = lane_sum(st.ss[h]);
        }
    }
}

/* Rule 3a from the skewness k along the rows of axes. */
static void flip_frames_k(const double axes[9], const double k[3], sdb_norm *out)
{
    double kt[3], score[4], best;
    int canonical = 0, order[4], i, j, a, n = 0;
    for (a = 0; a < 3; a++)
        kt[a] = fabs(k[a]) >= SKEW_TIE ? k[a] : 0.0;
    for (i = 0; i < 4; i++)
        score[i] = FLIPS[i][0] * kt[0] + FLIPS[i][1] * kt[1] + FLIPS[i][2] * kt[2];
    best = score[0];
    for (i = 1; i < 4; i++)
        if (score[i] > best) {
            best = score[i];
            canonical = i;
        }
    /* Others by descending score, stable in list order. */
    for (i = 0; i < 4; i++)
        order[i] = i;
    for (i = 1; i < 4; i++)
        for (j = i; j > 0 && score[order[j - 1]] < score[order[j]]; j--) {
            int t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    for (i = -1; i < 4; i++) {
        int f = i < 0 ? canonical : order[i];
        if (i >= 0 && (f == canonical || !(score[f] >= best - 2.0 * SKEW_AMBIGUOUS)))
            continue;
        for (a = 0; a < 3; a++)
            for (j = 0; j < 3; j++)
                out->rot[n][3 * a + j] = FLIPS[f][a] * axes[3 * a + j];
        n++;
    }
    out->n_frames = (size_t)n;
}

static void plane_basis(const double *u, double *a0, double *b0)
{
    const double *g = G1;
    double gu, nrm;
    int r;
    if (fabs(dot3(g, u)) > G_PARALLEL)
        g = G2;
    gu = dot3(g, u);
    for (r = 0; r < 3; r++)
        a0[r] = g[r] - gu * u[r];
    nrm = sqrt(dot3(a0, a0));
    for (r = 0; r < 3; r++)
        a0[r] = a0[r] / nrm;
    cross3(u, a0, b0);
}

#define SDB_PI 3.14159265358979323846

#if HARMONIC_ORDER_MIN != 3
#error "plane_rotations starts its powers at z^3"
#endif

/* In-plane bases (a, b) fixed by the lowest strong harmonic; returns the
 * count and writes (a_j, b_j) to ab[j][0..5]. The sums hs are those of
 * (a, b) when conj == 0, of (a, -b) when conj == 1: z becomes its conjugate,
 * and conj(z)^h is bitwise conj(z^h), so m_h -> conj(m_h) exactly. */
static int plane_rotations(const double *a, const double *b, const harmonics *hs, int conj, double ab[][6])
{
    const double *mr = hs->mr, *mi = hs->mi, *rs = hs->rs;
    int h, order = 1, j, r;
    double theta0 = 0.0;
    for (h = HARMONIC_ORDER_MIN; h <= HARMONIC_ORDER_MAX; h++) {
        double strength = hypot(mr[h], mi[h]) / (rs[h] > 1e-300 ? rs[h] : 1e-300);
        if (strength >= HARMONIC_MIN) {
            order = h;
            theta0 = atan2(conj ? -mi[h] : mi[h], mr[h]) / (double)h;
            break;
        }
    }
    for (j = 0; j < order; j++) {
        double th = theta0 + 2.0 * SDB_PI * (double)j / (double)order, c = cos(th), s = sin(th);
        for (r = 0; r < 3; r++) {
            ab[j][r] = c * a[r] + s * b[r];
            ab[j][3 + r] = -s * a[r] + c * b[r];
        }
    }
    return order;
}

/* Frames for a degenerate plane with unique axis u; yz: rows (u, a, b),
 * else (xy) rows (a, b, u). */
static void degenerate_frames(const double *u, int yz, const sdb_plan *q, int both_signs, sdb_norm *out)
{
    double a0[3], b0[3], k_u, sigmas[2];
    int ns = 1, si, r;
    size_t n = 0;
    harmonics hs;
    plane_basis(u, a0, b0);
    sample_stats(q, u, 1, &k_u, a0, b0, &hs); /* one pass: harmonics of (a0, b0), skewness along u */
    sigmas[0] = (k_u >= 0 || fabs(k_u) < SKEW_TIE) ? 1.0 : -1.0;
    if (both_signs && fabs(k_u) < SKEW_AMBIGUOUS)
        sigmas[ns++] = -sigmas[0];
    for (si = 0; si < ns; si++) {
        double us[3], bs[3], ab[HARMONIC_ORDER_MAX][6];
        int j, nr;
        for (r = 0; r < 3; r++) {
            us[r] = sigmas[si] * u[r];
            bs[r] = sigmas[si] * b0[r];
        }
        nr = plane_rotations(a0, bs, &hs, sigmas[si] < 0, ab);
        for (j = 0; j < nr && n < SHAPEDB_MAX_FRAMES; j++, n++) {
            double *R = out->rot[n];
            const double *rows[3];
            if (yz) {
                rows[0] = us; rows[1] = ab[j]; rows[2] = ab[j] + 3;
            } else {
                rows[0] = ab[j]; rows[1] = ab[j] + 3; rows[2] = us;
            }
            for (r = 0; r < 3; r++)
                memcpy(R + 3 * r, rows[r], 3 * sizeof(double));
        }
    }
    out->n_frames = n;
}

void sdb_make_transform(const double rot[9], double scale, const double center[3], double T[16])
{
    int r, c;
    for (r = 0; r < 3; r++) {
        double rc = rot[3 * r] * center[0] + rot[3 * r + 1] * center[1] + rot[3 * r + 2] * center[2];
        for (c = 0; c < 3; c++)
            T[4 * r + c] = scale * rot[3 * r + c];
        T[4 * r + 3] = -scale * rc;
    }
    T[12] = T[13] = T[14] = 0.0;
    T[15] = 1.0;
}

int sdb_is_similarity(const double T[16])
{
    const double s2 = (T[0] * T[0] + T[1] * T[1]) + T[2] * T[2];
    double limit;
    int i, j;
    if (!(s2 > 0.0 && s2 < INFINITY) || T[12] != 0.0 || T[13] != 0.0 || T[14] != 0.0 || T[15] != 1.0)
        return 0;
    limit = SIMILARITY_TOL * s2;
    for (i = 0; i < 3; i++)
        for (j = i; j < 3; j++) {
            const double *a = T + 4 * i, *b = T + 4 * j;
            const double g = (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2];
            if (!(fabs(i == j ? g - s2 : g) <= limit))
                return 0;
        }
    return 1;
}

void shapedb_invert_transform(const double T[16], double inv[16])
{
    double s2;
    int r, c;
    if (!T || !inv)
        return;
    s2 = T[0] * T[0] + T[1] * T[1] + T[2] * T[2];
    for (r = 0; r < 3; r++) {
        /* (p0 + p1) + p2, as the SDK and the service evaluate it (not 0.0 + p0 + ...,
         * which turns a -0.0 p0 into +0.0 and can flip the sign of a zero result). */
        const double acc = (T[r] * T[3] + T[4 + r] * T[7]) + T[8 + r] * T[11];
        for (c = 0; c < 3; c++)
            inv[4 * r + c] = T[4 * c + r] / s2;
        inv[4 * r + 3] = -acc / s2;
    }
    inv[12] = inv[13] = inv[14] = 0.0;
    inv[15] = 1.0;
}

/* The farthest sample (section 3b, triple): two passes, the largest radius,
 * then the first sample (in sample order) within RADIUS_TIE of it. */
typedef struct far_state {
    double rmax, thr, p[3];
    int found;
} far_state;

static void rmax_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n)
{
    far_state *st = arg;
    size_t k;
    (void)w;
    for (k = 0; k < n; k++) {
        double r = sqrt(x[k] * x[k] + y[k] * y[k] + z[k] * z[k]);
        if (r > st->rmax)
            st->rmax = r;
    }
}

static void far_sink(void *arg, const double *x, const double *y, const double *z, const double *w, size_t n)
{
    far_state *st = arg;
    size_t k;
    (void)w;
    for (k = 0; k < n && !st->found; k++)
        if (sqrt(x[k] * x[k] + y[k] * y[k] + z[k] * z[k]) >= st->thr) {
            st->p[0] = x[k];
            st->p[1] = y[k];
            st->p[2] = z[k];
            st->found = 1;
        }
}

static void flip_frames(const double axes[9], const sdb_plan *q, sdb_norm *out)
{
    double k[3];
    sample_stats(q, axes, 3, k, NULL, NULL, NULL);
    flip_frames_k(axes, k, out);
}

void sdb_normalize_flips(const double axes[9], const sdb_skew *sk, sdb_norm *out)
{
    double k[3];
    int i;
    for (i = 0; i < 3; i++)
        k[i] = skew_value(lane_sum(sk->m2[i]), lane_sum(sk->m3[i]));
    flip_frames_k(axes, k, out);
    out->degenerate = SHAPEDB_DEGEN_NONE;
}

/* Scale, centre, moments and the eigenvectors (e1, e2 signed by g1) into
 * out; returns the degeneracy class from the gaps. */
static shapedb_degenerate principal(const shapedb_mass *mass, sdb_norm *out, double *e1, double *e2, double *e3)
{
    double scale = pow(mass->volume, -1.0 / 3.0), s5 = pow(scale, 5.0), jn[9], w[3], vecs[9], g12, g23;
    int i;
    memset(out, 0, sizeof *out);
    for (i = 0; i < 9; i++)
        jn[i] = mass->inertia[i] * s5;
    sdb_eigh3(jn, w, vecs);
    for (i = 0; i < 3; i++) {
        e1[i] = vecs[3 * i];
        e2[i] = vecs[3 * i + 1];
        e3[i] = vecs[3 * i + 2];
    }
    signed_to(e1, G1);
    signed_to(e2, G1);
    g12 = (w[1] - w[0]) / w[2];
    g23 = (w[2] - w[1]) / w[2];
    out->scale = scale;
    memcpy(out->center, mass->center, sizeof out->center);
    memcpy(out->moments, w, sizeof out->moments);
    if (g12 < DEGENERATE_GAP && g23 < DEGENERATE_GAP)
        return SHAPEDB_DEGEN_XYZ;
    if (g23 < DEGENERATE_GAP)
        return SHAPEDB_DEGEN_YZ;
    if (g12 < DEGENERATE_GAP)
        return SHAPEDB_DEGEN_XY;
    return SHAPEDB_DEGEN_NONE;
}

int sdb_normalize_begin(const shapedb_mass *mass, sdb_norm *out, double axes[9])
{
    double e1[3], e2[3], e3[3];
    if (principal(mass, out, e1, e2, e3) != SHAPEDB_DEGEN_NONE)
        return 0;
    cross3(e1, e2, e3);
    memcpy(axes, e1, sizeof e1);
    memcpy(axes + 3, e2, sizeof e2);
    memcpy(axes + 6, e3, sizeof e3);
    return 1;
}

void sdb_normalize(const shapedb_mass *mass, const sdb_plan *q, sdb_norm *out)
{
    double e1[3], e2[3], e3[3];
    const shapedb_degenerate dg = principal(mass, out, e1, e2, e3);
    if (dg == SHAPEDB_DEGEN_XYZ) {
        far_state st;
        double u[3], r;
        memset(&st, 0, sizeof st);
        sdb_plan_run(q, NULL, rmax_sink, &st);
        st.thr = st.rmax * (1.0 - RADIUS_TIE);
        sdb_plan_run(q, NULL, far_sink, &st);
        if (!st.found) { /* no sample at all: the first one would be index 0 */
            st.p[0] = st.p[1] = st.p[2] = 0.0;
        }
        r = sqrt(st.p[0] * st.p[0] + st.p[1] * st.p[1] + st.p[2] * st.p[2]);
        u[0] = st.p[0] / r;
        u[1] = st.p[1] / r;
        u[2] = st.p[2] / r;
        degenerate_frames(u, 1, q, 0, out);
        out->degenerate = SHAPEDB_DEGEN_XYZ;
    } else if (dg == SHAPEDB_DEGEN_YZ) {
        degenerate_frames(e1, 1, q, 1, out);
        out->degenerate = SHAPEDB_DEGEN_YZ;
    } else if (dg == SHAPEDB_DEGEN_XY) {
        signed_to(e3, G1); /* the unique axis: the third eigenvector itself */
        degenerate_frames(e3, 0, q, 1, out);
        out->degenerate = SHAPEDB_DEGEN_XY;
    } else {
        double axes[9];
        cross3(e1, e2, e3);
        memcpy(axes, e1, sizeof e1);
        memcpy(axes + 3, e2, sizeof e2);
        memcpy(axes + 6, e3, sizeof e3);
        flip_frames(axes, q, out);
        out->degenerate = SHAPEDB_DEGEN_NONE;
    }
}
