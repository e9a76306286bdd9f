/* Compiled kernels of the dot index: a uniform-grid nearest-dot index (nearest and k nearest
 * dots) and the slot association over it.
 *
 * Python owner: runecal.detect.s06_planes (DotIndex and match_slots through _match_lib). Numpy
 * reference: the scipy cKDTree path of DotIndex and match_slots: the same nearest dots and the
 * same matches, the k nearest neighbours the same but for exact ties
 * (tests/detect/test_rings.py compares them). Called through ctypes
 * (runecal/_native/loader.py, library DOTINDEX).
 */
#include "module.h"
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define DOTINDEX_ABI_VERSION 1

/* DotIdx (s06_planes._DotIdx, the ctypes Structure of the same layout that DotIndex holds): n dots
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

int64_t runecal_dotindex_abi(void) { return DOTINDEX_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_dotindex, "Compiled dot index and slot association of runecal.detect.s06_planes (called through ctypes).")
