/* Compiled kernels of stage 1's contour sums: the moments of the candidate contours (Green's
 * theorem) and the contour residual of their moment ellipses; and its threshold images: the
 * level image of the local range upscaled 2x and compared with the grey image in one pass.
 *
 * Python owner: runecal.detect.s02_candidates (through runecal/_native/contours.py, library
 * CONTOURS of runecal/_native/loader.py). Numpy reference: s02_candidates._contour_moments and
 * _contour_residual_numpy; the same sums in the same order (vertex order, as numpy's bincount), so
 * equal bit for bit (tests/detect/test_bandfit_native.py compares them). The threshold's
 * reference is s02_candidates._level_image with cv2.compare (OpenCV's bilinear 2x upscale of
 * uint8 in its fixed-point form: equal bit for bit, tests/detect/test_ellipses.py).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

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

/* The uint8 level image of the local range at small pixel (r, k): sign > 0 (dark ink)
 * lo + lut[hi - lo] where the range exceeds thr, else 0; sign < 0 (light ink) hi - lut[hi - lo]
 * there, else 255 (saturating, as cv2.add / cv2.subtract). */
static inline int level_at(const uint8_t *hi, const uint8_t *lo, const uint8_t *lut, int thr,
                           int sign, int64_t i)
{
    const int r = hi[i] - lo[i] > 0 ? hi[i] - lo[i] : 0;
    if (sign > 0) {
        const int t = lo[i] + lut[r];
        return r > thr ? (t > 255 ? 255 : t) : 0;
    }
    const int t = hi[i] - lut[r];
    return r > thr ? (t < 0 ? 0 : t) : 255;
}

/* The horizontal sums (in quarters) of the 2x-upscaled level image along small row y, for the
 * output columns 2 ks .. 2 ke - 1 (sums[0] is column 2 ks): column 2k takes small columns k - 1
 * and k with weights 1 and 3, column 2k + 1 columns k and k + 1 with 3 and 1 (indices clamped to
 * the image); lev is a scratch row of ke - ks + 2 values. */
static void level_row_sums(const uint8_t *hi, const uint8_t *lo, const uint8_t *lut, int thr, int sign,
                           int64_t ws, int64_t y, int64_t ks, int64_t ke, int *lev, uint16_t *sums)
{
    for (int64_t j = ks - 1; j <= ke; j++) {
        const int64_t k = j < 0 ? 0 : (j > ws - 1 ? ws - 1 : j);
        lev[j - ks + 1] = level_at(hi, lo, lut, thr, sign, y * ws + k);
    }
    const int64_t n = ke - ks;
    for (int64_t i = 0; i < n; i++) {
        sums[2 * i] = (uint16_t)(lev[i] + 3 * lev[i + 1]);
        sums[2 * i + 1] = (uint16_t)(3 * lev[i + 1] + lev[i + 2]);
    }
}

/* The threshold image of s02_candidates._threshold and _split_binary in the boxes tiles (n, 4:
 * u0, v0, u1, v1, full-resolution pixels, end exclusive) of an (h, w) image, h and w even:
 * 255 where gray is below (sign > 0) or above (sign < 0) the level image upscaled 2x, else 0;
 * written to out, an array whose element [0, 0] is image pixel (ou, ov) and whose rows are
 * ostride apart (out is left as it is outside the boxes); with mask (or NULL; the same origin,
 * rows mstride apart), also 0 where mask is 0. hi, lo: (h / 2, w / 2) local maximum and minimum; lut
 * (256,): the level's step ceil(level * range); thr: the range must exceed it (255: never).
 * The upscale is OpenCV's bilinear resize of uint8 to exactly 2x in its fixed-point form: the
 * horizontal sums S exact (quarters), each vertical product truncated to quarters, then
 * rounded: T = ((S0 w0 >> 2) + (S1 w1 >> 2) + 2) >> 2, output row 2k taking small rows k - 1
 * and k with w0, w1 = 1, 3, row 2k + 1 rows k and k + 1 with 3, 1 (clamped to the image). */
int64_t runecal_contours_threshold(int64_t h, int64_t w, const uint8_t *hi, const uint8_t *lo,
                                   const uint8_t *lut, int64_t thr, int64_t sign, const uint8_t *gray,
                                   int64_t n, const int64_t *tiles, uint8_t *out, int64_t ou,
                                   int64_t ov, int64_t ostride, const uint8_t *mask, int64_t mstride)
{
    const int64_t hs = h / 2, ws = w / 2;
    if (h < 2 || w < 2 || h % 2 || w % 2) return -1;
    int64_t tw = 0;
    for (int64_t t = 0; t < n; t++)
        if (tiles[4 * t + 2] - tiles[4 * t] > tw) tw = tiles[4 * t + 2] - tiles[4 * t];
    uint16_t *buf = malloc(sizeof(uint16_t) * 2 * (size_t)(tw + 2));
    int *lev = malloc(sizeof(int) * (size_t)(tw / 2 + 4));
    if (!buf || !lev) { free(buf); free(lev); return -2; }
    for (int64_t t = 0; t < n; t++) {
        const int64_t u0 = tiles[4 * t], v0 = tiles[4 * t + 1], u1 = tiles[4 * t + 2], v1 = tiles[4 * t + 3];
        if (u0 < 0 || v0 < 0 || u1 > w || v1 > h || u1 <= u0 || v1 <= v0 || u0 < ou || v0 < ov) {
            free(buf);
            free(lev);
            return -3;
        }
        /* the small columns whose output pairs cover the box */
        const int64_t ks = u0 / 2, ke = (u1 + 1) / 2, off = u0 - 2 * ks;
        uint16_t *slot[2] = {buf, buf + 2 * (ke - ks)};
        int64_t held[2] = {-1, -1};  /* the small row whose sums each slot holds */
        for (int64_t v = v0; v < v1; v++) {
            const int even = (v & 1) == 0;
            int64_t y0 = even ? v / 2 - 1 : v / 2, y1 = y0 + 1;
            const int w0 = even ? 1 : 3, w1 = 4 - w0;
            if (y0 < 0) y0 = 0;
            if (y1 > hs - 1) y1 = hs - 1;
            /* rows advance by at most one small row per output row: keep y0's slot, refill the other */
            int a = held[0] == y0 ? 0 : (held[1] == y0 ? 1 : -1);
            if (a < 0) {
                a = held[1] == y1 ? 0 : 1;
                level_row_sums(hi, lo, lut, (int)thr, (int)sign, ws, y0, ks, ke, lev, slot[a]);
                held[a] = y0;
            }
            int b = held[a] == y1 ? a : 1 - a;
            if (held[b] != y1) {
                level_row_sums(hi, lo, lut, (int)thr, (int)sign, ws, y1, ks, ke, lev, slot[b]);
                held[b] = y1;
            }
            const uint16_t *s0 = slot[a] + off, *s1 = slot[b] + off;
            const uint8_t *g = gray + v * w + u0;
            uint8_t *o = out + (v - ov) * ostride + (u0 - ou);
            const int64_t len = u1 - u0;
            if (sign > 0) {
                for (int64_t i = 0; i < len; i++) {
                    const uint16_t T = (uint16_t)((((uint16_t)(s0[i] * w0) >> 2) + ((uint16_t)(s1[i] * w1) >> 2) + 2) >> 2);
                    o[i] = g[i] < T ? 255 : 0;
                }
            } else {
                for (int64_t i = 0; i < len; i++) {
                    const uint16_t T = (uint16_t)((((uint16_t)(s0[i] * w0) >> 2) + ((uint16_t)(s1[i] * w1) >> 2) + 2) >> 2);
                    o[i] = g[i] > T ? 255 : 0;
                }
            }
            if (mask) {
                const uint8_t *m = mask + (v - ov) * mstride + (u0 - ou);
                for (int64_t i = 0; i < len; i++) o[i] &= m[i];
            }
        }
    }
    free(buf);
    free(lev);
    return 0;
}

int64_t runecal_contours_abi(void) { return CONTOURS_ABI_VERSION; }

#include "module.h"

RUNECAL_KERNEL_MODULE(_contours, "Compiled contour sums of runecal.detect.s02_candidates (called through ctypes).")
