"""LDB (the "LBP" modality): batched bits equal the per-cell reference, and known bits on hand-made patches."""

from itertools import combinations

import cv2
import numpy as np
import pytest

from peac.features.ldb import LdbLayout, LdbParams, cell_edges, ldb_batch
from tests.reference_descriptors import reference_ldb


def smooth_patches(k, p, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([cv2.GaussianBlur(x, (5, 5), 2.0) for x in rng.integers(0, 256, (k, p, p), dtype=np.uint8)])


def test_width_is_1386_bits_for_the_paper_grids():
    assert LdbParams().width == 3 * (6 + 36 + 120 + 300) == 1386


@pytest.mark.parametrize("params", [LdbParams(), LdbParams(patch=48, grids=(2, 3, 6)), LdbParams(patch=37, grids=(3, 5))])
def test_batched_bits_equal_the_reference_exactly(params):
    patches = smooth_patches(6, params.patch, seed=params.patch)
    fast = ldb_batch(LdbLayout.build(params), patches)
    ref = np.stack([reference_ldb(p, params) for p in patches])
    assert fast.shape == (6, params.width) and fast.dtype == np.float32
    np.testing.assert_array_equal(fast, ref)
    assert 0.2 < fast.mean() < 0.8  # real patches set and clear bits


def test_cell_edges_round_to_the_nearest_pixel():
    assert cell_edges(64, 3) == [0, 21, 43, 64]
    assert cell_edges(64, 5) == [0, 13, 26, 38, 51, 64]


def test_left_half_bright_patch():
    patch = np.zeros((64, 64), np.uint8)
    patch[:, :32] = 200
    bits = ldb_batch(LdbLayout.build(LdbParams()), patch[None])[0]
    level2 = bits[:18].reshape(6, 3)  # 2x2 grid: cells TL, TR, BL, BR; pairs in order
    pairs = list(combinations(range(4), 2))
    bright = {0, 2}
    expected_intensity = [1.0 if i in bright and j not in bright else 0.0 for i, j in pairs]
    np.testing.assert_array_equal(level2[:, 0], expected_intensity)
    np.testing.assert_array_equal(level2[:, 1:], 0.0)  # every 2x2 cell is flat: no gradient tests fire
    # 3x3 grid: the middle column straddles the edge, so its dx (right minus left) is negative
    level3 = bits[18 : 18 + 108].reshape(36, 3)
    for p, (i, j) in enumerate(combinations(range(9), 2)):
        assert level3[p, 1] == (1.0 if (j % 3 == 1 and i % 3 != 1) else 0.0), (i, j)
        assert level3[p, 2] == 0.0  # nothing changes from top to bottom


def test_flat_patch_sets_no_bit():
    bits = ldb_batch(LdbLayout.build(LdbParams()), np.full((2, 64, 64), 77, np.uint8))
    assert not bits.any()


def test_empty_batch():
    assert ldb_batch(LdbLayout.build(LdbParams()), np.zeros((0, 64, 64), np.uint8)).shape == (0, 1386)
