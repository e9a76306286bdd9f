"""Reading a mrcal model's chessboard observations (the real tour data in runecal.testing.data_dir())."""

import numpy as np
import pytest

from runecal.chessboard.mrcal_inputs import read_mrcal_board_session
from runecal.errors import InputFileError
from runecal.testing import data_dir

DATA = data_dir() / "mrcal-tour-real-board" / "opencv8-0.cameramodel"


@pytest.mark.skipif(not DATA.exists(), reason="mrcal tour real-board model not present")
def test_reads_the_real_session():
    s = read_mrcal_board_session(DATA)
    # the data's README: 186 views of a 10 x 10 board, 18,597 corners, 0.077 m spacing, 6016 x 4016
    assert s.observations.n_views == 186
    assert s.observations.n_observations == 18597
    assert s.grid == (10, 10) and s.spacing_mm == pytest.approx(77.0)
    assert s.observations.image_size == (6016, 4016)
    assert s.points[11].tolist() == [77.0, 77.0, 0.0]
    assert s.warp_mm is not None and abs(s.warp_mm[0]) > 0.5  # a real board bows by ~1 mm
    assert np.all(np.concatenate(s.observations.weight) > 0)


def test_not_a_model(tmp_path):
    p = tmp_path / "x.cameramodel"
    p.write_text("not a model")
    with pytest.raises(InputFileError):
        read_mrcal_board_session(p)
