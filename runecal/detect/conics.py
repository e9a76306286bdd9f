"""Conic and plane geometry shared by the detector's stages: ellipse <-> conic, projected
circles, dual-conic fits, the two plane orientations of a circle's cone, homographies.

A conic is a symmetric ``(3, 3)`` matrix ``C`` with ``q_h^T C q_h = 0`` for the homogeneous pixel
``q_h = (u, v, 1)`` (pixels, (0, 0) the centre of the top-left pixel, docs/conventions.md).
runecal normalises conics to ``||C||_F = 1`` with the sign chosen so that the inside of an
ellipse is negative (``q_h^T C q_h < 0`` at its centre). A dual conic ``C* ~ C^-1`` holds the
lines tangent to the conic: ``l^T C* l = 0``.

Every function here is vectorised: a leading ``(...)`` batch of conics is accepted wherever a
single ``(3, 3)`` conic is; symbol ``N`` is the number of conics.

References
----------
.. [1] F. Bergamasco, A. Albarelli, L. Cosmo, E. Rodola, A. Torsello, "An Accurate and Robust
   Artificial Marker based on Cyclic Codes", IEEE PAMI 38(12), 2016 (the paper's [25] is [2]).
.. [2] J.-N. Ouellet, P. Hebert, "Precise ellipse estimation without contour point extraction",
   Machine Vision and Applications 21(1), 2009.
.. [3] R. Hartley, A. Zisserman, "Multiple View Geometry", 2nd ed., sec. 2.2.3 (conics), 2.8.1
   (pole-polar), 8.6 (vanishing lines), 4.4.4 (normalisation).
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..camera import R_from_r

__all__ = [
    "normalize_conic",
    "conic_from_ellipse",
    "ellipse_from_conic",
    "project_circle_conic",
    "fit_conic_points",
    "conic_point_distance",
    "sample_ellipse",
    "fit_dual_conics",
    "ellipse_perimeter",
    "conic_center_shape",
    "plane_normals",
    "fit_homography",
    "apply_h",
]


def normalize_conic(C: np.ndarray) -> np.ndarray:
    """Scale conics to ``||C||_F = 1`` with the inside of an ellipse negative.

    Parameters
    ----------
    C : (..., 3, 3) float
        Conics (any scale, any sign). Non-symmetric input is symmetrised.

    Returns
    -------
    C : (..., 3, 3) float
        Normalised conics. The sign makes the quadratic part of an ellipse positive definite
        (``C[0,0] + C[1,1] > 0``), so its inside is negative. All-zero conics come back NaN.
    """
    C = np.asarray(C, dtype=float)
    C = 0.5 * (C + np.swapaxes(C, -1, -2))
    n = np.linalg.norm(C, axis=(-2, -1))
    s = np.sign(C[..., 0, 0] + C[..., 1, 1])
    s = np.where(s == 0, 1.0, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(n > 0, s / n, np.nan)
    return C * f[..., None, None]


def conic_from_ellipse(center, axes, angle) -> np.ndarray:
    """Conic matrix of an ellipse given by centre, semi-axes and orientation.

    Parameters
    ----------
    center : (..., 2) float, pixels
        Ellipse centre ``(u, v)``.
    axes : (..., 2) float, pixels
        Semi-axes ``(a, b)`` (``a`` along ``angle``); both > 0.
    angle : (...) float, rad
        Angle of the first axis from +u towards +v.

    Returns
    -------
    C : (..., 3, 3) float
        Normalised conic (``||C||_F = 1``, inside negative).
    """
    center = np.asarray(center, float)
    axes = np.asarray(axes, float)
    angle = np.asarray(angle, float)
    c, s = np.cos(angle), np.sin(angle)
    a2, b2 = axes[..., 0] ** 2, axes[..., 1] ** 2
    # (q - q0)^T M (q - q0) = 1 with M = Rot diag(1/a^2, 1/b^2) Rot^T  [3, eqn. 2.1 family]
    A = c * c / a2 + s * s / b2
    B = c * s * (1 / a2 - 1 / b2)
    Cc = s * s / a2 + c * c / b2
    u0, v0 = center[..., 0], center[..., 1]
    D = -(A * u0 + B * v0)
    E = -(B * u0 + Cc * v0)
    F = A * u0 * u0 + 2 * B * u0 * v0 + Cc * v0 * v0 - 1.0
    C = np.stack([np.stack([A, B, D], -1), np.stack([B, Cc, E], -1), np.stack([D, E, F], -1)], -2)
    return normalize_conic(C)


def ellipse_from_conic(C: np.ndarray):
    """Centre, semi-axes and orientation of conics that are real ellipses.

    Parameters
    ----------
    C : (..., 3, 3) float
        Conics in pixels (any scale or sign).

    Returns
    -------
    center : (..., 2) float, pixels
    axes : (..., 2) float, pixels
        Semi-axes ``a >= b``.
    angle : (...) float, rad
        Angle of the major axis from +u towards +v, in ``(-pi/2, pi/2]``.

    Entries that are not real ellipses (hyperbolas, parabolas, imaginary or degenerate conics)
    are NaN.
    """
    C = normalize_conic(C)
    M = C[..., :2, :2]
    d = C[..., :2, 2]
    det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] ** 2
    ok = det > 1e-300
    dets = np.where(ok, det, 1.0)
    # centre: M q0 = -d (the pole of the line at infinity, [3] sec. 2.8.1)
    u0 = (-M[..., 1, 1] * d[..., 0] + M[..., 0, 1] * d[..., 1]) / dets
    v0 = (M[..., 0, 1] * d[..., 0] - M[..., 0, 0] * d[..., 1]) / dets
    # value of the quadratic form at the centre: k = F + d . q0 (negative inside)
    k = C[..., 2, 2] + d[..., 0] * u0 + d[..., 1] * v0
    ok &= k < 0
    # eigen-decomposition of M (2x2 closed form)
    tr = M[..., 0, 0] + M[..., 1, 1]
    disc = np.sqrt(np.maximum(((M[..., 0, 0] - M[..., 1, 1]) * 0.5) ** 2 + M[..., 0, 1] ** 2, 0.0))
    lam_small = tr * 0.5 - disc  # major axis direction
    lam_big = tr * 0.5 + disc
    ok &= lam_small > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.sqrt(-k / np.where(ok, lam_small, np.nan))
        b = np.sqrt(-k / np.where(ok, lam_big, np.nan))
    # eigenvector of lam_small: angle of the major axis
    angle = 0.5 * np.arctan2(-2 * M[..., 0, 1], M[..., 1, 1] - M[..., 0, 0])
    angle = np.where(angle <= -np.pi / 2, angle + np.pi, angle)
    center = np.stack([u0, v0], -1)
    center = np.where(ok[..., None], center, np.nan)
    axes = np.stack([a, b], -1)
    angle = np.where(ok, angle, np.nan)
    return center, axes, angle


def sample_ellipse(center, axes, angle, n: int = 32) -> np.ndarray:
    """``n`` points evenly spaced in the eccentric anomaly on each ellipse.

    Parameters
    ----------
    center : (N, 2) float, pixels
    axes : (N, 2) float, pixels
    angle : (N,) float, rad
    n : int

    Returns
    -------
    q : (N, n, 2) float, pixels
    """
    center = np.asarray(center, float).reshape(-1, 2)
    axes = np.asarray(axes, float).reshape(-1, 2)
    angle = np.asarray(angle, float).reshape(-1)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = axes[:, :1] * np.cos(t)
    y = axes[:, 1:] * np.sin(t)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return np.stack([center[:, :1] + c * x - s * y, center[:, 1:] + s * x + c * y], -1)


def project_circle_conic(K: np.ndarray, rt_cam_board: np.ndarray, center_xyz: np.ndarray,
                         radius: float) -> np.ndarray:
    """Pinhole (undistorted) pixel conic of a circle lying in the board plane.

    The circle is ``{c + x e_x + y e_y : x^2 + y^2 = r^2}`` in the board frame (``e_x, e_y``
    the board axes, so it lies in the plane ``z = c_z`` parallel to the board). With
    ``H = K [R e_x, R e_y, R c + t]`` mapping circle-plane coordinates ``(x, y, 1)`` to pixels,
    the circle ``Q = diag(1, 1, -r^2)`` maps to ``C = H^-T Q H^-1`` ([3] eqn. 2.6).

    Parameters
    ----------
    K : (3, 3) float
        Camera matrix, pixels.
    rt_cam_board : (6,) float
        Pose board -> camera (Rodrigues rad, translation mm).
    center_xyz : (3,) or (N, 3) float, mm, board frame
        Circle centre(s).
    radius : float or (N,) float, mm

    Returns
    -------
    C : (3, 3) or (N, 3, 3) float
        Normalised pixel conic(s) of the undistorted image.
    """
    K = np.asarray(K, float)
    rt = np.asarray(rt_cam_board, float).ravel()
    if K.shape != (3, 3) or rt.shape != (6,):
        raise ValueError(f"need K (3, 3) and rt_cam_board (6,), got {K.shape} and {rt.shape}")
    c = np.asarray(center_xyz, float)
    single = c.ndim == 1
    c = c.reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, float), (len(c),))
    if np.any(~(r > 0)):
        raise ValueError("radius must be > 0")
    R = R_from_r(rt[:3])
    t_c = c @ R.T + rt[3:]  # (N, 3) circle centre in the camera frame
    if np.any(t_c[:, 2] <= 0):
        raise ValueError("circle centre behind the camera (z_cam <= 0)")
    H = np.empty((len(c), 3, 3))
    H[:, :, 0] = K @ R[:, 0]
    H[:, :, 1] = K @ R[:, 1]
    H[:, :, 2] = t_c @ K.T
    Hinv = np.linalg.inv(H)
    Q = np.zeros((len(c), 3, 3))
    Q[:, 0, 0] = 1.0
    Q[:, 1, 1] = 1.0
    Q[:, 2, 2] = -(r ** 2)
    C = normalize_conic(np.swapaxes(Hinv, -1, -2) @ Q @ Hinv)
    return C[0] if single else C


def fit_conic_points(q: np.ndarray) -> np.ndarray:
    """Algebraic least-squares conic through points, batched, with Hartley normalisation.

    Each set is centred on its mean and scaled to RMS distance sqrt(2) ([3] sec. 4.4.4); the
    conic is the unit vector ``p`` minimising ``||A p||`` for the design matrix
    ``A = [u^2, uv, v^2, u, v, 1]``, i.e. the eigenvector of the smallest eigenvalue of the
    6x6 scatter ``A^T A``. The scatter is assembled from the 15 moments ``sum u^a v^b``
    (``a + b <= 4``) and its smallest eigenvector found by inverse iteration (steps of
    ``solve``, shifted by ``1e-13 trace`` so that an exact fit stays solvable). With the
    normalisation the eigenvalue gap is O(1) for ellipse samples, so a set stops moving
    after two steps (at most 8 are run): the fitted centres equal the SVD of ``A`` (the textbook method, kept in
    tests/detect/test_conics.py as the reference) to ~3e-12 px, at a sixth of its cost.
    Exact for points on a conic; used to carry an ellipse through a smooth map
    (undistortion) by sampling it, where the residuals are tiny.

    Parameters
    ----------
    q : (N, M, 2) float, pixels
        ``M >= 5`` points per conic.

    Returns
    -------
    C : (N, 3, 3) float
        Normalised conics.
    """
    q = np.asarray(q, float)
    if q.ndim != 3 or q.shape[-1] != 2 or q.shape[1] < 5:
        raise ValueError(f"q must be (N, M>=5, 2), got {q.shape}")
    n, m_pts = q.shape[:2]
    m = q.mean(axis=1)
    du = q[..., 0] - m[:, :1]
    dv = q[..., 1] - m[:, 1:]
    s = np.sqrt(2.0) / np.maximum(np.sqrt((du * du + dv * dv).mean(-1)), 1e-12)  # (N,)
    x = du * s[:, None]
    y = dv * s[:, None]
    px = [None, x, x * x]
    py = [None, y, y * y]
    px += [px[2] * x, px[2] * px[2]]
    py += [py[2] * y, py[2] * py[2]]
    moments: dict = {(0, 0): np.full(n, float(m_pts))}

    def moment(a, b):
        if (a, b) not in moments:
            moments[(a, b)] = (py[b] if a == 0 else px[a] if b == 0 else px[a] * py[b]).sum(1)
        return moments[(a, b)]

    mono = [(2, 0), (1, 1), (0, 2), (1, 0), (0, 1), (0, 0)]  # the columns of A
    M = np.empty((n, 6, 6))
    for i, (ai, bi) in enumerate(mono):
        for j in range(i, 6):
            M[:, i, j] = M[:, j, i] = moment(ai + mono[j][0], bi + mono[j][1])
    diag = np.arange(6)
    M[:, diag, diag] += (1e-13 * np.trace(M, axis1=1, axis2=2))[:, None]
    p = np.tile(np.array([1.0, 0.0, 1.0, 0.0, 0.0, -1.0]), (n, 1))  # start: a centred circle
    rows = np.arange(n)
    for _ in range(8):
        p_new = np.linalg.solve(M[rows], p[rows, :, None])[..., 0]
        p_new /= np.sqrt((p_new * p_new).sum(1))[:, None]
        step = np.abs(p_new - p[rows]).max(1)
        p[rows] = p_new
        rows = rows[step > 1e-13]  # still moving (NaN input stops here)
        if len(rows) == 0:
            break
    Cn = np.empty((n, 3, 3))
    Cn[:, 0, 0], Cn[:, 1, 1], Cn[:, 2, 2] = p[:, 0], p[:, 2], p[:, 5]
    Cn[:, 0, 1] = Cn[:, 1, 0] = p[:, 1] / 2
    Cn[:, 0, 2] = Cn[:, 2, 0] = p[:, 3] / 2
    Cn[:, 1, 2] = Cn[:, 2, 1] = p[:, 4] / 2
    # undo the normalisation: x_n = T q  ->  C = T^T C_n T
    T = np.zeros((n, 3, 3))
    T[:, 0, 0] = s
    T[:, 1, 1] = s
    T[:, 0, 2] = -s * m[:, 0]
    T[:, 1, 2] = -s * m[:, 1]
    T[:, 2, 2] = 1.0
    return normalize_conic(np.swapaxes(T, -1, -2) @ Cn @ T)


def conic_point_distance(C: np.ndarray, q: np.ndarray) -> np.ndarray:
    """First-order (Sampson) signed distance of points to conics, pixels.

    ``d = q_h^T C q_h / ||grad||`` with ``grad = 2 (C q_h)[:2]``; negative inside an ellipse
    (for runecal's sign convention). Accurate to first order near the curve.

    Parameters
    ----------
    C : (N, 3, 3) or (3, 3) float
    q : (N, M, 2) or (M, 2) float, pixels

    Returns
    -------
    d : (N, M) or (M,) float, pixels
    """
    C = normalize_conic(C)
    q = np.asarray(q, float)
    qh = np.concatenate([q, np.ones(q.shape[:-1] + (1,))], -1)
    Cq = qh @ C if C.ndim == 2 else np.einsum("nij,nmj->nmi", C, qh)
    val = (Cq * qh).sum(-1)
    g = 2 * np.linalg.norm(Cq[..., :2], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return val / g


def fit_dual_conics(group: np.ndarray, xy: np.ndarray, normal: np.ndarray, weight: np.ndarray,
                    n_groups: int, center0: np.ndarray, scale0: np.ndarray):
    """Batched weighted dual-conic fit to tangent lines (Ouellet & Hebert [2]).

    Each sample ``i`` contributes the line through its pixel ``x_i`` with unit normal ``n_i``
    (the image gradient direction): ``l_i = (n_u, n_v, -n . x_i)``. A line tangent to the conic
    satisfies ``l^T C* l = 0`` ([2] eqn. 4, [3] sec. 2.2.3), linear in the six entries of the
    dual conic ``C*``. With ``C*[2,2] = 1`` fixed ([2] sec. 3: the ellipse centre is near the
    origin of the normalised frame, so that entry is far from 0) the fit is the linear least
    squares problem ``min sum_i w_i (l_i^T C* l_i)^2`` ([2] eqn. 6), ``w_i`` the weights.

    Conditioning: each group is translated by ``center0`` and scaled by ``1 / scale0`` first
    (Hartley-style, [3] sec. 4.4.4), so the normalised lines have ``c ~ 1``; with ``T`` that
    transform, lines map as ``l' = T^-T l``, hence ``C* = T^-1 C*' T^-T`` and
    ``C = C*^-1 = T^T C*'^-1 T``.

    Parameters
    ----------
    group : (S,) int, sorted ascending
        Group (conic) index of each sample, in ``[0, n_groups)``.
    xy : (S, 2) float, pixels
        Sample positions.
    normal : (S, 2) float
        Unit normals (gradient directions).
    weight : (S,) float
        Weights ``w_i`` of the squared residuals (>= 0); runecal passes ``|grad I|^2``.
    n_groups : int
    center0 : (n_groups, 2) float, pixels
        Normalisation centres (current ellipse centres).
    scale0 : (n_groups,) float, pixels
        Normalisation scales (current semi-major axes).

    Returns
    -------
    C : (n_groups, 3, 3) float
        Normalised primal conics; NaN for groups with fewer than 5 weighted samples or a
        singular system.
    dist : (S,) float, pixels
        Signed distance from each sample pixel to the nearest tangent of the fitted conic
        parallel to its line (positive along ``normal``); NaN where the fit failed.
    """
    group = np.asarray(group, np.intp)
    S = len(group)
    s = 1.0 / np.asarray(scale0, float)
    sg = s[group]
    x = (xy[:, 0] - center0[:, 0].copy()[group]) * sg
    y = (xy[:, 1] - center0[:, 1].copy()[group]) * sg
    a, b = normal[:, 0], normal[:, 1]
    c = -(a * x + b * y)
    counts = np.bincount(group, minlength=n_groups)
    # weighted design rows [a^2, ab, b^2, ac, bc | -c^2] ([2] eqn. 5 with F = 1), scattered into
    # a zero-padded (n_groups, max_count, 6) block so that all normal matrices come from one
    # batched matrix product
    rw = np.sqrt(weight)
    m = int(counts.max()) if S else 1
    starts = np.cumsum(counts) - counts
    pos = np.arange(S) - starts[group]
    Z = np.zeros((n_groups, max(m, 1), 6))
    Z[group, pos, 0] = rw * a * a
    Z[group, pos, 1] = rw * a * b
    Z[group, pos, 2] = rw * b * b
    Z[group, pos, 3] = rw * a * c
    Z[group, pos, 4] = rw * b * c
    Z[group, pos, 5] = -rw * c * c
    G = np.swapaxes(Z, 1, 2) @ Z  # (n_groups, 6, 6)
    Nm = G[:, :5, :5].copy()
    bv = G[:, :5, 5].copy()
    ok = counts >= 5
    # scale-free singularity test on the normal matrices
    diag = np.einsum("nii->ni", Nm)
    ok &= np.all(diag > 0, axis=1)
    Nm[~ok] = np.eye(5)
    bv[~ok] = 0
    # Nm is symmetric positive semi-definite: its 2-norm condition number is the ratio of its
    # extreme eigenvalues (eigvalsh is ~2x cheaper than the SVD of np.linalg.cond)
    with np.errstate(all="ignore"):
        ev = np.abs(np.linalg.eigvalsh(Nm))
        cond = ev.max(1) / ev.min(1)
    ok &= cond < 1e12
    p = np.linalg.solve(Nm, bv[..., None])[..., 0]
    A, B, Cc, D, E = (p[:, i] for i in range(5))
    one = np.ones(n_groups)
    Cs = np.stack([np.stack([A, B / 2, D / 2], -1), np.stack([B / 2, Cc, E / 2], -1),
                   np.stack([D / 2, E / 2, one], -1)], -2)  # normalised dual conic C*'
    # distances of the sample lines to the parallel tangents, in the normalised frame:
    # (n, k) tangent  <=>  C*33 k^2 + 2 (C*13 a + C*23 b) k + n^T C*_2x2 n = 0
    g = group
    qa = 1.0
    qb = (D / 2)[g] * a + (E / 2)[g] * b
    qc = A[g] * a * a + B[g] * a * b + Cc[g] * b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = np.sqrt(qb * qb - qa * qc)
        k1 = (-qb + disc) / qa
        k2 = (-qb - disc) / qa
    d1, d2 = k1 - c, k2 - c  # sample at n.x = -c; tangent n.x = -k: signed offset along n
    dist = np.where(np.abs(d1) < np.abs(d2), d1, d2) / sg
    # back to pixels: C = T^T inv(C*') T
    with np.errstate(all="ignore"):
        Cinv = np.linalg.inv(np.where(ok[:, None, None], Cs, np.eye(3)))
    T = np.zeros((n_groups, 3, 3))
    T[:, 0, 0] = s
    T[:, 1, 1] = s
    T[:, 0, 2] = -s * center0[:, 0]
    T[:, 1, 2] = -s * center0[:, 1]
    T[:, 2, 2] = 1.0
    C = normalize_conic(np.swapaxes(T, -1, -2) @ Cinv @ T)
    C[~ok] = np.nan
    dist[~ok[g]] = np.nan
    return C, dist


def ellipse_perimeter(axes: np.ndarray) -> np.ndarray:
    """Ramanujan's approximation of the ellipse perimeter, pixels."""
    a, b = axes[:, 0], axes[:, 1]
    hh = ((a - b) / np.maximum(a + b, 1e-12)) ** 2
    return np.pi * (a + b) * (1 + 3 * hh / (10 + np.sqrt(4 - 3 * hh)))


def conic_center_shape(C: np.ndarray):
    """Centre (N, 2) and shape matrix S (N, 2, 2) with ``(q - q0)^T S (q - q0) = 1``."""
    A = C[:, :2, :2]
    b = C[:, :2, 2]
    with np.errstate(all="ignore"):
        q0 = -np.linalg.solve(A, b[..., None])[..., 0]
        k = np.einsum("ni,ni->n", b, -q0) - C[:, 2, 2]  # b^T A^-1 b - c
        S = A / k[:, None, None]
    return q0, S


def plane_normals(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two feasible plane orientations of each circle's cone (eq. (2)).

    With the cone ``X^T Q X = 0`` scaled to eigenvalues ``l1 >= l2 > 0 > l3`` and eigenvectors
    ``v1, v2, v3``, the supporting plane's normal is ``h v1 +/- g v3`` with
    ``h = sqrt((l1 - l2)/(l1 - l3))``, ``g = sqrt((l2 - l3)/(l1 - l3))`` (eq. (2), third column of
    ``R_Q``; the two back-facing solutions are dropped).

    Parameters
    ----------
    Q : (N, 3, 3) float
        Conics in undistorted normalized coordinates.

    Returns
    -------
    m : (N, 2, 3) float
        Unit normals, camera frame, oriented as the board's ``z`` axis (into the print, away
        from the camera: ``m_z > 0``).
    ok : (N,) bool
        False where the conic is not a real ellipse (signature not ``(+, +, -)``).
    """
    Q = np.asarray(Q, float)
    fn = _normals_lib()
    if fn is not None and Q.ndim == 3 and Q.shape[1:] == (3, 3):
        # the same per conic, compiled (3x3 Jacobi eigen-decomposition instead of LAPACK's;
        # tests/detect/test_rings.py compares them); the two normals may come in either order
        Qc = np.ascontiguousarray(Q)
        m = np.empty((len(Q), 2, 3))
        ok = np.empty(len(Q), np.bool_)
        fn(len(Q), Qc.ctypes.data, m.ctypes.data, ok.ctypes.data)
        return m, ok
    return _plane_normals_numpy(Q)


def _normals_lib():
    from .._native.loader import NORMALS

    vp = ctypes.c_void_p
    return NORMALS.function("runecal_plane_normals", [ctypes.c_int64, vp, vp, vp])


def _plane_normals_numpy(Q: np.ndarray):
    """numpy implementation of :func:`plane_normals` (the reference)."""
    fin = np.all(np.isfinite(Q), axis=(1, 2))
    if not fin.all():  # LAPACK raises on NaN: those conics are no ellipses (ok False)
        Q = np.where(fin[:, None, None], Q, np.eye(3))
    with np.errstate(all="ignore"):
        lam, V = np.linalg.eigh(Q)  # ascending
    # make the signature (+, +, -): flip when two eigenvalues are negative
    flip = (lam[:, 1] < 0)
    lam = np.where(flip[:, None], -lam[:, ::-1], lam)
    V = np.where(flip[:, None, None], V[:, :, ::-1], V)
    # now lam ascending: l3 = lam[:,0] < 0 < l2 = lam[:,1] <= l1 = lam[:,2]
    l3, l2, l1 = lam[:, 0], lam[:, 1], lam[:, 2]
    ok = (l3 < 0) & (l2 > 0) & np.isfinite(l1) & fin
    den = np.where(ok, l1 - l3, 1.0)
    h = np.sqrt(np.clip((l1 - l2) / den, 0, 1))
    g = np.sqrt(np.clip((l2 - l3) / den, 0, 1))
    v1 = V[:, :, 2]
    v3 = V[:, :, 0]
    m = np.stack([h[:, None] * v1 + g[:, None] * v3, -h[:, None] * v1 + g[:, None] * v3], axis=1)
    m *= np.where(m[..., 2:3] < 0, -1.0, 1.0)
    with np.errstate(all="ignore"):
        m /= np.linalg.norm(m, axis=-1, keepdims=True)
    ok &= np.all(np.isfinite(m), axis=(1, 2))
    return m, ok


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Least-squares homography ``dst ~ H src`` over all points (OpenCV's normalized DLT + LM).

    Parameters
    ----------
    src, dst : (M, 2) float, M >= 4

    Returns
    -------
    H : (3, 3) float with ``H[2, 2] = 1``, or None when degenerate.
    """
    import cv2

    src = np.ascontiguousarray(src, np.float64).reshape(-1, 2)
    dst = np.ascontiguousarray(dst, np.float64).reshape(-1, 2)
    if len(src) < 4 or not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        return None
    try:
        H, _ = cv2.findHomography(src, dst, 0)
    except cv2.error:
        return None
    if H is None or not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-300:
        return None
    return H / H[2, 2]


def apply_h(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply a homography (3, 3) to points (M, 2)."""
    ph = p @ H[:, :2].T + H[:, 2]
    with np.errstate(all="ignore"):
        return ph[:, :2] / ph[:, 2:3]
