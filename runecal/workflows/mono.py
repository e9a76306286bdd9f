"""The mono workflow: images (or detections.json) -> observations -> calibration -> files.

Stages
------
1. Inputs: one ``detections.json`` (:func:`runecal.detect.read_detections`), or images and
   folders (:func:`.files.list_images`) detected twice (:func:`detect_two_pass`: without a
   camera, with a lens scan when that reads too little, then again with the first pass's rough
   calibration).
2. Observations: :func:`runecal.observations.observations_from_detections`, doubtful tags
   verified by :func:`runecal.calibrate.checks.tags_to_drop`.
3. Calibration: :func:`calibrate_observations` (degeneracy checks,
   :func:`runecal.calibrate.calibrate` with the image re-localisation loop of
   :mod:`runecal.loop` when the images are readable, rejection clusters).
4. Outputs, written together (:class:`runecal.fileio.OutputSet`): camera.yaml / .json /
   .cameramodel, the exports and the HTML report (:mod:`runecal.calibrate.export`,
   :mod:`runecal.calibrate.report`).

:func:`run_mono` chains them and returns a :class:`MonoRun`; ``runecal calibrate`` and
``runecal demo`` print it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..calibrate.solve import CalibrationParams, CalibrationResult, calibrate
from ..errors import CalibrationError, InputFileError
from ..observations import Observations, WeightSummary, observations_from_detections

__all__ = ["MonoRun", "run_mono", "detect_two_pass", "lens_scan", "read_fully", "second_pass_better",
           "detections_observations", "calibrate_observations", "mono_stage", "status_line", "LENS_SCAN_KAPPA",
           "LENS_SCAN_MIN_VIEWS", "SEED_VIEWS", "SEED_MIN_READ", "seed_indices"]


@dataclass(frozen=True)
class MonoRun:
    """What one mono calibration run did.

    Attributes
    ----------
    result : CalibrationResult
        Its ``observations`` carry the detection evidence and the robust stage's weights.
    observations : Observations
        The observations calibrated (detector's centres, before re-localisation).
    target : runecal.targets.model.Target
    image_paths : tuple of str
        The image of each view (resolved next to a detections.json).
    weights : WeightSummary
        Points the robust stage down-weighted or rejected (from ``result.observations``).
    summary : str
        The printed summary (estimate with sigmas, RMS, iterations, rejections, warnings).
    notes : tuple of str
        Images or tags left out and stages skipped, with the reason.
    written : tuple of str
        Files and folders written.
    timings_s : mapping str -> float, seconds
        Wall time ``detect``, ``calibrate``, ``total``, and the CPU time (user + system of the
        process and its workers) of each, ``detect_cpu``, ``calibrate_cpu``, ``total_cpu``.
    """

    result: CalibrationResult
    observations: Observations
    target: object
    image_paths: tuple
    weights: WeightSummary
    summary: str
    notes: tuple
    written: tuple
    timings_s: Mapping[str, float]


def detections_observations(dets: Sequence, target) -> tuple[Observations, list[str]]:
    """Observations of the images where the target was found, from ``runecal.detect``
    results (one per image), doubtful tags verified; one note per image or tag left out.

    Raises
    ------
    CalibrationError
        If the target was found in no image.
    InputFileError
        If the images have different sizes.
    """
    from ..calibrate.checks import tags_to_drop

    return observations_from_detections(dets, target, drop_tags=tags_to_drop, keep_empty=False)


def second_pass_better(n_tags_1: int, n_dots_1: int, n_tags_2: int, n_dots_2: int) -> bool:
    """Whether a second-pass detection (with the rough camera) replaces the first: it must have
    dots, no fewer tags, and at least 90 % of the first pass's dots (see :func:`detect_two_pass`)."""
    return n_dots_2 > 0 and n_tags_2 >= n_tags_1 and n_dots_2 >= 0.9 * n_dots_1


#: Pass 1's lens scan: trial barrel distortions, as k1 in units of the image's half-width
#: (``k1 = kappa (f / (W / 2))^2``), tried in this order on images where the camera-less pass
#: read nothing (:func:`lens_scan`).
LENS_SCAN_KAPPA = (-0.1, -0.2)
#: ... run only when the camera-less pass read fewer views than this or than half of the images
#: (otherwise the rough calibration from the views read lets pass 2 read the others, and a
#: retry of an unreadable image costs up to ~0.5 s).
LENS_SCAN_MIN_VIEWS = 6


def _trial_camera(focal: float, size, kappa: float):
    """The detector's camera-less pinhole guess with a radial k1 of ``kappa`` half-width units."""
    from dataclasses import replace

    from ..detect import pinhole_camera

    return replace(pinhole_camera(focal, size), dist=np.array([kappa * (focal / (size[0] / 2.0)) ** 2, 0, 0, 0, 0]),
                   name=f"lens scan k1 = {kappa:+.2f} (half-width units)")


def lens_scan(dets: list, target, params, focal: float | None = None, jobs: int = 1,
              kappas: Sequence[float] = LENS_SCAN_KAPPA, progress: bool = False) -> tuple[list, int, int]:
    """Retry, with trial barrel distortions, the images where a camera-less pass read no tag.

    Without a camera the detector assumes a pinhole. A large tag whose outer rings reach into a
    strong lens's border is then often unreadable: its rings are no longer conics, the slots
    sampled from their homography miss the dots, and the code is undecodable (single RUNE-129
    filling A4, k1 = -0.35: 17 of 30 views read). With a rough lens model the rings are conics
    again. Each trial camera has the principal point at the image centre, the focal ``focal``
    (else the median refined focal of the views read, else the detector's fallback,
    ``params.focal.fallback`` x the image's larger side) and the distortion
    ``kappas[j]`` in half-width units; an image keeps the first trial that reads a tag. Only
    images holding at least half a tag's dots as candidates are retried. The readings are as
    rough as the trial model (a few dots may be a slot off): they only have to seed the rough
    calibration, whose robust stage rejects such dots, before pass 2 re-reads every image.

    Returns
    -------
    detections : list of ImageDetections (the input list, updated)
    n_tried, n_found : int
    """
    from ..detect import redetect_paths

    counts = np.bincount(np.asarray(target.dot_tag, int), minlength=len(target.tags)) if len(target.tags) else [0]
    per_tag = int(np.min(counts))
    need = max(6, per_tag // 2)
    lost = [i for i, d in enumerate(dets) if not d.skipped and not d.tags and d.path
            and d.ellipses is not None and len(d.ellipses) >= need]
    if not lost:
        return dets, 0, 0
    if focal is None:
        fs = [d.focal.best for d in dets if d.tags and d.focal is not None and np.isfinite(d.focal.best)]
        focal = float(np.median(fs)) if fs else None
    todo = list(lost)
    for kappa in kappas:
        if not todo:
            break
        by_size: dict = {}
        for i in todo:
            by_size.setdefault(tuple(dets[i].size), []).append(i)
        for size, idx in by_size.items():
            cam = _trial_camera(focal if focal else params.focal.fallback * max(size), size, kappa)
            for i, d in zip(idx, redetect_paths([dets[i] for i in idx], target, cam, params, jobs=jobs,
                                                progress=progress, desc=f"lens scan k1 {kappa:+.2f}")):
                if d.tags:
                    dets[i] = d
        todo = [i for i in todo if not dets[i].tags]
    return dets, len(lost), len(lost) - len(todo)


def read_fully(det, target) -> bool:
    """Whether a detection read every tag of ``target``, each with every dot expected in the
    image and none in an empty slot: a second pass cannot add dots to it (see
    :func:`detect_two_pass`)."""
    tags = getattr(det, "tags", ())
    if det.skipped or len(tags) != len(target.tags) or len({t.tag_index for t in tags}) != len(target.tags):
        return False
    return all(len(t.dot_index) >= t.n_expected and t.n_spurious == 0 for t in tags)


#: Pass 1 (camera-less) of :func:`detect_two_pass` runs on this many images, spread evenly over
#: the session; the others are detected once, with the camera those give.
SEED_VIEWS = 6
#: ... and on twice as many (then four times, ...) while the seed images read fewer views than this.
SEED_MIN_READ = 5


def seed_indices(n: int, k: int = SEED_VIEWS) -> list[int]:
    """``min(n, k)`` image indices spread evenly over ``0 .. n-1`` (first and last included):
    the images of :func:`detect_two_pass`'s camera-less pass."""
    if n <= k:
        return list(range(n))
    return sorted({int(round(x)) for x in np.linspace(0, n - 1, k)})


def detect_two_pass(files: Sequence[str], target, params: CalibrationParams, focal: float | None = None,
                    jobs: int = 1, progress: bool = True, skip_full: bool = False,
                    seed_views: int | None = SEED_VIEWS) -> tuple[list, list[str]]:
    """Detect without a camera in a few images, calibrate roughly, detect with that camera.

    Without a camera the detector guesses the focal length and ignores the lens distortion;
    under strong distortion that guess is poor (the vote is biased by the compressed dots near
    the border) and small, foreshortened tags are hard to read. Pass 1 therefore runs with a
    cheap search (``RingParams.max_failures = 2``; pass 2 uses 4), and only on ``seed_views``
    images spread evenly over the session (:func:`seed_indices`; None: every image), on twice
    as many spread images (and so on, up to every image) while those read fewer than
    :data:`SEED_MIN_READ` views. The views it finds give
    a calibration without the re-localisation loop (robust: the few dots pass 1 mis-labels
    under strong distortion are rejected there); pass 2 detects every image with that camera
    and the full search (the dot stages, candidates to edgemodel, are reused where pass 1 ran).
    A pass-2 result replaces pass 1's unless it has fewer tags or under 90 % of its dots: with
    the lens modelled its readings cover whole rings and its dot labels are right where pass 1,
    fitting homographies to distorted rings, can take a neighbouring slot's dot (strong lens:
    single-tag views 0.007-0.013 px RMS instead of up to 2.5 px; reports/exp_fig78.md). An
    image outside the seed that pass 2 reads nothing in is tried camera-less as well.
    When pass 1 read fewer than :data:`LENS_SCAN_MIN_VIEWS` views or under half of the images, the
    images it read nothing in are first retried with trial lenses (:func:`lens_scan`).
    With ``skip_full``, pass 2 skips the images pass 1 read fully (:func:`read_fully`: every
    tag, every expected dot). Their centres then stay pass 1's (bias-corrected through the
    pinhole guess: 0.017 px median error instead of 0.01 on a strong lens), so use it only when
    the re-localisation loop follows: it fits each labelled dot at the position the model
    predicts, whatever its first centre.

    Returns
    -------
    detections : list of ImageDetections
    notes : list of str
    """
    from dataclasses import replace

    from ..detect import DetectParams, detect_paths, redetect_paths

    dp = DetectParams()
    fast = replace(dp, rings=replace(dp.rings, max_failures=2))
    n = len(files)
    seed = list(range(n)) if seed_views is None else seed_indices(n, int(seed_views))
    dets: list = [None] * n

    def camera_less(idx: list[int], desc: str = "detect (pass 1, no camera)") -> list:
        """Pass 1's detection of the images ``idx``, in order."""
        return detect_paths([files[i] for i in idx], target, camera=None, focal=focal, params=fast, jobs=jobs,
                            progress=progress, desc=desc)

    for i, d in zip(seed, camera_less(seed)):
        dets[i] = d
    k = len(seed)
    while len(seed) < n and sum(bool(dets[i].tags) for i in seed) < SEED_MIN_READ:
        k *= 2
        more = [i for i in seed_indices(n, k) if dets[i] is None]
        if not more:  # seed_indices(n, k) returns every image once k >= n
            more = [i for i in range(n) if dets[i] is None]
        for i, d in zip(more, camera_less(more)):
            dets[i] = d
        seed = sorted(seed + more)
    notes: list[str] = []
    ran = [dets[i] for i in seed]
    # images with dot candidates (a retry keeps its candidates, so the lens scan leaves this as is)
    todo = [i for i in seed if not dets[i].skipped and dets[i].ellipses is not None and len(dets[i].ellipses)]
    n_read = sum(bool(dets[i].tags) for i in todo)
    if n_read < max(LENS_SCAN_MIN_VIEWS, 0.5 * len(todo)):
        ran, n_tried, n_found = lens_scan(ran, target, fast, focal=focal, jobs=jobs, progress=progress)
        for i, d in zip(seed, ran):
            dets[i] = d
        if n_tried:
            notes.append(f"lens scan (pass 1 retried with trial barrel distortions): tags in {n_found} of the "
                         f"{n_tried} images where the camera-less pass read none")
    rest = [i for i in range(n) if dets[i] is None]
    if not todo and not rest:
        return dets, notes
    try:
        obs, _ = detections_observations(ran, target)
        status_line(f"calibrate: rough solve for the second detection pass ({obs.n_views} views)", progress)
        # only a camera for pass 2: equal weights (the noise model's re-solves cost more than they
        # change a seed)
        rough = calibrate(obs, target.points, replace(params, max_iterations=0, view_noise=False),
                          sheet_size=target.sheet_size)
    except (CalibrationError, ValueError) as e:
        notes.append(f"second detection pass skipped: no first calibration ({e})")
        for i, d in zip(rest, camera_less(rest)):
            dets[i] = d
        return dets, notes
    finally:
        status_line("", progress)
    cam = rough.camera
    n_full = len(todo)
    if skip_full:
        todo = [i for i in todo if not read_fully(dets[i], target)]
    n_full -= len(todo)
    # with the lens modelled good tags read at the first attempts; 4 bounds the unreadable ones
    # (30 strong-lens views: same dots as no bound, 1.6x faster)
    full = replace(dp, rings=replace(dp.rings, max_failures=4))
    again = redetect_paths([dets[i] for i in todo], target, cam, full, jobs=jobs, progress=progress,
                           desc="detect (pass 2)")
    n_more = n_kept = 0
    for i, d in zip(todo, again):
        old = dets[i].board
        n_old = 0 if old is None else len(old)
        n_new = 0 if d.board is None else len(d.board)
        if not second_pass_better(len(dets[i].tags), n_old, len(d.tags), n_new):
            n_kept += 1
            continue
        n_more += n_new > n_old
        dets[i] = d
    for i, d in zip(rest, detect_paths([files[i] for i in rest], target, camera=cam, params=full, jobs=jobs,
                                       progress=progress, desc="detect (pass 2, new images)")):
        dets[i] = d
    lost = [i for i in rest if not dets[i].skipped and not dets[i].tags and dets[i].ellipses is not None
            and len(dets[i].ellipses)]
    n_back = 0
    for i, d in zip(lost, camera_less(lost, "detect (no camera, retry)")):
        if d.tags:
            dets[i] = d
            n_back += 1
    seeded = f"pass 1 (camera-less) in {len(seed)} of {n} images" + (", spread over the session" if rest else "")
    notes.append(f"{seeded}; second detection pass (with the first-pass camera) in {len(todo) + len(rest)} images: "
                 f"more dots in {n_more}, first pass kept in {n_kept}"
                 + (f"; not needed in {n_full} read fully by the first" if n_full else "")
                 + (f"; read camera-less only in {n_back}" if n_back else ""))
    return dets, notes


def status_line(text: str, enabled: bool) -> None:
    """One transient status line on stderr when it is a terminal ('' clears it)."""
    import sys

    if enabled and sys.stderr.isatty():
        sys.stderr.write("\r\x1b[K" + text)
        sys.stderr.flush()


def calibrate_observations(obs: Observations, target, params: CalibrationParams, image_paths: Sequence[str] | None,
                           jobs: int = 1, progress: bool = False,
                           responses: Sequence[str] | None = None) -> tuple[CalibrationResult, list[str]]:
    """Calibrate, with the image re-localisation loop when the images are readable.

    ``responses``: each view's tone response as its detection chose it (undone by the loop's
    fit); default linear.

    ``progress``: on a terminal, a status line for the solves and a bar per loop pass.

    Raises
    ------
    DegenerateSessionError
        When the views cannot determine the model
        (:func:`runecal.calibrate.checks.session_degeneracy` before the solve,
        :func:`runecal.calibrate.checks.solution_degeneracy` after it): identical views, a
        rank-deficient problem, a focal length whose sigma exceeds 10 % of itself.
    """
    from ..calibrate.checks import session_degeneracy, solution_degeneracy
    from ..errors import DegenerateSessionError

    why = session_degeneracy(obs, target.points, focal_given=params.focal is not None)
    if why:
        raise DegenerateSessionError(f"degenerate session: {why}")
    notes: list[str] = []
    reloc = None
    if params.max_iterations > 0:
        if image_paths is not None and all(Path(p).is_file() for p in image_paths):
            from ..loop import image_relocalizer

            reloc = image_relocalizer(list(image_paths), target, obs, jobs=jobs, progress=progress,
                                      responses=responses)
        else:
            notes.append("images not readable: re-localisation loop skipped (calibrated on the detected centres)")
    status_line(f"calibrate: solving ({obs.n_views} views, {params.model})", progress)
    try:
        result = calibrate(obs, target.points, params, relocalize=reloc, sheet_size=target.sheet_size)
    finally:
        status_line("", progress)
    why = solution_degeneracy(result.sigma, result.camera)
    if why:
        raise DegenerateSessionError(f"degenerate session: {why}")
    from ..calibrate.rejections import rejection_cluster_warnings

    clustered = rejection_cluster_warnings(result, target.points)
    if clustered:  # rejections piled up in one region: a systematic misfit, said as a warning
        import dataclasses

        result = dataclasses.replace(result, warnings=tuple(result.warnings) + tuple(clustered))
    return result, notes


def mono_stage(obs: Observations, points: np.ndarray, model: str, who: str, hint: str,
               sheet_size=None) -> CalibrationResult:
    """One camera of a rig calibrated alone (no re-localisation loop): the start of a rig solve.

    Views with fewer than 12 points are left out; ``opencv4`` is solved as ``opencv5``, whose
    start the rig solve truncates to k1 k2 p1 p2 and refines jointly.

    Parameters
    ----------
    obs : Observations
        The camera's views (empty ones allowed).
    points : (P, 3) float, mm, board frame
    model : str
    who, hint : str
        Error texts: the camera (``"left camera"``) and what else the user can do.

    Raises
    ------
    CalibrationError
        Fewer than 3 usable views, or the solve fails (the message names ``who``).
    """
    keep = [i for i in range(obs.n_views) if len(obs.q[i]) >= 12]
    if len(keep) < 3:
        raise CalibrationError(f"{who}: only {len(keep)} images with 12 or more dots; mono calibration needs at "
                               f"least 3 {hint}")
    try:
        return calibrate(obs.select_views(keep), points,
                         CalibrationParams(model="opencv5" if model == "opencv4" else model), sheet_size=sheet_size)
    except CalibrationError as e:
        raise CalibrationError(f"{who}: {e}") from None


def run_mono(inputs: Sequence[str], target_path: str, output: str, model: str = "opencv5",
             iterations: int = 5, focal: float | None = None, jobs: int = 1, k_sigma: float = 4.0,
             deformation: str = "auto", measured_scale: float | None = None,
             report: str | None = None, exports: tuple[str, ...] = (), progress: bool = True,
             argv: list[str] | None = None, truth=None, two_pass: bool = True,
             camera_name: str | None = None, equal_weights: bool = False) -> MonoRun:
    """The ``runecal calibrate`` workflow (see the module docstring).

    With ``two_pass`` (default) and images as input, detection runs twice (see
    :func:`detect_two_pass`): once without a camera, then again, in every image, with the camera
    calibrated from the first pass.

    Raises
    ------
    InputFileError, ValueError
        Bad inputs (not a RUNE target, no images, a malformed detections file).
    CalibrationError
        When the views cannot determine the camera.
    """
    from ..calibrate.checks import tags_to_drop
    from ..calibrate.export import write_outputs
    from ..calibrate.report import summary_text, write_report
    from ..fileio import OutputSet
    from ..targets.model import read_target

    target = read_target(target_path)
    if target.kind != "rune":
        raise InputFileError(f"{target_path}: calibrate needs a RUNE target (use `runecal chessboard` for chessboards)")
    params = CalibrationParams(model=model, max_iterations=iterations, focal=focal, k_sigma=k_sigma,
                               deformation=deformation, measured_scale=measured_scale, view_noise=not equal_weights)
    from ..parallel import cpu_seconds

    t0, c0 = time.perf_counter(), cpu_seconds()
    jsons = [p for p in inputs if str(p).lower().endswith(".json")]
    notes: list[str] = []
    responses = None
    if jsons:
        if len(jsons) != len(inputs) or len(jsons) > 1:
            raise ValueError("give either one detections.json or images/folders, not both")
        from ..detect import read_detections

        d = read_detections(jsons[0])
        try:
            obs, n0 = observations_from_detections(d, target, drop_tags=tags_to_drop)
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise InputFileError(f"{jsons[0]}: malformed detections file ({type(e).__name__}: {e})") from None
        notes += n0
        keep = [v for v in range(obs.n_views) if len(obs.q[v])]
        notes += [f"{obs.names[v]}: no target dots in detections" for v in range(obs.n_views) if not len(obs.q[v])]
        obs = obs.select_views(keep)
        base = Path(jsons[0]).parent
        paths = [p if Path(p).is_absolute() or Path(p).is_file() else str(base / p) for p in obs.names]
        # the tone response each image was detected with (older files: linear)
        images = d.get("images", []) if isinstance(d, dict) else []
        by_name = {str(im.get("path")): im.get("response") or "linear" for im in images if isinstance(im, dict)}
        responses = [by_name.get(str(n), "linear") for n in obs.names]
    else:
        from ..detect import detect_paths
        from .files import list_images

        files = list_images(list(inputs))
        if not files:
            raise InputFileError("no images found in " + ", ".join(map(str, inputs)))
        if two_pass:
            # every image is read again with the rough camera, also those pass 1 read fully:
            # pass 2's centres have the lens's bias correction (0.01 instead of 0.017 px median on
            # a strong lens), and they are the result wherever the loop is not kept
            dets, n1 = detect_two_pass(files, target, params, focal=focal, jobs=jobs, progress=progress)
            notes += n1
        else:
            dets = detect_paths(files, target, camera=None, focal=focal, jobs=jobs, progress=progress)
        obs, n2 = detections_observations(dets, target)
        paths = list(obs.names)
        notes += n2
        by_path = {str(d.path): getattr(d, "response", "linear") for d in dets}
        responses = [by_path.get(str(p), "linear") for p in paths]
    t_det, c_det = time.perf_counter() - t0, cpu_seconds() - c0
    result, n3 = calibrate_observations(obs, target, params, paths, jobs=jobs, progress=progress,
                                        responses=responses)
    notes += n3
    t_cal, c_cal = time.perf_counter() - t0 - t_det, cpu_seconds() - c0 - c_det
    timings = {"detect": {"wall_s": t_det, "cpu_s": c_det}, "calibrate": {"wall_s": t_cal, "cpu_s": c_cal},
               "jobs": int(jobs),
               "definition": "wall_s: elapsed; cpu_s: user + system CPU of the process and its workers"}
    inputs_rec = {"argv": argv or [], "target": str(target_path), "images": list(paths), "notes": list(notes)}
    # every output (camera files, exports, report) is one set: written to temporaries, then
    # renamed together; a failure anywhere leaves the previous outputs as they were
    with OutputSet() as oset:
        out = write_outputs(result, output, exports=exports, inputs=inputs_rec, output_set=oset,
                            camera_name=camera_name, timings=timings)
        index = oset.add_folder(report, lambda d: write_report(result, d, truth=truth)) if report else None
        oset.commit()
    notes += [f"--export {k} skipped: {v}" for k, v in out["skipped"].items()]
    written = list(out["written"]) + ([str(index)] if index else [])
    return MonoRun(result=result, observations=obs, target=target, image_paths=tuple(paths),
                   weights=result.observations.weight_summary(), summary=summary_text(result, truth),
                   notes=tuple(notes), written=tuple(written),
                   timings_s={"detect": t_det, "calibrate": t_cal, "total": time.perf_counter() - t0,
                              "detect_cpu": c_det, "calibrate_cpu": c_cal, "total_cpu": cpu_seconds() - c0})
