"""Render targets through a camera and compute the exact truth of what the image shows.

``render_view`` renders one target; ``render_scene`` several (painted far to near). Each image
comes with a :class:`ViewTruth` per target: the pose, every dot's *projected centre* (the image
of the circle's 3D centre through the camera, distortion included; not the ellipse centre)
and whether it is in frame / occluded; for chessboards every inner corner.

Symbols: ``K`` dots, ``M`` chessboard corners, ``H, W`` image height and width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..camera import Camera, R_from_r, transform_points
from ..targets.model import Target
from . import effects
from .look import Look, Print
from .raster import Shapes, coverage, halfplanes, pixel_rays

__all__ = ["ViewTruth", "render_view", "render_scene", "target_shapes", "make_occluders", "compute_truth",
           "luminance_camera"]

#: Points on each dot's outline used for the in-frame and occlusion tests.
_OUTLINE = 24


@dataclass(frozen=True)
class ViewTruth:
    """Ground truth of one target in one image.

    Attributes
    ----------
    rt_cam_board : (6,) float
        Board -> camera pose (Rodrigues rad, mm) used to render.
    dot_xy : (K, 2) float, pixels
        Projected dot centres ``(u, v)`` (distortion included); NaN if behind the camera.
    dot_visible : (K,) bool
        ``dot_in_frame & ~dot_occluded``: the dot's whole image is there to be measured.
    dot_in_frame : (K,) bool
        The whole outline lies at least ``Look.truth_margin_px`` inside the image.
    dot_occluded : (K,) bool
        An occluder or a nearer sheet comes within ``truth_margin_px`` of the outline, or the
        camera sees the back of the sheet. Conservative: a dot near an occluder's vertex may
        be flagged although a hair outside the margin.
    corner_xy : (M, 2) float, pixels
        Projected chessboard inner corners.
    corner_visible, corner_in_frame, corner_occluded : (M,) bool
        As for dots, for the corner point itself.
    image : str
        Image file relative to the session folder ('' when not written).
    camera : str
        ``'camera'`` (mono), ``'left'`` or ``'right'`` ('' when not written).
    """

    rt_cam_board: np.ndarray
    dot_xy: np.ndarray
    dot_visible: np.ndarray
    dot_in_frame: np.ndarray
    dot_occluded: np.ndarray
    corner_xy: np.ndarray
    corner_visible: np.ndarray
    corner_in_frame: np.ndarray
    corner_occluded: np.ndarray
    image: str = ""
    camera: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "rt_cam_board", np.asarray(self.rt_cam_board, float).reshape(6))
        for name in ("dot_xy", "corner_xy"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), float).reshape(-1, 2))
        for name in ("dot_visible", "dot_in_frame", "dot_occluded", "corner_visible", "corner_in_frame",
                     "corner_occluded"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), bool).ravel())

    @property
    def n_visible(self) -> int:
        """Number of visible calibration points (dots or corners)."""
        return int(self.dot_visible.sum() + self.corner_visible.sum())


# ------------------------------------------------------------------------------------------
# Board-frame geometry
# ------------------------------------------------------------------------------------------

def _sheet_halfplanes(target: Target) -> np.ndarray:
    w, h = target.sheet_size
    return halfplanes(np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]))


def target_shapes(target: Target, occluders: Sequence[np.ndarray] = (), printed: Print | None = None) -> Shapes:
    """Board-frame shapes of ``target``: sheet outline, dots, black squares, occluders.

    With a ``printed`` sheet the shapes stay in *designed* coordinates (the raster maps rays
    onto the deformed sheet): dot radii and square sides grow by ``dot_gain_mm`` (a dot
    gain is physical, in mm of the sheet; designed and physical mm differ by the print scale,
    a 0.1 % effect on a 0.1 mm gain, neglected), and the paper outline is the physical sheet,
    ``[0, W / s_x] x [0, H / s_y]`` in designed coordinates (the printer scales the print, not
    the paper).
    """
    sheet = _sheet_halfplanes(target)
    radius = target.dot_radius.copy()
    squares = tuple(halfplanes(sq) for sq in target.squares)
    if printed is not None and not printed.is_exact:
        g = printed.dot_gain_mm
        if len(radius) and np.min(radius) + g <= 0:
            raise ValueError(f"dot_gain_mm {g} would leave dots of radius {np.min(radius) + g:.3g} mm")
        radius = radius + g
        squares = tuple(np.column_stack([hp[:, :2], hp[:, 2] + g]) for hp in squares)
        d = printed.sheet
        if d is not None:
            w, h = target.sheet_size
            sheet = halfplanes(np.array([[0.0, 0.0], [w / d.scale_x, 0.0], [w / d.scale_x, h / d.scale_y],
                                         [0.0, h / d.scale_y]]))
    return Shapes(sheet=sheet, dot_center=target.dot_xyz[:, :2].copy(), dot_radius=radius,
                  ink_polys=squares, occluders=tuple(occluders))


def make_occluders(target: Target, look: Look, rng: np.random.Generator) -> list[np.ndarray]:
    """Opaque occluders lying on the board that cover ``look.occlude_fraction`` of the points.

    RUNE targets: a wedge from the centre of tag ``look.occlude_tag`` (drawn from ``rng`` when
    None) out to 1.15 R (outer dots end at 1.056 R), spanning the fewest consecutive sectors (starting at a sector drawn
    from ``rng``) that hold at least ``round(f * K_tag)`` of its dots; its edges run midway
    between sectors (sector s at angle 2 pi s / 43, docs/conventions.md), so neighbours are
    not touched. Chessboards: the convex hull of the ``round(f * M)`` corners nearest a corner
    drawn from ``rng``, grown by 0.45 square.

    Returns
    -------
    list of (E, 3) float
        Half-planes of convex pieces (wedges are split into pieces of at most 90 degrees).
    """
    f = float(look.occlude_fraction)
    if f <= 0.0:
        return []
    if target.kind == "rune":
        T = len(target.tags)
        if T == 0:
            return []
        tag = int(rng.integers(T)) if look.occlude_tag is None else int(look.occlude_tag)
        if tag >= T:
            raise ValueError(f"occlude_tag {tag} does not exist: target {target.name!r} has {T} tags")
        sel = target.dot_tag == tag
        need = max(1, int(round(f * int(sel.sum()))))
        counts = np.bincount(target.dot_sector[sel], minlength=43)
        s0 = int(rng.integers(43))
        got, span = 0, 0
        while got < need and span < 43:
            got += counts[(s0 + span) % 43]
            span += 1
        placement = target.tags[tag]
        c, R = placement.center, placement.radius
        a0 = 2 * np.pi * s0 / 43 - np.pi / 43
        a1 = a0 + 2 * np.pi * span / 43
        pieces = int(np.ceil((a1 - a0) / (np.pi / 2) - 1e-9))
        out = []
        for i in range(pieces):
            b0 = a0 + (a1 - a0) * i / pieces
            b1 = a0 + (a1 - a0) * (i + 1) / pieces
            th = np.linspace(b0, b1, max(3, int(np.ceil((b1 - b0) / np.deg2rad(2.0))) + 1))
            arc = np.stack([c[0] + 1.15 * R * np.cos(th), c[1] - 1.15 * R * np.sin(th)], -1)  # y down the sheet
            out.append(halfplanes(np.vstack([c[None], arc])))
        return out
    M = len(target.corner_xyz)
    if M == 0:
        return []
    import cv2

    need = max(1, int(round(f * M)))
    c0 = int(rng.integers(M))
    d = np.linalg.norm(target.corner_xyz[:, :2] - target.corner_xyz[c0, :2], axis=1)
    near = target.corner_xyz[np.argsort(d, kind="stable")[:need], :2]
    g = 0.45 * (target.square if target.square > 0 else 10.0)
    pts = (near[:, None, :] + np.array([[-g, -g], [g, -g], [g, g], [-g, g]])[None]).reshape(-1, 2)
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(float)
    return [halfplanes(hull)]


# ------------------------------------------------------------------------------------------
# Truth
# ------------------------------------------------------------------------------------------

def _project_checked(camera: Camera, rt: np.ndarray, p_board: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project board points; ``ok`` is False behind the camera or beyond the distortion's fold."""
    pc = transform_points(rt, p_board)
    q = camera.project(pc)
    ok = np.isfinite(q).all(axis=-1)
    if np.any(camera.dist) and len(q):
        with np.errstate(invalid="ignore", divide="ignore"):
            back = camera.unproject(np.where(ok[:, None], q, 0.0))
            ok &= np.linalg.norm(back - pc[:, :2] / pc[:, 2:3], axis=-1) < 1e-7
    return q, ok


def _covered_by_sheets(camera: Camera, q: np.ndarray, ok: np.ndarray, sheets: Sequence[tuple[Target, np.ndarray]]) -> np.ndarray:
    """Whether each pixel ``q (N, 2)`` shows one of ``sheets`` (painted over it)."""
    hit = np.zeros(len(q), bool)
    if not sheets or not len(q):
        return hit
    with np.errstate(invalid="ignore", divide="ignore"):
        m = camera.unproject(np.where(ok[:, None], q, 0.0))
        ray = np.concatenate([m, np.ones((len(m), 1))], axis=1)
        for tgt, rt in sheets:
            R = R_from_r(rt[:3])
            n, t = R[:, 2], rt[3:]
            lam = (n @ t) / (ray @ n)
            pb = (lam[:, None] * ray - t) @ R  # R^T (p - t)
            w, h = tgt.sheet_size
            hit |= ok & (lam > 0) & (pb[:, 0] >= 0) & (pb[:, 0] <= w) & (pb[:, 1] >= 0) & (pb[:, 1] <= h)
    return hit


def _near_occluders(p: np.ndarray, occluders: Sequence[np.ndarray], reach: np.ndarray) -> np.ndarray:
    """Whether board points ``p (N, 2)`` lie within ``reach (N,)`` mm of any occluder (lower bound)."""
    out = np.zeros(len(p), bool)
    for hp in occluders:
        d = np.max(p @ hp[:, :2].T - hp[:, 2], axis=1)
        out |= d < reach
    return out


def compute_truth(camera: Camera, target: Target, rt_cam_board: np.ndarray, look: Look = Look(),
                  occluders: Sequence[np.ndarray] = (), covering: Sequence[tuple[Target, np.ndarray]] = (),
                  printed: Print | None = None) -> ViewTruth:
    """Truth of one target: projected points, in-frame and occlusion flags.

    With a ``printed`` sheet every point is where it was printed: the designed point mapped by
    ``printed.deformation.apply`` (scale and height field), then projected; dot outlines use
    the grown radius (``dot_gain_mm``). A covering (nearer) sheet is tested as its plane.

    Parameters
    ----------
    camera : Camera
    target : Target
    rt_cam_board : (6,) float
    look : Look
        Only ``truth_margin_px`` is used.
    occluders : sequence of (E, 3) float
        Board-frame occluder half-planes (see :func:`make_occluders`).
    covering : sequence of (Target, rt_cam_board)
        Sheets painted over this one.
    printed : Print, optional
        How the sheet was printed and mounted (None: exactly, flat).
    """
    rt = np.asarray(rt_cam_board, float).ravel()
    deform = printed.sheet if printed is not None else None
    gain = printed.dot_gain_mm if printed is not None else 0.0

    def phys(p):
        return p if deform is None else deform.apply(p)

    W, H = camera.size
    m = float(look.truth_margin_px)
    R = R_from_r(rt[:3])
    front = bool((-(R.T @ rt[3:]))[2] < 0)

    def in_image(q):
        return (q[..., 0] >= -0.5 + m) & (q[..., 0] <= W - 0.5 - m) & (q[..., 1] >= -0.5 + m) & (q[..., 1] <= H - 0.5 - m)

    K = len(target.dot_xyz)
    if K:
        xy, ok_c = _project_checked(camera, rt, phys(target.dot_xyz))
        ang = np.linspace(0, 2 * np.pi, _OUTLINE, endpoint=False)
        ring = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1)
        radius = target.dot_radius + gain
        outline = target.dot_xyz[:, None, :] + radius[:, None, None] * ring[None]
        qo, ok_o = _project_checked(camera, rt, phys(outline.reshape(-1, 3)))
        qo, ok_o = qo.reshape(K, _OUTLINE, 2), ok_o.reshape(K, _OUTLINE)
        in_frame = ok_c & in_image(xy) & np.all(ok_o & in_image(qo), axis=1)
        with np.errstate(invalid="ignore"):
            r_px = np.min(np.linalg.norm(qo - xy[:, None, :], axis=-1), axis=1)
            mm_per_px = np.where(np.isfinite(r_px) & (r_px > 0), radius / r_px, np.inf)
        occluded = np.full(K, not front)
        occluded |= _near_occluders(target.dot_xyz[:, :2], occluders, radius + m * mm_per_px)
        pts = np.concatenate([qo, xy[:, None, :]], axis=1).reshape(-1, 2)
        oks = np.concatenate([ok_o, ok_c[:, None]], axis=1).ravel()
        occluded |= _covered_by_sheets(camera, pts, oks, covering).reshape(K, _OUTLINE + 1).any(axis=1)
    else:
        xy = np.zeros((0, 2))
        in_frame = occluded = np.zeros(0, bool)
    M = len(target.corner_xyz)
    if M:
        cxy, ok_k = _project_checked(camera, rt, phys(target.corner_xyz))
        c_in = ok_k & in_image(cxy)
        q1, _ = _project_checked(camera, rt, phys(target.corner_xyz + np.array([1.0, 0.0, 0.0])))
        q2, _ = _project_checked(camera, rt, phys(target.corner_xyz + np.array([0.0, 1.0, 0.0])))
        with np.errstate(invalid="ignore"):
            px_per_mm = np.minimum(np.linalg.norm(q1 - cxy, axis=1), np.linalg.norm(q2 - cxy, axis=1))
            reach = np.where(px_per_mm > 0, m / px_per_mm, np.inf)
        c_occ = np.full(M, not front)
        c_occ |= _near_occluders(target.corner_xyz[:, :2], occluders, reach)
        c_occ |= _covered_by_sheets(camera, cxy, ok_k, covering)
    else:
        cxy = np.zeros((0, 2))
        c_in = c_occ = np.zeros(0, bool)
    return ViewTruth(rt_cam_board=rt, dot_xy=xy, dot_visible=in_frame & ~occluded, dot_in_frame=in_frame,
                     dot_occluded=occluded, corner_xy=cxy, corner_visible=c_in & ~c_occ, corner_in_frame=c_in,
                     corner_occluded=c_occ)


# ------------------------------------------------------------------------------------------
# Rendering
# ------------------------------------------------------------------------------------------

def _depth(target: Target, rt: np.ndarray) -> float:
    w, h = target.sheet_size
    return float(transform_points(rt, np.array([[w / 2, h / 2, 0.0]]))[0, 2])


def luminance_camera(camera: Camera, look: Look) -> Camera:
    """The camera whose geometry the BT.601 luminance of a colour render follows.

    With lateral chromatic aberration the red and blue images are ``camera`` magnified about
    its principal point by ``ca_red`` / ``ca_blue`` (green is ``camera``). The luminance
    ``0.299 R + 0.587 G + 0.114 B`` of three copies of a neutral scene, each magnified by its
    own factor, has its edges and centroids where a single image magnified by
    ``a_Y = 0.299 ca_red + 0.587 + 0.114 ca_blue`` has them (to first order in
    ``a - 1``, i.e. to ~1e-8 px for ``|a - 1| ~ 2e-4``), so the truth and the written
    camera file of a colour session use ``camera`` with ``fx, fy`` (and skew) scaled by
    ``a_Y``: the camera that ``cv2.COLOR_BGR2GRAY`` sees. A detector reading only the green
    channel sees ``camera`` itself; the two differ by ``(a_Y - 1) |q - c|`` pixels (0.018 px at
    500 px from the centre for ``ca_red = 1.0002``, ``ca_blue = 0.9998``).

    Returns ``camera`` itself when there is no lateral colour.
    """
    if look.ca_red == 1.0 and look.ca_blue == 1.0:
        return camera
    w_b, w_g, w_r = effects.GREY_WEIGHTS
    a = w_r * look.ca_red + w_g + w_b * look.ca_blue
    K = camera.K.copy()
    K[0, :2] *= a
    K[1, 1] *= a
    return camera.replace(K=K)


def render_linear(camera: Camera, placements: Sequence[tuple[Target, np.ndarray]], look: Look,
                  rng: np.random.Generator, truth_camera: Camera | None = None) -> tuple[np.ndarray, list[ViewTruth], dict]:
    """The scene in linear light as the pixels integrate it, before defocus and the sensor.

    With ``look.psf == 'continuous'`` the Gaussian PSF (``look.blur_sigma_px``) is applied to
    the continuous image *before* pixel integration (``raster.coverage``): edges are sampled
    blurred, so the pixel values carry no pixel-grid aliasing; a textured or photo background
    (an image-space picture) is blurred on the pixel grid. With ``'grid'`` (default) the
    image is the sharp area-sampled scene. Either way
    ``sensor(optics(render_linear(...)))`` is exactly what :func:`render_scene` returns
    (:func:`runecal.render.effects.optics` applies the grid Gaussian only for ``'grid'``).

    Parameters
    ----------
    truth_camera : Camera, optional
        Camera the truth is projected through (default ``camera``; a colour render's truth
        uses :func:`luminance_camera`).

    Returns
    -------
    img : (H, W) float
        Pixel-integrated radiance (fraction of full scale; PSF-blurred for
        ``psf='continuous'``), with illumination applied.
    truths : list of ViewTruth, one per placement, in the given order
    info : dict
        What was drawn from ``rng``: background kind, gradient direction, occluders; with
        depth-dependent defocus also ``'depth'`` ((H, W) mm, camera-frame Z of what each
        pixel centre sees, ``inf`` for the background) and ``'focus_mm'``.
    """
    W, H = camera.size
    rays = pixel_rays(camera)
    img, bg_kind = effects.background((H, W), look, rng)
    img = img.copy()
    blur = look.blur_sigma_px if look.psf == "continuous" else 0.0
    if bg_kind != "flat" and blur > 0:
        img = effects.gaussian_psf(img, blur)
    placements, prints = _split_placements(placements)
    rts = [np.asarray(rt, float).ravel() for _, rt in placements]
    order = sorted(range(len(placements)), key=lambda i: -_depth(placements[i][0], rts[i]))  # far first
    occl: dict[int, list[np.ndarray]] = {}
    want_depth = _needs_depth(look)
    depth = np.full(H * W, np.inf) if want_depth else None
    for i in order:
        target = placements[i][0]
        occl[i] = make_occluders(target, look, rng)
        pr = prints[i]
        sheet, ink, occ, bm = coverage(camera, rts[i], target_shapes(target, occl[i], pr), look.supersample, rays,
                                       blur_sigma_px=blur, deformation=None if pr is None else pr.sheet,
                                       want_depth=want_depth)
        if want_depth:
            depth = np.where(sheet.ravel() >= 0.5, bm.depth, depth)
        ink = np.minimum(ink, sheet)
        img = img * (1.0 - sheet) + look.paper * (sheet - ink) + look.ink * ink
        img = img * (1.0 - occ) + look.occluder_level * occ
    add, gain, ang = effects.illumination((H, W), look, (camera.cx, camera.cy), rng)
    if gain is not None:
        img = img * gain
    if add is not None:
        img = img + add
    truths = []
    for i, (target, _) in enumerate(placements):
        later = order[order.index(i) + 1:]
        truths.append(compute_truth(camera if truth_camera is None else truth_camera, target, rts[i], look, occl[i],
                                    [(placements[j][0], rts[j]) for j in later], printed=prints[i]))
    info = {"background": bg_kind, "gradient_deg": ang, "painter_order": order,
            "occluders": {int(i): [hp.tolist() for hp in v] for i, v in occl.items() if v}}
    if want_depth:
        info["depth"] = depth.reshape(H, W)
        info["focus_mm"] = float(look.focus_mm) if look.focus_mm is not None else (
            _depth(placements[0][0], rts[0]) if placements else float("inf"))
    return img, truths, info


def _needs_depth(look: Look) -> bool:
    """Whether the look needs a per-pixel depth map (depth-dependent defocus)."""
    return float(getattr(look, "aperture_mm", 0.0)) > 0.0


def _split_placements(placements):
    """``(target, rt)`` or ``(target, rt, Print)`` items -> ([(target, rt)], [Print or None])."""
    pairs, prints = [], []
    for item in placements:
        if len(item) == 3:
            pr = item[2]
            if pr is not None and not isinstance(pr, Print):
                raise TypeError(f"the third item of a placement must be a Print or None, got {type(pr).__name__}")
            pairs.append((item[0], item[1]))
            prints.append(None if pr is None or pr.is_exact else pr)
        else:
            pairs.append((item[0], item[1]))
            prints.append(None)
    return pairs, prints


def render_scene(camera: Camera, placements: Sequence[tuple[Target, np.ndarray]], look: Look = Look(),
                 rng: np.random.Generator | None = None) -> tuple[np.ndarray, list[ViewTruth]]:
    """Render several targets (each on its sheet) in one image.

    Sheets are painted far to near (by the depth of their centres); a dot covered by a sheet
    painted later is marked occluded.

    Parameters
    ----------
    camera : Camera
    placements : sequence of (Target, (6,) rt_cam_board) or (Target, rt_cam_board, Print)
        A :class:`~runecal.render.look.Print` renders that sheet as printed and mounted
        (print scale, height field, dot gain) and its truth follows it.
    look : Look
    rng : numpy.random.Generator, optional
        Source of all randomness (background, occluders, gradient direction, noise). None:
        ``numpy.random.default_rng(0)``, so a call without one is still reproducible.

    Returns
    -------
    image : (H, W) uint8, uint16 or float32 (``look.dtype``), grayscale, ``image[v, u]``;
        (H, W, 3) BGR when ``look.color`` (Bayer or lateral colour)
    truths : list of ViewTruth, one per placement (colour: projected through
        :func:`luminance_camera`, the geometry of ``cv2.COLOR_BGR2GRAY`` of the image)
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a runecal.camera.Camera, got {type(camera).__name__}")
    if not isinstance(look, Look):
        raise TypeError(f"look must be a Look, got {type(look).__name__}")
    for item in placements:
        if len(item) not in (2, 3) or not isinstance(item[0], Target):
            raise TypeError("placements must be (Target, rt_cam_board) pairs or (Target, rt_cam_board, Print)")
        rt = np.asarray(item[1], float).ravel()
        if rt.shape != (6,) or not np.all(np.isfinite(rt)):
            raise ValueError(f"rt_cam_board must be 6 finite numbers, got shape {rt.shape}")
    rng = np.random.default_rng(0) if rng is None else rng
    tcam = luminance_camera(camera, look)
    img, truths, info = render_linear(camera, placements, look, rng, truth_camera=tcam)
    img = effects.optics(img, look, info.get("depth"), 0.5 * (camera.fx + camera.fy), info.get("focus_mm"))
    if look.color:
        img = effects.lateral_colour(img, look, (camera.cx, camera.cy))
    return effects.sensor(img, look, rng), truths


def render_view(target: Target, camera: Camera, rt_cam_board: np.ndarray, look: Look = Look(),
                rng: np.random.Generator | None = None, printed: Print | None = None) -> tuple[np.ndarray, ViewTruth]:
    """Render one target seen with pose ``rt_cam_board`` (board -> camera).

    Parameters
    ----------
    target : Target
    camera : Camera
    rt_cam_board : (6,) float
        Rodrigues rotation (rad) then translation (mm).
    look : Look
    rng : numpy.random.Generator, optional
        See :func:`render_scene`.
    printed : Print, optional
        How the sheet was printed and mounted (None: exactly, flat).

    Returns
    -------
    image : (H, W) uint8 (or uint16/float32 per ``look.dtype``), grayscale, ``image[v, u]``;
        (H, W, 3) BGR when ``look.color``
    truth : ViewTruth
    """
    img, truths = render_scene(camera, [(target, rt_cam_board, printed)], look, rng)
    return img, truths[0]
