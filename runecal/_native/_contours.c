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
#include <string.h>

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

/* dst[j] = max(src[j], src[j + p]) (or the min) for j < n: one doubling step of the window
 * extrema below (separate arrays, so that it vectorises). */
static void max_step(uint8_t *restrict dst, const uint8_t *restrict src, int64_t n, int64_t p)
{
    for (int64_t j = 0; j < n; j++) dst[j] = src[j] > src[j + p] ? src[j] : src[j + p];
}

static void min_step(uint8_t *restrict dst, const uint8_t *restrict src, int64_t n, int64_t p)
{
    for (int64_t j = 0; j < n; j++) dst[j] = src[j] < src[j + p] ? src[j] : src[j + p];
}

/* Running maximum (mx) and minimum (mn) over windows of k = 2 R + 1 consecutive values of the
 * row src (n values), clipped to the row: mx[i] = max src[i - R .. i + R] within [0, n).
 * Doubling on the row padded with R neutral values on each side: after the steps p = 1, 2, 4 ..
 * a[j] is the max over [j, j + P) (P the largest power of two <= k), and the window is
 * max(a[i], a[i + k - P]). buf: 4 (n + 2 R) bytes. */
static void window_extrema(const uint8_t *src, int64_t n, int64_t R, uint8_t *mx, uint8_t *mn, uint8_t *buf)
{
    const int64_t k = 2 * R + 1, m = n + 2 * R;
    uint8_t *a = buf, *a2 = buf + m, *b = buf + 2 * m, *b2 = buf + 3 * m;
    memset(a, 0, (size_t)R);  /* max: outside values count as 0 */
    memcpy(a + R, src, (size_t)n);
    memset(a + R + n, 0, (size_t)R);
    memset(b, 255, (size_t)R);  /* min: as 255 */
    memcpy(b + R, src, (size_t)n);
    memset(b + R + n, 255, (size_t)R);
    int64_t p = 1, len = m;
    while (2 * p <= k) {
        len -= p;  /* a[j] is needed for j + p < m of the step before */
        max_step(a2, a, len, p);
        min_step(b2, b, len, p);
        uint8_t *t = a; a = a2; a2 = t;
        t = b; b = b2; b2 = t;
        p *= 2;
    }
    max_step(mx, a, n, k - p);
    min_step(mn, b, n, k - p);
}

/* The local range of s02_candidates._LocalRange for an (h, w) uint8 image, h and w even: the
 * maximum hi and minimum lo (h / 2, w / 2) over a k x k window (k odd; clipped to the image, as
 * cv2.dilate / cv2.erode with a rectangle and their default border) of its 2x area downscale
 * (as cv2.resize INTER_AREA: (a + b + c + d + 2) >> 2 per 2x2 block). Rows, then blocks of
 * columns (max and min are separable over a rectangle), in place in hi and lo. */
int64_t runecal_contours_local_range(int64_t h, int64_t w, const uint8_t *gray, int64_t k, uint8_t *hi,
                                     uint8_t *lo)
{
    if (h < 2 || w < 2 || h % 2 || w % 2 || k < 1 || k % 2 == 0) return -1;
    const int64_t hs = h / 2, ws = w / 2, R = k / 2;
    const int64_t B = 256, m = hs + 2 * R;
    uint8_t *row = malloc((size_t)ws), *buf = malloc(4 * (size_t)(ws + 2 * R));
    uint8_t *a = malloc((size_t)(m * B)), *b = malloc((size_t)(m * B));
    if (!row || !buf || !a || !b) { free(row); free(buf); free(a); free(b); return -2; }
    for (int64_t r = 0; r < hs; r++) {
        const uint8_t *g0 = gray + 2 * r * w, *g1 = g0 + w;
        for (int64_t c = 0; c < ws; c++)
            row[c] = (uint8_t)((g0[2 * c] + g0[2 * c + 1] + g1[2 * c] + g1[2 * c + 1] + 2) >> 2);
        window_extrema(row, ws, R, hi + r * ws, lo + r * ws, buf);
    }
    /* columns: a block of columns at a time, so that the inner loops run along rows */
    for (int64_t c0 = 0; c0 < ws; c0 += B) {
        const int64_t nb = ws - c0 < B ? ws - c0 : B;
        for (int64_t j = 0; j < m; j++) {
            const int64_t i = j - R;
            uint8_t *aj = a + j * B, *bj = b + j * B;
            if (i >= 0 && i < hs) {
                memcpy(aj, hi + i * ws + c0, (size_t)nb);
                memcpy(bj, lo + i * ws + c0, (size_t)nb);
            } else {
                memset(aj, 0, (size_t)nb);    /* max: outside rows count as 0 */
                memset(bj, 255, (size_t)nb);  /* min: as 255 */
            }
        }
        int64_t p = 1;
        while (2 * p <= k) {
            for (int64_t j = 0; j + p < m; j++) {
                uint8_t *aj = a + j * B, *bj = b + j * B;
                const uint8_t *ap = a + (j + p) * B, *bp = b + (j + p) * B;
                for (int64_t c = 0; c < nb; c++) {
                    aj[c] = aj[c] > ap[c] ? aj[c] : ap[c];
                    bj[c] = bj[c] < bp[c] ? bj[c] : bp[c];
                }
            }
            p *= 2;
        }
        for (int64_t i = 0; i < hs; i++) {
            const uint8_t *x = a + i * B, *y = a + (i + k - p) * B, *u = b + i * B, *v = b + (i + k - p) * B;
            uint8_t *oh = hi + i * ws + c0, *ol = lo + i * ws + c0;
            for (int64_t c = 0; c < nb; c++) {
                oh[c] = x[c] > y[c] ? x[c] : y[c];
                ol[c] = u[c] < v[c] ? u[c] : v[c];
            }
        }
    }
    free(row); free(buf); free(a); free(b);
    return 0;
}

/* The live tiles of s02_candidates._LocalRange.live_tiles: occ (ny, nx) = 1 for every tile of
 * ts x ts small pixels that holds a pixel whose local range hi - lo exceeds thr or a neighbour
 * of one (its 3 x 3 neighbourhood within the image, as cv2.dilate), else 0; hi, lo (hs, ws). */
int64_t runecal_contours_live_tiles(int64_t hs, int64_t ws, const uint8_t *hi, const uint8_t *lo, int64_t thr,
                                    int64_t ts, int64_t ny, int64_t nx, uint8_t *occ)
{
    if (hs < 1 || ws < 1 || ts < 1 || ny * ts < hs || nx * ts < ws) return -1;
    uint8_t *live = malloc((size_t)ws), *any = malloc((size_t)nx);
    if (!live || !any) { free(live); free(any); return -2; }
    memset(occ, 0, (size_t)(ny * nx));
    for (int64_t r = 0; r < hs; r++) {
        const uint8_t *h = hi + r * ws, *l = lo + r * ws;
        for (int64_t c = 0; c < ws; c++) live[c] = (uint8_t)(h[c] - l[c] > thr);  /* hi >= lo */
        int row_any = 0;
        for (int64_t tx = 0; tx < nx; tx++) {
            /* a live pixel marks the tiles of its neighbours: columns tx ts - 1 .. (tx + 1) ts */
            int64_t c0 = tx * ts - 1, c1 = (tx + 1) * ts + 1;
            if (c0 < 0) c0 = 0;
            if (c1 > ws) c1 = ws;
            uint8_t a = 0;
            for (int64_t c = c0; c < c1; c++) a |= live[c];
            any[tx] = a;
            row_any |= a;
        }
        if (!row_any) continue;
        /* and the tiles of the rows r - 1 .. r + 1 within the image */
        const int64_t r0 = r > 0 ? r - 1 : 0, r1 = r + 1 < hs ? r + 1 : hs - 1;
        for (int64_t ty = r0 / ts; ty <= r1 / ts; ty++)
            for (int64_t tx = 0; tx < nx; tx++) occ[ty * nx + tx] |= any[tx];
    }
    free(live);
    free(any);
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
