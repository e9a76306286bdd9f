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

/* Exact inverse of distort1 by damped Newton (runecal.camera.undistort_normalized: same steps,
 * the 0.5 step clamp, the 1e-9 final check; each point stops on its own once its step is below
 * tol instead of when every point's is). xd, x0 (may be NULL), out: n x 2; dist: 12. */
int runecal_undistort(int64_t n, const double *xd, const double *x0, const double *dist, int64_t iterations,
                      double tol, double *out)
{
    for (int64_t i = 0; i < n; i++) {
        double ux = xd[2 * i], uy = xd[2 * i + 1];
        double x = ux, y = uy;
        if (x0 && isfinite(x0[2 * i]) && isfinite(x0[2 * i + 1])) { x = x0[2 * i]; y = x0[2 * i + 1]; }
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
        if (bad || !(e < 1e-9)) { x = NAN; y = NAN; }
        out[2 * i] = x;
        out[2 * i + 1] = y;
    }
    return 0;
}

static struct PyModuleDef chordink_module = {PyModuleDef_HEAD_INIT, "_chordink",
    "ctypes-loaded kernel of runecal.detect.refine (see runecal/detect/_native.py)", -1, NULL};

PyMODINIT_FUNC PyInit__chordink(void) { return PyModule_Create(&chordink_module); }
