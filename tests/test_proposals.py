"""Region proposals: a fixed budget, from either sensor alone, deterministic, and their recall."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from peac.boxes import box_iou, iou_matrix
from peac.dataset import Camera
from peac.errors import PeacError
from peac.proposals import (
    ProposalConfig,
    ProposalGenerator,
    _edge_energy,
    _greedy_nms,
    _best_first,
    _WindowSet,
    proposal_recall,
)

CAM = Camera()


def render(rng, z: float, lateral: float, camera_height: float = 0.72, person_height: float = 1.75):
    """A floor, a background wall of blocks, a post at its own distance and a person: color, depth, box."""
    h, w = CAM.height, CAM.width
    v = np.arange(h, dtype=np.float64)[:, None].repeat(w, 1)
    depth = np.zeros((h, w))
    below = v > CAM.cy + 1
    depth[below] = CAM.fy * camera_height / (v[below] - CAM.cy)
    depth[depth > 7.0] = 0.0  # beyond the sensor's range
    color = cv2.resize(rng.integers(50, 210, (h // 16, w // 16, 3)).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)

    def paint(x_m, width_m, top_m, bottom_m, dist, rgb):
        u0, u1 = CAM.cx + CAM.fx * (x_m - width_m / 2) / dist, CAM.cx + CAM.fx * (x_m + width_m / 2) / dist
        v0, v1 = CAM.cy - CAM.fy * (top_m - camera_height) / dist, CAM.cy - CAM.fy * (bottom_m - camera_height) / dist
        sl = (slice(int(max(v0, 0)), int(min(v1, h))), slice(int(max(u0, 0)), int(min(u1, w))))
        depth[sl] = dist + rng.normal(0, 0.01 * dist, depth[sl].shape)
        color[sl] = rgb
        return u0, v0, u1, v1

    paint(rng.uniform(-2, 2), 0.2, 2.4, 0.0, rng.uniform(2, 6), (90, 90, 95))  # a post
    color_p = tuple(int(c) for c in rng.integers(0, 255, 3))
    u0, v0, u1, v1 = paint(lateral, 0.45, person_height * 0.87, 0.0, z, color_p)  # torso and legs
    paint(lateral, 0.2, person_height, person_height * 0.87, z, (60, 80, 120))  # head
    box = np.array([max(u0, 0), max(v0 - CAM.fy * 0.13 * person_height / z, 0), 0, 0])
    box[2], box[3] = min(u1, w) - box[0], min(v1, h) - box[1]
    return color, (depth * 1000).astype(np.uint16), box


def scenes(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        z = rng.uniform(1.6, 6.0)
        yield render(rng, z, rng.uniform(-0.35, 0.35) * z)


def recall(gen, frames, darken=False, blind=False) -> float:
    hits = []
    for color, depth, box in frames:
        if darken:  # no light: the color camera returns noise around black
            color = np.random.default_rng(0).integers(0, 6, color.shape).astype(np.uint8)
        if blind:  # sunlight: the structured-light depth loses nearly every reading
            depth = np.where(np.random.default_rng(1).random(depth.shape) < 0.03, depth, 0).astype(np.uint16)
        boxes = gen(color, depth)
        assert boxes.shape == (32, 4) and boxes.dtype == np.float32
        hits.append(box_iou(boxes, box).max() >= 0.5)
    return float(np.mean(hits))


@pytest.fixture(scope="module")
def frames():
    return list(scenes(96, seed=3))


@pytest.mark.slow
def test_both_sensors_and_either_sensor_alone_find_the_person(frames):
    gen = ProposalGenerator({}, CAM)
    assert recall(gen, frames) >= 0.95
    assert recall(ProposalGenerator({}, CAM), frames, darken=True) >= 0.95
    # the ground plane fitted while depth worked carries the color windows when it fails
    gen = ProposalGenerator({}, CAM)
    for color, depth, _ in frames[:5]:
        gen(color, depth)
    assert recall(gen, frames, blind=True) >= 0.9
    # and with no floor ever seen, the windows of every plausible camera height still find most
    assert recall(ProposalGenerator({"camera_height_m": 1.2}, CAM), frames, blind=True) >= 0.85


def test_ground_plane_is_fitted_from_depth(frames):
    gen = ProposalGenerator({"camera_height_m": 1.5}, CAM)
    gen(*frames[0][:2])
    height = 1.0 / (gen.ground.slope * CAM.fy)
    assert height == pytest.approx(0.72, abs=0.03) and abs(gen.ground.offset) < 0.01
    unfitted = ProposalGenerator({"camera_height_m": 1.5}, CAM).ground
    assert 1.0 / (unfitted.slope * CAM.fy) == pytest.approx(1.5)


def test_sparse_sunlit_depth_is_pooled_into_a_floor_fit(frames):
    gen = ProposalGenerator({"camera_height_m": 1.5}, CAM)
    rng = np.random.default_rng(1)
    for color, depth, _ in frames[:12]:  # about 170 scattered readings a frame: too few alone
        gen(color, np.where(rng.random(depth.shape) < 0.01, depth, 0).astype(np.uint16))
    assert len(gen._fits) >= 5
    assert 1.0 / (gen.ground.slope * CAM.fy) == pytest.approx(0.72, abs=0.05)


def test_windows_at_the_border_have_no_contrast_from_the_missing_surround():
    ii = cv2.integral(np.full((40, 60), 200, np.uint8), sdepth=cv2.CV_32F)
    ws = _WindowSet(np.array([[-2.0, 0, 10, 30], [25, 0, 10, 30], [-10.0, 0, 60, 30]]), 60, 40)
    # a plain image: no window stands out, wherever it is (the border is not a dark object)
    np.testing.assert_allclose(ws.surround_contrast(ii), 0.0, atol=1e-3)
    assert ws.contrast(ii)[0] > 50  # what ignoring the border would have said


def test_fixed_budget_inside_the_image_and_deterministic(frames):
    color, depth, _ = frames[5]
    a = ProposalGenerator({"per_frame": 7}, CAM)(color, depth)
    b = ProposalGenerator({"per_frame": 7}, CAM)(color, depth)
    assert a.shape == (7, 4) and a.tobytes() == b.tobytes()
    assert (a[:, :2] >= 0).all() and (a[:, 2:] >= 1).all()
    assert (a[:, 0] + a[:, 2] <= CAM.width + 1e-3).all() and (a[:, 1] + a[:, 3] <= CAM.height + 1e-3).all()
    # both sensors dead: still the full budget, from the person-shaped prior
    blank = ProposalGenerator({}, CAM)(np.zeros_like(color), np.zeros_like(depth))
    assert blank.shape == (32, 4) and np.isfinite(blank).all()
    tiny = Camera(width=64, height=48, cx=31.5, cy=23.5)
    assert ProposalGenerator({}, tiny)(color[:48, :64], depth[:48, :64]).shape == (32, 4)


def reference_nms(boxes, scores, n, iou, kept, extra=None):
    """Greedy suppression over the full pairwise IoU matrix, pick by pick."""
    order = np.argsort(-scores, kind="stable")[: max(64, 16 * n)]
    cand = boxes[order]
    alive = np.ones(len(cand), bool) if not len(kept) else iou_matrix(cand, kept[:, :4]).max(1) <= iou
    overlap = iou_matrix(cand, cand) > iou
    picked = []
    for i in range(len(cand)):
        if alive[i] and len(picked) < n:
            picked.append(i)
            alive &= ~overlap[i]
    new = cand[picked] if extra is None else np.concatenate([cand[picked], extra[order][picked, None]], 1)
    return np.concatenate([kept[:, : new.shape[1]], new]) if len(kept) else new


def test_greedy_nms_picks_what_the_full_pairwise_suppression_picks():
    rng = np.random.default_rng(3)
    for trial in range(40):
        m = int(rng.integers(1, 700))
        xy = rng.uniform(0, 150, (m, 2))
        boxes = np.concatenate([xy, rng.uniform(2, 60, (m, 2))], 1).round(int(trial % 3))  # rounding makes exact ties
        scores = rng.integers(0, 20, m).astype(float) if trial % 2 else rng.normal(size=m)
        kept = np.zeros((0, 4)) if trial % 4 < 2 else boxes[rng.integers(0, m, 3)] + 1.0
        n, iou = int(rng.integers(1, 40)), float(rng.choice([0.3, 0.55, 0.85]))
        extra = rng.integers(0, 14, m).astype(float) if trial % 5 == 0 and not len(kept) else None
        got = _greedy_nms(boxes, scores, n, iou, kept, extra)
        want = reference_nms(boxes, scores, n, iou, kept, extra)
        assert got.tobytes() == want.tobytes(), trial
    # an overlap of exactly the threshold does not suppress (IoU 0.5 here), a larger one does
    pair = np.array([[0.0, 0, 10, 10], [0, 0, 10, 5], [1, 0, 10, 10]])
    assert _greedy_nms(pair, np.array([3.0, 2, 1]), 3, 0.5, np.zeros((0, 4))).tolist() == pair[:2].tolist()
    # a single box, and nothing to pick from
    assert _greedy_nms(np.array([[1.0, 2, 3, 4]]), np.zeros(1), 5, 0.5, np.zeros((0, 4))).tolist() == [[1, 2, 3, 4]]
    assert _greedy_nms(np.zeros((0, 4)), np.zeros(0), 5, 0.5, np.ones((1, 4))).shape == (1, 4)


def test_best_first_is_the_stable_sort_cut_short():
    rng = np.random.default_rng(5)
    for m in (1, 63, 64, 65, 700, 5000):
        for scores in (rng.normal(size=m), rng.integers(0, 4, m).astype(np.float32), np.zeros(m)):
            for cut in (1, 64, 512):
                want = np.argsort(-scores, kind="stable")[:cut]
                assert np.array_equal(_best_first(scores, cut), want), (m, cut)
    nan = np.array([0.5, np.nan, 2.0, np.nan, 1.0])
    assert np.array_equal(_best_first(nan, 2), np.argsort(-nan, kind="stable")[:2])


def test_color_windows_follow_the_ground_they_are_reused_for(frames):
    gen = ProposalGenerator({}, CAM)
    for color, depth, _ in frames[:8]:
        gen(color, depth)
        boxes, _ = gen._color_windows()
        fresh = np.concatenate([gen._ground_windows(k) for k in range(len(gen.z))])
        assert boxes.tobytes() == fresh.tobytes()
    assert gen._fits  # the ground moved from its default while the windows were reused


def test_iou_and_recall_counts():
    boxes = np.array([[0, 0, 10, 10], [5, 0, 10, 10], [20, 20, 5, 5]], float)
    np.testing.assert_allclose(box_iou(boxes, (0, 0, 10, 10)), [1.0, 50 / 150, 0.0])
    keys = pd.DataFrame(
        {
            "frame": [0, 0, 1, 1, 2, 2, 3, 3],
            "iou": [0.2, 0.6, 0.1, 0.3, 0.9, 0.0, 0.0, 0.0],
            "has_person": [True, True, True, True, True, True, False, False],
            "lux_norm": [0.9, 0.9, 0.1, 0.1, 0.2, 0.2, 0.5, 0.5],
        }
    )
    r = proposal_recall(keys, 0.5)
    assert (r["persons_all"], r["found_all"], r["persons_bright"], r["found_bright"], r["persons_dark"], r["found_dark"]) == (3, 2, 1, 1, 2, 1)
    assert r["recall_dark"] == 0.5 and r["recall_bright"] == 1.0


def test_bad_config_is_refused():
    with pytest.raises(PeacError, match=r"\[proposals\] per_frame must be at least 1"):
        ProposalConfig.from_dict({"per_frame": 0}, source="f.toml")
    with pytest.raises(PeacError, match="unknown key"):
        ProposalConfig.from_dict({"boxes": 3})
    with pytest.raises(PeacError, match=r"proposals\.stride must be a number, not 'wide'"):
        ProposalConfig.from_dict({"stride": "wide"})


def test_edge_energy_is_the_correctly_rounded_gradient_magnitude_wherever_the_image_sits():
    gray = np.random.default_rng(4).integers(0, 256, (120, 160)).astype(np.uint8)
    gx = cv2.Sobel(gray, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_64F, 0, 1, ksize=3)
    exact = np.hypot(gx, gy).astype(np.float32)
    for offset in range(8):  # the same pixels at other addresses: the bytes must not move
        buf = np.zeros(gray.size + 64, np.uint8)
        shifted = buf[offset : offset + gray.size].reshape(gray.shape)
        shifted[...] = gray
        energy = _edge_energy(shifted)
        assert energy.dtype == np.float32 and energy.tobytes() == exact.tobytes()
