/*
 * Compiled kernel of runecal.detect.s04_edgemodel.fit_edge_model (the blurred filled-ellipse
 * Gauss-Newton fit, see its docstring). The algorithm, its constants and its order of
 * operations are those of the numpy reference ``_fit_edge_model_numpy`` in s04_edgemodel.py; read
 * that first. Differences of implementation only:
 *
 *   - the samples of each dot are its contiguous range of the (sorted) ``group`` array
 *     instead of a zero-padded (n, m) row;
 *   - the neighbour pairs (``_dup_pairs``) come from a hash table instead of a sort, the
 *     nested test (``_nested``) from a sweep over the centres sorted by u instead of a k-d
 *     tree (same pairs, same order of summation);
 *   - sums are sequential or 4-lane (numpy: pairwise; BLAS for the normal equations), the
 *     10x10 solve is an unblocked LU with partial pivoting (numpy: LAPACK), exp is Cephes'
 *     (vexp: within 2 ulp of libm; numpy has its own SIMD exp) and ndtr is scipy's (Cephes)
 *     with its exp(-x^2) taken from the model's exp(-z^2/2) (ndtr_e). Results agree to
 *     rounding: ~1e-12 px on the centres of real images.
 *
 * Speed: the per-sample loops are written to be vectorised by the compiler (no calls, selects
 * instead of branches), the Gram matrix uses explicit 4-lane vectors. On x86 the whole
 * kernel is compiled three times, for the baseline ISA, AVX2 and AVX-512 (GCC), and the best
 * copy the CPU can run is used. All copies perform the same IEEE operations in the same order
 * (no FMA: built with -ffp-contract=off), so their results are identical bit for bit
 * (tests/detect/test_edgefit_native.py checks it). -fno-math-errno and -fno-trapping-math
 * (setup.py) let sqrt and the selects vectorise; they change no result.
 *
 * Python owner: runecal.detect.s04_edgemodel (fit_edge_model), through the ctypes wrapper
 * runecal/_native/edgefit.py (library EDGEFIT of runecal/_native/loader.py):
 * ``runecal_edgefit`` takes raw pointers. C99 plus GCC/clang vector extensions and target
 * attributes where available (plain scalar C otherwise). No -ffast-math: NaN tests must work.
 * The Python module part at the end (module.h) exists only so that setuptools builds this file
 * as an extension module; it has no methods.
 */

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define NP 10 /* unknowns per dot, _NP */
#define NK 11 /* Jacobian rows + residual row */

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
#ifndef M_SQRT1_2
#define M_SQRT1_2 0.70710678118654752440
#endif

#define EDGEFIT_ABI_VERSION 4

#if defined(__GNUC__) || defined(__clang__)
#define AINLINE static inline __attribute__((always_inline))
#define RESTRICT __restrict__
#ifndef EDGEFIT_PLAIN_C /* (define it to build the portable C path with GCC, for testing) */
#define HAVE_VECTOR_EXT 1
#endif
#else
#define AINLINE static inline
#define RESTRICT
#endif

/* elementwise loops over samples: no loop-carried dependence (the per-sample arrays never
 * overlap), so let the compiler vectorise without run-time alias checks */
#if defined(__clang__)
#define IVDEP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define IVDEP _Pragma("GCC ivdep")
#else
#define IVDEP
#endif

#if defined(HAVE_VECTOR_EXT) && (defined(__x86_64__) || defined(__i386__))
#define HAVE_X86_DISPATCH 1
#endif

/* numpy's maximum / minimum: NaN in either argument gives NaN */
AINLINE double np_max(double a, double b) { return (a >= b || a != a) ? a : b; }
AINLINE double np_min(double a, double b) { return (a <= b || a != a) ? a : b; }

/* ------------------------------------------------------------------------------------------ */
/* The unit normal CDF: scipy.special.ndtr (Cephes ndtr, erf, erfc: same coefficients and    */
/* branches) with its exp(-x^2) taken from the caller's exp(-z^2 / 2), the Gaussian factor   */
/* the model needs anyway (their arguments differ by rounding only: ~1e-15 relative in the   */
/* tails). With libm's own exp(-x^2) this is scipy's ndtr bit for bit.                         */
/* ------------------------------------------------------------------------------------------ */

static const double ndtr_P[] = {2.46196981473530512524E-10, 5.64189564831068821977E-1,
                                7.46321056442269912687E0,   4.86371970985681366614E1,
                                1.96520832956077098242E2,   5.26445194995477358631E2,
                                9.34528527171957607540E2,   1.02755188689515710272E3,
                                5.57535335369399327526E2};
static const double ndtr_Q[] = {1.32281951154744992508E1, 8.67072140885989742329E1,
                                3.54937778887819891062E2, 9.75708501743205489753E2,
                                1.82390916687909736289E3, 2.24633760818710981792E3,
                                1.65666309194161350182E3, 5.57535340817727675546E2};
static const double ndtr_R[] = {5.64189583547755073984E-1, 1.27536670759978104416E0,
                                5.01905042251180477414E0,  6.16021097993053585195E0,
                                7.40974269950448939160E0,  2.97886665372100240670E0};
static const double ndtr_S[] = {2.26052863220117276590E0, 9.39603524938001434673E0,
                                1.20489539808096656605E1, 1.70814450747565897222E1,
                                9.60896809063285878198E0, 3.36907645100081516050E0};
static const double ndtr_T[] = {9.60497373987051638749E0, 9.00260197203842689217E1,
                                2.23200534594684319226E3, 7.00332514112805075473E3,
                                5.55923013010394962768E4};
static const double ndtr_U[] = {3.35617141647503099647E1, 5.21357949780152679795E2,
                                4.59432382970980127987E3, 2.26290000613890934246E4,
                                4.92673942608635921086E4};

AINLINE double polevl(double x, const double *c, int deg) {
    double a = c[0];
    for (int i = 1; i <= deg; i++) a = a * x + c[i];
    return a;
}
AINLINE double p1evl(double x, const double *c, int deg) {
    double a = x + c[0];
    for (int i = 1; i < deg; i++) a = a * x + c[i];
    return a;
}

/* ndtr(z) given e = exp(-0.5 * z * z): the reference (branches as Cephes) */
AINLINE double ndtr_e(double z, double e) {
    if (z != z) return z;
    double x = z * M_SQRT1_2, ax = fabs(x);
    if (ax < 1.0) {
        double x2 = x * x;
        return 0.5 + 0.5 * (x * polevl(x2, ndtr_T, 4) / p1evl(x2, ndtr_U, 5));
    }
    double p, q;
    if (ax < 8.0) {
        p = polevl(ax, ndtr_P, 8);
        q = p1evl(ax, ndtr_Q, 8);
    } else {
        p = polevl(ax, ndtr_R, 5);
        q = p1evl(ax, ndtr_S, 6);
    }
    double y = e == 0.0 ? 0.0 : 0.5 * ((e * p) / q); /* 0.5 erfc(|x|); 0 on underflow */
    return x > 0 ? 1.0 - y : y;
}

/* The same without branches (both rational functions, then selects), for vector loops; equal
 * to ndtr_e bit for bit where |z| / sqrt(2) < 8 (the caller redoes the others with ndtr_e). */
AINLINE double ndtr_v(double z, double e) {
    double x = z * M_SQRT1_2, ax = fabs(x);
    int small = ax < 1.0;
    double x2 = x * x;
    double xs = small ? x2 : 0.0;
    double n1 = x * polevl(xs, ndtr_T, 4), d1 = p1evl(xs, ndtr_U, 5);
    double axc = small ? 1.0 : (ax < 8.0 ? ax : 8.0);
    double n2 = e * polevl(axc, ndtr_P, 8), d2 = p1evl(axc, ndtr_Q, 8);
    double y = (small ? n1 : n2) / (small ? d1 : d2);
    double ys = 0.5 + 0.5 * y;
    double yl = e == 0.0 ? 0.0 : 0.5 * y;
    yl = x > 0 ? 1.0 - yl : yl;
    double r = small ? ys : yl;
    return z != z ? z : r;
}

/* ------------------------------------------------------------------------------------------ */
/* Gram matrix G = K K^T of the (11, m) block (rows of stride ld, zero-padded to a multiple  */
/* of 4). Lane l of entry (i, j) sums the samples k = l mod 4 in order, then the lanes are    */
/* added as (l0 + l1) + (l2 + l3): the same in every build. Only the upper triangle without   */
/* [10][10] is written.                                                                        */
/* ------------------------------------------------------------------------------------------ */

#ifdef HAVE_VECTOR_EXT
typedef double v4d __attribute__((vector_size(32)));

/* (macros, not functions: a 32-byte vector argument would change the baseline ABI) */
#define LD4(dst, p) memcpy(&(dst), (p), sizeof(v4d))
#define HSUM4(v) (((v)[0] + (v)[1]) + ((v)[2] + (v)[3]))

#define V4Z ((v4d){0.0, 0.0, 0.0, 0.0})

/* rows i..i+2 against rows j..j+2 (all 9 pairs) */
AINLINE void gram33(const double *K, int64_t ld, int64_t m4, int i, int j, double G[NK][NK]) {
    const double *a0 = K + i * ld, *a1 = a0 + ld, *a2 = a1 + ld;
    const double *b0 = K + j * ld, *b1 = b0 + ld, *b2 = b1 + ld;
    v4d s00 = V4Z, s01 = V4Z, s02 = V4Z, s10 = V4Z, s11 = V4Z, s12 = V4Z, s20 = V4Z, s21 = V4Z,
        s22 = V4Z;
    for (int64_t k = 0; k < m4; k += 4) {
        v4d x0, x1, x2, y0, y1, y2;
        LD4(x0, a0 + k); LD4(x1, a1 + k); LD4(x2, a2 + k);
        LD4(y0, b0 + k); LD4(y1, b1 + k); LD4(y2, b2 + k);
        s00 += x0 * y0; s01 += x0 * y1; s02 += x0 * y2;
        s10 += x1 * y0; s11 += x1 * y1; s12 += x1 * y2;
        s20 += x2 * y0; s21 += x2 * y1; s22 += x2 * y2;
    }
    G[i][j] = HSUM4(s00); G[i][j + 1] = HSUM4(s01); G[i][j + 2] = HSUM4(s02);
    G[i + 1][j] = HSUM4(s10); G[i + 1][j + 1] = HSUM4(s11); G[i + 1][j + 2] = HSUM4(s12);
    G[i + 2][j] = HSUM4(s20); G[i + 2][j + 1] = HSUM4(s21); G[i + 2][j + 2] = HSUM4(s22);
}

/* rows i..i+2 against themselves (upper triangle) */
AINLINE void gram3d(const double *K, int64_t ld, int64_t m4, int i, double G[NK][NK]) {
    const double *a0 = K + i * ld, *a1 = a0 + ld, *a2 = a1 + ld;
    v4d s00 = V4Z, s01 = V4Z, s02 = V4Z, s11 = V4Z, s12 = V4Z, s22 = V4Z;
    for (int64_t k = 0; k < m4; k += 4) {
        v4d x0, x1, x2;
        LD4(x0, a0 + k); LD4(x1, a1 + k); LD4(x2, a2 + k);
        s00 += x0 * x0; s01 += x0 * x1; s02 += x0 * x2;
        s11 += x1 * x1; s12 += x1 * x2; s22 += x2 * x2;
    }
    G[i][i] = HSUM4(s00); G[i][i + 1] = HSUM4(s01); G[i][i + 2] = HSUM4(s02);
    G[i + 1][i + 1] = HSUM4(s11); G[i + 1][i + 2] = HSUM4(s12); G[i + 2][i + 2] = HSUM4(s22);
}

/* rows i..i+2 against rows 9, 10 */
AINLINE void gram32(const double *K, int64_t ld, int64_t m4, int i, double G[NK][NK]) {
    const double *a0 = K + i * ld, *a1 = a0 + ld, *a2 = a1 + ld;
    const double *b0 = K + 9 * ld, *b1 = b0 + ld;
    v4d s00 = V4Z, s01 = V4Z, s10 = V4Z, s11 = V4Z, s20 = V4Z, s21 = V4Z;
    for (int64_t k = 0; k < m4; k += 4) {
        v4d x0, x1, x2, y0, y1;
        LD4(x0, a0 + k); LD4(x1, a1 + k); LD4(x2, a2 + k);
        LD4(y0, b0 + k); LD4(y1, b1 + k);
        s00 += x0 * y0; s01 += x0 * y1;
        s10 += x1 * y0; s11 += x1 * y1;
        s20 += x2 * y0; s21 += x2 * y1;
    }
    G[i][9] = HSUM4(s00); G[i][10] = HSUM4(s01);
    G[i + 1][9] = HSUM4(s10); G[i + 1][10] = HSUM4(s11);
    G[i + 2][9] = HSUM4(s20); G[i + 2][10] = HSUM4(s21);
}

AINLINE void gram(const double *K, int64_t ld, int64_t m4, double G[NK][NK]) {
    /* row blocks {0,1,2} {3,4,5} {6,7,8} {9,10} */
    gram3d(K, ld, m4, 0, G);
    gram33(K, ld, m4, 0, 3, G);
    gram33(K, ld, m4, 0, 6, G);
    gram32(K, ld, m4, 0, G);
    gram3d(K, ld, m4, 3, G);
    gram33(K, ld, m4, 3, 6, G);
    gram32(K, ld, m4, 3, G);
    gram3d(K, ld, m4, 6, G);
    gram32(K, ld, m4, 6, G);
    { /* [9][9], [9][10] */
        const double *a0 = K + 9 * ld, *a1 = a0 + ld;
        v4d s00 = V4Z, s01 = V4Z;
        for (int64_t k = 0; k < m4; k += 4) {
            v4d x0, x1;
            LD4(x0, a0 + k); LD4(x1, a1 + k);
            s00 += x0 * x0; s01 += x0 * x1;
        }
        G[9][9] = HSUM4(s00); G[9][10] = HSUM4(s01);
    }
}
#else
AINLINE void gram(const double *K, int64_t ld, int64_t m4, double G[NK][NK]) {
    for (int i = 0; i < NK; i++)
        for (int j = i; j < NK; j++) {
            if (i == NK - 1) continue;
            const double *a = K + (int64_t)i * ld, *b = K + (int64_t)j * ld;
            double s[4] = {0.0, 0.0, 0.0, 0.0};
            for (int64_t k = 0; k < m4; k += 4)
                for (int l = 0; l < 4; l++) s[l] += a[k + l] * b[k + l];
            G[i][j] = (s[0] + s[1]) + (s[2] + s[3]);
        }
}
#endif

/* LU with partial pivoting (as LAPACK getrf/getrs: first largest pivot, same elimination and
 * substitution order) of the 10x10 system H x = g; returns 0 when a pivot is zero or not
 * finite. H (rows of LDU) is overwritten. */
#define LDU 10
AINLINE int solve10(double H[NP][LDU], const double *g, double *x) {
    int piv[NP];
    double b[NP];
    for (int j = 0; j < NP; j++) {
        int p = j;
        double best = fabs(H[j][j]);
        for (int i = j + 1; i < NP; i++) {
            double v = fabs(H[i][j]);
            if (v > best) { best = v; p = i; }
        }
        piv[j] = p;
        if (!(best > 0.0) || !isfinite(best)) return 0;
        if (p != j)
            for (int c = 0; c < NP; c++) { double t = H[j][c]; H[j][c] = H[p][c]; H[p][c] = t; }
        double inv = 1.0 / H[j][j];
        for (int i = j + 1; i < NP; i++) {
            double l = H[i][j] * inv;
            H[i][j] = l;
            for (int c = j + 1; c < NP; c++) H[i][c] -= l * H[j][c];
        }
    }
    for (int i = 0; i < NP; i++) b[i] = g[i];
    for (int j = 0; j < NP; j++)
        if (piv[j] != j) { double t = b[j]; b[j] = b[piv[j]]; b[piv[j]] = t; }
    for (int i = 1; i < NP; i++) /* L y = b, unit diagonal */
        for (int c = 0; c < i; c++) b[i] -= H[i][c] * b[c];
    for (int i = NP - 1; i >= 0; i--) { /* U x = y */
        for (int c = i + 1; c < NP; c++) b[i] -= H[i][c] * b[c];
        b[i] /= H[i][i];
    }
    for (int i = 0; i < NP; i++) x[i] = b[i];
    return 1;
}

/* ------------------------------------------------------------------------------------------ */
/* Workspace: one caller-owned block (kept between calls, so that its pages are not faulted  */
/* in again for every image); the only allocation here is the neighbour-source list.         */
/* ------------------------------------------------------------------------------------------ */

#define NSMP 11 /* per-sample double arrays, see smp_t */

static int64_t hash_cap(int64_t S) {
    int64_t cap = 16;
    while (cap < 2 * S) cap <<= 1;
    return cap;
}

static int64_t al64(int64_t b) { return (b + 63) & ~(int64_t)63; }

typedef struct {
    double *smp;                   /* NSMP * (S + 4) */
    double *K;                     /* NK * (mmax + 4), at most NK * (S + 4) */
    int64_t *start, *act, *rstart; /* n + 1, n, n + 1 */
    int64_t *nb_ptr, *recv;        /* S + 1, S */
    int32_t *tab, *next, *cnt, *dupslot; /* hash_cap(S), S, S, S */
    unsigned char *nest, *keep, *ok; /* n, S, n */
    double *sortbuf;               /* 2 n */
    int64_t cap, ss;               /* hash capacity, stride of the sample arrays */
} work_t;

static int64_t layout(int64_t n, int64_t S, unsigned char *base, work_t *w) {
    int64_t o = 0, cap = hash_cap(S);
    int64_t S1 = S + 4, n1 = n + 1;
#define TAKE(field, type, count)                                                              \
    do {                                                                                      \
        if (w) w->field = (type *)(base + o);                                                 \
        o = al64(o + (int64_t)sizeof(type) * (count));                                        \
    } while (0)
    TAKE(smp, double, NSMP * al64(S1));
    TAKE(K, double, NK * S1);
    TAKE(start, int64_t, n1);
    TAKE(act, int64_t, n1);
    TAKE(rstart, int64_t, n1);
    TAKE(nb_ptr, int64_t, S1);
    TAKE(recv, int64_t, S1);
    TAKE(tab, int32_t, cap);
    TAKE(next, int32_t, S1);
    TAKE(cnt, int32_t, S1);
    TAKE(dupslot, int32_t, S1);
    TAKE(nest, unsigned char, n1);
    TAKE(keep, unsigned char, S1);
    TAKE(ok, unsigned char, n1);
    TAKE(sortbuf, double, 2 * n1);
#undef TAKE
    if (w) {
        w->cap = cap;
        w->ss = al64(S1);
    }
    return o + 64; /* slack for aligning the base */
}

/* Bytes of workspace runecal_edgefit needs for n dots and S samples. */
int64_t runecal_edgefit_worksize(int64_t n, int64_t S) { return layout(n, S, NULL, NULL); }

/* ------------------------------------------------------------------------------------------ */
/* _nested: a candidate whose centre lies inside another's ellipse. The k-d tree pairs within */
/* r = max(a) are replaced by a sweep over the centres sorted by u (finite centres and axes:  */
/* the caller checks).                                                                          */
/* ------------------------------------------------------------------------------------------ */

static int cmp_u(const void *pa, const void *pb) {
    double a = *(const double *)pa, b = *(const double *)pb;
    return (a > b) - (a < b);
}

static void nested(int64_t n, const double *center, const double *axes, double *sortbuf,
                   unsigned char *out) {
    memset(out, 0, (size_t)n);
    if (n < 2) return;
    double r = axes[0];
    for (int64_t i = 1; i < n; i++) r = np_max(r, axes[2 * i]);
    for (int64_t i = 0; i < n; i++) {
        sortbuf[2 * i] = center[2 * i];
        sortbuf[2 * i + 1] = (double)i; /* exact: n < 2^53 */
    }
    qsort(sortbuf, (size_t)n, 2 * sizeof(double), cmp_u);
    for (int64_t p = 0; p < n; p++) {
        int64_t i = (int64_t)sortbuf[2 * p + 1];
        for (int64_t q = p + 1; q < n; q++) {
            int64_t j = (int64_t)sortbuf[2 * q + 1];
            double du = center[2 * j] - center[2 * i];
            if (du > r) break;
            double dv = center[2 * j + 1] - center[2 * i + 1];
            double d = sqrt(du * du + dv * dv);
            if (d <= r && d < np_max(axes[2 * i + 1], axes[2 * j + 1])) out[i] = out[j] = 1;
        }
    }
}

/* ------------------------------------------------------------------------------------------ */
/* _dup_pairs as CSR over the receiving samples. For a pixel seen by the kept samples         */
/* s_0 < ... < s_{L-1}, receiver s_l gets the sources s_{(l+o) % L}, o = 1..L-1, in that      */
/* order (the order in which numpy's bincount sums them). Open-addressing table of chain      */
/* heads; chains in ascending sample order. Fills w->nb_ptr (S + 1), w->recv (the receivers,  */
/* ascending, *nrecv of them) and returns the sources (malloc'd; NULL if out of memory).      */
/* ------------------------------------------------------------------------------------------ */

static int64_t *dup_pairs(int64_t S, const int64_t *pixel, const unsigned char *keep, work_t *w,
                          int64_t *nrecv) {
    int64_t cap = w->cap, ndup = 0;
    uint64_t mask = (uint64_t)cap - 1;
    int shift = 64;
    for (int64_t c = cap; c > 1; c >>= 1) shift--;
    int32_t *tab = w->tab, *next = w->next, *cnt = w->cnt, *dupslot = w->dupslot;
    int64_t *ptr = w->nb_ptr, *recv = w->recv;
    memset(tab, 0xff, (size_t)cap * sizeof *tab); /* -1 */
    memset(cnt, 0, (size_t)S * sizeof *cnt);
    for (int64_t k = S - 1; k >= 0; k--) { /* push-front: the chains end up ascending */
        if (!keep[k]) continue;
        int64_t key = pixel[k];
        uint64_t h = ((uint64_t)key * 0x9E3779B97F4A7C15ULL) >> shift;
        while (tab[h] >= 0 && pixel[tab[h]] != key) h = (h + 1) & mask;
        int32_t old = tab[h];
        next[k] = old;
        tab[h] = (int32_t)k;
        if (old >= 0 && next[old] < 0) dupslot[ndup++] = (int32_t)h; /* second member */
    }
    for (int64_t q = 0; q < ndup; q++) {
        int32_t hd = tab[dupslot[q]], L = 0;
        for (int32_t t = hd; t >= 0; t = next[t]) L++;
        for (int32_t t = hd; t >= 0; t = next[t]) cnt[t] = L - 1;
    }
    int64_t nr = 0;
    ptr[0] = 0;
    for (int64_t k = 0; k < S; k++) {
        ptr[k + 1] = ptr[k] + cnt[k];
        if (cnt[k]) recv[nr++] = k;
    }
    *nrecv = nr;
    int64_t *src = (int64_t *)malloc((size_t)(ptr[S] > 0 ? ptr[S] : 1) * sizeof *src);
    if (!src) return NULL;
    for (int64_t q = 0; q < ndup; q++) {
        int32_t hd = tab[dupslot[q]];
        for (int32_t s = hd; s >= 0; s = next[s]) {
            int64_t o = ptr[s];
            for (int32_t t = next[s]; t >= 0; t = next[t]) src[o++] = t;
            for (int32_t t = hd; t != s; t = next[t]) src[o++] = t;
        }
    }
    return src;
}

/* ------------------------------------------------------------------------------------------ */
/* Sector of the angular residual: floor((atan2(y, x) + pi) * 16 / (2 pi)) % 16, NaN -> 0    */
/* (numpy's cast of NaN on x86, then % 16). sector_fast: by comparisons, -1 within 1e-9       */
/* (relative) of a sector boundary (a multiple of pi / 8), where sector_slow (atan2) decides.  */
/* ------------------------------------------------------------------------------------------ */

AINLINE double sector_fast(double x, double y) {
    const double t1 = 0.41421356237309503, t3 = 2.4142135623730949; /* tan(pi/8), tan(3pi/8) */
    double ax = fabs(x), ay = fabs(y), e = 1e-9 * (ax + ay);
    double a1 = ax * t1, a3 = ax * t3;
    int safe = ay > e && ax > e && fabs(ay - a1) > e && fabs(ay - ax) > e && fabs(ay - a3) > e;
    double j = (ay > a1 ? 1.0 : 0.0) + (ay > ax ? 1.0 : 0.0) + (ay > a3 ? 1.0 : 0.0);
    double sc = x > 0 ? (y > 0 ? 8.0 + j : 7.0 - j) : (y > 0 ? 15.0 - j : j);
    return safe ? sc : -1.0;
}

static int sector_slow(double x, double y) {
    double v = (atan2(y, x) + M_PI) * (16 / (2 * M_PI));
    return (v >= 0.0 && v < 1e18) ? (int)((int64_t)v % 16) : 0;
}

/* ------------------------------------------------------------------------------------------ */
/* per-dot steps                                                                               */
/* ------------------------------------------------------------------------------------------ */

typedef struct { /* per-sample arrays (stride ss) */
    double *DU, *DV, *W, *R, *JD, *OWN;     /* state */
    double *D, *F, *IG, *COV, *DI;          /* this evaluation */
} smp_t;

/* exp(x) (Cephes exp: Pade form on [-ln2/2, ln2/2], 2^n by exponent bits; within 2 ulp of
 * libm, 0 below -745.1, NaN kept): written without branches or calls, for vector loops */
AINLINE double vexp(double x) {
    const double LOG2E = 1.4426950408889634073599, C1 = 6.93145751953125E-1,
                 C2 = 1.42860682030941723212E-6, MAGIC = 6755399441055744.0; /* 1.5 2^52 */
    double xc = x < -745.5 ? -745.5 : x;
    xc = xc > 709.0 ? 709.0 : xc;
    double n = (xc * LOG2E + MAGIC) - MAGIC; /* round to nearest */
    double r = xc - n * C1;
    r = r - n * C2;
    double rr = r * r;
    double px = r * ((1.26177193074810590878E-4 * rr + 3.02994407707441961300E-2) * rr +
                     9.99999999999999999910E-1);
    double qx = ((3.00198505138664455042E-6 * rr + 2.52448340349684104192E-3) * rr +
                 2.27265548208155028766E-1) * rr + 2.00000000000000000009E0;
    double y = 1.0 + 2.0 * (px / (qx - px));
    /* 2^n as 2^na 2^nb, na >= -1022, so that subnormal results come out right */
    double na = n < -1022.0 ? -1022.0 : n, nb = n - na;
    double ta = na + MAGIC, tb = nb + MAGIC, sa, sb;
    uint64_t ua, ub;
    memcpy(&ua, &ta, 8);
    memcpy(&ub, &tb, 8);
    ua = (ua << 52) + ((uint64_t)1023 << 52);
    ub = (ub << 52) + ((uint64_t)1023 << 52);
    memcpy(&sa, &ua, 8);
    memcpy(&sb, &ub, 8);
    return (y * sa) * sb;
}

/* own model terms of dot (t, cx, cy) on samples s0..s1: d, f, 1/g, Phi(z), dI/dd and
 * own = A Phi(z) (the numpy iteration's first block, and the final evaluation's) */
AINLINE void own_terms(const double *t, double cx, double cy, int64_t s0, int64_t s1,
                       const smp_t *a) {
    const double sq2pi = sqrt(2 * M_PI);
    int64_t m = s1 - s0;
    double m00 = t[2], m01 = t[3], m11 = t[4];
    double sg = np_max(t[7], 0.05), A = t[6];
    double msi = -1.0 / sg, dsc = A / (sg * sq2pi);
    double dfb = -1.0 / sqrt(np_max(m00 + m11, 1e-12)); /* d where |M q| <= 1e-12 */
    const double *RESTRICT du = a->DU + s0, *RESTRICT dv = a->DV + s0;
    double *RESTRICT D = a->D + s0, *RESTRICT F = a->F + s0, *RESTRICT IG = a->IG + s0;
    double *RESTRICT COV = a->COV + s0, *RESTRICT DI = a->DI + s0, *RESTRICT OWN = a->OWN + s0;
    int64_t big = 0;
    IVDEP
    for (int64_t j = 0; j < m; j++) {
        double x = du[j] - cx, y = dv[j] - cy;
        double mx = m00 * x + m01 * y;
        double my = m01 * x + m11 * y;
        double f = sqrt(np_max(x * mx + y * my, 0.0));
        double g = sqrt(mx * mx + my * my);
        double ig = 1.0 / np_max(g, 1e-12);
        D[j] = g > 1e-12 ? (f - 1.0) * f * ig : dfb;
        F[j] = f;
        IG[j] = ig;
    }
    IVDEP
    for (int64_t j = 0; j < m; j++) {
        double z = D[j] * msi;
        double e = vexp(-0.5 * z * z);
        double cov = ndtr_v(z, e);
        big |= fabs(z * M_SQRT1_2) >= 8.0;
        COV[j] = cov;
        DI[j] = e * dsc;
        OWN[j] = A * cov;
    }
    if (big) /* |z| >= 8 sqrt(2) (pixels >= 11 sigma from the edge): Cephes' other branch */
        for (int64_t j = 0; j < m; j++) {
            double z = D[j] * msi;
            if (fabs(z * M_SQRT1_2) >= 8.0) {
                double cov = ndtr_e(z, vexp(-0.5 * z * z));
                COV[j] = cov;
                OWN[j] = A * cov;
            }
        }
}

/* residuals of dot t on samples s0..s1 with the neighbours' current ink; returns sum |r| */
AINLINE double residuals(const double *t, int64_t s0, int64_t s1, const double *value,
                         const smp_t *a, int use_nb, const int64_t *recv, int64_t r0, int64_t r1,
                         const int64_t *nb_ptr, const int64_t *nb_src) {
    int64_t m = s1 - s0;
    double t5 = t[5], t8 = t[8], t9 = t[9];
    const double *RESTRICT du = a->DU + s0, *RESTRICT dv = a->DV + s0;
    const double *RESTRICT val = value + s0, *RESTRICT own = a->OWN + s0;
    double *RESTRICT R = a->R + s0;
    IVDEP
    for (int64_t j = 0; j < m; j++) {
        double r = val[j] - (t5 + t8 * du[j] + t9 * dv[j]);
        r += own[j];
        R[j] = r;
    }
    if (use_nb)
        for (int64_t p = r0; p < r1; p++) {
            int64_t k = recv[p];
            double sn = 0.0;
            for (int64_t q = nb_ptr[k]; q < nb_ptr[k + 1]; q++) sn += a->OWN[nb_src[q]];
            R[k - s0] += sn;
        }
    double s[4] = {0.0, 0.0, 0.0, 0.0};
    int64_t j = 0;
    for (; j + 4 <= m; j += 4)
        for (int l = 0; l < 4; l++) s[l] += fabs(R[j + l]);
    for (; j < m; j++) s[0] += fabs(R[j]);
    return (s[0] + s[1]) + (s[2] + s[3]);
}

/* weights (robust: Huber at kk), dI/dd, and the weighted Jacobian + residual block K */
AINLINE void jacobian(const double *t, double cx, double cy, int64_t s0, int64_t s1,
                      const smp_t *a, int robust, double kk, double *K, int64_t ld) {
    int64_t m = s1 - s0;
    double m00 = t[2], m01 = t[3], m11 = t[4];
    double msi = -1.0 / np_max(t[7], 0.05);
    const double *RESTRICT du = a->DU + s0, *RESTRICT dv = a->DV + s0;
    const double *RESTRICT R = a->R + s0, *RESTRICT D = a->D + s0, *RESTRICT F = a->F + s0;
    const double *RESTRICT IG = a->IG + s0, *RESTRICT COV = a->COV + s0;
    const double *RESTRICT DI = a->DI + s0;
    double *RESTRICT W = a->W + s0, *RESTRICT JD = a->JD + s0;
    double *RESTRICT K0 = K, *RESTRICT K1 = K + ld, *RESTRICT K2 = K + 2 * ld;
    double *RESTRICT K3 = K + 3 * ld, *RESTRICT K4 = K + 4 * ld, *RESTRICT K5 = K + 5 * ld;
    double *RESTRICT K6 = K + 6 * ld, *RESTRICT K7 = K + 7 * ld, *RESTRICT K8 = K + 8 * ld;
    double *RESTRICT K9 = K + 9 * ld, *RESTRICT K10 = K + 10 * ld;
#define JACOBIAN_ROW(RW)                                                                      \
    do {                                                                                      \
        double r = R[j], rw = (RW);                                                           \
        /* d = (F - sqrt F) / G: dd = ((1 - 1 / (2 sqrt F)) dF - d dG) / G */                 \
        double x = du[j] - cx, y = dv[j] - cy;                                                \
        double mx = m00 * x + m01 * y, my = m01 * x + m11 * y;                                \
        double d = D[j], ig = IG[j];                                                          \
        double dw = DI[j] * rw;                                                               \
        double c1 = (1.0 - 0.5 / np_max(F[j], 1e-6)) * ig;                                    \
        c1 *= dw;                                                                             \
        double c2 = d * ig;                                                                   \
        c2 *= ig;                                                                             \
        c2 *= dw;                                                                             \
        double c1x = c1 * x, c1y = c1 * y;                                                    \
        double aa = c1x - c2 * mx, bb = c1y - c2 * my;                                        \
        c1x += aa;                                                                            \
        c1y += bb;                                                                            \
        JD[j] = DI[j];                                                                        \
        K0[j] = -(m00 * c1x + m01 * c1y); /* centre */                                        \
        K1[j] = -(m01 * c1x + m11 * c1y);                                                     \
        K2[j] = x * aa; /* form */                                                            \
        K3[j] = y * aa + x * bb;                                                              \
        K4[j] = y * bb;                                                                       \
        K5[j] = rw;             /* paper level */                                             \
        K6[j] = COV[j] * -rw;   /* step */                                                    \
        K7[j] = dw * (d * msi); /* edge sigma */                                              \
        K8[j] = du[j] * rw;     /* paper gradient */                                          \
        K9[j] = dv[j] * rw;                                                                   \
        K10[j] = r * rw;                                                                      \
    } while (0)
    if (robust) {
        IVDEP
        for (int64_t j = 0; j < m; j++) {
            double wt = np_min(kk / np_max(fabs(R[j]), 1e-12), 1.0);
            W[j] = wt;
        }
        IVDEP
        for (int64_t j = 0; j < m; j++) JACOBIAN_ROW(sqrt(W[j]));
    } else {
        IVDEP
        for (int64_t j = 0; j < m; j++) JACOBIAN_ROW(1.0);
    }
#undef JACOBIAN_ROW
    int64_t m4 = (m + 3) & ~(int64_t)3;
    for (int row = 0; row < NK; row++)
        for (int64_t j = m; j < m4; j++) K[row * ld + j] = 0.0;
}

/* ------------------------------------------------------------------------------------------ */
/* the fit                                                                                    */
/* ------------------------------------------------------------------------------------------ */

AINLINE int64_t fit_impl(int64_t n, int64_t S, const int64_t *group, const double *xy,
                         const double *value, const double *center, const double *axes,
                         const double *angle, const double *pol, const int64_t *pixel,
                         int64_t iterations, double sigma0, double tol_px, int64_t robust_from,
                         int64_t freeze_from, void *work, double *out) {
    const double lam = 1e-3;
    int64_t *nb_src = NULL, *nb_ptr = NULL, *recv = NULL, nrecv = 0;
    int use_nb = 0;
    work_t w;
    double *th = out, *conic = out + NP * n, *contrast = out + 19 * n, *residual = out + 20 * n;
    int64_t *n_used = (int64_t *)(out + 21 * n);
    unsigned char *ok;

    if (S > INT32_MAX - 8) return -1;
    if (S > 0 && (group[0] < 0 || group[S - 1] >= n)) return -2;
    layout(n, S, (unsigned char *)(((uintptr_t)work + 63) & ~(uintptr_t)63), &w);
    ok = w.ok;

    smp_t a;
    {
        double *b = w.smp;
        int64_t ss = w.ss;
        double **f[NSMP] = {&a.DU, &a.DV, &a.W, &a.R, &a.JD, &a.OWN,
                            &a.D,  &a.F,  &a.IG, &a.COV, &a.DI};
        for (int q = 0; q < NSMP; q++) *f[q] = b + q * ss;
    }
    double *K = w.K;
    int64_t *start = w.start, *act = w.act, *rstart = w.rstart;
    { /* each dot's range of samples; group must be sorted */
        int64_t i = 0;
        start[0] = 0;
        for (int64_t k = 0; k < S; k++) {
            int64_t gk = group[k];
            if (gk < i || gk >= n) return -2;
            while (i < gk) start[++i] = k;
        }
        while (i < n) start[++i] = S;
    }
    int64_t mmax = 0;
    for (int64_t i = 0; i < n; i++)
        if (start[i + 1] - start[i] > mmax) mmax = start[i + 1] - start[i];
    int64_t ld = (mmax + 3) & ~(int64_t)3;
    if (ld < 4) ld = 4;

    /* initial parameters: M = Rot diag(1/a^2, 1/b^2) Rot^T; paper outside, ink inside */
    for (int64_t i = 0; i < n; i++) {
        double *t = th + NP * i;
        double ea = axes[2 * i], eb = axes[2 * i + 1];
        double c = cos(angle[i]), s = sin(angle[i]);
        double m00, m01, m11, cu = center[2 * i], cv = center[2 * i + 1];
        t[0] = cu;
        t[1] = cv;
        t[2] = m00 = c * c / (ea * ea) + s * s / (eb * eb);
        t[3] = m01 = c * s * (1 / (ea * ea) - 1 / (eb * eb));
        t[4] = m11 = s * s / (ea * ea) + c * c / (eb * eb);
        t[7] = sigma0;
        t[8] = t[9] = 0.0;
        int64_t s0 = start[i], m = start[i + 1] - s0;
        double dfb = -1.0 / sqrt(np_max(m00 + m11, 1e-12));
        const double *RESTRICT q = xy + 2 * s0;
        double *RESTRICT du = a.DU + s0, *RESTRICT dv = a.DV + s0, *RESTRICT d0 = a.D + s0;
        double *RESTRICT W = a.W + s0, *RESTRICT R = a.R + s0, *RESTRICT JD = a.JD + s0;
        double *RESTRICT OWN = a.OWN + s0;
        IVDEP
        for (int64_t j = 0; j < m; j++) {
            double x = q[2 * j] - cu, y = q[2 * j + 1] - cv;
            double mx = m00 * x + m01 * y, my = m01 * x + m11 * y;
            double f = sqrt(np_max(x * mx + y * my, 0.0));
            double g = sqrt(mx * mx + my * my);
            double ig = 1.0 / np_max(g, 1e-12);
            du[j] = x;
            dv[j] = y;
            d0[j] = g > 1e-12 ? (f - 1.0) * f * ig : dfb;
            W[j] = 1.0;
            R[j] = 0.0;
            JD[j] = 0.0;
            OWN[j] = 0.0;
        }
        double psum = 0.0, isum = 0.0, vmin = INFINITY, pl = pol[i];
        int64_t cnt_o = 0, cnt_i = 0;
        const double *RESTRICT val = value + s0;
        for (int64_t j = 0; j < m; j++) {
            int o = d0[j] > 1.2, in = d0[j] < -0.8;
            psum += val[j] * (double)o;
            isum += val[j] * (double)in;
            cnt_o += o;
            cnt_i += in;
            vmin = np_min(vmin, val[j] * pl);
        }
        double P = psum / (double)(cnt_o > 1 ? cnt_o : 1);
        double Ink = isum / (double)(cnt_i > 1 ? cnt_i : 1);
        t[5] = P;
        t[6] = P - (cnt_i > 0 ? Ink : vmin * pl);
        ok[i] = m >= 3 * NP;
    }

    /* neighbour model: the pixels shared by the bands of non-nested dots */
    if (pixel && n > 1) {
        nested(n, center, axes, w.sortbuf, w.nest);
        for (int64_t k = 0; k < S; k++) w.keep[k] = !w.nest[group[k]];
        nb_src = dup_pairs(S, pixel, w.keep, &w, &nrecv);
        if (!nb_src) return -1;
        nb_ptr = w.nb_ptr;
        recv = w.recv;
        use_nb = nrecv > 0;
        int64_t p = 0; /* each dot's range of receivers */
        for (int64_t i = 0; i <= n; i++) {
            while (p < nrecv && recv[p] < start[i]) p++;
            rstart[i] = p;
        }
    }

    int64_t na = 0;
    for (int64_t i = 0; i < n; i++)
        if (ok[i]) act[na++] = i;
    int64_t frz = robust_from > freeze_from ? robust_from : freeze_from;
    for (int64_t it = 0; it < iterations && na > 0; it++) {
        /* own terms of all active dots first (the neighbours' residuals need them) */
        for (int64_t q = 0; q < na; q++) {
            int64_t i = act[q];
            const double *t = th + NP * i;
            own_terms(t, t[0] - center[2 * i], t[1] - center[2 * i + 1], start[i], start[i + 1],
                      &a);
        }
        int robust = it >= robust_from;
        int64_t nn = 0;
        for (int64_t q = 0; q < na; q++) {
            int64_t i = act[q];
            double *t = th + NP * i;
            int64_t s0 = start[i], s1 = start[i + 1], cnt = s1 - s0;
            double cx = t[0] - center[2 * i], cy = t[1] - center[2 * i + 1];
            double sa = residuals(t, s0, s1, value, &a, use_nb, recv, use_nb ? rstart[i] : 0,
                                  use_nb ? rstart[i + 1] : 0, nb_ptr, nb_src);
            /* robust scale (mean |r| of a normal = 0.8 sigma), Huber weights at 3 sigma */
            double kk = 3.0 * np_max(1.25 * sa / (double)(cnt > 1 ? cnt : 1), 0.5);
            jacobian(t, cx, cy, s0, s1, &a, robust, kk, K, ld);
            double G[NK][NK];
            gram(K, ld, (cnt + 3) & ~(int64_t)3, G);
            /* normal equations, Levenberg damping */
            double H[NP][LDU], g[NP], dg[NP], step[NP];
            double mdg = G[0][0], nf = 0.0;
            for (int r = 0; r < NP; r++) {
                dg[r] = G[r][r];
                mdg = np_max(mdg, dg[r]);
                g[r] = G[r][NP];
                for (int c = r; c < NP; c++) {
                    H[r][c] = H[c][r] = G[r][c];
                    nf += G[r][c] - G[r][c]; /* NaN unless finite */
                }
            }
            mdg = np_max(mdg, 1e-12);
            /* the damped H is finite iff G is (the damping is made of G's diagonal) */
            int okh = dg[0] > 0 && dg[1] > 0 && nf == 0.0;
            for (int r = 0; r < NP; r++) {
                H[r][r] = H[r][r] + lam * dg[r];
                H[r][r] = H[r][r] + 1e-9 * mdg;
            }
            if (okh && !solve10(H, g, step)) okh = 0;
            if (!okh)
                for (int r = 0; r < NP; r++) step[r] = 0.0;
            /* keep steps sane: centre within 1 px, sigma positive, form positive definite */
            double sn = sqrt(step[0] * step[0] + step[1] * step[1]);
            if (sn > 1.0) {
                double sc = 1.0 / sn;
                for (int r = 0; r < NP; r++) step[r] *= sc;
            }
            double tn[NP];
            for (int r = 0; r < NP; r++) tn[r] = t[r] + step[r];
            int pd = tn[2] > 0 && tn[4] > 0 && tn[2] * tn[4] - tn[3] * tn[3] > 0 && tn[7] > 0.05;
            int upd = okh && pd;
            if (upd)
                for (int r = 0; r < NP; r++) t[r] = tn[r];
            if (!okh) ok[i] = 0;
            /* converged (tiny robust step) or failed (normal equations): leaves the loop */
            int dn = !okh || (it >= frz && upd && sn < tol_px);
            if (!dn) act[nn++] = i;
        }
        na = nn;
    }
    /* dots still moving when the iterations ran out: evaluate again at their final parameters */
    for (int64_t q = 0; q < na; q++) {
        int64_t i = act[q];
        const double *t = th + NP * i;
        own_terms(t, t[0] - center[2 * i], t[1] - center[2 * i + 1], start[i], start[i + 1], &a);
    }
    for (int64_t q = 0; q < na; q++) {
        int64_t i = act[q];
        residuals(th + NP * i, start[i], start[i + 1], value, &a, use_nb, recv,
                  use_nb ? rstart[i] : 0, use_nb ? rstart[i + 1] : 0, nb_ptr, nb_src);
        memcpy(a.JD + start[i], a.DI + start[i],
               (size_t)(start[i + 1] - start[i]) * sizeof(double));
    }
    free(nb_src);

    /* residual per angular sector, from each dot's last evaluation */
    for (int64_t i = 0; i < n; i++) {
        const double *t = th + NP * i;
        double cx = t[0] - center[2 * i], cy = t[1] - center[2 * i + 1];
        int64_t s0 = start[i], m = start[i + 1] - s0;
        const double *RESTRICT du = a.DU + s0, *RESTRICT dv = a.DV + s0;
        const double *RESTRICT W = a.W + s0, *RESTRICT JD = a.JD + s0, *RESTRICT R = a.R + s0;
        double *RESTRICT sec = a.F + s0;
        IVDEP
        for (int64_t j = 0; j < m; j++) sec[j] = sector_fast(du[j] - cx, dv[j] - cy);
        double sw[16], sd[16], md[16], tot = 0.0;
        int64_t nu = 0;
        for (int s = 0; s < 16; s++) sw[s] = sd[s] = 0.0;
        for (int64_t j = 0; j < m; j++) {
            int s = sec[j] >= 0 ? (int)sec[j] : sector_slow(du[j] - cx, dv[j] - cy);
            double wj = W[j] * JD[j];
            double wjj = wj * JD[j];
            sw[s] += wjj;
            sd[s] += wj * R[j];
            tot += wjj;
            nu += W[j] > 0.5;
        }
        /* sector offset of the edge: dd = sum J r / sum J^2, sectors with at least one edge
         * pixel's worth of information */
        double thr = 0.05 * np_max(tot / 16, 1e-12);
        int nbs = 0;
        for (int s = 0; s < 16; s++) {
            md[s] = sw[s] > thr ? sd[s] / sw[s] : NAN;
            if (isfinite(md[s])) nbs++;
            else md[s] = 0.0;
            md[s] = md[s] * md[s];
        }
        /* numpy's pairwise sum of 16 values: 8 accumulators, then a tree */
        double r8[8];
        for (int s = 0; s < 8; s++) r8[s] = md[s] + md[s + 8];
        double ss = ((r8[0] + r8[1]) + (r8[2] + r8[3])) + ((r8[4] + r8[5]) + (r8[6] + r8[7]));
        residual[i] = nbs >= 8 ? sqrt(ss / (double)(nbs > 1 ? nbs : 1)) : NAN;
        n_used[i] = nu;
    }
    /* conic of the centred form (normalize_conic: symmetrised, unit Frobenius norm, inside
     * negative; NaN where the fit failed) and contrast A * polarity */
    for (int64_t i = 0; i < n; i++) {
        const double *t = th + NP * i;
        double *C = conic + 9 * i;
        int fine = ok[i];
        for (int r = 0; r < NP; r++) fine = fine && isfinite(t[r]);
        double M00 = t[2], M01 = t[3], M11 = t[4], cu = t[0], cv = t[1];
        double q[9];
        q[0] = M00; q[1] = M01; q[3] = M01; q[4] = M11;
        q[2] = q[6] = -(M00 * cu + M01 * cv);
        q[5] = q[7] = -(M01 * cu + M11 * cv);
        q[8] = M00 * cu * cu + 2 * M01 * cu * cv + M11 * cv * cv - 1.0;
        double c[9], sq[9];
        for (int r = 0; r < 3; r++)
            for (int k = 0; k < 3; k++) c[3 * r + k] = 0.5 * (q[3 * r + k] + q[3 * k + r]);
        for (int k = 0; k < 9; k++) sq[k] = c[k] * c[k];
        /* numpy's pairwise sum of 9 values: 8 accumulators, a tree, then the 9th */
        double s8 = ((sq[0] + sq[1]) + (sq[2] + sq[3])) + ((sq[4] + sq[5]) + (sq[6] + sq[7]));
        double nrm = sqrt(s8 + sq[8]);
        double tr = c[0] + c[4];
        double sgn = tr > 0 ? 1.0 : (tr < 0 ? -1.0 : (tr == 0 ? 1.0 : tr));
        double f = nrm > 0 ? sgn / nrm : NAN;
        for (int k = 0; k < 9; k++) C[k] = fine ? c[k] * f : NAN;
        contrast[i] = t[6] * pol[i];
    }
    return 0;
}

/* ------------------------------------------------------------------------------------------ */
/* entry points                                                                                */
/* ------------------------------------------------------------------------------------------ */

#define FIT_ARGS                                                                              \
    int64_t n, int64_t S, const int64_t *group, const double *xy, const double *value,        \
        const double *center, const double *axes, const double *angle, const double *pol,     \
        const int64_t *pixel, int64_t iterations, double sigma0, double tol_px,               \
        int64_t robust_from, int64_t freeze_from, void *work, double *out
#define FIT_CALL                                                                              \
    n, S, group, xy, value, center, axes, angle, pol, pixel, iterations, sigma0, tol_px,      \
        robust_from, freeze_from, work, out

static int64_t fit_base(FIT_ARGS) { return fit_impl(FIT_CALL); }

#ifdef HAVE_X86_DISPATCH
__attribute__((target("avx2"))) static int64_t fit_avx2(FIT_ARGS) { return fit_impl(FIT_CALL); }
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 12 /* (tested with GCC 12) */
/* 8-lane loops (GCC keeps 4 lanes for AVX-512 targets unless told): ~10 % faster than AVX2 on
 * Zen 4; the Gram matrix keeps its explicit 4-lane vectors, so the results are the same */
#define HAVE_AVX512_COPY 1
__attribute__((target("avx512f,avx512dq,avx512vl,prefer-vector-width=512"))) static int64_t
fit_avx512(FIT_ARGS) {
    return fit_impl(FIT_CALL);
}
#endif
#endif

/* Which compiled copy runs: 1 baseline, 2 AVX2, 3 AVX-512, given the CPU and ``isa``: 0 the
 * best the CPU has, 1 baseline, 2 at most AVX2. */
int64_t runecal_edgefit_isa(int64_t isa) {
#ifdef HAVE_X86_DISPATCH
    __builtin_cpu_init();
#ifdef HAVE_AVX512_COPY
    if (isa == 0 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
        __builtin_cpu_supports("avx512vl"))
        return 3;
#endif
    if (isa != 1 && __builtin_cpu_supports("avx2")) return 2;
#endif
    (void)isa;
    return 1;
}

/*
 * The fit. Inputs: n dots, S samples; group (S) sorted ascending in [0, n); xy (S, 2); value
 * (S); center, axes (n, 2) (finite when pixel is given and n > 1); angle, pol (n); pixel (S)
 * or NULL (no neighbour model); iterations, sigma0, tol_px as fit_edge_model; robust_from,
 * freeze_from: _ROBUST_FROM, _FREEZE_FROM; work: runecal_edgefit_worksize(n, S) bytes;
 * isa: see runecal_edgefit_isa.
 * Output, out (22 n doubles): th (n, 10) final parameters, conic (n, 3, 3) normalised (NaN
 * where the fit failed), contrast (n), residual (n), then n_used (n) as int64.
 * Returns 0, -1 (out of memory, or S >= 2^31), -2 (group not sorted or out of range).
 */
int64_t runecal_edgefit(FIT_ARGS, int64_t isa) {
#ifdef HAVE_X86_DISPATCH
    int64_t which = runecal_edgefit_isa(isa);
#ifdef HAVE_AVX512_COPY
    if (which == 3) return fit_avx512(FIT_CALL);
#endif
    if (which == 2) return fit_avx2(FIT_CALL);
#endif
    (void)isa;
    return fit_base(FIT_CALL);
}

int64_t runecal_edgefit_abi(void) { return EDGEFIT_ABI_VERSION; }

#include "module.h"

RUNECAL_KERNEL_MODULE(_edgefit, "Compiled kernel of runecal.detect.s04_edgemodel.fit_edge_model (called through ctypes).")
