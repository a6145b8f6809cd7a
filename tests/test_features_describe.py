"""``peac.features.describe``: the one entry point for a descriptor on patches, and what the extractor computes."""

import threading

import numpy as np
import pytest

from peac.dataset import Camera
from peac.errors import PeacError
from peac.features import FeatureExtractor, describe
from peac.features.crops import sample_patches
from peac.features.extractor import one_blas_thread
from peac.features.gist import GistParams
from peac.features.hog import HogParams
from peac.features.ldb import LdbParams
from tests.reference_descriptors import reference_gist, reference_hog, reference_ldb
from tests.test_features_extractor import BOXES, scene


def patches(shape, seed=0):
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def test_each_modality_on_its_input_size():
    assert describe("HOG", patches((3, 64, 32, 3))).shape == (3, 756)
    assert describe("HOG-D", patches((3, 64, 32))).shape == (3, 756)  # depth: one channel
    assert describe("LBP", patches((3, 64, 64))).shape == (3, 1386)
    assert describe("GIST-D", patches((3, 24, 24))).shape == (3, 512)
    for name, shape in (("HOG", (0, 64, 32, 3)), ("LBP", (0, 64, 64)), ("GIST", (0, 24, 24))):
        out = describe(name, np.zeros(shape, np.uint8))
        assert out.shape[0] == 0 and out.dtype == np.float32


def test_raw_rows_equal_the_reference_with_any_parameters():
    hog, ldb, gist = HogParams(window=(48, 96), bins=12), LdbParams(patch=48, window=44, grids=(2, 4)), GistParams(patch=(32, 40), boundary=6)
    h, l, g = patches((2, 96, 48, 3), 1), patches((2, 48, 48), 2), patches((2, 40, 32), 3)
    np.testing.assert_allclose(describe("HOG", h, hog), [reference_hog(p, hog) for p in h], atol=1e-6)
    np.testing.assert_array_equal(describe("LBP", l, ldb), [reference_ldb(p, ldb) for p in l])
    np.testing.assert_allclose(describe("GIST", g, gist), [reference_gist(p, gist) for p in g], rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize(
    "args, message",
    [
        (("SIFT", patches((1, 24, 24))), "unknown modality 'SIFT'"),
        (("GIST", patches((1, 32, 32))), r"GIST patches must be \(n, 24, 24\) uint8 grey, not uint8 array of shape \(1, 32, 32\)"),
        (("LBP", patches((1, 64, 64)).astype(np.float32)), "LBP patches must be"),
        (("HOG", patches((1, 64, 32, 4))), r"or \(n, 64, 32, 3\) uint8 BGR"),
        (("HOG", patches((64, 32))), "HOG patches must be"),
        (("GIST", patches((1, 24, 24)), LdbParams()), "GIST takes GistParams, not LdbParams"),
        (("LBP", patches((1, 64, 64)), LdbParams(window=64)), "bad descriptor parameters: ldb.window 64"),
    ],
)
def test_bad_input_is_a_one_line_error(args, message):
    with pytest.raises(PeacError, match=message):
        describe(*args)


def test_the_extractor_computes_every_modality_through_describe():
    fx = FeatureExtractor()
    color, depth = scene(seed=4)
    frame = fx.prepare(color, depth, Camera(width=160, height=120))
    p = fx.params
    cut = {
        "HOG": sample_patches(frame.color, BOXES, p.hog.window), "HOG-D": sample_patches(frame.depth, BOXES, p.hog.window),
        "LBP": sample_patches(frame.grey, BOXES, (64, 64)), "LBP-D": sample_patches(frame.depth, BOXES, (64, 64)),
        "GIST": sample_patches(frame.grey, BOXES, p.gist.patch), "GIST-D": sample_patches(frame.depth, BOXES, p.gist.patch),
    }
    for name in cut:
        params = {"HOG": p.hog, "LBP": p.ldb, "GIST": p.gist}[name.removesuffix("-D")]
        np.testing.assert_array_equal(fx.modality(name, frame, BOXES), describe(name, cut[name], params), err_msg=name)


def test_threads_get_the_same_rows():
    # the GIST bank keeps scratch arrays: each thread has its own
    crops = patches((40, 24, 24), 5)
    with one_blas_thread():
        alone = describe("GIST", crops)
        results = [None] * 3

        def work(i):
            for _ in range(2):
                results[i] = describe("GIST", crops)

        threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert all(np.array_equal(r, alone) for r in results)
