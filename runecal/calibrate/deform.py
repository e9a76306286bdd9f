"""The target's own geometry, estimated with the camera: print scale and a bowed sheet.

A calibration that takes the printed target to be exactly its description blames the lens for
the printer and the board: an anisotropic print scale of 0.1 % (0.3 mm over A4) or a 1-2 mm bow
moves every dot by far more than its centre noise, so the solver bends the distortion to absorb
it and rejects the dots it cannot. This module solves the intrinsics, every view's pose and a
:class:`runecal.targets.deform.SheetDeformation` jointly (Gauss-Newton / Levenberg-Marquardt on
the inlier dots), with the deformation parameters' covariance.

Parameters of the deformation (``theta``, ``D`` of them, in this order):

- ``aniso`` (when the model has a scale): ``scale_x = 1 + aniso``, ``scale_y = 1``. A common
  scale of the whole sheet is not observable from images (it trades exactly with the distance of
  every pose), so only the ratio x/y is estimated; the absolute scale comes from the description
  or from a measured scale bar (``measured_scale``). The same gauge puts every length of the
  estimate, heights included, in units of the print's y scale (a 0.1 % effect).
- ``c_ij`` (mm) for the height-field monomials ``s**i t**j`` of
  :func:`runecal.targets.deform.height_terms` up to the model's order. Degrees 0 and 1 are the
  pose's gauge and are left out.

Models, by name: ``none``; ``scale`` (aniso only); ``bow`` (mrcal's ``calobject_warp`` shape:
``s**2`` and ``t**2``); ``quadratic`` (aniso + every degree-2 term: bow x, bow y and the twist
``s t``); ``cubic`` and ``quartic`` (aniso + the height field to degree 3 or 4); ``auto`` (the
richest model up to ``quartic`` that the session determines and that the data prefer by the
Bayesian information criterion; see :func:`choose_deformation`); ``free`` (the ``auto`` sheet,
then every dot free around it: :func:`fit_free_points`).

Symbols: ``V`` views, ``N`` inlier observations, ``I`` intrinsics, ``D`` deformation
parameters.

References
----------
.. [1] D. Kogan, mrcal: calibration-object warp (``calobject_warp``), mrcal documentation,
   "Formulation" (a parabola in x and y over the board).
.. [2] T. Schöps, V. Larsson, M. Pollefeys, T. Sattler, "Why having 10,000 parameters in your
   camera model is better than twelve", CVPR 2020 (pattern points free in the bundle
   adjustment).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..targets.deform import SheetDeformation, height_terms

__all__ = ["DEFORMATION_CHOICES", "DeformationModel", "DeformationFit", "fit_deformation",
           "choose_deformation", "auto_deformation", "undetermined_reason", "FreePointsFit", "fit_free_points"]

#: Names accepted by ``CalibrationParams.deformation`` / ``--deformation``.
DEFORMATION_CHOICES = ("auto", "none", "scale", "bow", "quadratic", "cubic", "quartic", "free")

#: Candidates ``auto`` considers, simplest first.
_AUTO_LADDER = ("none", "scale", "quadratic", "cubic", "quartic")


@dataclass(frozen=True)
class DeformationModel:
    """Which deformation parameters a solve estimates.

    Attributes
    ----------
    name : str
    scale : bool
        Estimate the x/y print-scale ratio.
    terms : tuple of (int, int)
        Height-field monomials ``s**i t**j`` estimated.
    """

    name: str
    scale: bool
    terms: tuple

    @classmethod
    def from_name(cls, name: str) -> "DeformationModel":
        if name == "none":
            return cls(name, False, ())
        if name == "scale":
            return cls(name, True, ())
        if name == "bow":
            return cls(name, False, ((2, 0), (0, 2)))
        orders = {"quadratic": 2, "cubic": 3, "quartic": 4}
        if name in orders:
            return cls(name, True, height_terms(orders[name]))
        raise ValueError(f"deformation model must be one of {DEFORMATION_CHOICES[1:]}, got {name!r}")

    @property
    def n_params(self) -> int:
        return int(self.scale) + len(self.terms)

    @property
    def param_names(self) -> list[str]:
        return (["aniso"] if self.scale else []) + [f"c{i}{j}" for i, j in self.terms]

    def deformation(self, theta: np.ndarray, sheet_size: tuple[float, float]) -> SheetDeformation:
        """The :class:`SheetDeformation` of parameter vector ``theta`` ((D,))."""
        theta = np.asarray(theta, float).reshape(self.n_params)
        k = 0
        sx = 1.0
        if self.scale:
            sx = 1.0 + float(theta[0])
            k = 1
        return SheetDeformation(sheet_size, sx, 1.0, tuple((t, float(c)) for t, c in zip(self.terms, theta[k:])))

    def theta_of(self, deformation: SheetDeformation | None) -> np.ndarray:
        """Parameter vector of an existing deformation (its terms outside the model dropped)."""
        theta = np.zeros(self.n_params)
        if deformation is None:
            return theta
        k = 0
        if self.scale:
            theta[0] = deformation.scale_x / deformation.scale_y - 1.0
            k = 1
        d = dict(deformation.height)
        for i, t in enumerate(self.terms):
            theta[k + i] = d.get(t, 0.0)
        return theta

    def point_jacobian(self, p_design: np.ndarray, sheet_size: tuple[float, float]) -> np.ndarray:
        """``d p / d theta`` for designed points: (K, 3, D), mm per unit of each parameter."""
        p_design = np.asarray(p_design, float)
        J = np.zeros((len(p_design), 3, self.n_params))
        k = 0
        if self.scale:
            J[:, 0, 0] = p_design[:, 0]
            k = 1
        W, H = sheet_size
        s = 2.0 * p_design[:, 0] / W - 1.0
        t = 2.0 * p_design[:, 1] / H - 1.0
        for m, (i, j) in enumerate(self.terms):
            J[:, 2, k + m] = s ** i * t ** j
        return J


@dataclass(frozen=True)
class DeformationFit:
    """Result of a joint camera + poses + deformation solve.

    Attributes
    ----------
    model : DeformationModel
    deformation : SheetDeformation
    theta : (D,) float
    sigma : (D,) float
        1-sigma of each parameter (``aniso`` unitless, ``c_ij`` mm), from the Gauss-Newton
        covariance scaled by the residuals' noise estimate.
    covariance : (I + D, I + D) float
        Covariance of the intrinsics and the deformation parameters (poses marginalised).
    intrinsics : (I,) float
        ``fx fy cx cy`` then the distortion (OpenCV order).
    rt_cam_board : (V, 6) float
        Poses (NaN rows for views that took no part).
    rms_per_coordinate_px : float
    n_residuals : int
        ``2 N``.
    bic : float
        ``n ln(RSS / n) + k ln(n)`` with ``n = 2 N`` and ``k`` every estimated parameter.
    max_correlation : float
        Largest |correlation| between a deformation parameter and an intrinsic: near 1 the
        session cannot tell the target's shape from the lens.
    """

    model: DeformationModel
    deformation: SheetDeformation
    theta: np.ndarray
    sigma: np.ndarray
    covariance: np.ndarray
    intrinsics: np.ndarray
    rt_cam_board: np.ndarray
    rms_per_coordinate_px: float
    n_residuals: int
    bic: float
    max_correlation: float

    def summary(self) -> dict:
        """JSON-friendly description (parameters with sigmas, bow in mm)."""
        out = {"model": self.model.name, "deformation": self.deformation.to_dict(),
               "parameters": {n: {"value": float(v), "sigma": float(s)}
                              for n, v, s in zip(self.model.param_names, self.theta, self.sigma)},
               "rms_per_coordinate_px": self.rms_per_coordinate_px, "bic": self.bic,
               "max_correlation_with_intrinsics": self.max_correlation}
        bx, by = self.deformation.bow_mm()
        out["bow_x_mm"], out["bow_y_mm"] = bx, by
        out["scale_ratio_x_over_y"] = self.deformation.scale_x / self.deformation.scale_y
        return out


def _project_with_jacobians(intr: np.ndarray, n_dist: int, rt: np.ndarray, p: np.ndarray):
    """Project board points ``p`` ((K, 3) mm) with OpenCV's model and its analytic Jacobians.

    Returns
    -------
    q : (K, 2) float, pixels
    J_pose : (2K, 6)  d q / d (r, t)
    J_intr : (2K, I)  d q / d (fx, fy, cx, cy, dist...)
    J_p : (K, 2, 3)   d q / d p_board
    """
    import cv2

    K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
    dist = np.asarray(intr[4:4 + n_dist], float)
    q, J = cv2.projectPoints(p.reshape(-1, 1, 3), rt[:3].reshape(3, 1), rt[3:].reshape(3, 1), K, dist)
    J_pose = J[:, :6]
    J_intr = np.c_[J[:, 6:10], J[:, 10:10 + n_dist]]
    R = cv2.Rodrigues(rt[:3].reshape(3, 1))[0]
    J_t = J[:, 3:6].reshape(-1, 2, 3)  # d q / d p_cam, since p_cam = R p + t
    return q.reshape(-1, 2), J_pose, J_intr, J_t @ R


def _gather(obs, inlier, view_active):
    views = [v for v in range(obs.n_views) if view_active[v] and int(np.sum(inlier[v])) > 0]
    return views, [(obs.point_index[v][inlier[v]], obs.q[v][inlier[v]], obs.weight[v][inlier[v]]) for v in views]


def _solve_arrow(M: np.ndarray, rhs: np.ndarray, G: int) -> np.ndarray:
    """Solve ``M x = rhs`` for a block-arrow ``M``: a global block of ``G`` parameters coupled to
    independent 6-parameter blocks (one pose per view) that are not coupled to each other.

    By the Schur complement of the pose blocks: ``O(V (G^2 + 36 G))`` instead of a dense solve
    of ``G + 6 V`` unknowns. Raises ``numpy.linalg.LinAlgError`` when a block is singular.
    """
    V = (len(rhs) - G) // 6
    idx = G + 6 * np.arange(V)[:, None] + np.arange(6)
    Vb = M[idx[:, :, None], idx[:, None, :]]                 # (V, 6, 6)
    W = M[:G, G:].reshape(G, V, 6).transpose(1, 0, 2)        # (V, G, 6)
    rb = rhs[G:].reshape(V, 6)
    Vi_Wt = np.linalg.solve(Vb, W.transpose(0, 2, 1))        # (V, 6, G)
    Vi_rb = np.linalg.solve(Vb, rb[..., None])[..., 0]       # (V, 6)
    S = M[:G, :G] - np.einsum("kga,kah->gh", W, Vi_Wt)
    xg = np.linalg.solve(S, rhs[:G] - np.einsum("kga,ka->g", W, Vi_rb))
    return np.r_[xg, (Vi_rb - np.einsum("kag,g->ka", Vi_Wt, xg)).ravel()]


def _levenberg_marquardt(x: np.ndarray, cost_of, normal_of, max_iterations: int, tol: float, tries: int = 10,
                         solve=np.linalg.solve):
    """Minimise a sum of squares by Levenberg-Marquardt.

    ``cost_of(x)`` is the sum of squares, ``normal_of(x)`` the Gauss-Newton normal equations
    ``(J^T J, J^T r)`` at ``x``, ``solve(M, rhs)`` solves the damped system (a structured
    solver such as :func:`_solve_arrow`). The columns are scaled by ``sqrt(diag(J^T J))`` so that
    the damping ``lam`` treats every parameter alike; a step is taken only when it lowers the
    cost. Stops when the relative decrease falls below ``tol`` or no damping gives a decrease.

    Returns
    -------
    x : (n,) float
    cost : float
    """
    cost = cost_of(x)
    lam = 1e-3
    for _ in range(max_iterations):
        A, b = normal_of(x)
        d = np.sqrt(np.maximum(np.diag(A), 1e-30))
        An = A / np.outer(d, d)
        bn = b / d
        eye = np.eye(len(b))
        for _try in range(tries):
            try:
                step = -solve(An + lam * eye, bn) / d
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            x_n = x + step
            cost_n = cost_of(x_n)
            if np.isfinite(cost_n) and cost_n < cost:
                rel = (cost - cost_n) / max(cost, 1e-300)
                x, cost = x_n, cost_n
                lam = max(lam / 10, 1e-12)
                break
            lam *= 10
        else:
            break
        if rel < tol:
            break
    return x, cost


def fit_deformation(obs, points: np.ndarray, inlier, view_active, intrinsics: np.ndarray, rt_cam_board: np.ndarray,
                    n_dist: int, model: DeformationModel | str, sheet_size: tuple[float, float],
                    start: SheetDeformation | None = None, max_iterations: int = 20,
                    tol: float = 1e-9) -> DeformationFit:
    """Solve intrinsics, poses and the sheet's deformation jointly on the inlier dots.

    Parameters
    ----------
    obs : Observations
    points : (P, 3) float, mm, board frame
        The target's *designed* points (``Target.dot_xyz``).
    inlier : sequence of V (N_i,) bool
        Dots taking part.
    view_active : (V,) bool
    intrinsics : (I,) float
        Start: ``fx fy cx cy`` and ``n_dist`` distortion coefficients (OpenCV order).
    rt_cam_board : (V, 6) float
        Start poses.
    n_dist : int
        4, 5, 8 or 12.
    model : DeformationModel or str
    sheet_size : (float, float), mm
    start : SheetDeformation, optional
        Start of the deformation (its terms outside ``model`` are dropped).
    max_iterations : int
        Levenberg-Marquardt iterations.
    tol : float
        Stop when the relative decrease of the cost falls below this.

    Returns
    -------
    DeformationFit
    """
    if isinstance(model, str):
        model = DeformationModel.from_name(model)
    points = np.asarray(points, float)
    views, data = _gather(obs, inlier, view_active)
    if not views:
        raise ValueError("no inlier observations to fit a deformation to")
    I = 4 + n_dist
    D = model.n_params
    G = I + D
    V = len(views)
    dpdth = model.point_jacobian(points, sheet_size)          # (P, 3, D)
    intr = np.array(intrinsics[:I], float)
    theta = model.theta_of(start)
    rt = np.array([rt_cam_board[v] for v in views], float)

    def evaluate(intr, theta, rt, jac: bool):
        deformation = model.deformation(theta, sheet_size)
        p_all = deformation.apply(points)
        cost = 0.0
        blocks = []
        for k, (pidx, q, w) in enumerate(data):
            qh, J_pose, J_intr, J_p = _project_with_jacobians(intr, n_dist, rt[k], p_all[pidx])
            r = ((qh - q) * w[:, None]).reshape(-1)
            cost += float(r @ r)
            if jac:
                J_th = np.einsum("kab,kbd->kad", J_p, dpdth[pidx]).reshape(2 * len(pidx), D)
                wr = np.repeat(w, 2)[:, None]
                blocks.append((r, np.c_[J_intr, J_th] * wr, J_pose * wr))
        return cost, blocks

    n_res = 2 * sum(len(d[0]) for d in data)

    def unpack(x):
        return x[:I], x[I:G], x[G:].reshape(V, 6)

    def normal_of(x):
        # normal equations, global block (intrinsics + deformation) first, then 6 per view
        _, blocks = evaluate(*unpack(x), True)
        n = G + 6 * V
        A = np.zeros((n, n))
        b = np.zeros(n)
        for k, (r, Jg, Jp) in enumerate(blocks):
            sl = slice(G + 6 * k, G + 6 * k + 6)
            A[:G, :G] += Jg.T @ Jg
            A[:G, sl] = Jg.T @ Jp
            A[sl, :G] = A[:G, sl].T
            A[sl, sl] = Jp.T @ Jp
            b[:G] += Jg.T @ r
            b[sl] = Jp.T @ r
        return A, b

    x, _ = _levenberg_marquardt(np.r_[intr, theta, rt.ravel()], lambda x: evaluate(*unpack(x), False)[0],
                                normal_of, max_iterations, tol, solve=lambda M, rhs: _solve_arrow(M, rhs, G))
    intr, theta, rt = unpack(x)
    # covariance of the global block with the poses marginalised (Schur complement)
    cost, blocks = evaluate(intr, theta, rt, True)
    S = np.zeros((G, G))
    for r, Jg, Jp in blocks:
        Agg, Agp, App = Jg.T @ Jg, Jg.T @ Jp, Jp.T @ Jp
        S += Agg - Agp @ np.linalg.solve(App, Agp.T)
    k_all = G + 6 * V
    sigma2 = cost / max(n_res - k_all, 1)
    try:
        cov = np.linalg.inv(S) * sigma2
    except np.linalg.LinAlgError:
        cov = np.full((G, G), np.inf)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    max_corr = float(np.nanmax(np.abs(corr[I:, :I]))) if D and np.all(np.isfinite(corr[I:, :I])) else (
        0.0 if not D else 1.0)
    rt_out = np.full((obs.n_views, 6), np.nan)
    rt_out[views] = rt
    rms = float(np.sqrt(cost / n_res))
    bic = float(n_res * np.log(max(cost, 1e-300) / n_res) + k_all * np.log(n_res))
    return DeformationFit(model=model, deformation=model.deformation(theta, sheet_size), theta=theta,
                          sigma=sd[I:], covariance=cov, intrinsics=intr, rt_cam_board=rt_out,
                          rms_per_coordinate_px=rms, n_residuals=n_res, bic=bic, max_correlation=max_corr)


@dataclass(frozen=True)
class FreePointsFit:
    """Every target point free (a bundle adjustment of the pattern), the parametric sheet as prior.

    Attributes
    ----------
    base : DeformationFit
        The parametric model the offsets are measured from (their prior mean).
    offsets : (P, 3) float, mm, board frame
        Each point's position minus ``base.deformation.apply(design)``; zero for points never
        observed.
    offset_sigma : (P, 3) float, mm
        1-sigma of each offset (poses, intrinsics and the other points marginalised).
    intrinsics : (I,) float
    rt_cam_board : (V, 6) float
    rms_per_coordinate_px : float
    prior_mm : float
        Standard deviation of the offsets' prior.
    """

    base: DeformationFit
    offsets: np.ndarray
    offset_sigma: np.ndarray
    intrinsics: np.ndarray
    rt_cam_board: np.ndarray
    rms_per_coordinate_px: float
    prior_mm: float

    def points(self, p_design: np.ndarray) -> np.ndarray:
        """The estimated physical points ((P, 3) mm) of the designed ones."""
        return self.base.deformation.apply(p_design) + self.offsets


def fit_free_points(obs, points: np.ndarray, inlier, view_active, base: DeformationFit, n_dist: int,
                    prior_mm: float = 0.1, max_iterations: int = 15, tol: float = 1e-9) -> FreePointsFit:
    """Bundle-adjust every target point, with the parametric sheet ``base`` as a Gaussian prior.

    The pattern's points are free up to what the prior holds: a similarity of the whole point
    set trades with the poses, and the prior (each offset ~ N(0, ``prior_mm``**2) per axis)
    fixes it. This is Schöps et al.'s dense pattern model [2]_ with runecal's parametric
    sheet as its mean: what a printer's local errors or a warped board do beyond a smooth
    height field is absorbed by the offsets, so they cannot bias the camera.

    Parameters
    ----------
    obs : Observations
    points : (P, 3) float, mm
        Designed points.
    inlier, view_active
        As for :func:`fit_deformation`.
    base : DeformationFit
        Parametric solve to start from (its intrinsics, poses and sheet).
    n_dist : int
    prior_mm : float, mm
        Prior standard deviation of a point's offset from the parametric sheet. 0.1 mm is
        generous for a laser print (toner placement is good to ~0.02 mm); raise it for a
        hand-made target.

    Returns
    -------
    FreePointsFit
    """
    points = np.asarray(points, float)
    views, data = _gather(obs, inlier, view_active)
    I = 4 + n_dist
    P = len(points)
    V = len(views)
    p0 = base.deformation.apply(points)
    intr = np.array(base.intrinsics[:I], float)
    rt = np.array([base.rt_cam_board[v] for v in views], float)
    off = np.zeros((P, 3))
    n_res = 2 * sum(len(d[0]) for d in data)
    sigma_px = max(base.rms_per_coordinate_px, 1e-6)
    wp = sigma_px / prior_mm  # prior residual = offset * wp, in pixels
    n = I + 3 * P + 6 * V
    op = I  # offsets' first column

    def evaluate(intr, off, rt, jac):
        p_all = p0 + off
        cost = float(np.sum((off * wp) ** 2))
        parts = []
        for k, (pidx, q, w) in enumerate(data):
            qh, J_pose, J_intr, J_p = _project_with_jacobians(intr, n_dist, rt[k], p_all[pidx])
            r = ((qh - q) * w[:, None]).reshape(-1)
            cost += float(r @ r)
            if jac:
                parts.append((pidx, w, r, J_intr * np.repeat(w, 2)[:, None], J_pose * np.repeat(w, 2)[:, None],
                              J_p * w[:, None, None]))
        return cost, parts

    def normal(parts, off):
        A = np.zeros((n, n))
        b = np.zeros(n)
        for k, (pidx, w, r, Ji, Jr, Jp) in enumerate(parts):
            sv = slice(I + 3 * P + 6 * k, I + 3 * P + 6 * k + 6)
            A[:I, :I] += Ji.T @ Ji
            A[:I, sv] += Ji.T @ Jr
            A[sv, sv] += Jr.T @ Jr
            b[:I] += Ji.T @ r
            b[sv] += Jr.T @ r
            r2 = r.reshape(-1, 2)
            Ji2 = Ji.reshape(-1, 2, I)
            Jr2 = Jr.reshape(-1, 2, 6)
            cols = op + 3 * pidx[:, None] + np.arange(3)          # (K, 3)
            # point-point (3x3 per point), point-intrinsics, point-pose, gradient
            App = np.einsum("kai,kaj->kij", Jp, Jp)
            Api = np.einsum("kai,kaj->kij", Jp, Ji2)
            Apr = np.einsum("kai,kaj->kij", Jp, Jr2)
            bp = np.einsum("kai,ka->ki", Jp, r2)
            A[cols[:, :, None], cols[:, None, :]] += App
            A[cols[:, :, None], np.arange(I)[None, None, :]] += Api
            A[np.arange(I)[None, :, None], cols[:, None, :]] += np.transpose(Api, (0, 2, 1))
            A[cols[:, :, None], np.arange(sv.start, sv.stop)[None, None, :]] += Apr
            A[np.arange(sv.start, sv.stop)[None, :, None], cols[:, None, :]] += np.transpose(Apr, (0, 2, 1))
            b[cols] += bp
        idx = np.arange(op, op + 3 * P)
        A[idx, idx] += wp ** 2
        b[idx] += wp ** 2 * off.reshape(-1)
        A[I + 3 * P:, :I] = A[:I, I + 3 * P:].T  # the intrinsics-pose blocks were filled on one side
        return A, b

    def unpack(x):
        return x[:I], x[op:op + 3 * P].reshape(P, 3), x[I + 3 * P:].reshape(V, 6)

    def normal_of(x):
        i, o, r = unpack(x)
        return normal(evaluate(i, o, r, True)[1], o)

    x, _ = _levenberg_marquardt(np.r_[intr, off.ravel(), rt.ravel()], lambda x: evaluate(*unpack(x), False)[0],
                                normal_of, max_iterations, tol, tries=8)
    intr, off, rt = unpack(x)
    cost, parts = evaluate(intr, off, rt, True)
    A, _ = normal(parts, off)
    sigma2 = cost / max(n_res - (I + 6 * V), 1)
    try:
        cov_diag = np.diag(np.linalg.inv(A)) * sigma2
    except np.linalg.LinAlgError:
        cov_diag = np.full(n, np.inf)
    osig = np.sqrt(np.clip(cov_diag[op:op + 3 * P], 0, None)).reshape(P, 3)
    rt_out = np.full((obs.n_views, 6), np.nan)
    rt_out[views] = rt
    r_only = cost - float(np.sum((off * wp) ** 2))
    return FreePointsFit(base=base, offsets=off, offset_sigma=osig, intrinsics=intr, rt_cam_board=rt_out,
                         rms_per_coordinate_px=float(np.sqrt(max(r_only, 0.0) / n_res)), prior_mm=float(prior_mm))


#: What a session must give for a deformation model to count as determined: the largest
#: 1-sigma of the x/y scale ratio (2e-4 = 0.06 mm over A4), of a height coefficient (mm), and
#: the largest |correlation| of a deformation parameter with an intrinsic.
MAX_ANISO_SIGMA = 2e-4
MAX_HEIGHT_SIGMA_MM = 0.1
MAX_CORRELATION = 0.995


def undetermined_reason(fit: DeformationFit, max_aniso_sigma: float = MAX_ANISO_SIGMA,
                        max_height_sigma_mm: float = MAX_HEIGHT_SIGMA_MM,
                        max_correlation: float = MAX_CORRELATION) -> str | None:
    """Why the session does not determine ``fit``'s deformation, or None when it does."""
    if fit.model.n_params == 0:
        return None
    if not np.all(np.isfinite(fit.sigma)):
        return "the normal equations are singular"
    k = 0
    if fit.model.scale:
        if fit.sigma[0] > max_aniso_sigma:
            return f"print-scale ratio sigma {fit.sigma[0]:.2g} > {max_aniso_sigma:g}"
        k = 1
    if len(fit.sigma) > k and np.max(fit.sigma[k:]) > max_height_sigma_mm:
        j = int(np.argmax(fit.sigma[k:]))
        return (f"height term {fit.model.param_names[k + j]} sigma {fit.sigma[k + j]:.2g} mm "
                f"> {max_height_sigma_mm:g} mm")
    if fit.max_correlation > max_correlation:
        return f"a deformation parameter correlates {fit.max_correlation:.4f} with the intrinsics"
    return None


def choose_deformation(fits: dict, max_aniso_sigma: float = MAX_ANISO_SIGMA,
                       max_height_sigma_mm: float = MAX_HEIGHT_SIGMA_MM,
                       max_correlation: float = MAX_CORRELATION) -> tuple[str, list[str]]:
    """Pick the model ``auto`` uses among fitted candidates.

    The richest candidate (in the order none < scale < quadratic < cubic < quartic) that the
    session determines (every parameter's sigma below the bounds, no parameter confounded with
    the intrinsics) and that lowers the Bayesian information criterion against the previous
    accepted one.

    Parameters
    ----------
    fits : dict of str -> DeformationFit
    max_aniso_sigma, max_height_sigma_mm, max_correlation : float
        The bounds of :func:`undetermined_reason` (module constants by default).

    Returns
    -------
    name : str
    notes : list of str
        Why each richer candidate was not taken.
    """
    chosen = "none"
    notes = []
    for name in _AUTO_LADDER[1:]:
        if name not in fits:
            continue
        why = undetermined_reason(fits[name], max_aniso_sigma, max_height_sigma_mm, max_correlation)
        if why is not None:
            notes.append(f"{name}: not determined by this session ({why})")
            continue
        if chosen in fits and fits[name].bic >= fits[chosen].bic:
            notes.append(f"{name}: no better by BIC ({fits[name].bic:.1f} >= {fits[chosen].bic:.1f})")
            continue
        chosen = name
    return chosen, notes


def auto_deformation(fit_model) -> tuple[DeformationFit, list[str]]:
    """The ``auto`` model: fit candidates up the ladder, keep what :func:`choose_deformation` picks.

    ``fit_model(name) -> DeformationFit`` fits one candidate. The ladder stops once two richer
    models in a row are not taken (a session that rejects cubic and quartic has no use for more).

    Returns
    -------
    fit : DeformationFit
        The chosen candidate's fit.
    notes : list of str
        Why the richer candidates fitted were not taken.
    """
    fits, chosen, misses, notes = {}, "none", 0, []
    for m in _AUTO_LADDER:
        fits[m] = fit_model(m)
        new, notes = choose_deformation(fits)
        misses = 0 if new != chosen or m == "none" else misses + 1
        chosen = new
        if misses == 2:
            break
    return fits[chosen], notes
