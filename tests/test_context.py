"""The context columns of a proposal: depth validity, grey mean and contrast, frame saturation."""

from __future__ import annotations

import cv2
import numpy as np

from peac.context import CONTEXT_COLUMNS, SATURATED, proposal_context


def frame(seed=0, h=48, w=64):
    rng = np.random.default_rng(seed)
    color = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.integers(0, 4000, (h, w)).astype(np.uint16)
    depth[rng.random((h, w)) < 0.3] = 0
    return color, depth


def direct(color, depth, box):
    """The same figures by slicing the box out (bounds rounded outwards and clipped, as box_bounds does)."""
    h, w = depth.shape
    x0 = int(np.clip(np.floor(box[0]), 0, w - 1)); y0 = int(np.clip(np.floor(box[1]), 0, h - 1))
    x1 = int(np.clip(np.ceil(box[0] + box[2]), x0 + 1, w)); y1 = int(np.clip(np.ceil(box[1] + box[3]), y0 + 1, h))
    b, g, r = (color[y0:y1, x0:x1, c].astype(np.float64) for c in range(3))
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)[y0:y1, x0:x1].astype(np.float64)
    return {"depth_valid": np.mean(depth[y0:y1, x0:x1] > 0), "grey_mean": grey.mean() / 255, "grey_std": grey.std() / 255,
            "saturated": np.mean(color.max(axis=2) >= SATURATED)}


def test_matches_the_box_sliced_out_including_boxes_outside_the_frame():
    color, depth = frame()
    boxes = np.array([[3.2, 4.7, 20.1, 30.0], [0, 0, 64, 48], [-10, -5, 15, 12], [60.5, 40.2, 30, 30], [100, 100, 5, 5]])
    got = proposal_context(color, depth, boxes)
    assert list(got) == list(CONTEXT_COLUMNS)
    for k, box in enumerate(boxes):
        want = direct(color, depth, box)
        for name in CONTEXT_COLUMNS:
            assert got[name].dtype == np.float32
            np.testing.assert_allclose(got[name][k], want[name], rtol=1e-5, atol=1e-6)


def test_blank_depth_dark_and_glaring_frames():
    color, depth = frame(1)
    boxes = np.array([[5, 5, 20, 30], [30, 10, 16, 20]])
    assert (proposal_context(color, np.zeros_like(depth), boxes)["depth_valid"] == 0).all()
    dark = proposal_context(np.zeros_like(color), depth, boxes)
    assert (dark["grey_mean"] == 0).all() and (dark["grey_std"] == 0).all() and (dark["saturated"] == 0).all()
    glare = proposal_context(np.full_like(color, 255), depth, boxes)
    assert (glare["saturated"] == 1).all() and np.allclose(glare["grey_mean"], 1)


def test_does_not_depend_on_the_other_boxes_of_the_frame():
    color, depth = frame(2)
    boxes = np.random.default_rng(3).uniform(0, 40, (9, 4)) + [0, 0, 2, 2]
    together = proposal_context(color, depth, boxes)
    for k in range(len(boxes)):
        alone = proposal_context(color, depth, boxes[k:k + 1])
        for name in CONTEXT_COLUMNS:
            assert together[name][k].tobytes() == alone[name][0].tobytes()
    assert all(v.shape == (0,) for v in proposal_context(color, depth, np.zeros((0, 4))).values())


def test_frames_of_other_sizes_in_turn_give_the_values_each_gives_alone():
    """The integral images are reused from frame to frame: a frame of another size between
    two calls must not leave anything behind."""
    boxes = np.array([[3.2, 4.7, 20.1, 30.0], [0, 0, 64, 48], [-10, -5, 15, 12]])
    small, large = frame(4), frame(5, h=96, w=80)
    first = proposal_context(*small, boxes)
    proposal_context(*large, boxes)
    again = proposal_context(*small, boxes)
    for k, box in enumerate(boxes):
        want = direct(*small, box)
        for name in CONTEXT_COLUMNS:
            assert first[name][k].tobytes() == again[name][k].tobytes()
            np.testing.assert_allclose(again[name][k], want[name], rtol=1e-5, atol=1e-6)
