"""mrcal's splined model: fits a strongly distorted lens; warns when coverage is poor."""

import numpy as np

from runecal.camera import builtin_camera
from runecal.calibrate import CalibrationParams, calibrate, projection_error_vs_truth
from runecal.observations import synthetic_observations
from runecal.testing.synthetic import sample_views


def test_splined_fits_and_warns_on_coverage(grid):
    cam = builtin_camera("strong")
    P = grid[0]
    rng = np.random.default_rng(2)
    rts = sample_views(cam, (297.0, 210.0), 16, rng)
    obs = synthetic_observations(cam, P, rts, 0.05, rng)
    res = calibrate(obs, P, CalibrationParams(model="splined", spline_grid=(10, 8)))
    assert res.lensmodel_mrcal.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC")
    # the spline is not the OpenCV polynomial: within 0.1 px over the covered centre of the image
    _, q, d = projection_error_vs_truth(res.mrcal_model, cam)
    centre = (np.abs(q[:, 0] - 640) < 400) & (np.abs(q[:, 1] - 480) < 300)
    assert np.sqrt(np.mean(np.sum(d[centre] ** 2, axis=1))) < 0.1
    assert abs(res.rms_per_coordinate_px / 0.05 - 1) < 0.1
    assert "splined" in res.camera.extra["note"]
    assert not any("knot cells" in w for w in res.warnings)  # these views cover the image
    # the same views cropped to the middle of the image leave knot cells empty: a warning
    from runecal.calibrate.checks import session_warnings

    q = np.concatenate(obs.q)
    q = q[(np.abs(q[:, 0] - 640) < 450) & (np.abs(q[:, 1] - 480) < 330)]
    w = session_warnings(q, rts, cam.size, "splined", res.params)
    assert any("knot cells" in x for x in w)
