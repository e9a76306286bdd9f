/* Compiled kernel of the calibration loop's blurred-disc forward model: the blurred ink
 * fraction of a printed dot at N pixels (Gauss-Hermite nodes across the outline normal, the
 * exact chord of the dot along it at each node), with its derivatives in the dot centre,
 * radius and edge sigma.
 *
 * Python owner: runecal.loop.refine (_chord_ink through _chord_lib). Numpy reference:
 * refine._chord_ink_numpy, the specification: elementwise over the N pixels, same formulas in
 * the same order, IEEE double (no -ffast-math, no implicit FMA), except the normal CDF: Phi(z)
 * and phi(z) share one exp(-z^2/2) here (Abramowitz & Stegun 7.1.26 for erfc, absolute error
 * <= 1.5e-7 in Phi, i.e. < 1e-4 grey levels of a 255 step; the image noise is ~2), and chords
 * that miss the dot cost nothing (tests/detect/test_refine.py compares the two). Called
 * through ctypes (runecal/_native/loader.py, library CHORDINK).
 */
#include "module.h"
#include <math.h>
#include <stdint.h>

#define CHORDINK_ABI_VERSION 1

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

int64_t runecal_chordink_abi(void) { return CHORDINK_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_chordink, "Compiled chord-ink model of runecal.loop.refine (called through ctypes).")
