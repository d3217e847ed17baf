/* Closed test meshes generated in C (for the fast-path tests). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "meshgen.h"

#define TM_PI 3.14159265358979323846

static void alloc(tm_mesh *m, size_t nv, size_t nf)
{
    m->v = malloc(3 * nv * sizeof *m->v);
    m->f = malloc(3 * nf * sizeof *m->f);
    m->nv = m->nf = 0;
    if (!m->v || !m->f)
        abort();
}

static void vert(tm_mesh *m, double x, double y, double z)
{
    m->v[3 * m->nv] = x;
    m->v[3 * m->nv + 1] = y;
    m->v[3 * m->nv + 2] = z;
    m->nv++;
}

static void tri(tm_mesh *m, int64_t a, int64_t b, int64_t c)
{
    m->f[3 * m->nf] = a;
    m->f[3 * m->nf + 1] = b;
    m->f[3 * m->nf + 2] = c;
    m->nf++;
}

/* quad a b c d (counter-clockwise seen from outside) */
static void quad(tm_mesh *m, int64_t a, int64_t b, int64_t c, int64_t d)
{
    tri(m, a, b, c);
    tri(m, a, c, d);
}

void tm_box(tm_mesh *m, double a, double b, double c, int s)
{
    const double ext[3] = {a, b, c};
    int axis, side, i, j;
    alloc(m, 6 * (size_t)(s + 1) * (s + 1), 12 * (size_t)s * s);
    for (axis = 0; axis < 3; axis++)
        for (side = 0; side < 2; side++) {
            /* u, v: the other two axes, ordered so that u x v points outward */
            const int u = (axis + 1) % 3, v = (axis + 2) % 3;
            const size_t base = m->nv;
            for (i = 0; i <= s; i++)
                for (j = 0; j <= s; j++) {
                    double p[3];
                    p[axis] = side ? ext[axis] / 2 : -ext[axis] / 2;
                    p[u] = -ext[u] / 2 + ext[u] * (double)i / s;
                    p[v] = -ext[v] / 2 + ext[v] * (double)j / s;
                    vert(m, p[0], p[1], p[2]);
                }
            for (i = 0; i < s; i++)
                for (j = 0; j < s; j++) {
                    int64_t p00 = (int64_t)(base + (size_t)i * (s + 1) + j), p10 = p00 + (s + 1), p01 = p00 + 1,
                            p11 = p10 + 1;
                    if (side)
                        quad(m, p00, p10, p11, p01);
                    else
                        quad(m, p00, p01, p11, p10);
                }
        }
}

void tm_cylinder(tm_mesh *m, double r, double h, int sec, int rows)
{
    int i, j;
    alloc(m, (size_t)sec * (rows + 1) + 2, 2 * (size_t)sec * rows + 2 * (size_t)sec);
    for (j = 0; j <= rows; j++)
        for (i = 0; i < sec; i++) {
            double th = 2 * TM_PI * i / sec;
            vert(m, r * cos(th), r * sin(th), -h / 2 + h * j / rows);
        }
    vert(m, 0, 0, -h / 2);
    vert(m, 0, 0, h / 2);
    for (j = 0; j < rows; j++)
        for (i = 0; i < sec; i++) {
            int64_t a = (int64_t)j * sec + i, b = (int64_t)j * sec + (i + 1) % sec;
            quad(m, a, b, b + sec, a + sec);
        }
    for (i = 0; i < sec; i++) {
        int64_t bot = (int64_t)(rows + 1) * sec, top = bot + 1;
        tri(m, bot, (i + 1) % sec, i);
        tri(m, top, (int64_t)rows * sec + i, (int64_t)rows * sec + (i + 1) % sec);
    }
}

void tm_ovoid(tm_mesh *m, int rings, int segs, const double pos[3], const double neg[3])
{
    int i, j, r;
    alloc(m, (size_t)(rings - 1) * segs + 2, 2 * (size_t)segs * (rings - 1));
    vert(m, 0, 0, 1);
    for (j = 1; j < rings; j++)
        for (i = 0; i < segs; i++) {
            double ph = TM_PI * j / rings, th = 2 * TM_PI * i / segs;
            vert(m, sin(ph) * cos(th), sin(ph) * sin(th), cos(ph));
        }
    vert(m, 0, 0, -1);
    for (i = 0; i < (int)m->nv; i++)
        for (r = 0; r < 3; r++)
            m->v[3 * i + r] *= m->v[3 * i + r] > 0 ? pos[r] : neg[r];
    for (i = 0; i < segs; i++)
        tri(m, 0, 1 + i, 1 + (i + 1) % segs);
    for (j = 1; j < rings - 1; j++)
        for (i = 0; i < segs; i++) {
            int64_t a = 1 + (int64_t)(j - 1) * segs + i, b = 1 + (int64_t)(j - 1) * segs + (i + 1) % segs;
            quad(m, a, a + segs, b + segs, b);
        }
    for (i = 0; i < segs; i++) {
        int64_t last = (int64_t)m->nv - 1, a = 1 + (int64_t)(rings - 2) * segs;
        tri(m, last, a + (i + 1) % segs, a + i);
    }
}

void tm_torus(tm_mesh *m, double R, double r, int maj, int min)
{
    int i, j;
    alloc(m, (size_t)maj * min, 2 * (size_t)maj * min);
    for (i = 0; i < maj; i++)
        for (j = 0; j < min; j++) {
            double u = 2 * TM_PI * i / maj, v = 2 * TM_PI * j / min, rr = R + r * cos(v);
            vert(m, rr * cos(u), rr * sin(u), r * sin(v));
        }
    for (i = 0; i < maj; i++)
        for (j = 0; j < min; j++) {
            int64_t a = (int64_t)i * min + j, b = (int64_t)((i + 1) % maj) * min + j;
            int64_t c = (int64_t)((i + 1) % maj) * min + (j + 1) % min, d = (int64_t)i * min + (j + 1) % min;
            quad(m, a, b, c, d);
        }
}

void tm_pose(tm_mesh *m, const double q[4], const double t[3])
{
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n, R[9];
    size_t i;
    R[0] = 1 - 2 * (y * y + z * z); R[1] = 2 * (x * y - w * z); R[2] = 2 * (x * z + w * y);
    R[3] = 2 * (x * y + w * z); R[4] = 1 - 2 * (x * x + z * z); R[5] = 2 * (y * z - w * x);
    R[6] = 2 * (x * z - w * y); R[7] = 2 * (y * z + w * x); R[8] = 1 - 2 * (x * x + y * y);
    for (i = 0; i < m->nv; i++) {
        double *p = m->v + 3 * i, a = p[0], b = p[1], c = p[2];
        p[0] = R[0] * a + R[1] * b + R[2] * c + t[0];
        p[1] = R[3] * a + R[4] * b + R[5] * c + t[1];
        p[2] = R[6] * a + R[7] * b + R[8] * c + t[2];
    }
}

void tm_free(tm_mesh *m)
{
    free(m->v);
    free(m->f);
    m->v = NULL;
    m->f = NULL;
}
