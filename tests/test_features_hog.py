"""HOG: the one-call mosaic equals OpenCV per window, and a vertical edge votes only for horizontal gradients."""

import cv2
import numpy as np
import pytest

from peac.features.hog import HogParams, _reflect_101, hog_batch
from tests.reference_descriptors import reference_hog


@pytest.mark.parametrize("channels", [3, None])
def test_mosaic_equals_one_window_at_a_time(channels):
    params = HogParams()
    rng = np.random.default_rng(3)
    shape = (7, 64, 32) + ((channels,) if channels else ())
    patches = np.stack([cv2.GaussianBlur(x, (3, 3), 1.0) for x in rng.integers(0, 256, shape, dtype=np.uint8)])
    fast = hog_batch(params.descriptor(), patches, params.width)
    ref = np.stack([reference_hog(p, params) for p in patches])
    assert fast.shape == (7, 756) and fast.dtype == np.float32
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-6)
    assert fast.std() > 0.01


def test_default_width_and_a_configured_window():
    assert HogParams().width == 3 * 7 * 4 * 9 == 756
    assert HogParams(window=(64, 128)).width == 3780  # the Dalal-Triggs person window
    assert HogParams(bins=12).width == 3 * 7 * 4 * 12
    assert HogParams(window=(30, 64)).problems()


def test_vertical_edge_votes_only_for_the_horizontal_gradient_bins():
    params = HogParams()
    patch = np.zeros((64, 32), np.uint8)
    patch[:, 16:] = 255
    values = hog_batch(params.descriptor(), patch[None], params.width)[0].reshape(-1, 9)
    # A horizontal gradient has angle 0, which OpenCV splits between the first and the last bin.
    np.testing.assert_array_equal(values[:, 1:8], 0.0)
    np.testing.assert_allclose(values[:, 0], values[:, 8], atol=1e-6)
    assert values[:, 0].max() > 0.1


def test_horizontal_edge_votes_only_for_the_vertical_gradient_bin():
    params = HogParams()
    patch = np.zeros((64, 32), np.uint8)
    patch[32:] = 255
    values = hog_batch(params.descriptor(), patch[None], params.width)[0].reshape(-1, 9)
    # angle 90 degrees lies exactly on the centre of bin 4 (bins of 20 degrees, centred at 10 + 20 i)
    np.testing.assert_array_equal(np.delete(values, 4, axis=1), 0.0)
    assert values[:, 4].max() > 0.1


def test_blank_window_is_zero_and_empty_batch():
    params = HogParams()
    assert not hog_batch(params.descriptor(), np.zeros((2, 64, 32, 3), np.uint8), params.width).any()
    assert hog_batch(params.descriptor(), np.zeros((0, 64, 32, 3), np.uint8), params.width).shape == (0, 756)


@pytest.mark.parametrize("shape", [(4, 64, 32, 3), (3, 64, 32), (2, 5, 4)])
@pytest.mark.parametrize("border", [1, 2, 3])
def test_tile_border_is_numpys_reflect_pad(shape, border):
    patches = np.random.default_rng(border).integers(0, 256, shape, dtype=np.uint8)
    want = np.pad(patches, [(0, 0), (border, border), (border, border)] + [(0, 0)] * (len(shape) - 3), mode="reflect")
    np.testing.assert_array_equal(_reflect_101(patches, border), want)
