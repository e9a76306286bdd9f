/* The camera's lens model in C, for the kernels that project through it: runecal/_native/
 * _camera.c (runecal.camera.distort_normalized, undistort_normalized), _centers.c (the dot-centre
 * chain) and _inimage.c (the slot readability test).
 *
 * Python owner: runecal.camera. Numpy reference: runecal.camera._distort_numpy (distort1: the
 * same formulas in the same order, so equal to numpy's result) and the Newton iteration of
 * runecal.camera.undistort_normalized (undistort1). IEEE double, no -ffast-math, no implicit
 * FMA (setup.py builds with -ffp-contract=off).
 */
#ifndef RUNECAL_NATIVE_DISTORTION_H
#define RUNECAL_NATIVE_DISTORTION_H

#include <math.h>
#include <stdint.h>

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

#endif
