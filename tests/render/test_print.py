"""The printed sheet: print scale, a bowed/twisted height field and dot gain, rendered exactly.

References are computed independently of the renderer's ray/surface machinery: the image of a
printed dot is the map ``designed (x, y) -> deformation.apply -> camera.project``, integrated
over the disc by quadrature (area-weighted centroid of the image region).
"""

from __future__ import annotations

import numpy as np
import pytest

from runecal.camera import Camera, R_from_r
from runecal.cli import main
from runecal.fileio import read_json
from runecal.render import Look, Print, read_print, read_truth, render_view, write_session
from runecal.render.raster import surface_points
from runecal.render.synthetic import dots_target
from runecal.targets.deform import SheetDeformation
from runecal.targets.model import write_target
from runecal.testing.references import centroid

#: Linear, unblurred, noiseless float output: the image is exactly paper - (paper - ink) * coverage.
EXACT = Look(blur_sigma_px=0.0, noise_sigma=0.0, dtype="float32", paper=0.9, ink=0.1, background_level=0.9)
CAM = Camera(K=np.array([[800.0, 0, 199.5], [0, 800.0, 149.5], [0, 0, 1]]), dist=np.zeros(5), size=(400, 300))
SHEET = (120.0, 90.0)
CENTRES = [[x, y] for x in (20.0, 60.0, 100.0) for y in (20.0, 45.0, 70.0)]
R_MM = 3.3  # ~9 px at 300 mm: pixel-grid aliasing of the centroid < 0.002 px
PRINT = Print.make(SHEET, scale_x=1.004, scale_y=0.997, bow_x=1.5, bow_y=0.8, twist=0.6)


def pose(r, centre_cam):
    """Pose putting the sheet's centre at ``centre_cam`` (camera frame, mm) with rotation ``r``."""
    rt = np.concatenate([r, [0.0, 0.0, 0.0]]).astype(float)
    rt[3:] = np.asarray(centre_cam, float) - R_from_r(rt[:3]) @ np.array([SHEET[0] / 2, SHEET[1] / 2, 0.0])
    return rt


POSES = {"fronto": pose([0.0, 0.0, 0.0], [0.0, 0.0, 300.0]), "tilted": pose([0.45, -0.3, 0.1], [0.0, 0.0, 320.0])}


def image_area_centroid(camera, rt, deform, c, r, n=48):
    """Centroid of the image of the printed disc (centre c, radius r, designed mm), by quadrature."""
    x, w = np.polynomial.legendre.leggauss(n)
    rho = 0.5 * r * (x + 1)
    th = np.pi * (x + 1)
    wr, wt = 0.5 * r * w, np.pi * w
    RR, TT = np.meshgrid(rho, th, indexing="ij")
    W = np.outer(wr, wt) * RR
    pts = np.stack([c[0] + RR * np.cos(TT), c[1] + RR * np.sin(TT)], -1).reshape(-1, 2)

    def q_of(p):
        p3 = deform.apply(p) if deform is not None else np.column_stack([p, np.zeros(len(p))])
        return camera.project_board(rt, p3)

    e = 1e-5
    q = q_of(pts)
    qx = (q_of(pts + [e, 0]) - q_of(pts - [e, 0])) / (2 * e)
    qy = (q_of(pts + [0, e]) - q_of(pts - [0, e])) / (2 * e)
    det = np.abs(qx[:, 0] * qy[:, 1] - qx[:, 1] * qy[:, 0]) * W.ravel()
    return (q * det[:, None]).sum(0) / det.sum()


def measured_centroids(img, truth_xy):
    cov = (EXACT.paper - img.astype(float)) / (EXACT.paper - EXACT.ink)
    out = []
    for q in truth_xy:
        u0, v0 = int(round(q[0])), int(round(q[1]))
        win = np.s_[v0 - 15: v0 + 16, u0 - 15: u0 + 16]
        out.append(centroid(cov[win]) + [u0 - 15, v0 - 15])
    return np.array(out)


def test_surface_points_lie_on_sheet_and_ray_with_exact_jacobian():
    d = PRINT.deformation
    rt = POSES["tilted"]
    m = np.random.default_rng(0).uniform(-0.2, 0.2, (200, 2))
    xy, lam, J = surface_points(d, rt, m, jacobian=True)
    assert np.all(np.isfinite(xy))
    from runecal.camera import transform_points

    pc = transform_points(rt, d.apply(xy))
    assert np.max(np.abs(pc[:, :2] / pc[:, 2:] - m)) < 1e-12 and np.max(np.abs(pc[:, 2] - lam)) < 1e-9
    e = 1e-6
    for k in range(2):
        dm = np.zeros(2)
        dm[k] = e
        fd = (surface_points(d, rt, m + dm)[0] - surface_points(d, rt, m - dm)[0]) / (2 * e)
        # central difference error ~ e^2 * third derivative: 1e-6 of a Jacobian of ~500 mm
        assert np.max(np.abs(fd - J[:, :, k])) < 1e-4 * np.max(np.abs(J))


@pytest.mark.parametrize("view", ["fronto", "tilted"])
def test_deformed_sheet_render_matches_truth(view):
    """Dot centroids on a scaled, bowed, twisted sheet agree with the exact image of each printed
    dot to the accuracy of flat renders (0.002 px at r ~ 9 px), and truth xy is the projection of
    the printed centre; both moved by the deformation by far more than that."""
    rt = POSES[view]
    tgt = dots_target(CENTRES, [R_MM] * len(CENTRES), sheet=SHEET)
    d = PRINT.deformation
    img, tr = render_view(tgt, CAM, rt, EXACT, printed=PRINT)
    flat_img, flat_tr = render_view(tgt, CAM, rt, EXACT)
    assert tr.dot_visible.all()
    assert np.max(np.abs(tr.dot_xy - CAM.project_board(rt, d.apply(tgt.dot_xyz)))) < 1e-9
    got = measured_centroids(img, tr.dot_xy)
    ref = np.array([image_area_centroid(CAM, rt, d, c, R_MM) for c in CENTRES])
    assert np.max(np.linalg.norm(got - ref, axis=1)) < 0.002
    flat_got = measured_centroids(flat_img, flat_tr.dot_xy)
    shift = np.linalg.norm(tr.dot_xy - flat_tr.dot_xy, axis=1)
    assert np.max(shift) > 0.5  # the deformation is resolved
    # The image moved as the truth says, up to the change of the perspective (ellipse-centre)
    # bias that the sheet's local slope (<= 0.05 rad here) causes: ~r^2 slope / Z, < 0.01 px.
    moved = np.linalg.norm((got - flat_got) - (tr.dot_xy - flat_tr.dot_xy), axis=1)
    assert np.max(moved) < 0.01


@pytest.mark.parametrize("psf", ["grid", "continuous"])
def test_deformed_sheet_through_strong_distortion(distorted_small, psf):
    """The same check through the builtin 'strong' lens (every sub-cell ray undistorted by Newton,
    then intersected with the sheet) and with the PSF applied before pixel integration (the
    blurred-edge path's own Jacobians); a blur moves no centroid, so the sharp reference holds."""
    cs = [[x, y] for x in (25.0, 60.0, 95.0) for y in (25.0, 65.0)]
    r_mm = 4.5  # 8-10 px at this distance and focal length
    tgt = dots_target(cs, [r_mm] * len(cs), sheet=SHEET)
    rt = pose([0.3, -0.35, 0.15], [25.0, 12.0, 120.0])
    look = EXACT.replace(psf=psf, blur_sigma_px=0.6 if psf == "continuous" else 0.0, supersample=4)
    img, tr = render_view(tgt, distorted_small, rt, look, printed=PRINT)
    assert tr.dot_visible.all()
    got = measured_centroids(img, tr.dot_xy)
    ref = np.array([image_area_centroid(distorted_small, rt, PRINT.deformation, c, r_mm) for c in cs])
    assert np.max(np.linalg.norm(got - ref, axis=1)) < 0.003


def test_dot_gain_grows_the_printed_radius():
    """Fronto-parallel: the ink area gives the printed radius r + gain (px = mm * f / Z)."""
    rt = POSES["fronto"]
    tgt = dots_target(CENTRES, [R_MM] * len(CENTRES), sheet=SHEET)
    px_per_mm = CAM.fx / 300.0
    for gain in (0.15, -0.08):
        img, tr = render_view(tgt, CAM, rt, EXACT, printed=Print(dot_gain_mm=gain))
        cov = (EXACT.paper - img.astype(float)) / (EXACT.paper - EXACT.ink)
        r_px = np.sqrt(cov.sum() / len(CENTRES) / np.pi)
        # area sampling is exact to < 0.002 px of radius; 0.15 mm is 0.4 px
        assert abs(r_px - (R_MM + gain) * px_per_mm) < 0.003
        assert np.max(np.abs(tr.dot_xy - CAM.project_board(rt, tgt.dot_xyz))) < 1e-9


def test_exact_print_is_the_plain_renderer(rune_target, distorted_small):
    rt = np.array([0.2, -0.1, 0.0, -117.0, -60.0, 420.0])
    look = Look(supersample=2)
    a = render_view(rune_target, distorted_small, rt, look, np.random.default_rng(3))
    b = render_view(rune_target, distorted_small, rt, look, np.random.default_rng(3), printed=Print())
    c = render_view(rune_target, distorted_small, rt, look, np.random.default_rng(3),
                    printed=Print(deformation=SheetDeformation(rune_target.sheet_size)))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[0], c[0])
    assert np.array_equal(a[1].dot_xy, b[1].dot_xy)


def test_session_records_and_reads_the_print(tmp_path, chessboard, distorted_small):
    pr = Print.preset("laser", chessboard.sheet_size)
    rt = np.array([0.1, 0.2, 0.0, -70.0, -60.0, 330.0])
    out = write_session(tmp_path / "s", chessboard, distorted_small, rt[None], Look(supersample=2), progress=False,
                        printed=pr)
    doc = read_json(out / "truth.json")
    assert doc["dot_gain_mm"] == 0.04 and doc["deformation"]["scale_x"] == 1.0012
    got = read_print(out)
    assert got == pr and got.deformation.bow_mm() == (1.5, 0.5)
    truths, meta = read_truth(out)
    assert meta["deformation"] == pr.deformation.to_dict()
    q = distorted_small.project_board(rt, pr.deformation.apply(chessboard.corner_xyz))
    assert np.max(np.abs(truths[0].corner_xy - q)) < 1e-9
    plain = write_session(tmp_path / "p", chessboard, distorted_small, rt[None], Look(supersample=2), progress=False)
    assert read_print(plain) == Print() and "deformation" not in read_json(plain / "truth.json")


def test_cli_print_options(tmp_path, rune_target, capsys):
    tfile = tmp_path / "t.json"
    write_target(tfile, rune_target)
    rc = main(["render", "--target", str(tfile), "--camera", "builtin:small", "--views", "1", "--supersample", "2",
               "--print", "laser", "--bow", "2.0", "0.0", "-o", str(tmp_path / "out"), "--quiet"])
    assert rc == 0
    pr = read_print(tmp_path / "out")
    assert pr.deformation.bow_mm() == (2.0, 0.0) and pr.deformation.scale_y == 0.9991 and pr.dot_gain_mm == 0.04
    rc = main(["render", "--target", str(tfile), "--dot-gain", "-9", "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "dot_gain_mm" in err


def test_bad_print_arguments():
    with pytest.raises(TypeError, match="SheetDeformation"):
        Print(deformation={"scale_x": 1.0})
    with pytest.raises(ValueError, match="unknown print preset"):
        Print.preset("inkjet-on-towel", SHEET)
    tgt = dots_target([[50.0, 40.0]], [0.1])
    with pytest.raises(ValueError, match="dot_gain_mm"):
        render_view(tgt, CAM, POSES["fronto"], EXACT, printed=Print(dot_gain_mm=-0.2))
