/* Compiled kernel of the plane normals of circle cones: per dot, the two feasible normals of
 * its supporting plane from its conic in undistorted normalized coordinates (eq. (2) of the
 * RUNE-Tag paper, see the Python owner).
 *
 * Python owner: runecal.detect.conics (plane_normals through _normals_lib; stages planes and
 * focal call it). Numpy reference: conics._plane_normals_numpy; a cyclic Jacobi 3x3
 * eigen-decomposition here instead of numpy.linalg.eigh, so the normals agree to rounding
 * (~3e-14; tests/detect/test_rings.py compares them). Called through ctypes
 * (runecal/_native/loader.py, library NORMALS).
 */
#include "module.h"
#include <math.h>
#include <stdint.h>

#define NORMALS_ABI_VERSION 1

/* Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations: eigenvalues w
 * ascending, eigenvectors in the columns of V (row-major). Returns 0 for non-finite input. */
static int eig3(const double *Ain, double w[3], double V[9])
{
    double a[9];
    double scale = 0;
    for (int k = 0; k < 9; k++) {
        if (!isfinite(Ain[k])) return 0;
        a[k] = Ain[k];
        if (fabs(a[k]) > scale) scale = fabs(a[k]);
    }
    for (int k = 0; k < 9; k++) V[k] = (k % 4 == 0) ? 1.0 : 0.0;
    if (scale == 0) { w[0] = w[1] = w[2] = 0; return 1; }
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = fabs(a[1]) + fabs(a[2]) + fabs(a[5]);
        if (off <= 1e-300 || off < 1e-17 * scale) break;
        static const int P[3] = {0, 0, 1}, Qi[3] = {1, 2, 2};
        for (int r = 0; r < 3; r++) {
            int p = P[r], q = Qi[r];
            double apq = a[3 * p + q];
            if (apq == 0) continue;
            double theta = (a[3 * q + q] - a[3 * p + p]) / (2 * apq);
            double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1));
            double c = 1 / sqrt(t * t + 1), sn = t * c;
            /* A <- J^T A J, V <- V J with J the rotation in the (p, q) plane */
            for (int k = 0; k < 3; k++) {  /* columns p, q */
                double akp = a[3 * k + p], akq = a[3 * k + q];
                a[3 * k + p] = c * akp - sn * akq;
                a[3 * k + q] = sn * akp + c * akq;
            }
            for (int k = 0; k < 3; k++) {  /* rows p, q */
                double apk = a[3 * p + k], aqk = a[3 * q + k];
                a[3 * p + k] = c * apk - sn * aqk;
                a[3 * q + k] = sn * apk + c * aqk;
            }
            a[3 * p + q] = a[3 * q + p] = 0;
            for (int k = 0; k < 3; k++) {
                double vkp = V[3 * k + p], vkq = V[3 * k + q];
                V[3 * k + p] = c * vkp - sn * vkq;
                V[3 * k + q] = sn * vkp + c * vkq;
            }
        }
    }
    double d[3] = {a[0], a[4], a[8]};
    int idx[3] = {0, 1, 2};
    for (int i = 0; i < 2; i++)
        for (int j = i + 1; j < 3; j++)
            if (d[idx[j]] < d[idx[i]]) { int t = idx[i]; idx[i] = idx[j]; idx[j] = t; }
    double Vs[9];
    for (int j = 0; j < 3; j++) {
        w[j] = d[idx[j]];
        for (int k = 0; k < 3; k++) Vs[3 * k + j] = V[3 * k + idx[j]];
    }
    for (int k = 0; k < 9; k++) V[k] = Vs[k];
    return 1;
}

/* Q: n x 9 (normalized conics), m: n x 6 (two unit normals, m_z >= 0), ok: n. */
int runecal_plane_normals(int64_t n, const double *Q, double *m, uint8_t *ok)
{
    for (int64_t i = 0; i < n; i++) {
        double w[3], V[9];
        double *mi = &m[6 * i];
        ok[i] = 0;
        for (int k = 0; k < 6; k++) mi[k] = NAN;
        if (!eig3(&Q[9 * i], w, V)) continue;
        /* signature (+, +, -): flip when two eigenvalues are negative */
        double l3, l2, l1, v1[3], v3[3];
        if (w[1] < 0) {
            l3 = -w[2]; l2 = -w[1]; l1 = -w[0];
            for (int k = 0; k < 3; k++) { v1[k] = V[3 * k + 0]; v3[k] = V[3 * k + 2]; }
        } else {
            l3 = w[0]; l2 = w[1]; l1 = w[2];
            for (int k = 0; k < 3; k++) { v1[k] = V[3 * k + 2]; v3[k] = V[3 * k + 0]; }
        }
        int good = (l3 < 0) && (l2 > 0) && isfinite(l1);
        double den = good ? l1 - l3 : 1.0;
        double hh = (l1 - l2) / den, gg = (l2 - l3) / den;
        hh = hh < 0 ? 0 : (hh > 1 ? 1 : hh);
        gg = gg < 0 ? 0 : (gg > 1 ? 1 : gg);
        double h = sqrt(hh), g = sqrt(gg);
        int fin = 1;
        for (int s = 0; s < 2; s++) {
            double sg = s == 0 ? 1.0 : -1.0, v[3], nn = 0;
            for (int k = 0; k < 3; k++) v[k] = sg * h * v1[k] + g * v3[k];
            if (v[2] < 0) for (int k = 0; k < 3; k++) v[k] = -v[k];
            for (int k = 0; k < 3; k++) nn += v[k] * v[k];
            nn = sqrt(nn);
            for (int k = 0; k < 3; k++) {
                mi[3 * s + k] = v[k] / nn;
                if (!isfinite(mi[3 * s + k])) fin = 0;
            }
        }
        ok[i] = (uint8_t)(good && fin);
    }
    return 0;
}

int64_t runecal_normals_abi(void) { return NORMALS_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_normals, "Compiled plane normals of circle cones of runecal.detect.conics (called through ctypes).")
