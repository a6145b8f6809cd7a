"""LDB (the "LBP" modality): batched bits equal the line-by-line Ldb.cpp reference, and the layout Ldb.cpp implies."""

from itertools import combinations

import cv2
import numpy as np
import pytest

from peac.features.ldb import LdbLayout, LdbParams, blur_batch, cell_origins, grid_cells, ldb_batch
from tests.reference_descriptors import opencv_region_gaussian, reference_ldb


def smooth_patches(k, p, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([cv2.GaussianBlur(x, (5, 5), 2.0) for x in rng.integers(0, 256, (k, p, p), dtype=np.uint8)])


def test_width_is_1386_bits_for_the_paper_grids():
    # what OpenABLE's Ldb.cpp writes for the 2x2 ... 5x5 grids (tests/data/golden/README.md: 1,386 bits)
    bits = ldb_batch(LdbLayout.build(LdbParams()), smooth_patches(1, 64))
    assert LdbParams().width == bits.shape[1] == 1386
    assert LdbParams(selected_bits=1384).width == 1384  # OpenABLE's shipped TRAINING build


@pytest.mark.parametrize(
    "params",
    [
        LdbParams(),
        LdbParams(patch=48, window=44, grids=(2, 4)),
        LdbParams(patch=37, window=31, grids=(3, 5)),
        LdbParams(patch=64, window=60, grids=(2, 6)),
        LdbParams(patch=60, window=60),  # cells 1 pixel from the crop edge: reflected rows above and below
        LdbParams(selected_bits=1384, selection_seed=7),
    ],
)
def test_batched_bits_equal_the_reference_exactly(params):
    patches = smooth_patches(6, params.patch, seed=params.patch + params.window)
    fast = ldb_batch(LdbLayout.build(params), patches)
    ref = np.stack([reference_ldb(p, params) for p in patches])
    assert fast.shape == (6, params.width) and fast.dtype == np.float32
    np.testing.assert_array_equal(fast, ref)
    assert 0.2 < fast.mean() < 0.8  # real patches set and clear bits


def test_the_cells_of_ldb_cpp():
    # computeCoordinates(step = 60 / n, 60): cells of step - 1 pixels, a 1-pixel gap, window row 0 unused
    assert cell_origins(60, 2) == [1, 31]
    assert cell_origins(60, 3) == [1, 21, 41]
    assert cell_origins(60, 4) == [1, 16, 31, 46]
    assert cell_origins(60, 5) == [1, 13, 25, 37, 49]
    assert grid_cells(60, 5)[:2] == [(1, 1, 11), (1, 13, 11)]
    # a window whose layout does not give n cells a side is refused, not silently changed
    assert LdbParams(window=64).problems() and not LdbParams(window=60).problems()
    assert LdbParams(patch=56).problems()  # the window must fit in the patch


def test_selected_bits_are_a_fixed_sorted_subset():
    patches = smooth_patches(3, 64, seed=1)
    every = ldb_batch(LdbLayout.build(LdbParams()), patches)
    params = LdbParams(selected_bits=1384, selection_seed=5)
    kept = params.kept_bits()
    assert len(kept) == 1384 and np.all(np.diff(kept) > 0)
    np.testing.assert_array_equal(ldb_batch(LdbLayout.build(params), patches), every[:, kept])
    np.testing.assert_array_equal(LdbParams(selected_bits=1384, selection_seed=5).kept_bits(), kept)
    assert not np.array_equal(LdbParams(selected_bits=1384, selection_seed=6).kept_bits(), kept)


def test_blur_of_all_crops_at_once_equals_each_alone():
    patches = np.random.default_rng(4).integers(0, 256, (5, 64, 64), dtype=np.uint8)
    together = blur_batch(patches)
    np.testing.assert_array_equal(together, np.stack([blur_batch(p[None])[0] for p in patches]))
    np.testing.assert_array_equal(together, np.stack([opencv_region_gaussian(p) for p in patches]))


def test_left_half_bright_patch():
    patch = np.zeros((64, 64), np.uint8)
    patch[:, :32] = 200
    bits = ldb_batch(LdbLayout.build(LdbParams()), patch[None])[0]
    level2 = bits[:18].reshape(6, 3)  # 2x2 grid: cells TL, TR, BL, BR; pairs in order
    pairs = list(combinations(range(4), 2))
    bright = {0, 2}
    brighter = [1.0 if i in bright and j not in bright else 0.0 for i, j in pairs]
    np.testing.assert_array_equal(level2[:, 0], brighter)
    # Ldb.cpp's halves are unequal: of a cell's 29 columns the left part has 14 and the
    # right part 15, of its 29 rows the top part 14. dy (bottom minus top) of a patch that
    # does not change down the columns is one row's sum, so it orders the cells as S does;
    # dx (right minus left) is about one column's sum, less the blurred edge: it too.
    np.testing.assert_array_equal(level2[:, 1], brighter)
    np.testing.assert_array_equal(level2[:, 2], brighter)


def test_flat_patch_sets_no_bit():
    bits = ldb_batch(LdbLayout.build(LdbParams()), np.full((2, 64, 64), 77, np.uint8))
    assert not bits.any()


def test_empty_batch():
    assert ldb_batch(LdbLayout.build(LdbParams()), np.zeros((0, 64, 64), np.uint8)).shape == (0, 1386)
