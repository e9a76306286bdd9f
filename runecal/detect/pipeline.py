"""The detection pipeline: image -> tags -> board observation (stages 1-6, each timed by name).

``detect_image`` runs, on one image: ``ellipses`` (stages 1-2), ``focal`` (stage 4, only without
a camera or focal length), ``planes`` (per-dot cones, eq. (1)-(2)), ``rings`` (stage 3, which
calls stage 5 on each new reading; the time spent there is reported as ``tags``), ``pose`` and
``centers`` (stage 6). ``detect_paths`` runs it over files and folders with a worker pool; a bad
image becomes an :class:`ImageDetections` carrying the reason, never an exception.

Symbols: ``T`` detected tags, ``P`` board points observed.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..camera import Camera, distort_normalized
from .ellipses import EllipseParams, Ellipses, find_ellipses
from .response import ResponseEstimate
from .focal import FocalEstimate, FocalParams, estimate_focal, focal_from_homographies
from .rings import RingParams, dot_planes, find_rings
from .tags import TagDetection, TagParams, TagVerifier, pose_from_points

__all__ = ["BoardObservation", "DetectParams", "ImageDetections", "detect_image", "detect_paths", "iter_detect_paths",
           "redetect_paths"]

#: Clock of ``ImageDetections.timings_ms`` (wall time). Benchmarks on a shared machine set it
#: to ``time.process_time`` (CPU time of the process; single-threaded OpenCV) for stage times
#: that other jobs do not inflate.
_clock = time.perf_counter


@dataclass(frozen=True)
class DetectParams:
    """Parameters of the whole detector: one frozen dataclass per stage plus pipeline switches.

    Attributes
    ----------
    ellipses : EllipseParams
        Stages 1-2.
    rings : RingParams
        Stage 3.
    tags : TagParams
        Stage 5.
    focal : FocalParams
        Stage 4.
    correct_centres : bool, default True
        Stage 6: report bias-corrected projected centres in ``xy`` when a pose is known. Turn it
        off to get ellipse centres in ``xy`` too (e.g. to compare with other detectors).
    refine_focal : bool, default True
        Without a camera, refine the voted focal length from the decoded tags' homographies.
    uncalibrated_normal_tol_deg : float, default 20, degrees
        Normal tolerance of the ring search when the focal length is only estimated.
    denoise_above : float, grey levels, default 60
        When the image's white-noise sigma (:func:`runecal.detect.ellipses.estimate_noise_sigma`)
        is at least this, every stage runs on the image smoothed by a Gaussian of
        ``denoise_sigma_px``: at such noise levels thresholding breaks the dots into noise
        blobs (a 400 px RUNE-129 at noise 80: found in 0 of 12 views raw, 12 of 12 smoothed).
        Below it the raw image reads every view and gives the better pose (smoothing from 25
        grey levels up made the pose 12-35 % worse at noise 30-60; reports/exp_pose.md).
        0 switches it off.
    denoise_sigma_px : float, pixels, default 1.0
    response : str, default 'auto'
        The camera's tone response, undone before stages 1-2 (the edge model assumes linear
        light; :mod:`runecal.detect.response`): ``'linear'`` (raw sensor data, linear renders),
        ``'srgb'`` (JPEGs and most 8-bit camera files), ``'gamma:<g>'`` (``E = I ** (1 / g)``)
        or ``'auto'``: the exponent is estimated from the dots' blurred-edge profiles
        (:func:`runecal.detect.response.estimate_response`); when it is determined and at least
        ``auto_min_gamma``, stages 1-2 run again on the image linearised with it, otherwise
        the image is taken as linear (``ImageDetections.response`` says which, and why).
    auto_min_gamma : float, default 1.3
        Smallest estimated exponent that ``'auto'`` applies. Cameras encode with compressive
        curves (exponent 1.8-2.6); an estimate near or below 1 on a linear image is the
        estimator's bias (about +-0.15 at blur 0.4-1.2 px), not a response.
    channel : str, default 'gray'
        Grey conversion of colour images: ``'gray'`` is BT.601 luminance (OpenCV's
        ``COLOR_BGR2GRAY``: 0.299 R + 0.587 G + 0.114 B); ``'green'``, ``'red'`` or
        ``'blue'`` use that channel alone (green for lenses with strong lateral colour, whose
        red and blue images are magnified differently: the dot centres are then those of
        the green image). A grey image is used as it is.
    measure_blur : bool, default True
        Measure the image's blur (the dots' median edge-profile sigma, pixels, reported in
        ``ImageDetections.blur_px``; a few ms). ``'auto'`` measures it anyway.
    """

    ellipses: EllipseParams = EllipseParams()
    rings: RingParams = RingParams()
    tags: TagParams = TagParams()
    focal: FocalParams = FocalParams()
    correct_centres: bool = True
    refine_focal: bool = True
    uncalibrated_normal_tol_deg: float = 20.0
    denoise_above: float = 60.0
    denoise_sigma_px: float = 1.0
    response: str = "auto"
    auto_min_gamma: float = 1.3
    channel: str = "gray"
    measure_blur: bool = True

    def __post_init__(self) -> None:
        from .response import CHANNELS, parse_response

        parse_response(self.response)  # ValueError naming the bad value
        if self.channel not in CHANNELS:
            raise ValueError(f"channel must be one of {', '.join(CHANNELS)}, got {self.channel!r}")
        if not self.auto_min_gamma >= 1.0:
            raise ValueError(f"auto_min_gamma must be >= 1, got {self.auto_min_gamma}")

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


@dataclass(frozen=True)
class BoardObservation:
    """The detected dots of one target, as calibration points.

    Only dots whose sub-pixel fit succeeded (residual <= ``EllipseParams.max_residual_px``);
    the tags' own dot lists also hold the stage-1 fallbacks used to read the code.

    Attributes
    ----------
    point_index : (P,) int
        Indices into ``target.points`` (= ``target.dot_xyz``).
    xy : (P, 2) float, pixels
        Best centre estimates (see ``ImageDetections.centre_kind``).
    xy_ellipse : (P, 2) float, pixels
        Ellipse centres.
    """

    point_index: np.ndarray
    xy: np.ndarray
    xy_ellipse: np.ndarray

    def __len__(self) -> int:
        return len(self.point_index)


@dataclass(frozen=True)
class ImageDetections:
    """Everything detected in one image; falsy (with ``reason``) when no tag was found.

    Attributes
    ----------
    path : str
        As given ('' for an array).
    size : (int, int)
        ``(width, height)``; (0, 0) if the image could not be read.
    tags : tuple of TagDetection
    board : BoardObservation
        All tags' dots as points of the target.
    rt_cam_board : (6,) float or None
        Board -> camera pose from all detected dots (with the camera or focal estimate).
    camera_source : str
        ``"camera"``, ``"focal"`` (given), ``"estimated"`` or ``""`` (not reached).
    camera : Camera or None
        The camera used (for ``estimated``: pinhole, principal point at the image centre).
    focal : FocalEstimate or None
        Stage 4's result when it ran.
    n_ellipses : int
        Dot candidates found.
    timings_ms : dict str -> float, milliseconds of wall-clock time
        Per stage: ``ellipses``, ``focal``, ``planes``, ``rings``, ``tags``, ``pose``,
        ``centers``, ``total`` (other jobs on the machine lengthen them).
    cpu_ms : dict str -> float, milliseconds of CPU time
        ``total``: CPU time of the process (all its threads) during :func:`detect_image`,
        what the detection cost whatever else runs on the machine.
    rejections : dict str -> int
        Stage-5 verdicts on rejected readings (diagnostics).
    centre_kind : str
        ``"projected"`` when ``xy`` are bias-corrected projected centres, else ``"ellipse"``.
    noise_sigma : float, grey levels
        The image's estimated white-noise sigma (NaN when not estimated: ``denoise_above`` 0).
    denoised : bool
        Whether the stages ran on the smoothed image (``DetectParams.denoise_above``).
    response : str
        The tone response undone before stages 1-2 (``'linear'``, ``'srgb'``,
        ``'gamma:<g>'``); with ``DetectParams.response = 'auto'`` the one chosen.
    response_estimate : ResponseEstimate or None
        What ``'auto'`` measured (exponent, its sigma, whether determined, why not).
    blur_px : float, pixels
        Median edge-profile sigma of the dots in linear light (PSF and pixel box combined;
        NaN when not measured).
    channel : str
        The grey conversion used (``DetectParams.channel``).
    reason : str
        Why nothing was found or the image was skipped ('' when tags were found).
    skipped : bool
        True when the image could not be processed at all (unreadable, bad size, ...).
    ellipses : Ellipses or None
        The image's dot candidates (stages 1-2); pass them back to :func:`detect_image` to
        detect again with another camera without refitting them (:func:`redetect_paths`).
    """

    path: str
    size: tuple[int, int]
    tags: tuple[TagDetection, ...] = ()
    board: BoardObservation | None = None
    rt_cam_board: np.ndarray | None = None
    camera_source: str = ""
    camera: Camera | None = None
    focal: FocalEstimate | None = None
    n_ellipses: int = 0
    timings_ms: dict = field(default_factory=dict)
    cpu_ms: dict = field(default_factory=dict)
    rejections: dict = field(default_factory=dict)
    centre_kind: str = "ellipse"
    reason: str = ""
    skipped: bool = False
    ellipses: Ellipses | None = field(default=None, repr=False, compare=False)
    noise_sigma: float = float("nan")
    denoised: bool = False
    response: str = "linear"
    response_estimate: "ResponseEstimate | None" = None
    blur_px: float = float("nan")
    channel: str = "gray"

    def __bool__(self) -> bool:
        return len(self.tags) > 0


def _in_image_lib():
    import ctypes

    from ..kernels import symbol

    vp, f64 = ctypes.c_void_p, ctypes.c_double
    return symbol("runecal.detect._chordink", "runecal_in_image",
                  [ctypes.c_int64, vp, vp, vp, vp, vp, vp, f64, f64, vp])


def _in_image_fn(camera: Camera):
    """Slot readability test: the whole expected dot lies inside the image (see find_rings).

    Compiled (``runecal_in_image`` in ``_chordink.c``, the same formulas) when available:
    tests/detect/test_pipeline.py compares the two."""
    w, h = camera.size
    fn = _in_image_lib()
    if fn is not None and len(camera.dist) <= 12:
        from ..camera import _full_dist

        K = np.ascontiguousarray(camera.K, float)
        d12 = np.ascontiguousarray(_full_dist(np.asarray(camera.dist, float).ravel()))
        kp, dp = K.ctypes.data, d12.ctypes.data

        def in_image_native(x, H, t, dot_r):
            x = np.ascontiguousarray(x, float)
            out = np.empty(len(x), np.bool_)
            fn(len(x), x.ctypes.data, np.ascontiguousarray(H, float).ctypes.data,
               np.ascontiguousarray(t, float).ctypes.data, np.ascontiguousarray(dot_r, float).ctypes.data,
               kp, dp, float(w), float(h), out.ctypes.data)
            return out

        in_image_native.keep = (K, d12)  # the addresses above stay valid
        return in_image_native

    def in_image(x, H, t, dot_r):
        q = camera.normalized_to_pixel(distort_normalized(x, camera.dist))
        t2 = t + np.column_stack([dot_r, np.zeros_like(dot_r)])
        x2h = t2 @ H[:, :2].T + H[:, 2]
        with np.errstate(all="ignore"):
            x2 = x2h[:, :2] / x2h[:, 2:3]
        q2 = camera.normalized_to_pixel(distort_normalized(x2, camera.dist))
        r = np.linalg.norm(q2 - q, axis=1) + 1.0  # + blur margin, px
        with np.errstate(invalid="ignore"):
            return ((q[:, 0] - r >= -0.5) & (q[:, 0] + r <= w - 0.5)
                    & (q[:, 1] - r >= -0.5) & (q[:, 1] + r <= h - 0.5) & (x2h[:, 2] > 0))

    return in_image


def _denoise(image, params: DetectParams):
    """``(image to detect in, ImageDetections noise fields)``: the image smoothed when its
    white-noise sigma reaches ``params.denoise_above`` (see :class:`DetectParams`)."""
    if not params.denoise_above > 0:
        return image, {}
    import cv2

    from .ellipses import _gray_native, estimate_noise_sigma

    sigma = estimate_noise_sigma(image)
    if not sigma >= params.denoise_above:
        return image, {"noise_sigma": sigma}
    gray = _gray_native(image, params.ellipses.max_image_pixels)
    smooth = cv2.GaussianBlur(gray.astype(np.float32, copy=False), (0, 0), float(params.denoise_sigma_px))
    # back to uint8 grey levels (the rounding adds 0.3 grey levels to a noise of >= denoise_above)
    return np.clip(np.rint(smooth), 0, 255).astype(np.uint8), {"noise_sigma": sigma, "denoised": True}


def _select_channel(image, channel: str):
    from .response import select_channel

    return select_channel(image, channel)


def _linear_ellipses(image, params: DetectParams, ellipses: Ellipses | None, record: dict):
    """Stages 1-2 on the image in linear light: ``(image to read, Ellipses)``.

    Undoes ``params.response`` (``'auto'``: estimated from the edges of a first pass; see
    :class:`DetectParams`) and fills ``record`` with the ``ImageDetections`` fields
    ``response``, ``response_estimate`` and ``blur_px``. Given ``ellipses`` (found earlier
    with the same parameters) are reused with the response they were found under
    (``Ellipses.response``) and nothing is estimated again.
    """
    from dataclasses import replace as _replace

    from .ellipses import _gray_native
    from .response import estimate_response, linearize, parse_response

    if ellipses is not None:
        resp = parse_response(ellipses.response or "linear")
        record["response"] = resp.name
        return linearize(image, resp, params.ellipses.max_image_pixels), ellipses
    resp = parse_response(params.response)
    if resp.kind != "auto":
        lin = linearize(image, resp, params.ellipses.max_image_pixels)
        ell = find_ellipses(lin, params.ellipses)
        record["response"] = resp.name
        if params.measure_blur and ell:
            est = estimate_response(_gray_native(lin, params.ellipses.max_image_pixels), ell, max_dots=30,
                                    gamma=1.0)
            record["blur_px"] = est.blur_px
        return lin, _replace(ell, response=resp.name)
    ell = find_ellipses(image, params.ellipses)
    if not ell:
        record["response"] = "linear"
        return image, ell
    est = estimate_response(_gray_native(image, params.ellipses.max_image_pixels), ell)
    record["response_estimate"] = est
    record["blur_px"] = est.blur_px
    if not (est.determined and est.gamma >= params.auto_min_gamma):
        record["response"] = "linear"
        return image, _replace(ell, response="linear")
    chosen = parse_response(f"gamma:{est.gamma:.3f}")
    lin = linearize(image, chosen, params.ellipses.max_image_pixels)
    ell2 = find_ellipses(lin, params.ellipses)
    if not ell2:  # keep the first pass rather than lose the image
        record["response"] = "linear"
        return image, _replace(ell, response="linear")
    record["response"] = chosen.name
    return lin, _replace(ell2, response=chosen.name)


def _pinhole(focal: float, size) -> Camera:
    w, h = size
    K = np.array([[focal, 0, (w - 1) / 2.0], [0, focal, (h - 1) / 2.0], [0, 0, 1]])
    return Camera(K=K, dist=np.zeros(0), size=(w, h), name="estimated")


def _image_shape(image) -> tuple[int, int]:
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3):
        raise ValueError(f"image must be a (H, W) or (H, W, C) numpy array, got "
                         f"{type(image).__name__}{getattr(image, 'shape', '')}")
    return int(image.shape[1]), int(image.shape[0])


def detect_image(image: np.ndarray, target, camera: Camera | None = None, focal: float | None = None,
                 params: DetectParams = DetectParams(), path: str = "",
                 ellipses: Ellipses | None = None) -> ImageDetections:
    """Detect the tags of ``target`` in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3|4) array
        Grey or BGR(A), uint8 / uint16 / float (see :func:`runecal.detect.ellipses.as_gray`).
    target : runecal.targets.Target
        A RUNE target (its tags' families are searched; only its ids are accepted).
    camera : Camera, optional
        Known intrinsics; its size must match the image's.
    focal : float, optional, pixels
        Known focal length (principal point at the image centre, no distortion). Ignored when
        ``camera`` is given.
    params : DetectParams
    path : str
        Recorded in the result.
    ellipses : Ellipses, optional
        Stages 1-2 already run on this image (``ImageDetections.ellipses`` of an earlier
        detection with the same ``params.ellipses``): skipped, only stages 3-6 run.

    Returns
    -------
    ImageDetections
        Falsy with a reason when no tag was found or the image cannot be used.

    Raises
    ------
    ValueError
        For a target that is not a RUNE target, a non-positive focal, or a non-array image.
    """
    t_all = _clock()
    c_all = time.process_time()
    if getattr(target, "kind", None) != "rune" or not target.tags:
        raise ValueError("target must be a RUNE target with at least one tag")
    if focal is not None and not (np.isfinite(focal) and focal > 0):
        raise ValueError(f"focal must be a positive number of pixels, got {focal}")
    size = _image_shape(image)
    timings: dict[str, float] = {}

    noise: dict = {}

    def done(**kw):
        timings["total"] = (_clock() - t_all) * 1e3
        return ImageDetections(path=path, size=size, timings_ms=timings,
                               cpu_ms={"total": (time.process_time() - c_all) * 1e3}, **noise, **kw)

    if size[0] == 0 or size[1] == 0:
        return done(reason="empty image", skipped=True)
    if camera is not None and tuple(camera.size) != size:
        return done(reason=f"image is {size[0]}x{size[1]} but the camera is "
                           f"{camera.size[0]}x{camera.size[1]}", skipped=True)
    t = _clock()
    noise["channel"] = params.channel
    try:
        image = _select_channel(image, params.channel)
        # the same decision as when given ``ellipses`` were found (same image, same params)
        image, nz = _denoise(image, params)
        noise.update(nz)
    except ValueError as e:  # too large, bad dtype: this image is unusable, the batch goes on
        return done(reason=str(e), skipped=True)
    if ellipses is not None and not isinstance(ellipses, Ellipses):
        raise ValueError(f"ellipses must be an Ellipses, got {type(ellipses).__name__}")
    try:
        image, ell = _linear_ellipses(image, params, ellipses, noise)
    except ValueError as e:
        return done(reason=str(e), skipped=True)
    timings["ellipses"] = (_clock() - t) * 1e3
    if not ell:
        return done(reason=ell.reason or "no dot candidates", n_ellipses=0, ellipses=ell)

    fest = None
    rparams = params.rings
    if camera is not None:
        cam, source = camera, "camera"
    elif focal is not None:
        cam, source = _pinhole(float(focal), size), "focal"
    else:
        t = _clock()
        fest = estimate_focal(ell.conic, size, params.focal)
        timings["focal"] = (_clock() - t) * 1e3
        f0 = fest.focal if fest else params.focal.fallback * max(size)
        cam, source = _pinhole(f0, size), "estimated"
        rparams = replace(rparams, normal_tol_deg=max(rparams.normal_tol_deg,
                                                      params.uncalibrated_normal_tol_deg),
                          sector_tol=max(rparams.sector_tol, 0.35))

    t = _clock()
    planes = dot_planes(ell.conic, cam)
    planes_cam = cam
    timings["planes"] = (_clock() - t) * 1e3
    in_image = _in_image_fn(cam)
    verifier = TagVerifier(target, planes, ell, cam, in_image, params.tags, gray=image)
    t_verify = [0.0]

    def timed(fn):
        """``fn`` with its time added to stage 5's (``tags``) instead of the ring search's."""
        def call(arg):
            t0 = _clock()
            try:
                return fn(arg)
            finally:
                t_verify[0] += _clock() - t0
        return call

    verify, complete = timed(verifier), timed(verifier.complete)

    families = sorted({tg.family for tg in target.tags}, key=lambda f: -len(f))  # rune129 first
    t = _clock()
    stats: dict = {}
    n_tags = {f: sum(tg.family == f for tg in target.tags) for f in families}
    tags = find_rings(planes, families, verify, in_image, rparams, stats=stats, max_tags=n_tags,
                      complete=complete if len(target.tags) > 1 else None)
    timings["rings"] = (_clock() - t - t_verify[0]) * 1e3
    timings["tags"] = t_verify[0] * 1e3
    if not tags:
        reason = "no tag found"
        if verifier.rejections:
            top = max(verifier.rejections, key=verifier.rejections.get)
            reason += f" ({stats.get('verified', 0)} readings verified; most common rejection: {top})"
        return done(reason=reason, n_ellipses=len(ell), camera_source=source, camera=cam, focal=fest,
                    rejections=dict(verifier.rejections), ellipses=ell)

    # pose (board and per tag), focal refinement when uncalibrated
    t = _clock()
    if source == "estimated" and params.refine_focal:
        f_ref = focal_from_homographies([d.homography for d in tags], cam.K[:2, 2])
        if np.isfinite(f_ref) and 0.2 * max(size) < f_ref < 20 * max(size):
            if fest is None or not fest:
                fest = FocalEstimate(focal=math.nan, principal_point=cam.K[:2, 2].copy(),
                                     reason=fest.reason if fest is not None else "")
            fest = replace(fest, refined=float(f_ref))
            cam2 = _pinhole(f_ref, size)
            Kr = cam2.K @ np.linalg.inv(cam.K)
            tags = [replace(d, homography=(Kr @ d.homography) / (Kr @ d.homography)[2, 2]) for d in tags]
            cam = cam2
    idx_img = np.concatenate([d.dot_index_image for d in tags])
    idx_tgt = np.concatenate([d.dot_index for d in tags])
    # undistorted normalized ellipse centres: the planes stage has them for its camera
    x_all = planes.x0 if cam is planes_cam else cam.unproject(ell.center)
    rt_board = pose_from_points(target.dot_xyz[idx_tgt], x_all[idx_img])
    new_tags = []
    for d in tags:
        if len(tags) == 1:  # the same points
            rt_tag = None if rt_board is None else rt_board.copy()
        else:
            rt_tag = pose_from_points(target.dot_xyz[d.dot_index], x_all[d.dot_index_image])
        new_tags.append(replace(d, rt_cam_tag=rt_tag))
    tags = new_tags
    timings["pose"] = (_clock() - t) * 1e3

    # stage 6: bias-corrected projected centres
    t = _clock()
    kind = "ellipse"
    if params.correct_centres and rt_board is not None:
        from .centers import correct_centers

        xy_all = correct_centers(ell.subset(idx_img), cam, rt_board)
        if np.all(np.isfinite(xy_all)):
            kind = "projected"
            out, k0 = [], 0
            for d in tags:
                n = len(d)
                out.append(replace(d, xy=np.asarray(xy_all[k0:k0 + n], float), centre_kind=kind))
                k0 += n
            tags = out
            # re-estimate the pose from the corrected centres (ellipse centres are biased)
            rt2 = pose_from_points(target.dot_xyz[idx_tgt], cam.unproject(xy_all), rt0=rt_board)
            if rt2 is not None:
                rt_board = rt2
    timings["centers"] = (_clock() - t) * 1e3
    # Calibration points: only dots whose sub-pixel fit succeeded. Stage 1-only fallbacks
    # (EllipseParams.keep_unrefined; residual > max_residual_px, ~0.1-0.3 px accurate) helped read
    # the code and stay in the tags' dot lists with their residual, but are no calibration points.
    fitted = np.concatenate([np.asarray(d.residual) for d in tags]) <= params.ellipses.max_residual_px
    keep = np.flatnonzero(fitted)
    order = keep[np.argsort(idx_tgt[keep], kind="stable")]
    board = BoardObservation(point_index=idx_tgt[order],
                             xy=np.concatenate([d.xy for d in tags])[order],
                             xy_ellipse=np.concatenate([d.xy_ellipse for d in tags])[order])
    return done(tags=tuple(sorted(tags, key=lambda d: (d.tag_index, d.id))), board=board,
                rt_cam_board=rt_board, camera_source=source, camera=cam, focal=fest,
                n_ellipses=len(ell), rejections=dict(verifier.rejections), centre_kind=kind, ellipses=ell)


# ------------------------------------------------------------------------------------------
# Batches
# ------------------------------------------------------------------------------------------

def read_image(path: str) -> np.ndarray | None:
    """Read an image file unchanged (8/16-bit, grey or colour); None when unreadable.

    Through :func:`runecal.imageio.read_image` (header size checked before decoding); that
    function raises with the reason instead of returning None.
    """
    from ..errors import ImageFileError
    from ..imageio import read_image as checked_read

    try:
        return checked_read(path)
    except ImageFileError:
        return None


def _detect_one(path: str, target, camera, focal, params, ellipses=None) -> ImageDetections:
    from ..errors import ImageFileError
    from ..imageio import read_image as checked_read

    try:
        img = checked_read(path)
    except ImageFileError as e:
        return ImageDetections(path=path, size=(0, 0), reason=str(e), skipped=True)
    if params.response == "auto":
        # a response the file declares (a JPEG's sRGB, a PNG's gAMA / sRGB chunk) beats an estimate
        from ..imageio import declared_response

        declared = declared_response(path)
        if declared is not None:
            params = replace(params, response=declared)
    try:
        return detect_image(img, target, camera=camera, focal=focal, params=params, path=path, ellipses=ellipses)
    except ValueError as e:
        h, w = img.shape[:2] if hasattr(img, "shape") else (0, 0)
        return ImageDetections(path=path, size=(int(w), int(h)), reason=f"bad image: {e}", skipped=True)


def _worker(args):
    return _detect_one(*args)


def _map_detect(tasks: list, jobs: int):
    """``_detect_one(*t)`` for each task, in order, in ``jobs`` forked worker processes when
    ``jobs > 1`` (results yielded as they come, for a progress bar)."""
    if int(jobs) == 1 or len(tasks) < 2:
        yield from (_worker(t) for t in tasks)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=int(jobs), mp_context=ctx) as ex:
        # at most 2 tasks per worker in flight: results held waiting for their turn stay few,
        # so memory does not grow with the number of images
        ahead = 2 * int(jobs)
        pending = [ex.submit(_worker, t) for t in tasks[:ahead]]
        for k in range(len(tasks)):
            r = pending.pop(0).result()
            if k + ahead < len(tasks):
                pending.append(ex.submit(_worker, tasks[k + ahead]))
            yield r


def redetect_paths(dets: Sequence[ImageDetections], target, camera: Camera,
                   params: DetectParams = DetectParams(), jobs: int = 1, progress: bool = False,
                   desc: str = "detect again") -> list[ImageDetections]:
    """Detect again, with ``camera``, in the images of earlier detections (their ``path``).

    Stages 1-2 are not rerun where a detection holds its ``ellipses`` (same
    ``params.ellipses`` assumed); the images are read again for stage 5's grey-level tests.
    Results in input order; entries without a path are returned unchanged. ``progress``: a
    bar labelled ``desc`` on a terminal.
    """
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    todo = [i for i, d in enumerate(dets) if d.path and not d.skipped]
    out = list(dets)
    tasks = [(dets[i].path, target, camera, None, params, dets[i].ellipses) for i in todo]
    bar = progress_bar(len(tasks), desc, enabled=progress)
    try:
        for i, r in zip(todo, _map_detect(tasks, jobs)):
            out[i] = r
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def detect_paths(paths: Sequence[str | os.PathLike], target, camera: Camera | None = None,
                 focal: float | None = None, params: DetectParams = DetectParams(), jobs: int = 1,
                 progress: bool = True) -> list[ImageDetections]:
    """Detect in many image files; results in input order.

    Parameters
    ----------
    paths : sequence of str or Path
        Image files (:func:`runecal.workflows.files.list_images` expands folders).
    target, camera, focal, params
        As for :func:`detect_image`.
    jobs : int, default 1
        Worker processes (1: in this process).
    progress : bool
        Show a progress bar on stderr (when more than one image).

    Returns
    -------
    list of ImageDetections
        One per image; an unreadable image gives a skipped entry with its reason.
    """
    return list(iter_detect_paths(paths, target, camera=camera, focal=focal, params=params, jobs=jobs,
                                  progress=progress))


def progress_bar(total: int, desc: str, unit: str = "img", enabled: bool = True):
    """A tqdm bar on stderr, or None when ``enabled`` is false, there is at most one item, or
    stderr is not a terminal (logs and pipes get no bar)."""
    import sys

    if not enabled or total < 2 or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, leave=False)


def iter_detect_paths(paths: Sequence[str | os.PathLike], target, camera: Camera | None = None,
                      focal: float | None = None, params: DetectParams = DetectParams(), jobs: int = 1,
                      progress: bool = True, desc: str = "detect"):
    """:func:`detect_paths` as a generator: each ImageDetections in input order as soon as it is
    ready, none kept (memory independent of the number of images).

    ``desc`` labels the progress bar (shown on a terminal only, see :func:`progress_bar`).
    """
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    files = [str(p) for p in paths]
    bar = progress_bar(len(files), desc, enabled=progress)
    try:
        for r in _map_detect([(f, target, camera, focal, params) for f in files], jobs):
            if bar is not None:
                bar.update(1)
            yield r
    finally:
        if bar is not None:
            bar.close()
