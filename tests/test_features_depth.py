"""The depth image: a fixed metric range, holes filled with the farthest neighbour, a failed sensor gives zeros."""

import numpy as np

from peac.features.depth_image import DepthParams, depth_to_image
from tests.reference_descriptors import reference_depth_image

MM = 0.001


def test_fixed_metric_range_maps_to_254_down_to_1():
    p = DepthParams(near_m=0.5, far_m=8.0, fill_radius=0)
    depth = np.array([[300, 500, 4250, 8000, 12000]], np.uint16)
    np.testing.assert_array_equal(depth_to_image(depth, MM, p), [[254, 254, 128, 1, 1]])
    # the unit comes from the camera: the same reading in centimetres is ten times farther
    assert depth_to_image(np.array([[50]], np.uint16), 0.01, p)[0, 0] == 254


def test_a_hole_takes_the_farthest_reading_within_the_radius():
    p = DepthParams(near_m=0.5, far_m=8.0, fill_radius=2)
    depth = np.full((9, 9), 1000, np.uint16)
    depth[:, 6:] = 6000  # background on the right
    depth[4, 4] = 0  # two pixels from the background: filled with the background
    depth[0, 0] = 0  # only near readings within two pixels
    img = depth_to_image(depth, MM, p)
    near, far = img[4, 0], img[4, 8]
    assert near > far > 1
    assert img[4, 4] == far and img[0, 0] == near


def test_holes_without_a_reading_nearby_become_zero():
    p = DepthParams(fill_radius=1)
    depth = np.full((8, 8), 2000, np.uint16)
    depth[2:7, 2:7] = 0
    img = depth_to_image(depth, MM, p)
    assert img[4, 4] == 0 and img[2, 2] == img[0, 0]  # the centre is too far from any reading


def test_failed_sensor_is_an_all_zero_image():
    assert not depth_to_image(np.zeros((48, 64), np.uint16), MM, DepthParams()).any()


def test_matches_the_reference_on_noisy_depth_with_holes():
    rng = np.random.default_rng(2)
    depth = rng.integers(300, 9000, (60, 80)).astype(np.uint16)
    depth[rng.random(depth.shape) < 0.2] = 0
    depth[10:40, 20:60] = 0
    for p in (DepthParams(), DepthParams(near_m=1.0, far_m=4.0, fill_radius=3), DepthParams(fill_radius=0)):
        np.testing.assert_array_equal(depth_to_image(depth, MM, p), reference_depth_image(depth, MM, p))
