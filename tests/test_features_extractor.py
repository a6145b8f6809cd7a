"""FeatureExtractor: the contract, the config, blank sensors, and the fast path against the per-crop reference."""

import math
import pickle

import cv2
import numpy as np
import pytest

from peac.config import load_config
from peac.dataset import Camera
from peac.errors import PeacError
from peac.features import MODALITIES, FeatureExtractor
from peac.features.specs import DESCRIPTORS, config_sections
from tests.reference_descriptors import reference_features

TOLERANCE = {"HOG": 1e-6, "LBP": 1e-6, "GIST": 1e-4}  # on L2-normalized rows; LBP bits are exact
#: Table 1's six modalities and their widths with the shipped parameters
TABLE1 = [("HOG", "color", 756), ("LBP", "color", 1386), ("GIST", "color", 512),
          ("HOG-D", "depth", 756), ("LBP-D", "depth", 1386), ("GIST-D", "depth", 512)]


def scene(seed=0, size=(160, 120)):
    """A textured color frame and a depth frame with a near block, a far wall and holes."""
    w, h = size
    rng = np.random.default_rng(seed)
    color = cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (5, 5), 1.5)
    depth = np.full((h, w), 5000, np.uint16)
    depth[20:100, 50:90] = 1500 + rng.integers(0, 200, (80, 40)).astype(np.uint16)
    depth[rng.random((h, w)) < 0.1] = 0
    depth[30:60, 45:55] = 0  # a shadow beside the near block
    return color, depth


BOXES = np.array(
    [[40, 10, 60, 100], [-25, -15, 70, 90], [120.5, 70.25, 60, 70], [400, 400, 30, 40], [0, 0, 160, 120], [60, 50, 8, 6]]
)


def test_contract_layout_and_types():
    fx = FeatureExtractor.from_config_file()
    assert [m[:2] for m in fx.modalities] == MODALITIES
    # the paper's six in Table 1's order, whatever other descriptors the table holds
    assert [m for m in fx.modalities if m[0] in {t[0] for t in TABLE1}] == TABLE1
    # the blocks come sensor by sensor, the descriptors in table order within each
    assert MODALITIES == [(spec.modality(s), s) for s in ("color", "depth") for spec in DESCRIPTORS if s in spec.sensors]
    assert isinstance(fx.version, str) and fx.version
    color, depth = scene()
    feats = fx.compute(color, depth, BOXES, Camera(width=160, height=120))
    assert list(feats) == [m[0] for m in MODALITIES]
    for name, sensor, width in fx.modalities:
        block = feats[name]
        assert block.shape == (len(BOXES), width) and block.dtype == np.float32
        assert np.isfinite(block).all()
        norms = np.linalg.norm(block, axis=1)
        # a row is unit length, or zero where the crop is flat: box 3 lies wholly outside the
        # frame (a replicated border pixel), and in depth boxes 1 and 2 see only the flat wall
        flat = [3] if sensor == "color" else [1, 2, 3]
        assert (norms[flat] == 0.0).all()
        np.testing.assert_allclose(np.delete(norms, flat), 1.0, atol=1e-5)


def test_fast_path_matches_the_per_crop_reference():
    color, depth = scene(seed=1)
    camera = Camera(width=160, height=120)
    fast = FeatureExtractor().compute(color, depth, BOXES, camera)
    ref = reference_features(color, depth, BOXES, camera)
    assert set(ref) == {t[0] for t in TABLE1} and set(ref) <= set(fast)
    for name, block in ref.items():
        np.testing.assert_allclose(fast[name], block, rtol=0, atol=TOLERANCE[name.removesuffix("-D")], err_msg=name)


def test_fast_path_matches_the_reference_with_other_parameters():
    config = {
        "hog": {"window": [48, 96], "block": [16, 16], "block_stride": [16, 16], "cell": [8, 8], "bins": 12},
        "ldb": {"patch": 48, "window": 44, "grids": [2, 4], "selected_bits": 100, "selection_seed": 3},
        "gist": {"patch": [32, 40], "boundary": 6, "scales": 3, "orientations": 6, "grid": 2},
        "depth": {"near_m": 1.0, "far_m": 4.0, "fill_radius": 3},
    }
    fx = FeatureExtractor(config)
    widths = dict(zip([t[0] for t in TABLE1], [3 * 6 * 4 * 12, 100, 3 * 6 * 4] * 2))
    assert {n: w for n, _, w in fx.modalities if n in widths} == widths
    color, depth = scene(seed=2)
    camera = Camera(width=160, height=120)
    fast = fx.compute(color, depth, BOXES[:3], camera)
    ref = reference_features(color, depth, BOXES[:3], camera, config)
    for name, block in ref.items():
        np.testing.assert_allclose(fast[name], block, rtol=0, atol=TOLERANCE[name.removesuffix("-D")], err_msg=name)


def test_blank_or_failed_sensors_give_zero_vectors_not_nan():
    fx = FeatureExtractor()
    color, depth = scene()
    camera = Camera(width=160, height=120)
    dark = fx.compute(np.zeros_like(color), depth, BOXES, camera)
    blind = fx.compute(color, np.zeros_like(depth), BOXES, camera)
    for name, sensor in MODALITIES:
        failed, working = (dark, blind) if sensor == "color" else (blind, dark)
        assert not failed[name].any() and working[name].any(), name
    for feats in (dark, blind):
        assert all(np.isfinite(b).all() for b in feats.values())


def test_deterministic_and_row_independent():
    fx = FeatureExtractor()
    color, depth = scene(seed=3)
    camera = Camera(width=160, height=120)
    a = fx.compute(color, depth, BOXES, camera)
    b = fx.compute(color, depth, BOXES[::-1], camera)
    for name in a:
        assert a[name].tobytes() == fx.compute(color, depth, BOXES, camera)[name].tobytes()
        np.testing.assert_array_equal(a[name], b[name][::-1])


def test_some_modalities_alone_are_the_bits_of_all_six():
    """``compute(..., modalities)`` (peac follow with a single-block baseline) computes only
    those, with the values they have beside the other five (GIST-D without GIST too)."""
    fx = FeatureExtractor()
    color, depth = scene(seed=5)
    camera = Camera(width=160, height=120)
    every = fx.compute(color, depth, BOXES, camera)
    for names in (["HOG"], ["GIST-D"], ["GIST-D", "HOG", "GIST"], ["LBP-D"]):
        some = fx.compute(color, depth, BOXES, camera, names)
        assert list(some) == [n for n in every if n in names]
        assert all(some[n].tobytes() == every[n].tobytes() for n in names)


def test_pickles_for_worker_processes():
    fx = FeatureExtractor({"gist": {"scales": 3}})
    clone = pickle.loads(pickle.dumps(fx))
    assert clone.config == fx.config and clone.modalities == fx.modalities
    color, depth = scene()
    a, b = fx.compute(color, depth, BOXES, Camera()), clone.compute(color, depth, BOXES, Camera())
    assert all(np.array_equal(a[n], b[n]) for n in a)


def test_no_boxes_gives_empty_blocks():
    fx = FeatureExtractor()
    color, depth = scene()
    feats = fx.compute(color, depth, np.zeros((0, 4)), Camera())
    assert {n: b.shape for n, b in feats.items()} == {n: (0, w) for n, _, w in fx.modalities}


def test_shipped_config_is_read_and_recorded_in_full():
    table = load_config("features")["descriptors"]
    fx = FeatureExtractor(table)
    assert fx.config == FeatureExtractor().config  # the shipped values are the defaults
    assert set(fx.config) == set(config_sections()) >= {"hog", "ldb", "gist", "depth"}
    assert fx.config["hog"]["window"] == [32, 64] and fx.config["gist"]["scales"] == 4
    # every parameter matters: a changed depth range changes the depth modalities only
    color, depth = scene()
    other = FeatureExtractor({"depth": {"far_m": 6.0}}).compute(color, depth, BOXES, Camera())
    base = fx.compute(color, depth, BOXES, Camera())
    assert not np.array_equal(other["HOG-D"], base["HOG-D"]) and np.array_equal(other["HOG"], base["HOG"])


def test_config_file_errors_name_the_file(tmp_path):
    path = tmp_path / "features.toml"
    path.write_text("[descriptors.hog]\nwindow = [32, 64]\nbinz = 9\n")
    with pytest.raises(PeacError, match=r"features\.toml: unknown key binz in \[descriptors\.hog\] \(known: bins, block, "):
        FeatureExtractor.from_config_file(path)
    for bad in ("'four'", "'4'", "4.5", "true"):
        path.write_text(f"[descriptors.gist]\nscales = {bad}\n")
        with pytest.raises(PeacError, match=r"descriptors\.gist\.scales must be an integer, not "):
            FeatureExtractor.from_config_file(path)
    # a whole number spelled as a float is the same setting, so the same cache
    assert FeatureExtractor({"gist": {"scales": 4.0, "prefilter_fc": 4}}).config == FeatureExtractor().config
    path.write_text("[descriptors.hog]\nwindow = [30, 64]\n")
    with pytest.raises(PeacError, match="hog.window minus hog.block"):
        FeatureExtractor.from_config_file(path)
    path.write_text("[proposals]\ncount = 32\n")
    with pytest.raises(PeacError, match="no \\[descriptors\\] table"):
        FeatureExtractor.from_config_file(path)


@pytest.mark.parametrize(
    "color, depth, boxes, message",
    [
        (np.zeros((48, 64), np.uint8), np.zeros((48, 64), np.uint16), BOXES, "color image must be"),
        (np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.float32), BOXES, "depth image must be"),
        (np.zeros((48, 64, 3), np.uint8), np.zeros((40, 64), np.uint16), BOXES, "color is 64x48 but depth is 64x40"),
        (np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.uint16), np.array([[0, 0, math.nan, 1]]), "NaN"),
        (np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.uint16), np.zeros((3, 5)), "boxes must be"),
    ],
)
def test_bad_input_is_a_one_line_error(color, depth, boxes, message):
    with pytest.raises(PeacError, match=message):
        FeatureExtractor().compute(color, depth, boxes, Camera())


def test_a_camera_without_a_depth_unit_is_refused():
    color, depth = scene()
    with pytest.raises(PeacError, match="depth_unit_m must be positive"):
        FeatureExtractor().compute(color, depth, BOXES, Camera(depth_unit_m=0.0))
