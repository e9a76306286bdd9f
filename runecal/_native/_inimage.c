/* Compiled kernel of the slot readability test: whether the whole expected dot of each slot
 * (plus one pixel) lies inside the image, through the homography and the lens.
 *
 * Python owner: runecal.detect.s07_rings (slot_in_image through _in_image_lib). Numpy
 * reference: the numpy in_image closure of slot_in_image; the same formulas in the same
 * order (tests/detect/test_pipeline.py compares the two). The lens model is distortion.h
 * (owner runecal.camera). Called through ctypes (runecal/_native/loader.py, library INIMAGE).
 */
#include "module.h"
#include "distortion.h"

#define INIMAGE_ABI_VERSION 1

/* For m slots: x (m x 2) the normalized image of the slot centre, t (m x 2) its reference
 * coordinates, dot_r (m) the dot radius there, H (3x3) reference -> normalized; K (3x3, only
 * its first two rows used), dist (12), image w x h. out (m): whole dot (+ 1 px) inside. */
int runecal_in_image(int64_t m, const double *x, const double *H, const double *t, const double *dot_r,
                     const double *K, const double *dist, double w, double h, uint8_t *out)
{
    double J[4];
    for (int64_t i = 0; i < m; i++) {
        double xd, yd, xd2, yd2;
        distort1(dist, x[2 * i], x[2 * i + 1], &xd, &yd, J);
        double qu = K[0] * xd + K[1] * yd + K[2], qv = K[4] * yd + K[5];
        double tu = t[2 * i] + dot_r[i], tv = t[2 * i + 1];
        double hx = tu * H[0] + tv * H[1] + H[2];
        double hy = tu * H[3] + tv * H[4] + H[5];
        double hz = tu * H[6] + tv * H[7] + H[8];
        distort1(dist, hx / hz, hy / hz, &xd2, &yd2, J);
        double qu2 = K[0] * xd2 + K[1] * yd2 + K[2], qv2 = K[4] * yd2 + K[5];
        double r = sqrt((qu2 - qu) * (qu2 - qu) + (qv2 - qv) * (qv2 - qv)) + 1.0;
        out[i] = (uint8_t)((qu - r >= -0.5) && (qu + r <= w - 0.5) && (qv - r >= -0.5) && (qv + r <= h - 0.5)
                           && (hz > 0));
    }
    return 0;
}

int64_t runecal_inimage_abi(void) { return INIMAGE_ABI_VERSION; }

RUNECAL_KERNEL_MODULE(_inimage, "Compiled slot readability test of runecal.detect.s07_rings (called through ctypes).")
