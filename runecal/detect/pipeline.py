"""The detection pipeline: image -> tags -> board observation, one stage after the other.

:func:`detect_image` calls, on one image, the stages of :mod:`runecal.detect` in their order
(``image``, ``candidates``, ``dualconic``, ``edgemodel``, ``focal``, ``planes``, ``rings`` with
``decode_verify`` and ``board`` as its callbacks, ``pose``, ``centers``) and assembles the
:class:`BoardObservation`. ``detect_paths`` runs it over files and folders with a worker pool; a
bad image becomes an :class:`ImageDetections` carrying the reason, never an exception.

Symbols: ``T`` detected tags, ``P`` board points observed.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..camera import Camera
from ..parallel import ordered_map
from .dots import EllipseParams, Ellipses
from .ellipses import find_ellipses
from .response import ResponseEstimate
from .s01_image import gray_native, prepare_image
from .s05_focal import FocalEstimate, FocalParams, estimate_focal, pinhole_camera
from .s06_planes import dot_planes
from .s07_rings import RingParams, find_rings, slot_in_image
from .s08_decode_verify import TagDetection, TagParams, TagVerifier
from .s09_board import BoardCompleter
from .s10_pose import refine_focal, tag_poses
from .s11_centers import corrected_tags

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
        Stages ``candidates``, ``dualconic``, ``edgemodel``.
    rings : RingParams
        Stage ``rings``.
    tags : TagParams
        Stages ``decode_verify`` and ``board``.
    focal : FocalParams
        Stage ``focal``.
    correct_centres : bool, default True
        Stage ``centers``: report bias-corrected projected centres in ``xy`` when a pose is known. Turn it
        off to get ellipse centres in ``xy`` too (e.g. to compare with other detectors).
    refine_focal : bool, default True
        Without a camera, refine the voted focal length from the decoded tags' homographies.
    uncalibrated_normal_tol_deg : float, default 20, degrees
        Normal tolerance of the ring search when the focal length is only estimated.
    denoise_above : float, grey levels, default 60
        When the image's white-noise sigma (:func:`runecal.detect.s01_image.estimate_noise_sigma`)
        is at least this, every stage runs on the image smoothed by a Gaussian of
        ``denoise_sigma_px``: at such noise levels thresholding breaks the dots into noise
        blobs (a 400 px RUNE-129 at noise 80: found in 0 of 12 views raw, 12 of 12 smoothed).
        Below it the raw image reads every view and gives the better pose (smoothing from 25
        grey levels up made the pose 12-35 % worse at noise 30-60; reports/exp_pose.md).
        0 switches it off.
    denoise_sigma_px : float, pixels, default 1.0
    response : str, default 'auto'
        The camera's tone response, undone before stage ``candidates`` (the edge model assumes linear
        light; :mod:`runecal.detect.response`): ``'linear'`` (raw sensor data, linear renders),
        ``'srgb'`` (JPEGs and most 8-bit camera files), ``'gamma:<g>'`` (``E = I ** (1 / g)``)
        or ``'auto'``: the exponent is estimated from the dots' blurred-edge profiles
        (:func:`runecal.detect.response.estimate_response`); when it is determined and at least
        ``auto_min_gamma``, stages ``candidates`` to ``edgemodel`` run again on the image linearised with it, otherwise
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
    the tags' own dot lists also hold the stage-``candidates`` fallbacks used to read the code.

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
        Stage ``focal``'s result when it ran.
    n_ellipses : int
        Dot candidates found.
    timings_ms : dict str -> float, milliseconds of wall-clock time
        Per stage (the keys of detections.json's ``timings_ms``): ``ellipses`` (stages
        ``image``, ``candidates``, ``dualconic``, ``edgemodel`` and the tone response),
        ``focal`` (only when it ran), ``planes``, ``rings`` (the ring search alone), ``tags``
        (its callbacks, stages ``decode_verify`` and ``board``), ``pose``, ``centers``, and
        ``total`` (other jobs on the machine lengthen them).
    cpu_ms : dict str -> float, milliseconds of CPU time
        ``total``: CPU time of the process (all its threads) during :func:`detect_image`,
        what the detection cost whatever else runs on the machine.
    rejections : dict str -> int
        Stage ``decode_verify``'s (and ``board``'s) verdicts on rejected readings (diagnostics).
    centre_kind : str
        ``"projected"`` when ``xy`` are bias-corrected projected centres, else ``"ellipse"``.
    noise_sigma : float, grey levels
        The image's estimated white-noise sigma (NaN when not estimated: ``denoise_above`` 0).
    denoised : bool
        Whether the stages ran on the smoothed image (``DetectParams.denoise_above``).
    response : str
        The tone response undone before stage ``candidates`` (``'linear'``, ``'srgb'``,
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
        The image's dot candidates (stages ``candidates`` to ``edgemodel``); pass them back to :func:`detect_image` to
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


def _linear_ellipses(image, params: DetectParams, ellipses: Ellipses | None, record: dict):
    """Stages ``candidates`` to ``edgemodel`` on the image in linear light: ``(image to read,
    Ellipses)``.

    Undoes ``params.response`` (``'auto'``: estimated from the edges of a first pass; see
    :class:`DetectParams`) and fills ``record`` with the ``ImageDetections`` fields
    ``response``, ``response_estimate`` and ``blur_px``. Given ``ellipses`` (found earlier
    with the same parameters) are reused with the response they were found under
    (``Ellipses.response``) and nothing is estimated again.
    """
    from dataclasses import replace as _replace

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
            est = estimate_response(gray_native(lin, params.ellipses.max_image_pixels), ell, max_dots=30,
                                    gamma=1.0)
            record["blur_px"] = est.blur_px
        return lin, _replace(ell, response=resp.name)
    ell = find_ellipses(image, params.ellipses)
    if not ell:
        record["response"] = "linear"
        return image, ell
    est = estimate_response(gray_native(image, params.ellipses.max_image_pixels), ell)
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
        Grey or BGR(A), uint8 / uint16 / float (see :func:`runecal.detect.s01_image.as_gray`).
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
        Stages ``candidates`` to ``edgemodel`` already run on this image
        (``ImageDetections.ellipses`` of an earlier detection with the same ``params.ellipses``):
        not run again.

    Returns
    -------
    ImageDetections
        Falsy with a reason when no tag was found or the image cannot be used.

    Raises
    ------
    ValueError
        For a target that is not a RUNE target, a non-positive focal, or a non-array image.
    TypeError
        For ``ellipses`` that are not an :class:`Ellipses`.
    """
    t_all = _clock()
    c_all = time.process_time()
    if getattr(target, "kind", None) != "rune" or not target.tags:
        raise ValueError("target must be a RUNE target with at least one tag")
    if focal is not None and not (np.isfinite(focal) and focal > 0):
        raise ValueError(f"focal must be a positive number of pixels, got {focal}")
    size = _image_shape(image)
    timings: dict[str, float] = {}
    record: dict = {}  # ImageDetections fields of the image stage and the tone response

    def done(**kw):
        timings["total"] = (_clock() - t_all) * 1e3
        return ImageDetections(path=path, size=size, timings_ms=timings,
                               cpu_ms={"total": (time.process_time() - c_all) * 1e3}, **record, **kw)

    if size[0] == 0 or size[1] == 0:
        return done(reason="empty image", skipped=True)
    if camera is not None and tuple(camera.size) != size:
        return done(reason=f"image is {size[0]}x{size[1]} but the camera is "
                           f"{camera.size[0]}x{camera.size[1]}", skipped=True)

    # image, candidates, dualconic, edgemodel (timed together as 'ellipses')
    t = _clock()
    record["channel"] = params.channel
    try:
        # the same decision as when given ``ellipses`` were found (same image, same params)
        image, rec = prepare_image(image, params.channel, params.denoise_above, params.denoise_sigma_px,
                                   params.ellipses.max_image_pixels)
        record.update(rec)
    except ValueError as e:  # too large, bad dtype: this image is unusable, the batch goes on
        return done(reason=str(e), skipped=True)
    if ellipses is not None and not isinstance(ellipses, Ellipses):
        raise TypeError(f"ellipses must be an Ellipses, got {type(ellipses).__name__}")
    try:
        image, ell = _linear_ellipses(image, params, ellipses, record)
    except ValueError as e:
        return done(reason=str(e), skipped=True)
    timings["ellipses"] = (_clock() - t) * 1e3
    if not ell:
        return done(reason=ell.reason or "no dot candidates", n_ellipses=0, ellipses=ell)

    # focal: the camera the ring search assumes
    fest = None
    rparams = params.rings
    if camera is not None:
        cam, source = camera, "camera"
    elif focal is not None:
        cam, source = pinhole_camera(float(focal), size), "focal"
    else:
        t = _clock()
        fest = estimate_focal(ell.conic, size, params.focal)
        timings["focal"] = (_clock() - t) * 1e3
        f0 = fest.focal if fest else params.focal.fallback * max(size)
        cam, source = pinhole_camera(f0, size), "estimated"
        rparams = replace(rparams, normal_tol_deg=max(rparams.normal_tol_deg,
                                                      params.uncalibrated_normal_tol_deg),
                          sector_tol=max(rparams.sector_tol, 0.35))

    # planes
    t = _clock()
    planes = dot_planes(ell.conic, cam)
    planes_cam = cam
    timings["planes"] = (_clock() - t) * 1e3

    # rings, calling decode_verify on each new reading and board after each accepted tag
    in_image = slot_in_image(cam)
    verifier = TagVerifier(target, planes, ell, cam, in_image, params.tags, gray=image)
    t_tags = [0.0]

    def timed(fn):
        """``fn`` with its time added to ``tags`` (decode_verify, board) instead of ``rings``."""
        def call(arg):
            t0 = _clock()
            try:
                return fn(arg)
            finally:
                t_tags[0] += _clock() - t0
        return call

    families = sorted({tg.family for tg in target.tags}, key=lambda f: -len(f))  # rune129 first
    n_tags = {f: sum(tg.family == f for tg in target.tags) for f in families}
    t = _clock()
    stats: dict = {}
    tags = find_rings(planes, families, timed(verifier), in_image, rparams, stats=stats, max_tags=n_tags,
                      complete=timed(BoardCompleter(verifier)) if len(target.tags) > 1 else None)
    timings["rings"] = (_clock() - t - t_tags[0]) * 1e3
    timings["tags"] = t_tags[0] * 1e3
    if not tags:
        reason = "no tag found"
        if verifier.rejections:
            top = max(verifier.rejections, key=verifier.rejections.get)
            reason += f" ({stats.get('verified', 0)} readings verified; most common rejection: {top})"
        return done(reason=reason, n_ellipses=len(ell), camera_source=source, camera=cam, focal=fest,
                    rejections=dict(verifier.rejections), ellipses=ell)

    # pose (the focal length refined first when it was only estimated)
    t = _clock()
    if source == "estimated" and params.refine_focal:
        tags, cam, fest = refine_focal(tags, cam, fest, size)
    # undistorted normalized ellipse centres: the planes stage has them for its camera
    x_all = planes.x0 if cam is planes_cam else cam.unproject(ell.center)
    rt_board, tags = tag_poses(tags, target.dot_xyz, x_all)
    timings["pose"] = (_clock() - t) * 1e3

    # centers
    t = _clock()
    kind = "ellipse"
    if params.correct_centres and rt_board is not None:
        tags, rt_board, kind = corrected_tags(tags, ell, cam, rt_board, target.dot_xyz)
    timings["centers"] = (_clock() - t) * 1e3

    return done(tags=tuple(sorted(tags, key=lambda d: (d.tag_index, d.id))),
                board=_board_observation(tags, params.ellipses.max_residual_px),
                rt_cam_board=rt_board, camera_source=source, camera=cam, focal=fest,
                n_ellipses=len(ell), rejections=dict(verifier.rejections), centre_kind=kind, ellipses=ell)


def _board_observation(tags: list, max_residual_px: float) -> BoardObservation:
    """The calibration points of the detected tags, in target-point order.

    Only dots whose sub-pixel fit succeeded: stage-``candidates`` fallbacks
    (``EllipseParams.keep_unrefined``; residual > ``max_residual_px``, ~0.1-0.3 px accurate)
    helped read the code and stay in the tags' dot lists with their residual, but are no
    calibration points.
    """
    idx_tgt = np.concatenate([d.dot_index for d in tags])
    fitted = np.concatenate([np.asarray(d.residual) for d in tags]) <= max_residual_px
    keep = np.flatnonzero(fitted)
    order = keep[np.argsort(idx_tgt[keep], kind="stable")]
    return BoardObservation(point_index=idx_tgt[order],
                            xy=np.concatenate([d.xy for d in tags])[order],
                            xy_ellipse=np.concatenate([d.xy_ellipse for d in tags])[order])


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


def warm_up(target) -> None:
    """Build, in this process, what a detection builds on its first image (the code families
    of ``target`` with their decoding tables), so that worker processes forked afterwards
    inherit it instead of each paying for it. Costs nothing when done already."""
    from ..coding import get_family
    from ..coding.codes import N

    for name in sorted({t.family for t in getattr(target, "tags", ())}):
        word = np.zeros(N, int)
        word[0] = 1  # one error: the algebraic decoder's tables are built
        get_family(name).decode(word)


def redetect_paths(dets: Sequence[ImageDetections], target, camera: Camera,
                   params: DetectParams = DetectParams(), jobs: int = 1, progress: bool = False,
                   desc: str = "detect again") -> list[ImageDetections]:
    """Detect again, with ``camera``, in the images of earlier detections (their ``path``).

    Stages ``candidates`` to ``edgemodel`` are not rerun where a detection holds its
    ``ellipses`` (same ``params.ellipses`` assumed); the images are read again for stage
    ``decode_verify``'s grey-level tests.
    Results in input order; entries without a path are returned unchanged. ``progress``: a
    bar labelled ``desc`` on a terminal.
    """
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    todo = [i for i, d in enumerate(dets) if d.path and not d.skipped]
    out = list(dets)
    tasks = [(dets[i].path, target, camera, None, params, dets[i].ellipses) for i in todo]
    if int(jobs) > 1 and len(tasks) > 1:
        warm_up(target)
    bar = progress_bar(len(tasks), desc, enabled=progress)
    try:
        for i, r in zip(todo, ordered_map(_worker, tasks, jobs)):
            out[i] = r
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return out


def detect_paths(paths: Sequence[str | os.PathLike], target, camera: Camera | None = None,
                 focal: float | None = None, params: DetectParams = DetectParams(), jobs: int = 1,
                 progress: bool = True, desc: str = "detect") -> list[ImageDetections]:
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
        Show a progress bar on stderr (when more than one image), labelled ``desc``.

    Returns
    -------
    list of ImageDetections
        One per image; an unreadable image gives a skipped entry with its reason.
    """
    return list(iter_detect_paths(paths, target, camera=camera, focal=focal, params=params, jobs=jobs,
                                  progress=progress, desc=desc))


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
    if int(jobs) > 1 and len(files) > 1:
        warm_up(target)
    bar = progress_bar(len(files), desc, enabled=progress)
    try:
        for r in ordered_map(_worker, [(f, target, camera, focal, params) for f in files], jobs):
            if bar is not None:
                bar.update(1)
            yield r
    finally:
        if bar is not None:
            bar.close()
