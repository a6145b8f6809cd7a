"""The YOLO adapter: decoding both output layouts, NMS, matching, and its errors, on tiny
ONNX models built here (a constant detection tensor plus 0 x the mean of the input)."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from peac.baselines.registry import get_method, load_method
from peac.baselines.yolo import decode_yolo
from peac.errors import PeacError
from tests.fakedata import write_fake_dataset
from tests.methodfakes import method_data

SIZE = 64  # network input; the fake frames are 64 x 48, so the letterbox pads 8 rows top and bottom
PERSON = (64 * 0.3, 48 * 0.2, 64 * 0.25, 48 * 0.6)  # the box tests.fakedata labels in every frame


def constant_detector(path, detections: np.ndarray) -> str:
    """An ONNX graph whose output is ``detections`` whatever the image (it still reads the input)."""
    const = numpy_helper.from_array(detections.astype(np.float32), "dets")
    zero = numpy_helper.from_array(np.zeros((), np.float32), "zero")
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Add", ["dets", "z"], ["output0"]),
    ]
    graph = helper.make_graph(
        nodes, "tiny_yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, SIZE, SIZE])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(detections.shape))],
        initializer=[const, zero],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return str(path)


def v5_rows() -> np.ndarray:
    """Three YOLOv5 rows in letterbox pixels: the person (0.9 x 0.8), a weaker duplicate, a non-person."""
    x, y, w, h = PERSON
    cx, cy = x + w / 2, y + h / 2 + 8
    rows = np.zeros((3, 85))
    rows[0, :6] = [cx, cy, w, h, 0.9, 0.8]
    rows[1, :6] = [cx + 1, cy, w, h, 0.9, 0.5]
    rows[2, :5] = [10, 20, 8, 16, 0.9]
    rows[2, 6] = 0.95  # class 1, not a person
    return rows


def yolo(weights, **kw):
    return get_method("YOLO")(weights=str(weights), input_size=SIZE, **kw)


@pytest.fixture
def data(tmp_path):
    root = write_fake_dataset(tmp_path / "peac", instances={1: 1, 2: 1}, n_frames=4)
    return method_data(root)


def test_decode_layouts_agree():
    rows = v5_rows()
    boxes5, conf5 = decode_yolo(rows[None])
    v8 = np.concatenate([rows[:, :4], rows[:, 4:5] * rows[:, 5:]], axis=1).T[None]  # (1, 84, 3)
    boxes8, conf8 = decode_yolo(v8)
    np.testing.assert_allclose(conf5, [0.72, 0.45, 0.0], atol=1e-6)
    np.testing.assert_allclose(conf8, conf5, atol=1e-6)
    np.testing.assert_allclose(boxes8, boxes5)
    with pytest.raises(PeacError, match=r"not a YOLO detector: output shape \(1, 7\)"):
        decode_yolo(np.zeros((1, 7)))


@pytest.mark.parametrize("layout", ["v5", "v8"])
def test_detect_and_score(tmp_path, data, layout):
    rows = v5_rows()
    dets = rows[None] if layout == "v5" else np.concatenate([rows[:, :4], rows[:, 4:5] * rows[:, 5:]], axis=1).T[None]
    method = yolo(constant_detector(tmp_path / f"{layout}.onnx", dets)).fit(data)
    boxes, conf = method.detect(np.zeros((48, 64, 3), np.uint8))
    # NMS keeps the stronger of the two overlapping person boxes; the non-person row is dropped
    np.testing.assert_allclose(conf, [0.72], atol=1e-6)
    np.testing.assert_allclose(boxes[0], PERSON, atol=1e-3)
    scores = method.score(data)
    keys = data.features.keys
    on_person = (keys["proposal"] == 0) & keys["has_person"]
    np.testing.assert_allclose(scores[on_person.to_numpy()], 0.72 - 0.25, atol=1e-6)
    np.testing.assert_allclose(scores[(keys["iou"] < 0.5).to_numpy()], 0.01 - 0.25 - 1.0)
    # frames with no labelled person still see the constant detection: the proposal on it scores
    assert set(np.round(scores, 6)) <= {round(0.72 - 0.25, 6), round(0.01 - 0.25 - 1.0, 6)}


def test_round_trip_and_changed_weights(tmp_path, data):
    path = constant_detector(tmp_path / "y.onnx", v5_rows()[None])
    method = yolo(path).fit(data)
    scores = method.score(data)
    method.save(tmp_path / "model")
    again = load_method(tmp_path / "model", expected_hash="another-hash")  # pretrained: no feature hash
    assert again.display_name == "YOLO (y)"
    np.testing.assert_array_equal(again.score(data), scores)
    constant_detector(path, 0.5 * v5_rows()[None])
    with pytest.raises(PeacError, match="weights file changed"):
        again.score(data)


def test_not_a_detector_and_not_onnx(tmp_path, data):
    wrong = yolo(constant_detector(tmp_path / "cls.onnx", np.zeros((1, 1000)))).fit(data)
    with pytest.raises(PeacError, match=r"cls.onnx: not a YOLO detector: output shape \(1, 1000\)"):
        wrong.score(data)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not a protobuf")
    with pytest.raises(PeacError, match="junk.onnx: not a readable ONNX model") as err:
        yolo(junk).fit(data)
    assert "\n" not in str(err.value)


def test_unavailable_without_weights(tmp_path, data):
    cls = get_method("YOLO")
    assert "--yolo-weights FILE" in cls.availability({"weights": ""})
    assert "not found" in cls.availability({"weights": str(tmp_path / "none.onnx")})
    with pytest.raises(PeacError, match="not available: no weights supplied: pass --yolo-weights FILE"):
        cls().fit(data)
