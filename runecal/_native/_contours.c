/* Compiled kernels of stage 1's contour sums: the moments of the candidate contours (Green's
 * theorem) and the contour residual of their moment ellipses.
 *
 * Python owner: runecal.detect.s02_candidates (through runecal/_native/contours.py, library
 * CONTOURS of runecal/_native/loader.py). Numpy reference: s02_candidates._contour_moments and
 * _contour_residual_numpy; the same sums in the same order (vertex order, as numpy's bincount), so
 * equal bit for bit (tests/detect/test_bandfit_native.py compares them).
 */
#include <math.h>
#include <stdint.h>

#define CONTOURS_ABI_VERSION 1

/* numpy's maximum: NaN in either argument gives NaN */
static inline double np_max(double a, double b) { return (a >= b || a != a) ? a : b; }

/* _contour_moments: m00, m10, m01, m20, m11, m02 (out (n, 6)) of the closed polygons of
 * lens[c] consecutive vertices of pts ((P, 2) int32, as cv2 contours), by Green's theorem,
 * sign made positive; the sums in vertex order, as numpy's bincount. */
int64_t runecal_contours_moments(int64_t n, const int64_t *lens, const int32_t *pts, double *out)
{
    int64_t o = 0;
    for (int64_t c = 0; c < n; c++) {
        const int64_t L = lens[c];
        double s00 = 0.0, s10 = 0.0, s01 = 0.0, s20 = 0.0, s11 = 0.0, s02 = 0.0;
        for (int64_t k = 0; k < L; k++) {
            int64_t kn = k + 1 < L ? o + k + 1 : o;
            double x = (double)pts[2 * (o + k)], y = (double)pts[2 * (o + k) + 1];
            double x1 = (double)pts[2 * kn], y1 = (double)pts[2 * kn + 1];
            double a = x * y1 - x1 * y;
            double xs = x + x1, ys = y + y1;
            s00 += a;
            s10 += a * xs;
            s01 += a * ys;
            s20 += a * ((x * x + x * x1) + x1 * x1);
            s11 += a * ((xs * ys + x * y) + x1 * y1);
            s02 += a * ((y * y + y * y1) + y1 * y1);
        }
        double m00 = s00 / 2, sg = m00 < 0 ? -1.0 : 1.0;
        double *r = out + 6 * c;
        r[0] = m00 * sg;
        r[1] = s10 / 6 * sg;
        r[2] = s01 / 6 * sg;
        r[3] = s20 / 12 * sg;
        r[4] = s11 / 24 * sg;
        r[5] = s02 / 12 * sg;
        o += L;
    }
    return 0;
}

/* The contour residual of _candidates_from: RMS over each contour's vertices of the Sampson
 * distance to the centred ellipse q^T M q = 1 (M00, M01, M11 per contour; centre cu, cv),
 * |d| capped at 1e6 and non-finite d taken as 1e6; out (n,). */
int64_t runecal_contours_residual(int64_t n, const int64_t *lens, const int32_t *pts,
                                  const double *cu, const double *cv, const double *M00,
                                  const double *M01, const double *M11, double *out)
{
    int64_t o = 0;
    for (int64_t c = 0; c < n; c++) {
        const int64_t L = lens[c];
        const double m00 = M00[c], m01 = M01[c], m11 = M11[c], u = cu[c], v = cv[c];
        double ss = 0.0;
        for (int64_t k = 0; k < L; k++) {
            double x = (double)pts[2 * (o + k)] - u, y = (double)pts[2 * (o + k) + 1] - v;
            double mx = m00 * x + m01 * y;
            double my = m01 * x + m11 * y;
            double d = ((x * mx + y * my) - 1.0) / np_max(2 * sqrt(mx * mx + my * my), 1e-300);
            d = isfinite(d) ? (fabs(d) <= 1e6 ? fabs(d) : 1e6) : 1e6;
            ss += d * d;
        }
        out[c] = sqrt(ss / (double)L);
        o += L;
    }
    return 0;
}

int64_t runecal_contours_abi(void) { return CONTOURS_ABI_VERSION; }

#include "module.h"

RUNECAL_KERNEL_MODULE(_contours, "Compiled contour sums of runecal.detect.s02_candidates (called through ctypes).")
