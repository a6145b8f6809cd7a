"""``peac.features.describe`` and the per-crop reference against the published programs' own outputs.

The golden vectors (``tests/data/golden``, README there) come from ``LMgist.m`` run in
Octave, OpenABLE's ``Ldb.cpp`` compiled, and OpenCV's C++ ``cv::HOGDescriptor``, on 20
fixed crops.
"""

from pathlib import Path

import numpy as np
import pytest

from peac.features import describe, normalize_rows
from peac.features.gist import GistParams
from peac.features.hog import HogParams
from peac.features.ldb import LdbParams, blur_batch
from tests.reference_descriptors import opencv_region_gaussian, reference_gist, reference_hog, reference_ldb

GOLDEN = Path(__file__).parent / "data" / "golden"
GIST_TOLERANCE = 1e-4  # max abs difference on L2-normalized rows


@pytest.fixture(scope="module")
def crops():
    return dict(np.load(GOLDEN / "crops.npz"))


@pytest.fixture(scope="module")
def golden():
    out = dict(np.load(GOLDEN / "reference.npz"))
    out["ldb_bits"] = np.unpackbits(out["ldb_bits"], axis=1, count=1386, bitorder="little").astype(np.float32)
    return out


def test_the_fixtures_are_what_the_readme_says(crops, golden):
    assert len(crops["names"]) == 20
    assert crops["hog"].shape == (20, 64, 32, 3) and crops["lbp"].shape == (20, 64, 64) and crops["gist"].shape == (20, 24, 24)
    assert golden["gist_b4"].shape == golden["gist_b32"].shape == (20, 512)
    assert golden["ldb_bits"].shape == (20, 1386) and golden["hog"].shape == (20, 756)
    # only the flat crop has no contrast; LMgist divides 0 by 0 there
    flat = [i for i, g in enumerate(crops["gist"]) if g.min() == g.max()]
    assert [crops["names"][i] for i in flat] == ["flat"]
    assert np.isnan(golden["gist_b4"][flat]).all() and not np.isnan(np.delete(golden["gist_b4"], flat, 0)).any()
    assert 0.3 < golden["ldb_bits"].mean() < 0.6


def _live(crops):
    return np.array([g.min() != g.max() for g in crops["gist"]])


@pytest.mark.parametrize("boundary, key", [(4, "gist_b4"), (32, "gist_b32")])
def test_gist_equals_lmgist(crops, golden, boundary, key):
    params = GistParams(boundary=boundary)  # 32: LMgist.m's own boundary extension
    live = _live(crops)
    fast = describe("GIST", crops["gist"], params)
    ref = np.stack([reference_gist(p, params) for p in crops["gist"]])
    lm = golden[key]
    assert fast.shape == (20, 512) and fast.dtype == np.float32
    assert np.abs(normalize_rows(fast[live]) - normalize_rows(lm[live])).max() <= GIST_TOLERANCE
    assert np.abs(normalize_rows(ref[live]) - normalize_rows(lm[live])).max() <= 1e-5  # double vs single precision
    # the raw values too, not only their direction
    np.testing.assert_allclose(fast[live], lm[live], rtol=1e-3, atol=1e-5)
    # the flat crop: zero here (peac's rule), NaN in LMgist and in the line-by-line reference
    assert not fast[~live].any() and np.isnan(ref[~live]).all()


def test_gist_boundary_changes_the_values(golden):
    # the two published runs differ, so the boundary the tests pin is not a no-op
    live = ~np.isnan(golden["gist_b4"]).any(axis=1)
    assert np.abs(normalize_rows(golden["gist_b4"][live]) - normalize_rows(golden["gist_b32"][live])).max() > 1e-2


def test_ldb_equals_openable_bit_for_bit(crops, golden):
    fast = describe("LBP", crops["lbp"])
    ref = np.stack([reference_ldb(p, LdbParams()) for p in crops["lbp"]])
    assert fast.shape == (20, 1386) and fast.dtype == np.float32
    np.testing.assert_array_equal(fast, golden["ldb_bits"])
    np.testing.assert_array_equal(ref, golden["ldb_bits"])


def test_ldb_blur_equals_openable(crops, golden):
    np.testing.assert_array_equal(blur_batch(crops["lbp"]), golden["ldb_blurred"])
    np.testing.assert_array_equal(np.stack([opencv_region_gaussian(p) for p in crops["lbp"]]), golden["ldb_blurred"])


def test_hog_equals_opencv(crops, golden):
    params = HogParams()
    fast = describe("HOG", crops["hog"])
    assert fast.shape == (20, 756) and fast.dtype == np.float32
    np.testing.assert_allclose(fast, golden["hog"], rtol=0, atol=1e-6)  # OpenCV's C++ build
    np.testing.assert_allclose(fast, np.stack([reference_hog(p, params) for p in crops["hog"]]), rtol=0, atol=1e-6)
