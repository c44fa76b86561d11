"""MADE / MARDE exactly as the paper defines them, and the z-buffered pinhole rendering."""

import math

import numpy as np
import pytest

from tadreamer.calibration.depth_metrics import depth_errors, render_depth
from tadreamer.errors import ValidationError
from tadreamer.types import Intrinsics


def test_made_and_marde_by_hand():
    gt = np.array([[1.0, 2.0], [4.0, 0.0]])
    pred = np.array([[1.5, 1.0], [np.nan, 3.0]])
    e = depth_errors(pred, gt)
    assert e.valid_pixels == 2  # NaN and 0 are not valid
    assert e.made_m == pytest.approx((0.5 + 1.0) / 2)
    assert e.marde_percent == pytest.approx((0.5 / 1.0 + 1.0 / 2.0) / 2 * 100)


def test_depth_range_limits():
    gt = np.array([[1.0, 10.0]])
    pred = np.array([[2.0, 10.0]])
    assert depth_errors(pred, gt, max_depth=5.0).valid_pixels == 1
    assert depth_errors(pred, gt, min_depth=5.0).made_m == 0.0


def test_no_common_pixels_gives_nan():
    e = depth_errors(np.zeros((3, 3)), np.ones((3, 3)))
    assert e.valid_pixels == 0 and math.isnan(e.made_m) and e.to_dict()["made_m"] is None


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValidationError, match="same"):
        depth_errors(np.ones((2, 3)), np.ones((3, 2)))


def test_render_round_trip_of_a_depth_image(rng):
    K = Intrinsics(50.0, 55.0, 31.5, 23.5, 64, 48)
    depth = rng.uniform(1.0, 5.0, (48, 64))
    r, c = np.mgrid[0:48, 0:64]
    pts = np.stack([(c - K.cx) / K.fx * depth, (r - K.cy) / K.fy * depth, depth], axis=-1).reshape(-1, 3)
    assert np.allclose(render_depth(pts, K), depth)


def test_render_keeps_the_nearest_point_and_ignores_points_behind():
    K = Intrinsics(10.0, 10.0, 2.0, 2.0, 5, 5)
    pts = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [0.0, 0.0, -1.0], [100.0, 0, 1.0]])
    image = render_depth(pts, K)
    assert image[2, 2] == 1.0 and np.count_nonzero(image) == 1
