/* Compiled kernel of the detector's stage centers: the image of each dot's circle centre, from
 * its fitted ellipse in distorted pixels, the lens model and the target plane's normal.
 *
 * Python owner: runecal.detect.s11_centers (correct_centers through _centres_lib and
 * _correct_centers_native). Numpy reference, per dot: s11_centers.undistort_conics (sample the
 * ellipse, undistort the samples exactly, refit with conics.fit_conic_points), then
 * circle_center_image (pole of the vanishing line) and project_undistorted (back through the
 * lens). Same steps and formulas; the 6x6 and 3x3 solves are Gaussian elimination with
 * partial pivoting here (numpy: LAPACK) and the moment sums sequential, so the centres agree
 * to rounding (~4e-11 px; tests/detect/test_centers.py compares them). The lens model is
 * distortion.h (owner runecal.camera). Called through ctypes
 * (runecal/_native/loader.py, library CENTERS).
 */
#include "module.h"
#include "distortion.h"

#define CENTERS_ABI_VERSION 1

/* Solve A x = b (n <= 6) by Gaussian elimination with partial pivoting (A, b overwritten).
 * Returns 0 for an exactly singular pivot. */
static int solve_small(int n, double *A, double *b)
{
    for (int k = 0; k < n; k++) {
        int piv = k;
        double best = fabs(A[k * n + k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > best) { best = fabs(A[i * n + k]); piv = i; }
        if (!(best > 0)) return 0;
        if (piv != k) {
            for (int j = 0; j < n; j++) { double t = A[k * n + j]; A[k * n + j] = A[piv * n + j]; A[piv * n + j] = t; }
            double t = b[k]; b[k] = b[piv]; b[piv] = t;
        }
        for (int i = k + 1; i < n; i++) {
            double f = A[i * n + k] / A[k * n + k];
            for (int j = k; j < n; j++) A[i * n + j] -= f * A[k * n + j];
            b[i] -= f * b[k];
        }
    }
    for (int k = n - 1; k >= 0; k--) {
        double acc = b[k];
        for (int j = k + 1; j < n; j++) acc -= A[k * n + j] * b[j];
        b[k] = acc / A[k * n + k];
    }
    return 1;
}

/* runecal.detect.conics.fit_conic_points of one set of m points (q: m x 2, m <= 64): the conic
 * (C: 3x3 row-major, normalised as normalize_conic) of the smallest eigenvector of the
 * Hartley-normalised moment scatter, by inverse iteration. Returns 0 on failure (NaN C). */
static int fit_conic1(int m, const double *q, double C[9])
{
    double mu = 0, mv = 0;
    for (int k = 0; k < m; k++) { mu += q[2 * k]; mv += q[2 * k + 1]; }
    mu /= m;
    mv /= m;
    double ss = 0;
    for (int k = 0; k < m; k++) {
        double du = q[2 * k] - mu, dv = q[2 * k + 1] - mv;
        ss += du * du + dv * dv;
    }
    double rms = sqrt(ss / m);
    double s = sqrt(2.0) / (rms > 1e-12 ? rms : 1e-12);
    /* moments S[a][b] = sum x^a y^b, a + b <= 4 */
    double S[5][5] = {{0}};
    for (int k = 0; k < m; k++) {
        double x = (q[2 * k] - mu) * s, y = (q[2 * k + 1] - mv) * s;
        double px[5] = {1, x, x * x, x * x * x, x * x * x * x};
        double py[5] = {1, y, y * y, y * y * y, y * y * y * y};
        for (int a = 0; a <= 4; a++)
            for (int b = 0; a + b <= 4; b++)
                S[a][b] += px[a] * py[b];
    }
    static const int ea[6] = {2, 1, 0, 1, 0, 0}, eb[6] = {0, 1, 2, 0, 1, 0};
    double M[36];
    double tr = 0;
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++)
            M[i * 6 + j] = S[ea[i] + ea[j]][eb[i] + eb[j]];
    for (int i = 0; i < 6; i++) tr += M[i * 7];
    for (int i = 0; i < 6; i++) M[i * 7] += 1e-13 * tr;
    double p[6] = {1, 0, 1, 0, 0, -1};
    for (int it = 0; it < 8; it++) {
        double A[36], b[6];
        for (int i = 0; i < 36; i++) A[i] = M[i];
        for (int i = 0; i < 6; i++) b[i] = p[i];
        if (!solve_small(6, A, b)) break;
        double nn = 0;
        for (int i = 0; i < 6; i++) nn += b[i] * b[i];
        nn = sqrt(nn);
        double step = 0;
        for (int i = 0; i < 6; i++) {
            double v = b[i] / nn;
            double d = fabs(v - p[i]);
            if (d > step || isnan(d)) step = d;
            p[i] = v;
        }
        if (!(step > 1e-13)) break;
    }
    /* C = T^T Cn T with T = [[s, 0, -s mu], [0, s, -s mv], [0, 0, 1]] */
    double a = p[0], bb = p[1] / 2, c = p[2], d = p[3] / 2, e = p[4] / 2, f = p[5];
    double tu = -s * mu, tv = -s * mv;
    double C00 = s * s * a, C01 = s * s * bb, C11 = s * s * c;
    double C02 = s * (a * tu + bb * tv + d), C12 = s * (bb * tu + c * tv + e);
    double C22 = tu * (a * tu + bb * tv + d) + tv * (bb * tu + c * tv + e) + (d * tu + e * tv + f);
    double n2 = C00 * C00 + C11 * C11 + C22 * C22 + 2 * (C01 * C01 + C02 * C02 + C12 * C12);
    double nrm = sqrt(n2);
    double sg = (C00 + C11) < 0 ? -1.0 : 1.0;
    if (!(nrm > 0) || !isfinite(nrm)) {
        for (int i = 0; i < 9; i++) C[i] = NAN;
        return 0;
    }
    double g = sg / nrm;
    C[0] = C00 * g; C[1] = C01 * g; C[2] = C02 * g;
    C[3] = C01 * g; C[4] = C11 * g; C[5] = C12 * g;
    C[6] = C02 * g; C[7] = C12 * g; C[8] = C22 * g;
    return 1;
}

/* runecal.detect.s11_centers.correct_centers for n dots: the ellipse (centre, semi-axes, angle)
 * of each dot in distorted pixels is sampled at ns points (ns <= 64), the samples undistorted
 * exactly (Newton from the first-order guess at the dot's centre), a conic fitted to them, the
 * pole of the vanishing line l_v = K^-T n_cam taken and mapped back through the lens.
 * K: 3x3 row-major (upper triangular), dist: 12, ncam: 3; out: n x 2 distorted pixels, NaN
 * where a step failed. Conics (n x 9, undistorted pixels) are also written when conic_out. */
int runecal_circle_centres(int64_t n, const double *center, const double *axes, const double *angle,
                           const double *K, const double *dist, const double *ncam, int64_t ns,
                           int64_t iterations, double tol, double *out, double *conic_out)
{
    if (ns < 5 || ns > 64) return -1;
    double K00 = K[0], K01 = K[1], K02 = K[2], K11 = K[4], K12 = K[5];
    /* l_v = K^-T n: K^T is lower triangular, forward substitution */
    double l0 = ncam[0] / K00;
    double l1 = (ncam[1] - K01 * l0) / K11;
    double l2 = ncam[2] - K02 * l0 - K12 * l1;
    double qs[128], cos_t[64], sin_t[64];
    for (int k = 0; k < ns; k++) {
        double t = k * (2 * M_PI / ns);
        cos_t[k] = cos(t);
        sin_t[k] = sin(t);
    }
    for (int64_t i = 0; i < n; i++) {
        double *o = &out[2 * i];
        o[0] = o[1] = NAN;
        if (conic_out) for (int k = 0; k < 9; k++) conic_out[9 * i + k] = NAN;
        double cu = center[2 * i], cv = center[2 * i + 1], A = axes[2 * i], B = axes[2 * i + 1];
        double th = angle[i];
        if (!(isfinite(cu) && isfinite(cv) && isfinite(A) && isfinite(B) && isfinite(th))) continue;
        /* centre: distorted normalised, exact inverse, Jacobian there */
        double cyn = (cv - K12) / K11, cxn = (cu - K02 - K01 * cyn) / K00;
        double xc, yc, fx, fy, J[4];
        undistort1(dist, cxn, cyn, cxn, cyn, iterations, tol, &xc, &yc);
        distort1(dist, isfinite(xc) ? xc : cxn, isfinite(yc) ? yc : cyn, &fx, &fy, J);
        double det = J[0] * J[3] - J[1] * J[2];
        double ct = cos(th), st = sin(th);
        int ok = 1;
        for (int k = 0; k < ns && ok; k++) {
            double x = A * cos_t[k], y = B * sin_t[k];
            double qu = cu + ct * x - st * y, qv = cv + st * x + ct * y;
            double yn = (qv - K12) / K11, xn = (qu - K02 - K01 * yn) / K00;
            double du = xn - cxn, dv = yn - cyn;
            double gx = xc + (J[3] * du - J[1] * dv) / det;
            double gy = yc + (J[0] * dv - J[2] * du) / det;
            if (!(isfinite(gx) && isfinite(gy))) { gx = xn; gy = yn; }
            double ux, uy;
            ok = undistort1(dist, xn, yn, gx, gy, iterations, tol, &ux, &uy);
            qs[2 * k] = K00 * ux + K01 * uy + K02;
            qs[2 * k + 1] = K11 * uy + K12;
        }
        if (!ok) continue;
        double C[9];
        if (!fit_conic1((int)ns, qs, C)) continue;
        if (conic_out) for (int k = 0; k < 9; k++) conic_out[9 * i + k] = C[k];
        /* pole of l_v: C x = l_v */
        double Am[9], b[3] = {l0, l1, l2};
        for (int k = 0; k < 9; k++) Am[k] = C[k];
        if (!solve_small(3, Am, b)) continue;
        if (!(fabs(b[2]) > 1e-300)) continue;
        double pu = b[0] / b[2], pv = b[1] / b[2];
        /* undistorted pixel -> ray -> distorted pixel */
        double ry = (pv - K12) / K11, rx = (pu - K02 - K01 * ry) / K00;
        double dx, dy, Jd[4];
        distort1(dist, rx, ry, &dx, &dy, Jd);
        o[0] = K00 * dx + K01 * dy + K02;
        o[1] = K11 * dy + K12;
    }
    return 0;
}

int64_t runecal_centers_abi(void) { return CENTERS_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_centers, "Compiled dot-centre chain of runecal.detect.s11_centers (called through ctypes).")
