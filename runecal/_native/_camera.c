/* Compiled kernels of the camera's lens model: distortion of normalized points with its
 * Jacobian, and its exact inverse by damped Newton.
 *
 * Python owner: runecal.camera (distort_normalized through _distort_lib, undistort_normalized
 * through _undistort_lib). Numpy reference: runecal.camera._distort_numpy and the Newton loop
 * of runecal.camera.undistort_normalized; the formulas are in distortion.h. Same operations in
 * the same order: distort equals numpy bit for bit, the inverse to rounding (tests/test_camera.py
 * compares them). Called through ctypes (runecal/_native/loader.py, library CAMERA).
 */
#include "module.h"
#include "distortion.h"

#define CAMERA_ABI_VERSION 1

/* runecal.camera.distort_normalized of n points (xy, out: n x 2; dist: 12); J (n x 4, row-major
 * 2x2 per point) may be NULL. Same formulas and order of operations: equal to numpy's result. */
int runecal_distort(int64_t n, const double *xy, const double *dist, double *out, double *J)
{
    double Jl[4];
    for (int64_t i = 0; i < n; i++) {
        distort1(dist, xy[2 * i], xy[2 * i + 1], &out[2 * i], &out[2 * i + 1], J ? &J[4 * i] : Jl);
    }
    return 0;
}

/* xd, x0 (may be NULL), out: n x 2; dist: 12. */
int runecal_undistort(int64_t n, const double *xd, const double *x0, const double *dist, int64_t iterations,
                      double tol, double *out)
{
    for (int64_t i = 0; i < n; i++) {
        double ux = xd[2 * i], uy = xd[2 * i + 1];
        double x = ux, y = uy;
        if (x0 && isfinite(x0[2 * i]) && isfinite(x0[2 * i + 1])) { x = x0[2 * i]; y = x0[2 * i + 1]; }
        undistort1(dist, ux, uy, x, y, iterations, tol, &out[2 * i], &out[2 * i + 1]);
    }
    return 0;
}

int64_t runecal_camera_abi(void) { return CAMERA_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_camera, "Compiled lens model of runecal.camera (called through ctypes).")
