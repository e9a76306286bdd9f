"""The HTML report: a parameter table that agrees with the result, every figure written."""

import re

import numpy as np
import pytest

from runecal.camera import builtin_camera
from runecal.calibrate import CalibrationParams, calibrate
from runecal.observations import synthetic_observations
from runecal.calibrate.report import parameter_table_html, write_report
from runecal.testing.synthetic import sample_views


@pytest.fixture(scope="module")
def result(grid):
    import dataclasses

    cam = builtin_camera("mild")
    rts = sample_views(cam, (297.0, 210.0), 10, np.random.default_rng(21))
    obs = synthetic_observations(cam, grid[0], rts, 0.1, np.random.default_rng(22))
    q = [a.copy() for a in obs.q]
    q[0][:5] += 3.0  # five gross outliers: rejected, and marked in the figures
    return cam, calibrate(dataclasses.replace(obs, q=tuple(q)), grid[0],
                          CalibrationParams(deformation="none", max_iterations=0))


def _rows(table_html):
    return [re.findall(r"<td>(.*?)</td>", row) for row in re.findall(r"<tr>(.*?)</tr>", table_html)[1:]]


def test_parameter_table_agrees_with_the_result(result):
    cam, res = result
    rows = _rows(parameter_table_html(res, truth=cam))
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    assert [r[0] for r in rows] == names
    cov = np.asarray(res.covariance)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    vec = np.r_[res.camera.fx, res.camera.fy, res.camera.cx, res.camera.cy, res.camera.dist]
    for i, r in enumerate(rows):
        assert float(r[1]) == pytest.approx(vec[i], rel=1e-5, abs=1e-9)
        assert float(r[2]) == pytest.approx(res.sigma[names[i]], rel=5e-3)  # 3 significant digits
        c = corr[i].copy()
        c[i] = 0
        j = int(np.argmax(np.abs(c)))
        other, value = r[4].split()
        assert other == names[j] and float(value) == pytest.approx(c[j], abs=0.006)
        assert float(r[6]) == pytest.approx(vec[i] - np.r_[cam.fx, cam.fy, cam.cx, cam.cy, cam.dist][i],
                                            rel=5e-3, abs=1e-9)


def test_report_writes_every_figure(result, tmp_path):
    _, res = result
    assert len(res.rejected_points) >= 5
    index = write_report(res, tmp_path)
    page = index.read_text()
    for f in ("residuals.png", "residual_field.png", "residual_radius.png", "histogram.png", "per_image_rms.png",
              "coverage.png", "distortion.png", "uncertainty.png", "poses.png", "iterations.png"):
        assert (tmp_path / f).stat().st_size > 5000, f
        assert f'src="{f}"' in page
    assert page.count("<table>") == 1 and "exclude systematic errors" in page
    # one thumbnail per view, named; view 0 holds the five rejected points
    V = res.observations.n_views
    assert sorted(p.name for p in (tmp_path / "views").iterdir()) == [f"{v:03d}.jpg" for v in range(V)]
    assert page.count("<figure") == V and f"<b>{res.observations.names[0]}</b>" in page
    n0 = int((~res.inlier[0]).sum())
    assert n0 >= 5 and f"{n0} rejected</figcaption>" in page
