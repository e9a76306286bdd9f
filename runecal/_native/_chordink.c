/* Compiled kernels of the calibration loop's dot fit (runecal.loop.refine): the blurred ink
 * fraction of a printed dot at N pixels (Gauss-Hermite nodes across the outline normal, the
 * exact chord of the dot along it at each node), with its derivatives in the dot centre,
 * radius and edge sigma; one Gauss-Newton evaluation of many dot fits (residuals, Hessian and
 * gradient, with Huber weights); and the board-plane map of pixels with its Jacobian.
 *
 * Python owner: runecal.loop.refine (_chord_ink through _chord_lib, _normal_equations through
 * _normal_lib, board_plane_map through _plane_map_lib). Numpy references:
 * refine._chord_ink_numpy, refine._normal_equations_numpy, refine._board_plane_map_numpy, the
 * specification: elementwise over the pixels, same formulas in the same order, IEEE double (no
 * -ffast-math, no implicit FMA). The board-plane map equals numpy bit for bit. The chord model
 * differs in the normal CDF: Phi(z) and phi(z) share one exp(-z^2/2) here (Abramowitz & Stegun
 * 7.1.26 for erfc, absolute error <= 1.5e-7 in Phi, i.e. < 1e-4 grey levels of a 255 step; the
 * image noise is ~2), and chords that miss the dot cost nothing. The normal equations sum in
 * sample order (numpy: blocked matrix products), so they agree to rounding; padding samples
 * cost nothing. tests/detect/test_refine.py compares each kernel with its reference. Called
 * through ctypes (runecal/_native/loader.py, library CHORDINK).
 */
#include "module.h"
#include "distortion.h"
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define CHORDINK_ABI_VERSION 2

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

/* The blurred ink fraction at one pixel and, with deriv, its derivatives (see the header). */
static inline void chord_one(double wx, double wy, double j00, double j01, double j10, double j11,
                             double r, double s, int64_t k, const double *gh_y, const double *gh_w,
                             int deriv, double *f_out, double *d_out)
{
    const double inv_sqrt_2pi = 1.0 / sqrt(2.0 * M_PI);
    double gu = j00 * wx + j10 * wy;
    double gv = j01 * wx + j11 * wy;
    double gn = sqrt(gu * gu + gv * gv);
    double nu = 1.0, nv = 0.0;
    if (gn > 1e-300) { nu = gu / gn; nv = gv / gn; }
    double anx = j00 * nu + j01 * nv, any_ = j10 * nu + j11 * nv;
    double atx = -j00 * nv + j01 * nu, aty = -j10 * nv + j11 * nu;
    double B = anx * anx + any_ * any_;
    double iB = 1.0 / B;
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
    *f_out = fi;
    if (deriv) { d_out[0] = dx; d_out[1] = dy; d_out[2] = dr; d_out[3] = ds; }
}

/* in: px py J00 J01 J10 J11 cx cy rr sg (each n), gh_y gh_w (k)
 * out: f (n); with deriv: dcx dcy drr dsg (n) */
int runecal_chord_ink(int64_t n, const double *px, const double *py, const double *J00,
                      const double *J01, const double *J10, const double *J11, const double *cx,
                      const double *cy, const double *rr, const double *sg, int64_t k,
                      const double *gh_y, const double *gh_w, int deriv, double *f, double *dcx,
                      double *dcy, double *drr, double *dsg)
{
    for (int64_t i = 0; i < n; i++) {
        double fi, d[4];
        chord_one(px[i] - cx[i], py[i] - cy[i], J00[i], J01[i], J10[i], J11[i], rr[i], sg[i], k,
                  gh_y, gh_w, deriv, &fi, d);
        f[i] = fi;
        if (deriv) { dcx[i] = d[0]; dcy[i] = d[1]; drr[i] = d[2]; dsg[i] = d[3]; }
    }
    return 0;
}

/* One Gauss-Newton evaluation of the dot fits rows[0..nr) (refine._normal_equations_numpy is
 * the reference). Dot i has m padded pixel samples (row i of the (n, m) arrays): board points
 * px py (mm), Jacobians J (n, m, 2, 2, mm per px), grey values val, valid (1 or 0); nbink
 * (nr, m, NULL for none) is the neighbours' blurred ink at them (grey levels). The dot's nominal
 * centre cx cy and radius rho (mm), its parameters th[6 i ..] (offset u, v mm, radius scale,
 * sigma px, paper, step), its number of valid samples counts[i]. huber_k >= 0 weighs the samples
 * by Huber weights of threshold huber_k * max(1.25 mean|res|, 0.25), otherwise by valid.
 * Out, per row r of rows: res (nr, m, 0 at padding), the Hessian H (nr, 36, row-major 6 x 6, undamped) and
 * the gradient g (nr, 6) of the weighted least squares. Returns 0, or -1 when out of memory. */
int runecal_refine_normal(int64_t nr, const int64_t *rows, int64_t m, const double *px,
                          const double *py, const double *J, const double *val,
                          const double *valid, const double *nbink, const double *cx,
                          const double *cy, const double *rho, const double *th,
                          const double *counts, int64_t k, const double *gh_y,
                          const double *gh_w, double huber_k, double *res, double *H, double *g)
{
    double *jm = (double *)malloc(sizeof(double) * 6 * (size_t)(m > 0 ? m : 1));
    if (!jm)
        return -1;
    for (int64_t r_ = 0; r_ < nr; r_++) {
        const int64_t i = rows[r_];
        const double *t = th + 6 * i;
        double ox = t[0], oy = t[1], s = t[2], sg = t[3] > 0.05 ? t[3] : 0.05, Pl = t[4], A = t[5];
        double ccx = cx[i] + ox, ccy = cy[i] + oy, rr = s * rho[i];
        const int64_t o = i * m;
        double *rs = res + r_ * m;
        const double *nb = nbink ? nbink + r_ * m : NULL;
        double sabs = 0.0;
        for (int64_t j = 0; j < m; j++) {
            if (!(valid[o + j] != 0)) {
                rs[j] = 0.0; /* padding: no sample */
                continue;
            }
            const double *Jj = J + 4 * (o + j);
            double f, d[4];
            chord_one(px[o + j] - ccx, py[o + j] - ccy, Jj[0], Jj[1], Jj[2], Jj[3], rr, sg, k,
                      gh_y, gh_w, 1, &f, d);
            double model = Pl - A * f;
            if (nb)
                model = model - nb[j];
            double r = val[o + j] - model;
            rs[j] = r;
            sabs += fabs(r) * valid[o + j];
            double *c = jm + 6 * j;
            c[0] = -A * d[0];
            c[1] = -A * d[1];
            c[2] = -A * d[2] * rho[i];
            c[3] = -A * d[3];
            c[4] = 1.0;
            c[5] = -f;
        }
        double kh = 0.0;
        if (huber_k >= 0) {
            double cnt = counts[i] > 1 ? counts[i] : 1;
            double scale = 1.25 * sabs / cnt;
            kh = huber_k * (scale > 0.25 ? scale : 0.25);
        }
        double h[36] = {0}, gg[6] = {0};
        for (int64_t j = 0; j < m; j++) {
            double w = valid[o + j];
            if (!(w != 0))
                continue;
            double r = rs[j];
            if (huber_k >= 0) {
                double ar = fabs(r);
                double hw = kh / (ar > 1e-12 ? ar : 1e-12);
                w = (hw < 1.0 ? hw : 1.0) * w;
            }
            const double *c = jm + 6 * j;
            for (int a = 0; a < 6; a++) {
                double ca = c[a] * w;
                gg[a] += ca * r;
                for (int b = a; b < 6; b++)
                    h[6 * a + b] += ca * c[b];
            }
        }
        for (int a = 0; a < 6; a++) {
            g[6 * r_ + a] = gg[a];
            for (int b = 0; b < 6; b++)
                H[36 * r_ + 6 * a + b] = a <= b ? h[6 * a + b] : h[6 * b + a];
        }
    }
    free(jm);
    return 0;
}

/* refine.board_plane_map of n pixels q (n x 2), same operations in the same order as the numpy
 * code (bit for bit): pixel -> distorted normalized through K (k5: fx, skew, cx, fy, cy), the
 * exact inverse distortion (d12, Newton from x0 (n x 2, may be NULL) as
 * runecal.camera.undistort_normalized with iterations, tol; skipped when no_dist), the ray's
 * intersection with the board plane (hi: inverse of [r1 r2 t], row-major 3 x 3) and the
 * Jacobian d p / d q (kinv: inverse of K's 2 x 2 block, row-major). Out: p (n x 2, mm) and
 * J (n x 4, row-major 2 x 2 per pixel), NaN where the ray misses the plane or the inverse fails. */
int runecal_board_plane_map(int64_t n, const double *q, const double *x0, const double *k5,
                            const double *d12, int no_dist, int64_t iterations, double tol,
                            const double *hi, const double *kinv, double *p, double *J)
{
    const double fx = k5[0], skew = k5[1], cx = k5[2], fy = k5[3], cy = k5[4];
    for (int64_t i = 0; i < n; i++) {
        double yd = (q[2 * i + 1] - cy) / fy;
        double xd = (q[2 * i] - cx - skew * yd) / fx;
        double x = xd, y = yd;
        if (!no_dist) {
            double sx = xd, sy = yd;
            if (x0 && isfinite(x0[2 * i]) && isfinite(x0[2 * i + 1])) { sx = x0[2 * i]; sy = x0[2 * i + 1]; }
            undistort1(d12, xd, yd, sx, sy, iterations, tol, &x, &y);
        }
        double fxd, fyd, Jd[4];
        distort1(d12, x, y, &fxd, &fyd, Jd);
        double w0 = hi[0] * x + hi[1] * y + hi[2];
        double w1 = hi[3] * x + hi[4] * y + hi[5];
        double w2 = hi[6] * x + hi[7] * y + hi[8];
        double iw = w2 > 0 ? 1.0 / w2 : NAN; /* w2 = 1 / depth: the plane is in front */
        double X = w0 * iw, Y = w1 * iw;
        double h00 = (hi[0] - X * hi[6]) * iw, h01 = (hi[1] - X * hi[7]) * iw;
        double h10 = (hi[3] - Y * hi[6]) * iw, h11 = (hi[4] - Y * hi[7]) * iw;
        double det = Jd[0] * Jd[3] - Jd[1] * Jd[2];
        double idet = det != 0 ? 1.0 / det : NAN;
        double a = Jd[3] * idet, b = -Jd[1] * idet, c = -Jd[2] * idet, d = Jd[0] * idet;
        double q00 = a * kinv[0] + b * kinv[2], q01 = a * kinv[1] + b * kinv[3];
        double q10 = c * kinv[0] + d * kinv[2], q11 = c * kinv[1] + d * kinv[3];
        p[2 * i] = X;
        p[2 * i + 1] = Y;
        J[4 * i] = h00 * q00 + h01 * q10;
        J[4 * i + 1] = h00 * q01 + h01 * q11;
        J[4 * i + 2] = h10 * q00 + h11 * q10;
        J[4 * i + 3] = h10 * q01 + h11 * q11;
    }
    return 0;
}

int64_t runecal_chordink_abi(void) { return CHORDINK_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_chordink, "Compiled chord-ink model of runecal.loop.refine (called through ctypes).")
