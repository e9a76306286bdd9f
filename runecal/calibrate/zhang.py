"""Zhang's closed-form initialisation: homographies -> intrinsics -> per-view poses (stage 2a).

Distortion is ignored here (it is estimated by the non-linear refinement that follows); the
result only has to be inside the refinement's basin of convergence.

References
----------
.. [1] Z. Zhang, "A flexible new technique for camera calibration", IEEE PAMI 22(11), 2000.
       Equation numbers below refer to this paper.
.. [2] R. Hartley, "In defense of the eight-point algorithm", IEEE PAMI 19(6), 1997
       (normalisation before the DLT).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import rt_from_Rt

__all__ = ["ZhangResult", "homography_dlt", "intrinsics_from_homographies", "pose_from_homography",
           "zhang_init"]


def _normalizer(x: np.ndarray) -> np.ndarray:
    """(3, 3) similarity taking ``x`` (N, 2) to zero mean, mean distance sqrt(2) [2]."""
    c = x.mean(axis=0)
    d = np.sqrt(((x - c) ** 2).sum(axis=1)).mean()
    s = np.sqrt(2.0) / max(d, 1e-12)
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def homography_dlt(p_xy: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    """Homography ``q ~ H p`` by the normalised DLT [2].

    Parameters
    ----------
    p_xy : (N, 2) float, mm, board plane coordinates (z = 0)
    q : (N, 2) float, pixels

    Returns
    -------
    H : (3, 3) float, with ``H[2, 2] = 1``, or None when N < 4 or the points are degenerate.
    """
    p_xy = np.asarray(p_xy, float)
    q = np.asarray(q, float)
    if len(p_xy) < 4:
        return None
    Tp, Tq = _normalizer(p_xy), _normalizer(q)
    ph = np.c_[p_xy, np.ones(len(p_xy))] @ Tp.T
    qh = np.c_[q, np.ones(len(q))] @ Tq.T
    z = np.zeros((len(ph), 3))
    A = np.vstack([np.c_[ph, z, -qh[:, :1] * ph], np.c_[z, ph, -qh[:, 1:2] * ph]])
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    if s[-2] < 1e-10 * s[0]:  # rank < 8: collinear points
        return None
    Hn = Vt[-1].reshape(3, 3)
    H = np.linalg.inv(Tq) @ Hn @ Tp
    if abs(H[2, 2]) < 1e-300:
        return None
    return H / H[2, 2]


def _v(H: np.ndarray, i: int, j: int) -> np.ndarray:
    """Zhang's v_ij [1, eq. (7)] from columns i, j of H."""
    hi, hj = H[:, i], H[:, j]
    return np.array([hi[0] * hj[0], hi[0] * hj[1] + hi[1] * hj[0], hi[1] * hj[1],
                     hi[2] * hj[0] + hi[0] * hj[2], hi[2] * hj[1] + hi[1] * hj[2], hi[2] * hj[2]])


def intrinsics_from_homographies(Hs: list[np.ndarray], image_size: tuple[int, int],
                                 fix_principal_point: bool = False) -> tuple[np.ndarray | None, str]:
    """Camera matrix from >= 2 (pp fixed) or >= 3 homographies, zero skew [1, sec. 3.1].

    The homographies are first conditioned by a pixel normaliser (image centre to 0, half the
    diagonal to 1) so that the linear system is well scaled.

    Parameters
    ----------
    Hs : list of (3, 3) float
        Board plane (mm) -> pixels.
    image_size : (int, int)
        ``(width, height)``.
    fix_principal_point : bool
        Assume the principal point at the image centre and solve only fx, fy (needs >= 1 view;
        used when the full solution is ill-posed, e.g. nearly fronto-parallel views).

    Returns
    -------
    K : (3, 3) float or None
    reason : str
        Empty on success, else why it failed (e.g. "B not positive definite").
    """
    w, h = image_size
    cx0, cy0 = (w - 1) / 2.0, (h - 1) / 2.0
    s = 2.0 / np.hypot(w, h)
    N = np.array([[s, 0, -s * cx0], [0, s, -s * cy0], [0, 0, 1.0]])
    Hn = [N @ H / np.linalg.norm(N @ H) for H in Hs]
    if fix_principal_point:
        # With c at the origin, omega = diag(a, b, 1), a = 1/fx^2, b = 1/fy^2; eqs. (3)-(4) become
        # linear in (a, b): h1x h2x a + h1y h2y b = -h1z h2z, (h1x^2 - h2x^2) a + (h1y^2 - h2y^2) b = h2z^2 - h1z^2.
        A, y = [], []
        for H in Hn:
            h1, h2 = H[:, 0], H[:, 1]
            A.append([h1[0] * h2[0], h1[1] * h2[1]]); y.append(-h1[2] * h2[2])
            A.append([h1[0] ** 2 - h2[0] ** 2, h1[1] ** 2 - h2[1] ** 2]); y.append(h2[2] ** 2 - h1[2] ** 2)
        A, y = np.array(A), np.array(y)
        if np.linalg.matrix_rank(A, tol=1e-12 * np.abs(A).max()) < 2:
            # Fronto-parallel views leave fx, fy individually undetermined: assume fx = fy.
            a = float(np.linalg.lstsq(A.sum(axis=1, keepdims=True), y, rcond=None)[0][0])
            ab = np.array([a, a])
        else:
            ab = np.linalg.lstsq(A, y, rcond=None)[0]
        if np.any(ab <= 0):
            return None, "focal length not determined (views too close to fronto-parallel?)"
        Kn = np.diag([1 / np.sqrt(ab[0]), 1 / np.sqrt(ab[1]), 1.0])
    else:
        if len(Hs) < 3:
            return None, f"need at least 3 views for Zhang's closed form, got {len(Hs)}"
        rows = []
        for H in Hn:
            rows.append(_v(H, 0, 1))                  # eq. (8), first row
            rows.append(_v(H, 0, 0) - _v(H, 1, 1))    # eq. (8), second row
        V = np.array(rows)
        V = np.vstack([V, 10.0 * np.array([0, 1.0, 0, 0, 0, 0]) * np.abs(V).max()])  # zero skew: B12 = 0
        _, _, Vt = np.linalg.svd(V)
        b = Vt[-1]                                      # eq. (9): V b = 0
        B11, B12, B22, B13, B23, B33 = b
        if B11 < 0:
            B11, B12, B22, B13, B23, B33 = -b
        den = B11 * B22 - B12 ** 2
        if B11 <= 0 or den <= 0:
            return None, "B not positive definite (degenerate views)"
        # Closed form of [1, appendix B]
        v0 = (B12 * B13 - B11 * B23) / den
        lam = B33 - (B13 ** 2 + v0 * (B12 * B13 - B11 * B23)) / B11
        if lam / B11 <= 0:
            return None, "B not positive definite (degenerate views)"
        alpha = np.sqrt(lam / B11)
        beta = np.sqrt(lam * B11 / den)
        u0 = -B13 * alpha ** 2 / lam  # skew gamma = 0
        Kn = np.array([[alpha, 0, u0], [0, beta, v0], [0, 0, 1.0]])
    K = np.linalg.inv(N) @ Kn
    K = K / K[2, 2]
    K[0, 1] = 0.0
    return K, ""


def pose_from_homography(H: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Board -> camera pose ``rt_cam_board`` (6,) from a plane homography [1, sec. 3.1].

    ``r1 = lambda K^-1 h1``, ``r2 = lambda K^-1 h2``, ``r3 = r1 x r2``, ``t = lambda K^-1 h3``,
    then the nearest rotation (SVD); the sign is chosen so that the board is in front (t_z > 0).
    """
    A = np.linalg.solve(K, H)
    lam = 2.0 / (np.linalg.norm(A[:, 0]) + np.linalg.norm(A[:, 1]))
    if A[2, 2] * lam < 0:
        lam = -lam
    r1, r2, t = lam * A[:, 0], lam * A[:, 1], lam * A[:, 2]
    R = np.c_[r1, r2, np.cross(r1, r2)]
    U, _, Vt = np.linalg.svd(R)
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return rt_from_Rt(np.vstack([R, t]))


@dataclass(frozen=True)
class ZhangResult:
    """Closed-form initial calibration.

    Attributes
    ----------
    K : (3, 3) float or None
        Camera matrix, pixels (None on failure).
    rt_cam_board : (V, 6) float
        Initial board -> camera pose per view (NaN rows for views without a homography).
    method : str
        ``"zhang"``, ``"zhang-fixed-pp"`` (principal point at the centre), ``"focal-scan"``
        (centre principal point, focal minimising the PnP reprojection error: used when the
        closed forms fail, e.g. under strong distortion) or ``"focal-given"``.
    reason : str
        Empty on success, else why it failed.
    """

    K: np.ndarray | None
    rt_cam_board: np.ndarray
    method: str = "zhang"
    reason: str = ""

    def __bool__(self) -> bool:
        return self.K is not None


def _plausible(K: np.ndarray, size: tuple[int, int]) -> bool:
    w, h = size
    f_ok = 0.05 * max(w, h) < K[0, 0] < 50 * max(w, h) and 0.05 * max(w, h) < K[1, 1] < 50 * max(w, h)
    aspect_ok = 0.5 < K[0, 0] / K[1, 1] < 2.0
    c_ok = 0.1 * w < K[0, 2] < 0.9 * w and 0.1 * h < K[1, 2] < 0.9 * h
    return bool(f_ok and aspect_ok and c_ok)


def _focal_scan(observations, points: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray | None, str]:
    """Focal (fx = fy, centre principal point) minimising the summed PnP reprojection error."""
    import cv2

    w, h = size
    views = [i for i in range(observations.n_views) if len(observations.q[i]) >= 6]
    if not views:
        return None, "no view with 6 or more dots for the focal scan"

    def cost(f):
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
        tot = 0.0
        for i in views:
            p = points[observations.point_index[i]]
            q = observations.q[i]
            ok, r, t = cv2.solvePnP(p, q, K, None, flags=cv2.SOLVEPNP_IPPE)
            if not ok:
                return np.inf
            r, t = cv2.solvePnPRefineLM(p, q, K, None, r, t)
            e = cv2.projectPoints(p, r, t, K, None)[0].reshape(-1, 2) - q
            tot += float(np.sum(e ** 2))
        return tot

    fs = np.geomspace(0.2, 5.0, 33) * max(w, h)
    c = np.array([cost(f) for f in fs])
    if not np.any(np.isfinite(c)):
        return None, "focal scan found no pose"
    k = int(np.nanargmin(c))
    lo, hi = fs[max(k - 1, 0)], fs[min(k + 1, len(fs) - 1)]
    from scipy.optimize import minimize_scalar

    f = float(minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3 * fs[k]}).x)
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]]), ""


def zhang_init(observations, points: np.ndarray, focal: float | None = None) -> ZhangResult:
    """Initial intrinsics and poses from planar observations.

    Parameters
    ----------
    observations : Observations
    points : (P, 3) float, mm, board frame, all with z = 0
    focal : float, pixels, optional
        Known focal length: skip the closed form, put the principal point at the image centre.

    Returns
    -------
    ZhangResult
        Falsy with a reason when no initial camera could be found.
    """
    import cv2

    points = np.asarray(points, float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (P, 3), got shape {points.shape}")
    if np.abs(points[:, 2]).max(initial=0) > 1e-9 * max(1.0, np.abs(points).max()):
        raise ValueError("Zhang initialisation needs a planar target with z = 0")
    size = observations.image_size
    Hs, hv = [], []
    for i in range(observations.n_views):
        H = homography_dlt(points[observations.point_index[i], :2], observations.q[i])
        if H is not None:
            Hs.append(H)
            hv.append(i)
    nan_poses = np.full((observations.n_views, 6), np.nan)
    if not Hs:
        return ZhangResult(None, nan_poses, reason="no view has 4 or more non-collinear points")
    if focal is not None:
        if not focal > 0:
            raise ValueError(f"focal must be positive pixels, got {focal}")
        K = np.array([[focal, 0, (size[0] - 1) / 2], [0, focal, (size[1] - 1) / 2], [0, 0, 1.0]])
        method, reason = "focal-given", ""
    else:
        K, reason = intrinsics_from_homographies(Hs, size)
        method = "zhang"
        if K is None or not _plausible(K, size):
            K, reason2 = intrinsics_from_homographies(Hs, size, fix_principal_point=True)
            method = "zhang-fixed-pp"
            reason = reason2
            if K is not None and not _plausible(K, size):
                K, reason = None, f"closed-form focal implausible ({K[0, 0]:.0f} px)"
        if K is None:
            # Last resort (strong distortion bends the homographies until eqs. (3)-(4) have no
            # consistent solution): principal point at the centre, focal by a 1-D scan of the
            # total PnP reprojection error.
            K, why = _focal_scan(observations, points, size)
            method = "focal-scan"
            if K is None:
                return ZhangResult(None, nan_poses, method=method, reason=f"{reason}; {why}")
    poses = nan_poses.copy()
    for H, i in zip(Hs, hv):
        rt = pose_from_homography(H, K)
        # polish each pose on the observations (undistorted pinhole, distortion still unknown)
        p = points[observations.point_index[i]]
        ok, r, t = cv2.solvePnP(p, observations.q[i], K, None, rt[:3].copy(), rt[3:].copy(),
                                useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        poses[i] = np.r_[r.ravel(), t.ravel()] if ok and t.ravel()[2] > 0 else rt
    return ZhangResult(K, poses, method=method, reason="")
