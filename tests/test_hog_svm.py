"""HOG-SVM (pretrained): upscale choice, OpenCV's detector on frames, proposal matching."""

from __future__ import annotations

import numpy as np
import pytest

from peac.baselines.hog_svm import HOGSVMMethod
from peac.baselines.matching import iou_matrix, match_scores
from peac.baselines.registry import get_method, load_method
from tests.fakedata import write_fake_dataset
from tests.methodfakes import method_data


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = write_fake_dataset(tmp_path_factory.mktemp("hog") / "peac", instances={1: 1, 2: 1}, n_frames=4)
    return method_data(root)


def test_iou_and_matching():
    a = np.array([[0, 0, 10, 10], [20, 20, 10, 10]], float)
    b = np.array([[0, 0, 10, 10], [5, 0, 10, 10]], float)
    np.testing.assert_allclose(iou_matrix(a, b), [[1.0, 50 / 150], [0.0, 0.0]])
    # best overlapping detection wins; an unmatched proposal falls below every matched score
    scores = match_scores(a, np.array([[0, 0, 10, 10], [1, 0, 10, 10]], float), np.array([0.3, 0.9]), threshold=0.5, floor=0.0)
    np.testing.assert_allclose(scores, [0.4, -1.5])
    np.testing.assert_allclose(match_scores(a, np.zeros((0, 4)), np.zeros(0), 0.5, 0.0), [-1.5, -1.5])


def test_upscale_from_training_people(data):
    method = get_method("HOG-SVM")().fit(data)
    heights = data.features.keys.loc[data.features.y == 1, "h"]
    assert method.display_name == "HOG-SVM (pretrained)"
    assert method.upscale_ == pytest.approx(min(100 / np.percentile(heights, 10), 3.0))
    assert get_method("HOG-SVM")(upscale=1.5).fit(data).upscale_ == 1.5


def test_detector_runs_and_scores_by_matching(data, tmp_path, monkeypatch):
    method = get_method("HOG-SVM")().fit(data)
    boxes, weights = method.detect(np.zeros((48, 64, 3), np.uint8))
    assert boxes.shape == (0, 4) and weights.shape == (0,)  # a blank frame has no people
    scores = method.score(data)
    assert scores.shape == (len(data.features.y),)
    assert np.all(scores == 0.0 - 0.0 - 1.0)  # noise frames: no detections, every row unmatched
    method.save(tmp_path / "m")
    again = load_method(tmp_path / "m")
    assert again.upscale_ == method.upscale_
    np.testing.assert_array_equal(again.score(data), scores)

    # a detection on the labelled box reaches exactly the proposals overlapping it
    person = data.features.keys[["x", "y", "w", "h"]].to_numpy()[0]
    monkeypatch.setattr(HOGSVMMethod, "detect", lambda self, img: (person[None], np.array([1.25])))
    scores = method.score(data)
    keys = data.features.keys
    near = iou_matrix(keys[["x", "y", "w", "h"]].to_numpy(), person[None])[:, 0] >= 0.5
    np.testing.assert_allclose(scores[near], 1.25)
    np.testing.assert_allclose(scores[~near], -1.0)
