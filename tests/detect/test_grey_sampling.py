"""Grey samples of stage ``decode_verify`` (TagVerifier._sample): an integer image of a large
photo is converted to grey levels only in the tiles the samples reach; every sample must be
the bilinear sample of the whole converted image, NaN outside it."""

import cv2
import numpy as np
import pytest

from runecal.detect import TagParams
from runecal.detect.ellipses import find_ellipses
from runecal.detect.s01_image import as_gray
from runecal.detect.s06_planes import dot_planes
from runecal.detect.s07_rings import slot_in_image
from runecal.detect.s08_decode_verify import TagVerifier
from runecal.render import Look, look_at_pose, render_view


@pytest.fixture(scope="module")
def view(camera, tag129):
    rt = look_at_pose((0.0, 0.0, 400.0), tag129.tags[0].center, np.radians(20), 0.3, 0.2)
    img, _ = render_view(tag129, camera, rt, Look(blur_sigma_px=0.6, noise_sigma=1.0), np.random.default_rng(4))
    ell = find_ellipses(img)
    return dot_planes(ell.conic, camera), ell


def _whole(image, q):
    """The reference: bilinear samples of the whole image converted at once."""
    m = q.astype(np.float32).reshape(-1, 1, 2)
    return cv2.remap(as_gray(image), m[..., 0], m[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan")).reshape(-1)


def _points(rng, w, h):
    """Point sets a tag's sampling gives: clusters inside the image, across its edges and
    corners (exact edge pixels, half a pixel out), wholly outside, and non-finite points."""
    sets = []
    for _ in range(40):
        c = rng.uniform([-30, -30], [w + 30, h + 30])
        sets.append(c + rng.normal(0, rng.choice([1.0, 20.0, 300.0]), (int(rng.integers(1, 60)), 2)))
    sets.append(np.array([[0, 0], [w - 1, h - 1], [-0.5, 10], [w - 0.51, h - 1.001], [w - 1 + 1e-3, 5]]))
    sets.append(np.array([[np.nan, 5], [np.inf, -np.inf], [1e7, 4e4], [20.25, 30.75]]))
    sets.append(rng.uniform(-9, -2.01, (10, 2)))
    sets.append(np.round(rng.uniform(0, [w, h], (50, 2))))
    for _ in range(150):  # small clusters just before or after a multiple of 64 px
        c = 64.0 * rng.integers(1, [w // 64, h // 64]) + rng.choice([-1.0, 1.0], 2) * rng.uniform(0, 2, 2)
        sets.append(c + rng.uniform(-0.5, 0.5, (int(rng.integers(1, 4)), 2)))
    return sets


@pytest.mark.parametrize("kind", ["uint8", "uint16", "bgr", "bgra", "bool", "int32", "float32"])
def test_samples_equal_those_of_the_whole_converted_image(kind, view, camera, tag129):
    rng = np.random.default_rng(7)
    h, w = 2048, 2100  # above the size converted whole, not a multiple of the tile
    shape = {"bgr": (h, w, 3), "bgra": (h, w, 4)}.get(kind, (h, w))
    top = {"uint16": 65536, "bool": 2, "int32": 1000}.get(kind, 256)
    dtype = {"bgr": np.uint8, "bgra": np.uint8, "bool": bool}.get(kind, kind)
    image = rng.integers(0, top, shape).astype(dtype)
    if kind == "float32":
        image = image / np.float32(255.0)
    planes, ell = view
    ver = TagVerifier(tag129, planes, ell, camera, slot_in_image(camera), TagParams(), gray=image)
    for q in _points(rng, w, h):
        # one verifier for all sets (tiles converted by earlier samplings) and a new one per set
        fresh = TagVerifier(tag129, planes, ell, camera, slot_in_image(camera), TagParams(), gray=image)
        ref = _whole(image, q)
        np.testing.assert_array_equal(ver._sample(q), ref)
        np.testing.assert_array_equal(fresh._sample(q), ref)
