"""One side of a comparison: a calibrated camera with whatever evidence came with it.

A :class:`Session` is built from a camera file (``.yaml`` OpenCV FileStorage, or an mrcal
``.cameramodel``) or directly from a :class:`runecal.calibrate.CalibrationResult`. It always
holds an ``mrcal.cameramodel`` (converted from the OpenCV form when needed, so that
``mrcal.projection_diff`` works on any pair) and, when available, the parameter sigmas, the
residuals and the observed pixels (coverage).

What is available depends on the source:

============================  =========  ==============  ======================  ==========
source                        sigmas     uncertainty map residuals / coverage    RMS
============================  =========  ==============  ======================  ==========
``.yaml`` with ``sigma_*``    from file  not available   not available           from file
``.cameramodel`` + opt. inp.  computed   yes (mrcal)     yes                     computed
``.cameramodel`` without      no         not available   not available           no
CalibrationResult             result's   yes (mrcal)     yes (inliers)           result's
============================  =========  ==============  ======================  ==========

Sigmas computed from a ``.cameramodel``'s optimisation inputs are mrcal's: the intrinsics block
of ``s^2 (J^T J)^-1`` at the solution (regularisation terms included, as in mrcal's own
uncertainty), with ``s^2 = sum(r^2) / (N_meas - N_state)`` from the point/board residuals.

Symbols: ``N`` observations, ``I`` intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Camera, read_camera
from ..errors import CameraFileError

__all__ = ["Session", "load_session", "session_from_camera", "session_from_result", "mrcal_model_from_camera",
           "intrinsic_names"]

_DIST_NAMES = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4"]
_OPENCV_MRCAL = {0: "LENSMODEL_PINHOLE", 4: "LENSMODEL_OPENCV4", 5: "LENSMODEL_OPENCV5",
                 8: "LENSMODEL_OPENCV8", 12: "LENSMODEL_OPENCV12"}


def intrinsic_names(lensmodel: str, n: int) -> list[str]:
    """Names of an mrcal intrinsics vector of length ``n``: ``fx fy cx cy`` then the lens's own."""
    if "OPENCV" in lensmodel or lensmodel == "LENSMODEL_PINHOLE":
        return (["fx", "fy", "cx", "cy"] + _DIST_NAMES)[:n]
    return ["fx", "fy", "cx", "cy"] + [f"c{i}" for i in range(n - 4)]


@dataclass(frozen=True)
class Session:
    """A calibrated camera and the evidence of its calibration.

    Attributes
    ----------
    label : str
        Short name used in tables and figures ("A", "rune", ...).
    source : str
        Where it came from (path as given, or "calibration result").
    model : mrcal.cameramodel
        The camera; its extrinsics are ignored by the comparison unless asked.
    lensmodel : str
        mrcal lens model string.
    intrinsics : (I,) float
        ``fx fy cx cy`` then the distortion parameters (mrcal's layout, = OpenCV's order).
    names : list of str
        Name of each entry of ``intrinsics``.
    sigma : dict of str -> float
        1-sigma of the parameters that have one (same units as the parameter).
    sigma_source : str
        How ``sigma`` was obtained ("" when none).
    has_uncertainty : bool
        ``model`` carries its optimisation inputs, so mrcal's projection uncertainty exists.
    rms_per_point_px, rms_per_coordinate_px : float, pixels
        Reprojection RMS (docs/conventions.md); NaN when unknown.
    residuals : (N, 2) float, pixels, or None
        Reprojection residuals of the inlier observations.
    q_observed : (N, 2) float, pixels, or None
        The observed pixels (coverage).
    n_views : int
        Views used (-1 when unknown).
    notes : tuple of str
        What is missing and why.
    """

    label: str
    source: str
    model: Any
    lensmodel: str
    intrinsics: np.ndarray
    names: list
    sigma: dict = field(default_factory=dict)
    sigma_source: str = ""
    has_uncertainty: bool = False
    rms_per_point_px: float = float("nan")
    rms_per_coordinate_px: float = float("nan")
    residuals: np.ndarray | None = None
    q_observed: np.ndarray | None = None
    n_views: int = -1
    notes: tuple = ()

    @property
    def imagersize(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        w, h = self.model.imagersize()
        return int(w), int(h)


def mrcal_model_from_camera(camera: Camera):
    """``mrcal.cameramodel`` (LENSMODEL_PINHOLE/OPENCV4/5/8/12) of an OpenCV-form camera.

    Raises
    ------
    ValueError
        If the camera has skew (``K[0, 1] != 0``), which mrcal's OpenCV models cannot hold.
    """
    import mrcal

    if abs(camera.K[0, 1]) > 1e-12 * abs(camera.K[0, 0]):
        raise ValueError(f"camera {camera.name!r} has skew K[0,1] = {camera.K[0, 1]:g}; mrcal models have none")
    lm = _OPENCV_MRCAL[len(camera.dist)]
    intr = np.r_[camera.fx, camera.fy, camera.cx, camera.cy, camera.dist].astype(float)
    return mrcal.cameramodel(intrinsics=(lm, intr), imagersize=np.array(camera.size, np.int32),
                             rt_cam_ref=np.zeros(6))


def _evidence_from_inputs(oi: dict, icam: int = 0) -> tuple[np.ndarray, np.ndarray, int]:
    """Residuals, observed pixels and view count from mrcal optimisation inputs (camera ``icam``)."""
    import mrcal

    res, qs = [], []
    if oi.get("observations_point") is not None and len(oi["observations_point"]):
        r, q = mrcal.measurements_point(oi, icam_intrinsics=icam, return_observations=True)
        res.append(np.asarray(r).reshape(-1, 2))
        qs.append(np.asarray(q)[..., :2].reshape(-1, 2))
    if oi.get("observations_board") is not None and len(oi["observations_board"]):
        r, q = mrcal.measurements_board(oi, icam_intrinsics=icam, return_observations=True)
        res.append(np.asarray(r).reshape(-1, 2))
        qs.append(np.asarray(q)[..., :2].reshape(-1, 2))
    views = set()
    for key in ("indices_point_camintrinsics_camextrinsics", "indices_frame_camintrinsics_camextrinsics"):
        idx = oi.get(key)
        if idx is not None and len(idx):
            idx = np.asarray(idx)
            sel = idx[:, 1] == icam
            views.update((key[:6], int(v)) for v in (idx[sel, 2] if key.startswith("indices_point") else idx[sel, 0]))
    r = np.concatenate(res) if res else np.zeros((0, 2))
    q = np.concatenate(qs) if qs else np.zeros((0, 2))
    return r, q, len(views)


def _sigmas_from_inputs(oi: dict, icam: int, names: list[str], residuals: np.ndarray) -> dict[str, float]:
    """1-sigma of camera ``icam``'s intrinsics from mrcal's J^T J at the solution."""
    import mrcal

    _, x, J, fac = mrcal.optimizer_callback(**oi, no_jacobian=False, no_factorization=False)
    i0 = mrcal.state_index_intrinsics(icam, **oi)
    nI = mrcal.num_states_intrinsics(**oi)
    if i0 is None or nI <= 0 or fac is None:
        return {}
    nstate = J.shape[1]
    dof = len(residuals) * 2 - nstate
    if dof <= 0:
        return {}
    s2 = float(np.sum(residuals ** 2)) / dof
    bt = np.zeros((nI, nstate))
    bt[np.arange(nI), i0 + np.arange(nI)] = 1.0
    cov_packed = fac.solve_xt_JtJ_bt(bt)[:, i0:i0 + nI]
    scale = np.ones(nstate)
    mrcal.unpack_state(scale, **oi)
    s = scale[i0:i0 + nI]
    var = s2 * np.diag(cov_packed) * s * s
    # the state holds only the optimised intrinsics; map them to names
    nfree = len(var)
    core = bool(oi.get("do_optimize_intrinsics_core", True))
    dist = bool(oi.get("do_optimize_intrinsics_distortions", True))
    free_names = (names[:4] if core else []) + (names[4:] if dist else [])
    if len(free_names) != nfree:
        return {}
    return {n: float(np.sqrt(v)) for n, v in zip(free_names, var) if v >= 0}


def load_session(path: str | Path, label: str | None = None) -> Session:
    """Read a camera file as a :class:`Session`.

    Parameters
    ----------
    path : path-like
        ``.cameramodel`` (mrcal) or any OpenCV FileStorage camera file (``.yaml``, ``.yml``,
        ``.xml``, ``.json`` with ``camera_matrix``).
    label : str, optional
        Default: the file's stem.

    Raises
    ------
    CameraFileError
        If the file cannot be read.
    """
    p = Path(path)
    label = label or p.stem
    if not p.is_file():
        raise CameraFileError(f"camera file not found: {path}")
    if p.suffix == ".cameramodel":
        import mrcal

        try:
            m = mrcal.cameramodel(str(p))
        except Exception as e:  # mrcal raises plain Exception/CameramodelParseException on bad files
            raise CameraFileError(f"cannot read mrcal camera model {path}: {str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__}") from None
        lm, intr = m.intrinsics()
        names = intrinsic_names(lm, len(intr))
        oi = m.optimization_inputs()
        notes: list[str] = []
        if oi is None:
            notes.append("no optimisation inputs in the model: sigmas, projection uncertainty, residuals and "
                         "coverage not available")
            return Session(label=label, source=str(path), model=m, lensmodel=lm, intrinsics=np.asarray(intr, float),
                           names=names, notes=tuple(notes))
        icam = m.icam_intrinsics()
        r, q, nv = _evidence_from_inputs(oi, icam)
        try:
            sig = _sigmas_from_inputs(oi, icam, names, r)
            src = "mrcal J^T J of the optimisation inputs, s^2 = sum r^2 / (N_meas - N_state)"
        except Exception as e:  # defensive: mrcal internals vary between versions
            sig, src = {}, ""
            notes.append(f"sigmas not computed ({type(e).__name__})")
        rms_c = float(np.sqrt(np.mean(r ** 2))) if len(r) else float("nan")
        return Session(label=label, source=str(path), model=m, lensmodel=lm, intrinsics=np.asarray(intr, float),
                       names=names, sigma=sig, sigma_source=src if sig else "", has_uncertainty=True,
                       rms_per_point_px=rms_c * np.sqrt(2), rms_per_coordinate_px=rms_c, residuals=r,
                       q_observed=q, n_views=nv, notes=tuple(notes))
    cam = read_camera(p)
    return session_from_camera(cam, label=label, source=str(path))


def session_from_camera(camera: Camera, label: str, source: str = "camera") -> Session:
    """A :class:`Session` from an OpenCV-form camera (sigmas and RMS from ``camera.extra``)."""
    m = mrcal_model_from_camera(camera)
    lm, intr = m.intrinsics()
    names = intrinsic_names(lm, len(intr))
    ex = camera.extra
    sig = {n: float(ex[f"sigma_{n}"]) for n in names
           if isinstance(ex.get(f"sigma_{n}"), (int, float)) and np.isfinite(ex[f"sigma_{n}"])}
    rp = float(ex["rms_per_point_px"]) if isinstance(ex.get("rms_per_point_px"), (int, float)) else float("nan")
    rc = float(ex["rms_per_coordinate_px"]) if isinstance(ex.get("rms_per_coordinate_px"), (int, float)) else float("nan")
    if np.isnan(rc) and np.isfinite(rp):
        rc = rp / np.sqrt(2)
    if np.isnan(rp) and np.isfinite(rc):
        rp = rc * np.sqrt(2)
    nv = int(ex["n_views"]) if isinstance(ex.get("n_views"), (int, float)) else -1
    notes = ["an OpenCV camera file holds no optimisation inputs: projection uncertainty, residuals and "
             "coverage not available"]
    if not sig:
        notes.append("no sigma_* fields in the file: parameter sigmas not available")
    return Session(label=label, source=source, model=m, lensmodel=lm, intrinsics=np.asarray(intr, float),
                   names=names, sigma=sig, sigma_source="sigma_* fields of the file" if sig else "",
                   rms_per_point_px=rp, rms_per_coordinate_px=rc, n_views=nv, notes=tuple(notes))


def session_from_result(result: Any, label: str, source: str = "calibration result") -> Session:
    """A :class:`Session` from a :class:`runecal.calibrate.CalibrationResult`.

    Uses the result's own sigmas and RMS, its mrcal model (with optimisation inputs, so the
    projection uncertainty is available) and its inlier residuals and observed pixels.
    """
    m = result.mrcal_model
    lm, intr = m.intrinsics()
    names = intrinsic_names(lm, len(intr))
    obs = result.observations
    res, qs = [], []
    for v in range(obs.n_views):
        keep = np.asarray(result.inlier[v], bool)
        r = np.asarray(result.residuals[v], float).reshape(-1, 2)
        keep = keep & np.all(np.isfinite(r), axis=1)  # rejected views carry NaN residuals
        if keep.any():
            res.append(r[keep])
            qs.append(obs.q[v][keep])
    sig = {k: float(v) for k, v in dict(result.sigma).items() if k in names and np.isfinite(v)}
    return Session(label=label, source=source, model=m, lensmodel=lm, intrinsics=np.asarray(intr, float),
                   names=names, sigma=sig, sigma_source="calibration result" if sig else "",
                   has_uncertainty=m.optimization_inputs() is not None,
                   rms_per_point_px=float(result.rms_per_point_px),
                   rms_per_coordinate_px=float(result.rms_per_coordinate_px),
                   residuals=np.concatenate(res) if res else np.zeros((0, 2)),
                   q_observed=np.concatenate(qs) if qs else np.zeros((0, 2)),
                   n_views=len(res))
