/*
 * Compiled kernel of stage 2's dual-conic pass of
 * runecal.detect.s03_dualconic. The numpy code in s03_dualconic.py is the reference and the
 * specification; read it first:
 *
 *   runecal_bandfit_refine    one dual-conic pass of refine_dual_conic for every conic:  
 *                             _band_samples_numpy (box = ellipse + band + 1 clipped to the
 *                             one-pixel interior, Sampson distance in centred form, |d| <= band,
 *                             Scharr gradient) followed by dual_conic_pass (gradient / normal
 *                             agreement, contrast, conics.fit_dual_conics: weighted 5x5 normal
 *                             equations, cond < 1e12, solve, back to a normalised primal conic;
 *                             the 16-sector residual, n_edge) and conics.ellipse_from_conic of
 *                             the fitted conic. Conics are independent: a loop over them.
 *   runecal_bandfit_enum      the band pixels of _band_samples_numpy (group, xy, flat index,
 *                             pixel value, gradient, distance, normal; any subset). Called with
 *                             cap < 0 for an upper bound of the count (the pixels of all boxes),
 *                             then with buffers of that size.
 *   runecal_bandfit_ellipses  conics.normalize_conic + ellipse_from_conic (ellipse_of).
 *
 * Same formulas in the same order of operations as numpy (-ffp-contract=off: no implicit FMA),
 * samples in numpy's order (conic, then row-major in the box). Band samples and contrast are
 * therefore equal to numpy's bit for bit; the fit differs by rounding only:
 *   - the Gram matrix of the design rows is summed in sample order with one fused multiply-add
 *     per sample in the AVX2/FMA copy (what numpy's matmul, OpenBLAS syrk, computes on such
 *     CPUs: bit-identical up to 512 samples), with a multiply and an add in the baseline copy;
 *   - the 5x5 solve and the 3x3 inverse are LU with partial pivoting (numpy: LAPACK gesv);
 *   - cond < 1e12 is decided from the Frobenius norms of the matrix and of its inverse
 *     (cond <= product <= 5 cond), with a cyclic Jacobi eigenvalue routine for the rare
 *     matrices in between (numpy: eigvalsh);
 *   - the sector of a sample is found by comparisons with tan(pi / 8) etc. except within 1e-12
 *     of a boundary, where atan2 is evaluated as numpy does (the C library's atan2 and sin/cos
 *     of the box limits may differ from numpy's SIMD ones in the last bit);
 *   - an exactly singular dual conic (numpy: LinAlgError) gives a NaN conic here.
 * Measured on rendered tags: conic entries within ~3e-15, centres within ~5e-13 px for real
 * dots (~1e-10 px for ill-conditioned fits of clutter).
 *
 * Image types: uint8 (the Scharr sums in integers, as numpy's int32), float32 (as_gray's) and
 * float64. Per-pixel loops run row by row over whole boxes in loops the compiler vectorises; on
 * x86 the pass and the enumerator are compiled twice (baseline and AVX2+FMA, target attributes,
 * run-time dispatch). Python owner: runecal.detect.s03_dualconic (stage dualconic),
 * through the ctypes wrapper runecal/_native/bandfit.py (library BANDFIT of
 * runecal/_native/loader.py); the Python module part at the end (module.h) only lets
 * setuptools build this file as an extension module. No shared state: every call allocates its
 * own work arrays (thread-safe).
 */

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define BANDFIT_ABI_VERSION 2

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#if defined(__GNUC__) || defined(__clang__)
#define AINLINE static inline __attribute__((always_inline))
#define RESTRICT __restrict__
#if (defined(__x86_64__) || defined(__i386__)) && !defined(BANDFIT_PLAIN_C)
#define HAVE_X86_DISPATCH 1 /* (define BANDFIT_PLAIN_C to build the baseline copy only) */
#include <immintrin.h>
#endif
#else
#define AINLINE static inline
#define RESTRICT
#endif

/* per-sample loops: the arrays never overlap, vectorise without run-time alias checks */
#if defined(__clang__)
#define IVDEP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define IVDEP _Pragma("GCC ivdep")
#else
#define IVDEP
#endif

/* numpy's maximum / minimum: NaN in either argument gives NaN */
static inline double np_max(double a, double b) { return (a >= b || a != a) ? a : b; }

/* float -> int64 as numpy's astype(int) on x86 (out of range and NaN: INT64_MIN) */
static inline int64_t to_i64(double x)
{
    return (x >= -9223372036854775808.0 && x < 9223372036854775808.0) ? (int64_t)x : INT64_MIN;
}

static inline double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : (x == 0 ? 0.0 : x)); }

/* conics.normalize_conic: symmetrise, ||C||_F = 1, C00 + C11 > 0 (NaN for a zero conic) */
static void normalize_conic(const double *in, double *out)
{
    double C[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = 0.5 * (in[3 * i + j] + in[3 * j + i]);
    double q[9];
    for (int i = 0; i < 9; i++)
        q[i] = C[i] * C[i];
    /* numpy's add.reduce over the 9 entries: 8 pairwise lanes, then the ninth */
    double ss = (((q[0] + q[1]) + (q[2] + q[3])) + ((q[4] + q[5]) + (q[6] + q[7]))) + q[8];
    double n = sqrt(ss);
    double s = sgn(C[0] + C[4]);
    if (s == 0)
        s = 1.0;
    double f = n > 0 ? s / n : NAN;
    for (int i = 0; i < 9; i++)
        out[i] = C[i] * f;
}

/* conics.ellipse_from_conic: centre, semi-axes a >= b, angle; NaN when not a real ellipse.
 * Returns whether it is one. */
static int ellipse_from_conic_a(const double *Cin, double *ell, int angle);

static int ellipse_from_conic(const double *Cin, double *ell /* cu, cv, a, b, angle */)
{
    return ellipse_from_conic_a(Cin, ell, 1);
}

/* (without the angle: ell[4] is left NaN) */
static int ellipse_from_conic_a(const double *Cin, double *ell, int angle)
{
    double C[9];
    normalize_conic(Cin, C);
    double M00 = C[0], M01 = C[1], M11 = C[4], d0 = C[2], d1 = C[5];
    double det = M00 * M11 - M01 * M01;
    int ok = det > 1e-300;
    double dets = ok ? det : 1.0;
    double u0 = (-M11 * d0 + M01 * d1) / dets;
    double v0 = (M01 * d0 - M00 * d1) / dets;
    double k = (C[8] + d0 * u0) + d1 * v0;
    ok = ok && k < 0;
    double tr = M00 + M11;
    double h = (M00 - M11) * 0.5;
    double disc = sqrt(np_max(h * h + M01 * M01, 0.0));
    double lam_small = tr * 0.5 - disc;
    double lam_big = tr * 0.5 + disc;
    ok = ok && lam_small > 0;
    double a = sqrt(-k / (ok ? lam_small : NAN));
    double b = sqrt(-k / (ok ? lam_big : NAN));
    double ang = NAN;
    if (angle) {
        ang = 0.5 * atan2(-2 * M01, M11 - M00);
        if (ang <= -M_PI / 2)
            ang = ang + M_PI;
    }
    ell[0] = ok ? u0 : NAN;
    ell[1] = ok ? v0 : NAN;
    ell[2] = a;
    ell[3] = b;
    ell[4] = ok ? ang : NAN;
    return ok;
}

/* ------------------------------------------------------------------------------------------ */
/* band of one conic (_band_samples_numpy)                                                     */
/* ------------------------------------------------------------------------------------------ */

typedef struct {
    int64_t u0, v0, bw, bh;
    double cc0, cc1, k, m00, m01, m11;
} box_t;

/* the conic's box (ellipse + band + 1, clipped to the one-pixel interior) and the centred
 * quadratic form of the Sampson distance; ell (if not NULL) receives ellipse_from_conic */
static void band_box(int64_t h, int64_t w, const double *conic, double band, box_t *bx,
                     double *ell)
{
    double e[5];
    ellipse_from_conic(conic, e);
    if (ell)
        memcpy(ell, e, sizeof e);
    double cu = e[0], cv = e[1], a = e[2], b = e[3], ang = e[4];
    double ca = cos(ang), sa = sin(ang);
    double t1 = a * ca, t2 = b * sa, t3 = a * sa, t4 = b * ca;
    double ex = (sqrt(t1 * t1 + t2 * t2) + band) + 1;
    double ey = (sqrt(t3 * t3 + t4 * t4) + band) + 1;
    int ok = isfinite(ex + ey + (cu + cv));
    int64_t u0 = ok ? to_i64(floor(cu - ex)) : 1;
    int64_t u1 = ok ? to_i64(ceil(cu + ex)) : 1;
    int64_t v0 = ok ? to_i64(floor(cv - ey)) : 1;
    int64_t v1 = ok ? to_i64(ceil(cv + ey)) : 1;
    if (u0 < 1) u0 = 1;
    if (v0 < 1) v0 = 1;
    if (u1 > w - 2) u1 = w - 2;
    if (v1 > h - 2) v1 = h - 2;
    bx->u0 = u0;
    bx->v0 = v0;
    /* (numpy's int64 arithmetic would wrap for boxes beyond +-2^63; not reproduced) */
    bx->bw = (ok && u1 >= u0) ? u1 - u0 + 1 : 0;
    bx->bh = (ok && v1 >= v0) ? v1 - v0 + 1 : 0;
    double Cn[9];
    normalize_conic(conic, Cn);
    bx->cc0 = ok ? cu : 0.0;
    bx->cc1 = ok ? cv : 0.0;
    bx->k = (Cn[8] + Cn[2] * bx->cc0) + Cn[5] * bx->cc1;
    bx->m00 = Cn[0];
    bx->m01 = Cn[1];
    bx->m11 = Cn[4];
}

static int dtype_ok(int64_t dtype) { return dtype == 1 || dtype == 4 || dtype == 8; }

/* Work arrays for one conic (sized for the largest box), one allocation per call: the
 * per-pixel values of the whole box, the kept (band) pixels, the used samples. */
typedef struct {
    double *bd, *bx, *by, *bg, *bgu, *bgv; /* box: distance, M q (x, y), |M q|, gradient */
    double *bgm, *bgp;                     /* box: |gradient|, its projection on the normal */
    int64_t *kp;                           /* kept: row << 32 | column in the box */
    double *px, *py, *ua, *ub, *uw, *uc;   /* used: pixel, unit gradient, weight, line c */
    double *z;                             /* used: 6 weighted design rows (stride ld) */
    int32_t *sec;                          /* used: sector */
    int64_t ld;
    void *block;
} work_t;

static int work_alloc(work_t *W, int64_t area)
{
    if (area < 1) area = 1;
    int64_t ld = (area + 3) & ~(int64_t)3;
    size_t nd = (size_t)(6 * area + area + 2 * area + 6 * area + 6 * ld + area + 8);
    double *p = (double *)malloc(nd * sizeof(double));
    if (!p)
        return 0;
    W->block = p;
    W->bd = p; p += area; W->bx = p; p += area; W->by = p; p += area; W->bg = p; p += area;
    W->bgu = p; p += area; W->bgv = p; p += area;
    W->kp = (int64_t *)p; p += area;
    W->bgm = p; p += area; W->bgp = p; p += area;
    W->px = p; p += area; W->py = p; p += area; W->ua = p; p += area; W->ub = p; p += area;
    W->uw = p; p += area; W->uc = p; p += area;
    W->z = p; p += 6 * ld;
    W->sec = (int32_t *)p;
    W->ld = ld;
    return 1;
}

/* Scharr gradient (_scharr_at) of the bw pixels of a row; r0, r1, r2 point at the pixel left
 * of the first one in the rows above, at and below it. uint8 sums in integers (numpy: int32),
 * floats in double; then times 1/32. */
AINLINE void row_grad_u8(const uint8_t *RESTRICT r0, const uint8_t *RESTRICT r1,
                         const uint8_t *RESTRICT r2, int bw, double *RESTRICT gu,
                         double *RESTRICT gv)
{
    IVDEP
    for (int q = 0; q < bw; q++) {
        int32_t a = (int32_t)r2[q + 2] - (int32_t)r0[q];
        int32_t b = (int32_t)r0[q + 2] - (int32_t)r2[q];
        int32_t su = 3 * (a + b) + 10 * ((int32_t)r1[q + 2] - (int32_t)r1[q]);
        int32_t sv = 3 * (a - b) + 10 * ((int32_t)r2[q + 1] - (int32_t)r0[q + 1]);
        gu[q] = (double)su * (1.0 / 32.0);
        gv[q] = (double)sv * (1.0 / 32.0);
    }
}

#define ROW_GRAD_FLOAT(NAME, T)                                                               \
    AINLINE void NAME(const T *RESTRICT r0, const T *RESTRICT r1, const T *RESTRICT r2,      \
                      int bw, double *RESTRICT gu, double *RESTRICT gv)                      \
    {                                                                                         \
        IVDEP                                                                                 \
        for (int q = 0; q < bw; q++) {                                                        \
            double a = (double)r2[q + 2] - (double)r0[q];                                     \
            double b = (double)r0[q + 2] - (double)r2[q];                                     \
            gu[q] = (3 * (a + b) + 10 * ((double)r1[q + 2] - (double)r1[q])) * (1.0 / 32.0);  \
            gv[q] = (3 * (a - b) + 10 * ((double)r2[q + 1] - (double)r0[q + 1])) * (1.0 / 32.0); \
        }                                                                                     \
    }
ROW_GRAD_FLOAT(row_grad_f32, float)
ROW_GRAD_FLOAT(row_grad_f64, double)

AINLINE void row_grad(const void *img, int64_t dtype, int64_t w, int64_t u0, int64_t v,
                      int bw, double *gu, double *gv)
{
    int64_t o = (v - 1) * w + (u0 - 1);
    if (dtype == 1) {
        const uint8_t *g = (const uint8_t *)img + o;
        row_grad_u8(g, g + w, g + 2 * w, bw, gu, gv);
    } else if (dtype == 4) {
        const float *g = (const float *)img + o;
        row_grad_f32(g, g + w, g + 2 * w, bw, gu, gv);
    } else {
        const double *g = (const double *)img + o;
        row_grad_f64(g, g + w, g + 2 * w, bw, gu, gv);
    }
}

/* What scan_box computes besides the distances: */
enum { SCAN_GEOMETRY = 0, /* M q and |M q| (the normals) */
       SCAN_GRADIENT = 1, /* and the Scharr gradient */
       SCAN_REFINE = 2 /* the gradient, its norm and its projection on the normal times the
                        * polarity (dual_conic_pass's gmag, gproj), not M q */ };

/* The band pixels of one box: the Sampson distance of every pixel (row by row, in loops
 * the compiler vectorises) and what mode asks for into the box arrays, then the pixels with
 * |d| <= band in row-major order (kp). Returns their count. */
AINLINE int64_t scan_box(const box_t *box, double band, work_t *W, const void *img,
                         int64_t dtype, int64_t w, int mode, double pol)
{
    const double m00 = box->m00, m01 = box->m01, m11 = box->m11, k = box->k;
    const double x0 = (double)box->u0 - box->cc0, y0 = (double)box->v0 - box->cc1;
    const int bw = (int)box->bw, bh = (int)box->bh;
    int64_t *RESTRICT kp = W->kp;
    int64_t m = 0;
    for (int r = 0; r < bh; r++) {
        const double y = y0 + (double)r;
        const double m01y = m01 * y, m11y = m11 * y;
        const int64_t o = (int64_t)r * bw;
        double *RESTRICT rd = W->bd + o;
        if (mode != SCAN_GEOMETRY)
            row_grad(img, dtype, w, box->u0, box->v0 + r, bw, W->bgu + o, W->bgv + o);
        if (mode == SCAN_REFINE) {
            const double *RESTRICT gu = W->bgu + o, *RESTRICT gv = W->bgv + o;
            double *RESTRICT gm = W->bgm + o, *RESTRICT gp = W->bgp + o;
            IVDEP
            for (int q = 0; q < bw; q++) {
                double x = x0 + (double)q;
                double ax = m00 * x + m01y;
                double ay = m01 * x + m11y;
                double g = sqrt(ax * ax + ay * ay);
                double g2 = 2 * g;
                /* numpy's maximum(., 1e-300), but 1e-300 for a NaN g: such a pixel is not in
                 * the band (g is NaN only where M q is, and then so is d) */
                rd[q] = ((x * ax + y * ay) + k) / (g2 > 1e-300 ? g2 : 1e-300);
                double g0 = g > 1e-300 ? g : 1e-300;
                double n0 = ax / g0, n1 = ay / g0;
                gm[q] = sqrt(gu[q] * gu[q] + gv[q] * gv[q]);
                gp[q] = (gu[q] * n0 + gv[q] * n1) * pol;
            }
        } else {
            double *RESTRICT rx = W->bx + o, *RESTRICT ry = W->by + o, *RESTRICT rg = W->bg + o;
            IVDEP
            for (int q = 0; q < bw; q++) {
                double x = x0 + (double)q;
                double ax = m00 * x + m01y;
                double ay = m01 * x + m11y;
                double g = sqrt(ax * ax + ay * ay);
                double g2 = 2 * g;
                rx[q] = ax;
                ry[q] = ay;
                rg[q] = g;
                rd[q] = ((x * ax + y * ay) + k) / (g2 > 1e-300 ? g2 : 1e-300);
            }
        }
        const int64_t rr = (int64_t)r << 32;
        for (int q = 0; q < bw; q++) { /* branch-free compaction */
            kp[m] = rr | q;
            m += fabs(rd[q]) <= band;
        }
    }
    return m;
}

/* column, row and box-array offset of kept pixel kp */
#define KP_Q(kp) ((int64_t)((kp) & 0xffffffff))
#define KP_R(kp) ((int64_t)((kp) >> 32))

/* ------------------------------------------------------------------------------------------ */
/* small dense linear algebra                                                                  */
/* ------------------------------------------------------------------------------------------ */

/* eigenvalues of a symmetric 5x5 matrix (cyclic Jacobi, A overwritten); 0 when an entry is
 * not finite */
static int jacobi_eig5(double A[5][5], double ev[5])
{
    for (int i = 0; i < 5; i++)
        for (int j = 0; j < 5; j++)
            if (!isfinite(A[i][j]))
                return 0;
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (int p = 0; p < 4; p++) {
            for (int q = p + 1; q < 5; q++) {
                double apq = A[p][q];
                if (apq == 0.0)
                    continue;
                double app = A[p][p], aqq = A[q][q];
                /* negligible against the diagonal (Jacobi's relative accuracy) */
                if (fabs(apq) <= 1.1e-16 * sqrt(fabs(app) * fabs(aqq)) || fabs(apq) <= 1e-300) {
                    A[p][q] = A[q][p] = 0.0;
                    continue;
                }
                rotated = 1;
                double theta = (aqq - app) / (2.0 * apq);
                double t = fabs(theta) > 1e150 ? 0.5 / theta
                                               : (theta >= 0 ? 1.0 : -1.0) /
                                                     (fabs(theta) + sqrt(theta * theta + 1.0));
                double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < 5; k++) { /* columns p, q */
                    double akp = A[k][p], akq = A[k][q];
                    A[k][p] = c * akp - s * akq;
                    A[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 5; k++) { /* rows p, q */
                    double apk = A[p][k], aqk = A[q][k];
                    A[p][k] = c * apk - s * aqk;
                    A[q][k] = s * apk + c * aqk;
                }
                A[p][q] = A[q][p] = 0.0;
            }
        }
        if (!rotated)
            break;
    }
    for (int i = 0; i < 5; i++)
        ev[i] = A[i][i];
    return 1;
}

/* LU factorisation with partial pivoting (as LAPACK getrf: first largest pivot) of the n x n
 * (n <= 5) matrix A in place; 0 when a pivot is zero or not finite */
static int lu_factor(int n, double A[5][5], int piv[5])
{
    for (int k = 0; k < n; k++) {
        int p = k;
        double m = fabs(A[k][k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(A[i][k]) > m) { m = fabs(A[i][k]); p = i; }
        piv[k] = p;
        if (!(m > 0.0) || !(m <= DBL_MAX))
            return 0;
        if (p != k)
            for (int j = 0; j < n; j++) { double t = A[k][j]; A[k][j] = A[p][j]; A[p][j] = t; }
        double r = 1.0 / A[k][k];
        for (int i = k + 1; i < n; i++) {
            A[i][k] *= r;
            for (int j = k + 1; j < n; j++)
                A[i][j] -= A[i][k] * A[k][j];
        }
    }
    return 1;
}

static void lu_solve(int n, double LU[5][5], const int piv[5], double *b)
{
    for (int k = 0; k < n; k++)
        if (piv[k] != k) { double t = b[k]; b[k] = b[piv[k]]; b[piv[k]] = t; }
    for (int i = 1; i < n; i++)
        for (int j = 0; j < i; j++)
            b[i] -= LU[i][j] * b[j];
    for (int i = n - 1; i >= 0; i--) {
        for (int j = i + 1; j < n; j++)
            b[i] -= LU[i][j] * b[j];
        b[i] /= LU[i][i];
    }
}

/* fit_dual_conics' test cond_2(Nm) < 1e12 (numpy: extreme eigenvalues of eigvalsh). With
 * the Frobenius norms, cond_2 <= ||Nm||_F ||Nm^-1||_F <= 5 cond_2 for a 5x5 matrix: the
 * product (from the LU factors, accurate to ~cond * 1e-15) decides outside [0.99e12,
 * 5.05e12]; in between (rare) the eigenvalues are computed. */
static int cond_ok(double Nm[5][5], double LU[5][5], const int piv[5])
{
    double nf = 0.0, ni = 0.0;
    for (int i = 0; i < 5; i++)
        for (int j = 0; j < 5; j++)
            nf += Nm[i][j] * Nm[i][j];
    for (int col = 0; col < 5; col++) {
        double e[5] = {0, 0, 0, 0, 0};
        e[col] = 1.0;
        lu_solve(5, LU, piv, e);
        for (int i = 0; i < 5; i++)
            ni += e[i] * e[i];
    }
    double cf = sqrt(nf) * sqrt(ni);
    if (cf < 0.99e12)
        return 1;
    if (cf > 5.05e12)
        return 0;
    double A[5][5], ev[5];
    memcpy(A, Nm, sizeof A);
    if (!jacobi_eig5(A, ev))
        return 0;
    double emax = fabs(ev[0]), emin = fabs(ev[0]);
    for (int i = 1; i < 5; i++) {
        double e = fabs(ev[i]);
        emax = e > emax ? e : emax;
        emin = e < emin ? e : emin;
    }
    return emax / emin < 1e12;
}

/* inverse of a 3x3 matrix (LU with partial pivoting, solved for the identity); 0 when
 * singular */
static int inv3(const double *M, double *out)
{
    double A[5][5];
    int piv[5];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            A[i][j] = M[3 * i + j];
    if (!lu_factor(3, A, piv))
        return 0;
    for (int col = 0; col < 3; col++) {
        double e[3] = {0, 0, 0};
        e[col] = 1.0;
        lu_solve(3, A, piv, e);
        for (int i = 0; i < 3; i++)
            out[3 * i + col] = e[i];
    }
    return 1;
}

static void matmul3(const double *A, const double *B, double *out)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[3 * i + j] = (A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j]) + A[3 * i + 2] * B[6 + j];
}

/* Ramanujan's perimeter (_perimeter) */
static double perimeter(double a, double b)
{
    double r = (a - b) / np_max(a + b, 1e-12);
    double hh = r * r;
    return M_PI * (a + b) * (1 + 3 * hh / (10 + sqrt(4 - 3 * hh)));
}

/* dual_conic_pass's sector index, int((atan2(rv, ru) + pi) * 16 / (2 pi)) % 16 (numpy's
 * int(NaN) % 16 is 0), decided by comparisons with tan(pi / 8), 1 and tan(3 pi / 8) except
 * within 1e-12 (relative) of a sector boundary or of an axis, where the formula itself is
 * evaluated (sector_slow). */
static int sector_slow(double ru, double rv)
{
    double t = (atan2(rv, ru) + M_PI) * (16 / (2 * M_PI));
    if (t != t)
        return 0;
    int64_t s = to_i64(t) % 16;
    return (int)(s < 0 ? s + 16 : s);
}

/* -1 where sector_slow must decide */
AINLINE int32_t sector_fast(double ru, double rv)
{
    const double T1 = 0.41421356237309503, T3 = 2.4142135623730949, eps = 1e-12;
    double ax = fabs(ru), ay = fabs(rv);
    double t1 = ax * T1, t3 = ax * T3;
    /* (near the axes too: there numpy's own rounding of atan2 + pi decides) */
    int32_t fast = (ay > eps * ax) & (ax > eps * ay) & (ax <= DBL_MAX) & (ay <= DBL_MAX) &
                   (fabs(ay - t1) > eps * ax) & (fabs(ay - ax) > eps * ax) &
                   (fabs(ay - t3) > eps * t3);
    int32_t j = (int32_t)(ay > t1) + (int32_t)(ay > ax) + (int32_t)(ay > t3);
    int32_t up = rv > 0, right = ru > 0;
    /* (ru > 0, rv > 0): 8 + j; (ru < 0, rv > 0): 15 - j; (ru > 0, rv < 0): 7 - j; else j */
    int32_t k = up ? (right ? 8 + j : 15 - j) : (right ? 7 - j : j);
    return fast ? k : -1;
}

/* The Gram matrix G = Z^T Z of the (nu, 6) weighted design rows z (six rows of stride ld),
 * every entry summed over the samples in order, one rounding per product and one per sum
 * (the copies without FMA). */
static void gram_seq(const double *z, int64_t ld, int64_t nu, double G[6][6])
{
    double acc[6][6];
    memset(acc, 0, sizeof acc);
    for (int64_t k = 0; k < nu; k++) {
        double v[6];
        for (int i = 0; i < 6; i++)
            v[i] = z[i * ld + k];
        for (int i = 0; i < 6; i++)
            for (int j = i; j < 6; j++)
                acc[i][j] += v[i] * v[j];
    }
    for (int i = 0; i < 6; i++)
        for (int j = i; j < 6; j++)
            G[i][j] = acc[i][j];
}

#ifdef HAVE_X86_DISPATCH
/* The same with a fused multiply-add per sample (s = fma(z_i, z_j, s), in sample order): what
 * numpy's matmul (OpenBLAS syrk) computes on x86 with FMA, for up to 512 samples bit for bit
 * (beyond, OpenBLAS splits the sum into blocks). */
__attribute__((target("avx2,fma"))) static inline void gram_fma(const double *z, int64_t ld,
                                                                int64_t nu, double G[6][6])
{
    __m256d a0l = _mm256_setzero_pd(), a0h = a0l, a1l = a0l, a1h = a0l, a2l = a0l, a2h = a0l,
            a3l = a0l, a3h = a0l, a4l = a0l, a4h = a0l, a5l = a0l, a5h = a0l;
    const double *z0 = z, *z1 = z + ld, *z2 = z + 2 * ld, *z3 = z + 3 * ld, *z4 = z + 4 * ld,
                 *z5 = z + 5 * ld;
    for (int64_t k = 0; k < nu; k++) {
        __m256d lo = _mm256_set_pd(z3[k], z2[k], z1[k], z0[k]);
        __m256d hi = _mm256_set_pd(0.0, 0.0, z5[k], z4[k]);
        __m256d b;
        b = _mm256_broadcast_sd(z0 + k);
        a0l = _mm256_fmadd_pd(b, lo, a0l); a0h = _mm256_fmadd_pd(b, hi, a0h);
        b = _mm256_broadcast_sd(z1 + k);
        a1l = _mm256_fmadd_pd(b, lo, a1l); a1h = _mm256_fmadd_pd(b, hi, a1h);
        b = _mm256_broadcast_sd(z2 + k);
        a2l = _mm256_fmadd_pd(b, lo, a2l); a2h = _mm256_fmadd_pd(b, hi, a2h);
        b = _mm256_broadcast_sd(z3 + k);
        a3l = _mm256_fmadd_pd(b, lo, a3l); a3h = _mm256_fmadd_pd(b, hi, a3h);
        b = _mm256_broadcast_sd(z4 + k);
        a4l = _mm256_fmadd_pd(b, lo, a4l); a4h = _mm256_fmadd_pd(b, hi, a4h);
        b = _mm256_broadcast_sd(z5 + k);
        a5l = _mm256_fmadd_pd(b, lo, a5l); a5h = _mm256_fmadd_pd(b, hi, a5h);
    }
    double r[6][8];
    _mm256_storeu_pd(r[0], a0l); _mm256_storeu_pd(r[0] + 4, a0h);
    _mm256_storeu_pd(r[1], a1l); _mm256_storeu_pd(r[1] + 4, a1h);
    _mm256_storeu_pd(r[2], a2l); _mm256_storeu_pd(r[2] + 4, a2h);
    _mm256_storeu_pd(r[3], a3l); _mm256_storeu_pd(r[3] + 4, a3h);
    _mm256_storeu_pd(r[4], a4l); _mm256_storeu_pd(r[4] + 4, a4h);
    _mm256_storeu_pd(r[5], a5l); _mm256_storeu_pd(r[5] + 4, a5h);
    for (int i = 0; i < 6; i++)
        for (int j = i; j < 6; j++)
            G[i][j] = r[i][j];
}
#endif

/* ------------------------------------------------------------------------------------------ */
/* one dual-conic pass of one conic                                                            */
/* ------------------------------------------------------------------------------------------ */

typedef struct {
    const void *img;
    int64_t dtype, h, w;
    double band, cos_max;
} image_t;

/* _band_samples_numpy + dual_conic_pass (with fit_dual_conics) + ellipse_from_conic for conic c */
AINLINE void refine_one(const image_t *im, const box_t *bx, work_t *W, double pol, double c0,
                        double c1, double ax0, double ax1, double *out_conic, double *out_center,
                        double *out_axes, double *out_residual, double *out_contrast,
                        int64_t *out_nedge, int fma_gram)
{
    (void)fma_gram;
    const double s = 1.0 / np_max(ax0, 1.0);
    const double cos_max = im->cos_max;
    /* band samples with their gradients */
    int64_t m = (bx->bw && bx->bh)
                    ? scan_box(bx, im->band, W, im->img, im->dtype, im->w, SCAN_REFINE, pol)
                    : 0;
    const int64_t bw = bx->bw;
    const int64_t *RESTRICT kp = W->kp;
    /* contrast (all band samples, in order) and the samples whose gradient is within the
     * angle of the normal */
    double con = 0.0;
    int64_t nu = 0;
    double *RESTRICT px = W->px, *RESTRICT py = W->py, *RESTRICT ua = W->ua,
           *RESTRICT ub = W->ub, *RESTRICT uw = W->uw, *RESTRICT uc = W->uc;
    const double *RESTRICT bgm = W->bgm, *RESTRICT bgp = W->bgp, *RESTRICT bgu = W->bgu,
                 *RESTRICT bgv = W->bgv;
    const double u0 = (double)bx->u0, v0 = (double)bx->v0;
    for (int64_t j = 0; j < m; j++) {
        int64_t q = KP_Q(kp[j]), r = KP_R(kp[j]), o = r * bw + q;
        double gp = bgp[o], gm = bgm[o];
        con += gp;
        px[nu] = u0 + (double)q;
        py[nu] = v0 + (double)r;
        ua[nu] = bgu[o]; /* the gradient for now, unit below */
        ub[nu] = bgv[o];
        uw[nu] = gm;
        nu += (gp > cos_max * gm) & (gm > 0);
    }
    *out_contrast = con / np_max(perimeter(ax0, ax1), 1e-9);
    *out_nedge = nu;
    /* fit_dual_conics: weighted design rows [a^2, ab, b^2, ac, bc | -c^2] and their Gram
     * matrix */
    const int64_t ld = W->ld;
    double *RESTRICT z0 = W->z, *RESTRICT z1 = z0 + ld, *RESTRICT z2 = z1 + ld,
           *RESTRICT z3 = z2 + ld, *RESTRICT z4 = z3 + ld, *RESTRICT z5 = z4 + ld;
    IVDEP
    for (int64_t j = 0; j < nu; j++) {
        double gmag = uw[j];
        double a = ua[j] / gmag, b = ub[j] / gmag;
        double wgt = gmag * gmag;
        double x = (px[j] - c0) * s, y = (py[j] - c1) * s;
        double cc = -(a * x + b * y);
        double rw = sqrt(wgt);
        ua[j] = a;
        ub[j] = b;
        uw[j] = wgt;
        uc[j] = cc;
        z0[j] = rw * a * a;
        z1[j] = rw * a * b;
        z2[j] = rw * b * b;
        z3[j] = rw * a * cc;
        z4[j] = rw * b * cc;
        z5[j] = -rw * cc * cc;
    }
    double G[6][6];
#ifdef HAVE_X86_DISPATCH
    if (fma_gram)
        gram_fma(W->z, ld, nu, G);
    else
#endif
        gram_seq(W->z, ld, nu, G);
    int ok = nu >= 5;
    for (int i = 0; i < 5; i++)
        ok = ok && G[i][i] > 0;
    double Nm[5][5], LU[5][5], bv[5];
    int piv[5];
    for (int i = 0; i < 5; i++) {
        for (int j = 0; j < 5; j++)
            Nm[i][j] = i <= j ? G[i][j] : G[j][i];
        bv[i] = G[i][5];
    }
    if (ok) {
        memcpy(LU, Nm, sizeof LU);
        ok = lu_factor(5, LU, piv) && cond_ok(Nm, LU, piv);
    }
    double Cp[9], Cs[9], Cinv[9], ell[5];
    double A = 0, B = 0, Cc = 0, D = 0, E = 0;
    if (ok) {
        lu_solve(5, LU, piv, bv);
        A = bv[0]; B = bv[1]; Cc = bv[2]; D = bv[3]; E = bv[4];
        Cs[0] = A; Cs[1] = B / 2; Cs[2] = D / 2;
        Cs[3] = B / 2; Cs[4] = Cc; Cs[5] = E / 2;
        Cs[6] = D / 2; Cs[7] = E / 2; Cs[8] = 1.0;
        ok = inv3(Cs, Cinv);
    }
    if (ok) { /* back to pixels: C = T^T inv(C*') T, normalised */
        double T[9] = {s, 0.0, -s * c0, 0.0, s, -s * c1, 0.0, 0.0, 1.0};
        double Tt[9] = {T[0], T[3], T[6], T[1], T[4], T[7], T[2], T[5], T[8]};
        double M1[9], M2[9];
        matmul3(Tt, Cinv, M1);
        matmul3(M1, T, M2);
        normalize_conic(M2, Cp);
        ellipse_from_conic_a(Cp, ell, 0);
    } else {
        for (int i = 0; i < 9; i++)
            Cp[i] = NAN;
        for (int i = 0; i < 5; i++)
            ell[i] = NAN;
    }
    memcpy(out_conic, Cp, sizeof Cp);
    out_center[0] = ell[0];
    out_center[1] = ell[1];
    out_axes[0] = ell[2];
    out_axes[1] = ell[3];
    /* residual: per-sector weighted mean distance of the sample lines to the parallel
     * tangents of the fit (fit_dual_conics' dist, 0 where not finite) */
    double *RESTRICT dd = W->z; /* (the design rows are no longer needed) */
    if (ok) {
        const double hD = D / 2, hE = E / 2;
        IVDEP
        for (int64_t j = 0; j < nu; j++) {
            double a = ua[j], b = ub[j];
            double qb = hD * a + hE * b;
            double qc = (A * a * a + B * a * b) + Cc * b * b;
            double disc = sqrt(qb * qb - qc);
            double d1 = (-qb + disc) - uc[j], d2 = (-qb - disc) - uc[j];
            double dist = (fabs(d1) < fabs(d2) ? d1 : d2) / s;
            dd[j] = fabs(dist) <= DBL_MAX ? dist : 0.0;
        }
    } else {
        for (int64_t j = 0; j < nu; j++)
            dd[j] = 0.0;
    }
    const double ct0 = isfinite(ell[0]) ? ell[0] : c0;
    const double ct1 = isfinite(ell[1]) ? ell[1] : c1;
    double sw[16], sd[16];
    memset(sw, 0, sizeof sw);
    memset(sd, 0, sizeof sd);
    int32_t *RESTRICT sec = W->sec;
    IVDEP
    for (int64_t j = 0; j < nu; j++)
        sec[j] = sector_fast(px[j] - ct0, py[j] - ct1);
    for (int64_t j = 0; j < nu; j++) { /* (bincount: in sample order) */
        int k = sec[j] >= 0 ? sec[j] : sector_slow(px[j] - ct0, py[j] - ct1);
        sw[k] += uw[j];
        sd[k] += uw[j] * dd[j];
    }
    double lane[4] = {0, 0, 0, 0};
    int nb = 0;
    for (int k = 0; k < 16; k++) {
        double md = sw[k] > 0 ? sd[k] / sw[k] : NAN;
        int fin = isfinite(md);
        nb += fin;
        double v2 = fin ? md : 0.0;
        lane[k & 3] += v2 * v2; /* (numpy's "@ ones(16)": 4 lanes, (l0 + l2) + (l1 + l3)) */
    }
    double sum = (lane[0] + lane[2]) + (lane[1] + lane[3]);
    *out_residual = nb >= 8 ? sqrt(sum / (nb > 1 ? nb : 1)) : NAN;
}

/* boxes of all conics; returns their pixel count, the largest box and the widest */
static int64_t all_boxes(const image_t *im, int64_t n, const double *conic, box_t *boxes,
                         double *ell, int64_t *most, int64_t *widest)
{
    int64_t total = 0;
    *most = *widest = 0;
    for (int64_t c = 0; c < n; c++) {
        band_box(im->h, im->w, conic + 9 * c, im->band, &boxes[c], ell ? ell + 5 * c : NULL);
        int64_t cnt = boxes[c].bw * boxes[c].bh;
        total += cnt;
        if (cnt > *most) *most = cnt;
        if (boxes[c].bw > *widest) *widest = boxes[c].bw;
    }
    return total;
}

#define REFINE_ARGS                                                                           \
    const image_t *im, int64_t n, const box_t *boxes, work_t *W, const double *center,       \
        const double *axes, const double *polarity, double *out_conic, double *out_center,    \
        double *out_axes, double *out_residual, double *out_contrast, int64_t *out_nedge
#define REFINE_CALL                                                                           \
    im, n, boxes, W, center, axes, polarity, out_conic, out_center, out_axes, out_residual,  \
        out_contrast, out_nedge

AINLINE void refine_impl(REFINE_ARGS, int fma_gram)
{
    for (int64_t c = 0; c < n; c++)
        refine_one(im, &boxes[c], W, polarity[c], center[2 * c], center[2 * c + 1],
                   axes[2 * c], axes[2 * c + 1], out_conic + 9 * c, out_center + 2 * c,
                   out_axes + 2 * c, out_residual + c, out_contrast + c, out_nedge + c, fma_gram);
}

#define ENUM_ARGS                                                                             \
    const image_t *im, int64_t n, const box_t *boxes, work_t *W, int64_t cap, int64_t *grp,   \
        double *xy, int64_t *pix, double *val, double *grad, double *dist, double *normal
#define ENUM_CALL im, n, boxes, W, cap, grp, xy, pix, val, grad, dist, normal

AINLINE int64_t enum_impl(ENUM_ARGS)
{
    const int64_t w = im->w, dtype = im->dtype;
    const int want_grad = grad != NULL;
    int64_t S = 0;
    for (int64_t c = 0; c < n; c++) {
        const box_t *bx = &boxes[c];
        if (bx->bw == 0 || bx->bh == 0)
            continue;
        int64_t m = scan_box(bx, im->band, W, im->img, dtype, w,
                             want_grad ? SCAN_GRADIENT : SCAN_GEOMETRY, 0.0);
        if (S + m > cap)
            return -2;
        const int64_t bw = bx->bw;
        for (int64_t j = 0; j < m; j++) {
            int64_t q = KP_Q(W->kp[j]), r = KP_R(W->kp[j]), ob = r * bw + q;
            int64_t u = bx->u0 + q, v = bx->v0 + r, i = v * w + u, o = S + j;
            if (grp) grp[o] = c;
            if (xy) { xy[2 * o] = (double)u; xy[2 * o + 1] = (double)v; }
            if (pix) pix[o] = i;
            if (val)
                val[o] = dtype == 1 ? (double)((const uint8_t *)im->img)[i]
                         : dtype == 4 ? (double)((const float *)im->img)[i]
                                      : ((const double *)im->img)[i];
            if (want_grad) { grad[2 * o] = W->bgu[ob]; grad[2 * o + 1] = W->bgv[ob]; }
            if (dist) dist[o] = W->bd[ob];
            if (normal) {
                double gmx = np_max(W->bg[ob], 1e-300);
                normal[2 * o] = W->bx[ob] / gmx;
                normal[2 * o + 1] = W->by[ob] / gmx;
            }
        }
        S += m;
    }
    return S;
}

/* ------------------------------------------------------------------------------------------ */
/* compiled copies (baseline; AVX2 on x86) and run-time dispatch. The copies perform the     */
/* same IEEE operations in the same order (no FMA: -ffp-contract=off, and "avx2" does not    */
/* enable it), so their results are identical bit for bit.                                   */
/* ------------------------------------------------------------------------------------------ */

static void refine_base(REFINE_ARGS) { refine_impl(REFINE_CALL, 0); }
static int64_t enum_base(ENUM_ARGS) { return enum_impl(ENUM_CALL); }

#ifdef HAVE_X86_DISPATCH
__attribute__((target("avx2,fma"))) static void refine_avx2(REFINE_ARGS)
{
    refine_impl(REFINE_CALL, 1);
}
__attribute__((target("avx2,fma"))) static int64_t enum_avx2(ENUM_ARGS)
{
    return enum_impl(ENUM_CALL);
}
#endif

/* the copy that isa selects: 0 the best the CPU has, 1 the baseline, 2 AVX2 if the CPU has
 * it. Returns 1 (baseline) or 2 (AVX2). */
int64_t runecal_bandfit_isa(int64_t isa)
{
#ifdef HAVE_X86_DISPATCH
    if (isa != 1) {
        __builtin_cpu_init();
        if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
            return 2;
    }
#endif
    (void)isa;
    return 1;
}

/* One pass of refine_dual_conic's loop for n conics. In: the image (dtype
 * 1 uint8, 4 float32, 8 float64; h x w, C order), the current conics (n, 3, 3), centres
 * (n, 2), axes (n, 2), polarity (n,) as float, the band half-width and
 * cos(max_gradient_angle_deg). Out: the fitted conics (NaN where the fit failed), their
 * ellipse_from_conic centres and axes, residual, contrast and n_edge. Returns the number of
 * box pixels of all conics (0: _band_samples returns None; nothing is written then), -1 for
 * an unsupported image type, -3 when out of memory. */
int64_t runecal_bandfit_refine(const void *img, int64_t dtype, int64_t h, int64_t w, int64_t n,
                               const double *conic, const double *center, const double *axes,
                               const double *polarity, double band, double cos_max,
                               double *out_conic, double *out_center, double *out_axes,
                               double *out_residual, double *out_contrast, int64_t *out_nedge,
                               int64_t isa)
{
    if (!dtype_ok(dtype))
        return -1;
    if (n <= 0)
        return 0;
    (void)isa;
    image_t imv = {img, dtype, h, w, band, cos_max}, *im = &imv;
    box_t *boxes = (box_t *)malloc((size_t)n * sizeof(box_t));
    if (!boxes)
        return -3;
    int64_t most, widest;
    int64_t total = all_boxes(im, n, conic, boxes, NULL, &most, &widest);
    if (total == 0) {
        free(boxes);
        return 0;
    }
    work_t Wv, *W = &Wv;
    if (!work_alloc(W, most)) {
        free(boxes);
        return -3;
    }
#ifdef HAVE_X86_DISPATCH
    if (runecal_bandfit_isa(isa) == 2)
        refine_avx2(REFINE_CALL);
    else
#endif
        refine_base(REFINE_CALL);
    free(W->block);
    free(boxes);
    return total;
}

/* The band pixels of _band_samples_numpy. cap < 0: returns the number of box pixels of all
 * conics (an upper bound of the sample count; 0 means _band_samples returns None) and fills
 * ell (n, 5: centre, axes, angle of ellipse_from_conic) if not NULL. cap >= 0: writes the
 * samples (group, xy, flat index, pixel value, gradient, Sampson distance, unit normal; any
 * output may be NULL) and returns their count; -2 if more than cap, -1 for an unsupported
 * image type, -3 when out of memory. */
int64_t runecal_bandfit_enum(const void *img, int64_t dtype, int64_t h, int64_t w, int64_t n,
                             const double *conic, double band, int64_t cap, int64_t *grp,
                             double *xy, int64_t *pix, double *val, double *grad, double *dist,
                             double *normal, double *ell, int64_t isa)
{
    if (!dtype_ok(dtype))
        return -1;
    if (n <= 0)
        return 0;
    (void)isa;
    image_t imv = {img, dtype, h, w, band, 0.0}, *im = &imv;
    box_t *boxes = (box_t *)malloc((size_t)n * sizeof(box_t));
    if (!boxes)
        return -3;
    int64_t most, widest;
    int64_t total = all_boxes(im, n, conic, boxes, ell, &most, &widest);
    if (cap < 0 || total == 0) {
        free(boxes);
        return total;
    }
    work_t Wv, *W = &Wv;
    if (!work_alloc(W, most)) {
        free(boxes);
        return -3;
    }
    int64_t S;
#ifdef HAVE_X86_DISPATCH
    if (runecal_bandfit_isa(isa) == 2)
        S = enum_avx2(ENUM_CALL);
    else
#endif
        S = enum_base(ENUM_CALL);
    free(W->block);
    free(boxes);
    return S;
}

/* With out_conic: normalised conics (conics.normalize_conic, out_conic (n, 3, 3)) and their
 * ellipses (conics.ellipse_from_conic of those: out_ell (n, 5) centre, semi-axes, angle), as
 * runecal.detect.dots.Ellipses.from_conics derives them. Without (NULL): the ellipses
 * of the conics as given (ellipse_from_conic(conic)). */
int64_t runecal_bandfit_ellipses(int64_t n, const double *conic, double *out_conic,
                                 double *out_ell)
{
    for (int64_t c = 0; c < n; c++) {
        double C[9];
        if (out_conic) {
            normalize_conic(conic + 9 * c, C);
            memcpy(out_conic + 9 * c, C, sizeof C);
        } else {
            memcpy(C, conic + 9 * c, sizeof C);
        }
        ellipse_from_conic(C, out_ell + 5 * c);
    }
    return 0;
}

int64_t runecal_bandfit_abi(void) { return BANDFIT_ABI_VERSION; }

#include "module.h"

RUNECAL_KERNEL_MODULE(_bandfit, "Compiled dual-conic pass of runecal.detect.s03_dualconic (called through ctypes).")
