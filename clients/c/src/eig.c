/* Symmetric 3x3 eigen-decomposition by the cyclic Jacobi method.
 *
 * Converged to machine precision (off-diagonal entries become negligible
 * against the diagonal in floating point, then exactly zero); eigenvalues
 * sorted ascending. The eigenvector signs are arbitrary: the protocol's sign
 * rules (docs/descriptors.md 3a) make the result independent of them. */
#include <math.h>
#include <string.h>

#include "eig.h"

void sdb_eigh3(const double a_in[9], double w[3], double vecs[9])
{
    static const int P[3] = {0, 0, 1}, Q[3] = {1, 2, 2};
    double a[9], v[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    int sweep, k, i, j;
    memcpy(a, a_in, sizeof a);
    /* Symmetrize (the callers pass symmetric matrices; make it exact). */
    a[3] = a[1]; a[6] = a[2]; a[7] = a[5];
    for (sweep = 0; sweep < 64; sweep++) {
        int rotated = 0;
        for (k = 0; k < 3; k++) {
            int p = P[k], q = Q[k], r = 3 - p - q;
            double apq = a[3 * p + q], app = a[3 * p + p], aqq = a[3 * q + q];
            double theta, t, c, s, arp, arq;
            if (apq == 0.0)
                continue;
            if (sweep >= 3 && fabs(app) + 100.0 * fabs(apq) == fabs(app)
                && fabs(aqq) + 100.0 * fabs(apq) == fabs(aqq)) {
                a[3 * p + q] = a[3 * q + p] = 0.0;
                continue;
            }
            rotated = 1;
            theta = (aqq - app) / (2.0 * apq);
            if (fabs(theta) > 1e150)
                t = 0.5 / theta;
            else
                t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
            c = 1.0 / sqrt(t * t + 1.0);
            s = t * c;
            a[3 * p + p] = app - t * apq;
            a[3 * q + q] = aqq + t * apq;
            a[3 * p + q] = a[3 * q + p] = 0.0;
            arp = a[3 * r + p];
            arq = a[3 * r + q];
            a[3 * r + p] = a[3 * p + r] = c * arp - s * arq;
            a[3 * r + q] = a[3 * q + r] = s * arp + c * arq;
            for (i = 0; i < 3; i++) {
                double vp = v[3 * i + p], vq = v[3 * i + q];
                v[3 * i + p] = c * vp - s * vq;
                v[3 * i + q] = s * vp + c * vq;
            }
        }
        if (!rotated)
            break;
    }
    /* Sort ascending (stable), carrying the columns. */
    {
        int idx[3] = {0, 1, 2};
        for (i = 1; i < 3; i++)
            for (j = i; j > 0 && a[4 * idx[j - 1]] > a[4 * idx[j]]; j--) {
                int t = idx[j];
                idx[j] = idx[j - 1];
                idx[j - 1] = t;
            }
        for (j = 0; j < 3; j++) {
            w[j] = a[4 * idx[j]];
            for (i = 0; i < 3; i++)
                vecs[3 * i + j] = v[3 * i + idx[j]];
        }
    }
}
