/* Compiled kernel of runecal.detect.refine._chord_ink (the blurred-disc forward model).
 *
 * Elementwise over N pixels; the Python reference (refine._chord_ink_numpy) is the
 * specification: same formulas in the same order, IEEE double (build without -ffast-math),
 * except the normal CDF: Phi(z) and phi(z) share one exp(-z^2/2) here (Abramowitz & Stegun
 * 7.1.26 for erfc, absolute error <= 1.5e-7 in Phi, i.e. < 1e-4 grey levels of a 255 step;
 * the image noise is ~2), and chords that miss the dot cost nothing.
 * Called through ctypes (runecal/detect/_native.py); the module init only makes the shared
 * library importable as an extension module.
 */
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* Phi(z) with |error| <= 1.5e-7 (A&S 7.1.26); *e receives exp(-z^2 / 2). */
static inline double ndtr_e(double z, double *e)
{
    double ez = exp(-0.5 * z * z);
    double a = fabs(z) * M_SQRT1_2;
    double t = 1.0 / (1.0 + 0.3275911 * a);
    double poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741
                  + t * (-1.453152027 + t * 1.061405429))));
    double half_erfc = 0.5 * poly * ez;
    *e = ez;
    return z < 0 ? half_erfc : 1.0 - half_erfc;
}

/* in: px py J00 J01 J10 J11 cx cy rr sg (each n), gh_y gh_w (k)
 * out: f (n); with deriv: dcx dcy drr dsg (n) */
int runecal_chord_ink(int64_t n, const double *px, const double *py, const double *J00,
                      const double *J01, const double *J10, const double *J11, const double *cx,
                      const double *cy, const double *rr, const double *sg, int64_t k,
                      const double *gh_y, const double *gh_w, int deriv, double *f, double *dcx,
                      double *dcy, double *drr, double *dsg)
{
    const double inv_sqrt_2pi = 1.0 / sqrt(2.0 * M_PI);
    for (int64_t i = 0; i < n; i++) {
        double wx = px[i] - cx[i], wy = py[i] - cy[i];
        double j00 = J00[i], j01 = J01[i], j10 = J10[i], j11 = J11[i];
        double gu = j00 * wx + j10 * wy;
        double gv = j01 * wx + j11 * wy;
        double gn = hypot(gu, gv);
        double nu = 1.0, nv = 0.0;
        if (gn > 1e-300) { nu = gu / gn; nv = gv / gn; }
        double anx = j00 * nu + j01 * nv, any_ = j10 * nu + j11 * nv;
        double atx = -j00 * nv + j01 * nu, aty = -j10 * nv + j11 * nu;
        double B = anx * anx + any_ * any_;
        double iB = 1.0 / B;
        double r = rr[i], s = sg[i];
        double rr2 = r * r;
        double isg = 1.0 / s;
        double fi = 0.0, dx = 0.0, dy = 0.0, dr = 0.0, ds = 0.0;
        for (int64_t q = 0; q < k; q++) {
            double yk = gh_y[q], wk = gh_w[q];
            double y = yk * s;
            double ux = wx + y * atx, uy = wy + y * aty;
            double Cb = ux * anx + uy * any_;
            double disc = Cb * Cb - B * (ux * ux + uy * uy - rr2);
            if (!(disc > 0))
                continue; /* the chord misses the dot: no ink, no derivative */
            double sq = sqrt(disc);
            double xp = (sq - Cb) * iB, xm = (-sq - Cb) * iB;
            double zp = xp * isg, zm = xm * isg;
            double ep, em;
            fi = fi + wk * (ndtr_e(zp, &ep) - ndtr_e(zm, &em));
            if (!deriv)
                continue;
            double php = ep * (wk * inv_sqrt_2pi) * isg;
            double phm = em * (wk * inv_sqrt_2pi) * isg;
            double lim = 0.05 * B;
            double isq = 1.0 / (sq > lim ? sq : lim);
            double epx = ux + xp * anx, epy = uy + xp * any_;
            double emx = ux + xm * anx, emy = uy + xm * any_;
            dx = dx + (php * epx + phm * emx) * isq;
            dy = dy + (php * epy + phm * emy) * isq;
            dr = dr + (php + phm) * r * isq;
            double dyp = -(epx * atx + epy * aty) * isq;
            double dym = (emx * atx + emy * aty) * isq;
            ds = ds + php * (dyp * yk - zp) - phm * (dym * yk - zm);
        }
        f[i] = fi;
        if (deriv) { dcx[i] = dx; dcy[i] = dy; drr[i] = dr; dsg[i] = ds; }
    }
    return 0;
}

/* OpenCV distortion (12 coefficients k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4) of one normalized
 * point and its Jacobian: runecal.camera.distort_normalized, same formulas. */
static inline void distort1(const double *d, double x, double y, double *xd, double *yd, double J[4])
{
    double k1 = d[0], k2 = d[1], p1 = d[2], p2 = d[3], k3 = d[4], k4 = d[5], k5 = d[6], k6 = d[7];
    double s1 = d[8], s2 = d[9], s3 = d[10], s4 = d[11];
    double r2 = x * x + y * y, r4 = r2 * r2, r6 = r4 * r2;
    double num = 1 + k1 * r2 + k2 * r4 + k3 * r6;
    double den = 1 + k4 * r2 + k5 * r4 + k6 * r6;
    double rad = num / den;
    *xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4;
    *yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4;
    double dnum = k1 + 2 * k2 * r2 + 3 * k3 * r4;
    double dden = k4 + 2 * k5 * r2 + 3 * k6 * r4;
    double drad = (dnum * den - num * dden) / (den * den);
    J[0] = rad + x * drad * 2 * x + 2 * p1 * y + p2 * 6 * x + (s1 + 2 * s2 * r2) * 2 * x;
    J[1] = x * drad * 2 * y + 2 * p1 * x + p2 * 2 * y + (s1 + 2 * s2 * r2) * 2 * y;
    J[2] = y * drad * 2 * x + p1 * 2 * x + 2 * p2 * y + (s3 + 2 * s4 * r2) * 2 * x;
    J[3] = rad + y * drad * 2 * y + p1 * 6 * y + 2 * p2 * x + (s3 + 2 * s4 * r2) * 2 * y;
}

/* runecal.camera.distort_normalized of n points (xy, out: n x 2; dist: 12); J (n x 4, row-major
 * 2x2 per point) may be NULL. Same formulas and order of operations: equal to numpy's result. */
int runecal_distort(int64_t n, const double *xy, const double *dist, double *out, double *J)
{
    double Jl[4];
    for (int64_t i = 0; i < n; i++) {
        distort1(dist, xy[2 * i], xy[2 * i + 1], &out[2 * i], &out[2 * i + 1], J ? &J[4 * i] : Jl);
    }
    return 0;
}

/* Exact inverse of distort1 at one point by damped Newton from (x, y) (runecal.camera.
 * undistort_normalized: same steps, the 0.5 step clamp, the 1e-9 final check; the point stops
 * once its step is below tol). Returns 0 and NaNs where it fails. */
static inline int undistort1(const double *dist, double ux, double uy, double x, double y,
                             int64_t iterations, double tol, double *ox, double *oy)
{
    double fx, fy, J[4];
    int bad = 0;
    for (int64_t it = 0; it < iterations; it++) {
        distort1(dist, x, y, &fx, &fy, J);
        double rx = fx - ux, ry = fy - uy;
        double det = J[0] * J[3] - J[1] * J[2];
        if (!(fabs(det) >= 1e-12)) { bad = 1; break; }
        double dx = (J[3] * rx - J[1] * ry) / det;
        double dy = (-J[2] * rx + J[0] * ry) / det;
        double nn = sqrt(dx * dx + dy * dy);
        if (nn > 0.5) { dx *= 0.5 / nn; dy *= 0.5 / nn; }
        x -= dx;
        y -= dy;
        if (fabs(dx) < tol && fabs(dy) < tol)
            break;
    }
    distort1(dist, x, y, &fx, &fy, J);
    double e = sqrt((fx - ux) * (fx - ux) + (fy - uy) * (fy - uy));
    if (bad || !(e < 1e-9)) { *ox = NAN; *oy = NAN; return 0; }
    *ox = x;
    *oy = y;
    return 1;
}

/* xd, x0 (may be NULL), out: n x 2; dist: 12. */
int runecal_undistort(int64_t n, const double *xd, const double *x0, const double *dist, int64_t iterations,
                      double tol, double *out)
{
    for (int64_t i = 0; i < n; i++) {
        double ux = xd[2 * i], uy = xd[2 * i + 1];
        double x = ux, y = uy;
        if (x0 && isfinite(x0[2 * i]) && isfinite(x0[2 * i + 1])) { x = x0[2 * i]; y = x0[2 * i + 1]; }
        undistort1(dist, ux, uy, x, y, iterations, tol, &out[2 * i], &out[2 * i + 1]);
    }
    return 0;
}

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

/* runecal.detect.centers.correct_centers for n dots: the ellipse (centre, semi-axes, angle)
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

/* ---- slot readability (runecal.detect.pipeline._in_image_fn) ----------------------------
 * For m slots: x (m x 2) the normalized image of the slot centre, t (m x 2) its reference
 * coordinates, dot_r (m) the dot radius there, H (3x3) reference -> normalized; K (3x3, only
 * its first two rows used), dist (12), image w x h. out (m): whole dot (+ 1 px) inside. */
int runecal_in_image(int64_t m, const double *x, const double *H, const double *t, const double *dot_r,
                     const double *K, const double *dist, double w, double h, uint8_t *out)
{
    double J[4];
    for (int64_t i = 0; i < m; i++) {
        double xd, yd, xd2, yd2;
        distort1(dist, x[2 * i], x[2 * i + 1], &xd, &yd, J);
        double qu = K[0] * xd + K[1] * yd + K[2], qv = K[4] * yd + K[5];
        double tu = t[2 * i] + dot_r[i], tv = t[2 * i + 1];
        double hx = tu * H[0] + tv * H[1] + H[2];
        double hy = tu * H[3] + tv * H[4] + H[5];
        double hz = tu * H[6] + tv * H[7] + H[8];
        distort1(dist, hx / hz, hy / hz, &xd2, &yd2, J);
        double qu2 = K[0] * xd2 + K[1] * yd2 + K[2], qv2 = K[4] * yd2 + K[5];
        double r = sqrt((qu2 - qu) * (qu2 - qu) + (qv2 - qv) * (qv2 - qv)) + 1.0;
        out[i] = (uint8_t)((qu - r >= -0.5) && (qu + r <= w - 0.5) && (qv - r >= -0.5) && (qv + r <= h - 0.5)
                           && (hz > 0));
    }
    return 0;
}

/* ---- nearest dot and slot association (runecal.detect.rings.match_slots) ----------------
 * DotIdx (runecal.detect.rings.DotIndex, a ctypes Structure of the same layout): n dots
 * (x0 n x 2 normalized centres, size n), the ng usable ones (good: their ids, pts: their
 * centres) in a uniform grid of nx x ny cells of size h from (gx, gy): order lists the
 * points cell by cell, start (nx * ny + 1) the offsets. */
typedef struct {
    int64_t n, ng, nx, ny;
    double gx, gy, h;
    const double *x0, *size, *pts;
    const int64_t *good, *order, *start;
} DotIdx;

/* The k nearest grid points of (qx, qy), nearest first (bd: squared distances, bi: point
 * indices; k <= 64), by rings of cells around the query's (clamped) cell until no unvisited
 * cell can be closer: every point of ring R or beyond is more than (R - 1) h away (also for a
 * query outside the grid, whose clamping only adds distance). Equal distances: the lower index
 * first. Returns how many were found (< k only when the grid has fewer points). */
static int64_t grid_search(const DotIdx *g, double qx, double qy, int64_t k, double *bd, int64_t *bi)
{
    int64_t nb = 0;
    if (!(isfinite(qx) && isfinite(qy)) || g->ng <= 0) return 0;
    double fx = floor((qx - g->gx) / g->h), fy = floor((qy - g->gy) / g->h);
    int64_t ci = fx < 0 ? 0 : (fx > g->nx - 1 ? g->nx - 1 : (int64_t)fx);
    int64_t cj = fy < 0 ? 0 : (fy > g->ny - 1 ? g->ny - 1 : (int64_t)fy);
    int64_t rmax = g->nx > g->ny ? g->nx : g->ny;
    for (int64_t R = 0; R <= rmax; R++) {
        if (R >= 1 && nb == k) {
            double lim = (double)(R - 1) * g->h;
            if (bd[k - 1] <= lim * lim) break;
        }
        int64_t j0 = cj - R, j1 = cj + R, i0 = ci - R, i1 = ci + R;
        for (int64_t j = j0; j <= j1; j++) {
            if (j < 0 || j >= g->ny) continue;
            int64_t step = (j == j0 || j == j1 || R == 0) ? 1 : i1 - i0;  /* inner rows: both ends */
            for (int64_t i = i0; i <= i1; i += step) {
                if (i < 0 || i >= g->nx) continue;
                int64_t c = j * g->nx + i;
                for (int64_t t = g->start[c]; t < g->start[c + 1]; t++) {
                    int64_t p = g->order[t];
                    double dx = g->pts[2 * p] - qx, dy = g->pts[2 * p + 1] - qy;
                    double d2 = dx * dx + dy * dy;
                    if (nb == k && !(d2 < bd[k - 1] || (d2 == bd[k - 1] && p < bi[k - 1]))) continue;
                    /* insert, keeping (bd, bi) ascending */
                    int64_t a = nb < k ? nb++ : k - 1;
                    while (a > 0 && (bd[a - 1] > d2 || (bd[a - 1] == d2 && bi[a - 1] > p))) {
                        bd[a] = bd[a - 1];
                        bi[a] = bi[a - 1];
                        a--;
                    }
                    bd[a] = d2;
                    bi[a] = p;
                }
            }
        }
    }
    return nb;
}

/* index (into pts) of the nearest point to (qx, qy), -1 for a non-finite query */
static int64_t grid_nn(const DotIdx *g, double qx, double qy)
{
    double d2;
    int64_t p;
    return grid_search(g, qx, qy, 1, &d2, &p) ? p : -1;
}

/* The k nearest grid points of each query (q: m x 2), nearest first, as scipy's
 * cKDTree.query(q, k): out_idx / out_dist (m x k); missing neighbours (k > ng) get index ng and
 * distance inf. k <= 64. */
int runecal_grid_knn(const DotIdx *g, int64_t m, const double *q, int64_t k, int64_t *out_idx,
                     double *out_dist)
{
    if (k < 1 || k > 64) return -1;
    for (int64_t s = 0; s < m; s++) {
        double bd[64];
        int64_t bi[64];
        int64_t nb = grid_search(g, q[2 * s], q[2 * s + 1], k, bd, bi);
        for (int64_t t = 0; t < k; t++) {
            out_idx[s * k + t] = t < nb ? bi[t] : g->ng;
            out_dist[s * k + t] = t < nb ? sqrt(bd[t]) : INFINITY;
        }
    }
    return 0;
}

int runecal_grid_nn(const DotIdx *g, int64_t m, const double *q, int64_t *out)
{
    for (int64_t s = 0; s < m; s++) out[s] = grid_nn(g, q[2 * s], q[2 * s + 1]);
    return 0;
}

/* match_slots: each prediction x (m x 2, normalized) takes its nearest usable dot; the dot's
 * centre goes back through H^-1 (H: 3x3, reference plane -> normalized) and is accepted within
 * tol dot radii of t_ref (m x 2) in r_ref (m) units, if not used, and with the rectified size
 * test when size_tol >= 0; a dot answers only its closest slot (ties: the first slot). Writes
 * out_slot, out_dot, out_d (<= m, ordered by dot id); returns their count, -1 out of memory,
 * -2 for a singular H. */
int64_t runecal_match_slots(const DotIdx *g, int64_t m, const double *x, const double *t_ref,
                            const double *r_ref, const uint8_t *used, const double *H, double tol,
                            double size_tol, int64_t *out_slot, int64_t *out_dot, double *out_d)
{
    /* H^-1 by the adjugate; det(H^-1) = 1 / det(H) */
    double A0 = H[4] * H[8] - H[5] * H[7], A1 = H[2] * H[7] - H[1] * H[8], A2 = H[1] * H[5] - H[2] * H[4];
    double A3 = H[5] * H[6] - H[3] * H[8], A4 = H[0] * H[8] - H[2] * H[6], A5 = H[2] * H[3] - H[0] * H[5];
    double A6 = H[3] * H[7] - H[4] * H[6], A7 = H[1] * H[6] - H[0] * H[7], A8 = H[0] * H[4] - H[1] * H[3];
    double det = H[0] * A0 + H[1] * A3 + H[2] * A6;
    if (!(det != 0) || !isfinite(det)) return -2;
    double Hi[9] = {A0 / det, A1 / det, A2 / det, A3 / det, A4 / det, A5 / det, A6 / det, A7 / det, A8 / det};
    double det_hi = 1.0 / det;
    int64_t n = g->n;
    int64_t *best_slot = malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
    double *best_d = malloc(sizeof(double) * (size_t)(n > 0 ? n : 1));
    int64_t *touched = malloc(sizeof(int64_t) * (size_t)(m > 0 ? m : 1));
    if (!best_slot || !best_d || !touched) { free(best_slot); free(best_d); free(touched); return -1; }
    int64_t nt = 0;
    for (int64_t c = 0; c < n; c++) best_slot[c] = -1;
    for (int64_t s = 0; s < m; s++) {
        int64_t p = grid_nn(g, x[2 * s], x[2 * s + 1]);
        if (p < 0) continue;
        int64_t c = g->good[p];
        double u = g->x0[2 * c], v = g->x0[2 * c + 1];
        double wh = u * Hi[6] + v * Hi[7] + Hi[8];
        double tu = (u * Hi[0] + v * Hi[1] + Hi[2]) / wh;
        double tv = (u * Hi[3] + v * Hi[4] + Hi[5]) / wh;
        double du = tu - t_ref[2 * s], dv = tv - t_ref[2 * s + 1];
        double d = sqrt(du * du + dv * dv) / r_ref[s];
        if (!(d < tol) || used[c]) continue;
        if (size_tol >= 0) {
            double rad = g->size[c] * sqrt(fabs(det_hi / (wh * wh * wh)));
            if (!(fabs(rad / r_ref[s] - 1.0) < size_tol)) continue;
        }
        if (best_slot[c] < 0) { touched[nt++] = c; best_slot[c] = s; best_d[c] = d; }
        else if (d < best_d[c]) { best_slot[c] = s; best_d[c] = d; }
    }
    /* ordered by dot id (insertion sort: nt is a few hundred at most) */
    for (int64_t a = 1; a < nt; a++) {
        int64_t v = touched[a], b = a - 1;
        while (b >= 0 && touched[b] > v) { touched[b + 1] = touched[b]; b--; }
        touched[b + 1] = v;
    }
    for (int64_t k = 0; k < nt; k++) {
        int64_t c = touched[k];
        out_slot[k] = best_slot[c];
        out_dot[k] = c;
        out_d[k] = best_d[c];
    }
    free(best_slot); free(best_d); free(touched);
    return nt;
}

/* ---- plane normals of circle cones (runecal.detect.rings.plane_normals, eq. (2)) ---------- */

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

static struct PyModuleDef chordink_module = {PyModuleDef_HEAD_INIT, "_chordink",
    "ctypes-loaded kernel of runecal.detect.refine (see runecal/detect/_native.py)", -1, NULL};

PyMODINIT_FUNC PyInit__chordink(void) { return PyModule_Create(&chordink_module); }
