"""Person-shaped region proposals from the color and the depth image, without the ground truth.

A person standing on the ground at distance Z appears as a box of height ``fy * H / Z``
whose bottom lies on the ground line of that distance. The generator searches that family
of windows at a few distances and scores every window with two independent cues, computed
on a small copy of the frame:

- depth: how much of the window's core lies at the window's distance, against its sides
  (a person is a narrow upright blob; a wall or the floor is not), after removing the
  ground plane fitted in the same depth image; the best windows are then fitted to the
  blob's extent;
- color: how much the core differs from the visible part of its sides in color and edge
  energy, for windows standing on the ground line (a side band beyond the image border has
  no pixels, and counting it as black would make every border window look like an object).

The ground plane (camera height and pitch) is fitted from the depth image whenever enough
floor is visible and kept for the frames that follow, so a frame whose depth is blinded by
sunlight still puts its color windows on the ground. Sunlight leaves only scattered
readings, so a frame with few of them pools those of the last frames (the mount is rigid)
before voting; until a few fits agree, the color windows stand on the ground lines of every
plausible camera height (0.3-1.6 m, a tenth of a person apart) rather than one guess.
Each sensor gets a share of the fixed budget by how usable its image is (valid depth
pixels; light in the color image), so a black color frame or an empty depth frame still
yields good regions from the other sensor.
All scores are integral-image lookups at precomputed window corners: about three
milliseconds per 640x480 frame on one core, deterministic for a given frame order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import scipy.sparse

from peac.boxes import iou_matrix
from peac.config import from_table
from peac.dataset import Camera
from peac.errors import PeacError

VERSION = "3"

_KERNEL3 = np.ones((3, 3), np.uint8)
_MIN_FLOOR_ROWS = 8  # work-image rows that must agree on a floor plane
_MIN_FLOOR_PIXELS = 60  # and at least this many depth readings
# inverse depth histogram for the floor votes: 0.4-10 m in steps of 3 %
_LOG_INV_MIN, _LOG_INV_STEP = float(np.log(0.1)), float(np.log(1.03))
_INV_BINS = int(np.ceil((np.log(2.5) - np.log(0.1)) / np.log(1.03)))
_POOL_BELOW, _POOL_FRAMES = 200, 15  # frames with fewer readings pool those of up to this many frames
_TRUSTED_FITS = 5  # floor fits before the ground plane alone places the color windows
_GROUND_MEMORY = 60  # the ground is the median of this many last floor fits (the mount is rigid)

# Frames whose normalized lux is below this count as dark in the recall report: under
# about 60 lux (0.5 on the log mapping over 0.1-40,000 lux) an ungained color camera
# sees a dark, noisy image.
DARK_LUX_NORM = 0.5


@dataclass(frozen=True)
class ProposalConfig:
    """The ``[proposals]`` table of ``configs/features.toml``."""

    per_frame: int = 32
    work_width: int = 160
    person_height_m: float = 1.75
    aspects: tuple[float, ...] = (0.33, 0.45)
    min_distance_m: float = 1.2
    max_distance_m: float = 8.0
    distances: int = 14
    camera_height_m: float = 0.7
    stride: float = 0.25
    depth_tolerance: float = 0.12
    min_depth_share: float = 0.1
    nms_iou: float = 0.55

    @classmethod
    def from_dict(cls, cfg: dict[str, Any] | None, source: str = "[proposals]") -> "ProposalConfig":
        return from_table(cls, cfg, source, "proposals")

    def problems(self) -> list[str]:
        checks = [
            (self.per_frame >= 1, "per_frame must be at least 1"),
            (32 <= self.work_width <= 1280, "work_width must be in 32..1280"),
            (0 < self.min_distance_m < self.max_distance_m, "need 0 < min_distance_m < max_distance_m"),
            (self.distances >= 2, "distances must be at least 2"),
            (self.person_height_m > 0 and self.camera_height_m > 0, "heights must be positive"),
            (len(self.aspects) >= 1 and all(0 < a < 2 for a in self.aspects), "aspects must be in (0, 2)"),
            (0 < self.stride <= 1, "stride must be in (0, 1]"),
            (0 < self.depth_tolerance < 1, "depth_tolerance must be in (0, 1)"),
            (0 <= self.min_depth_share <= 0.5, "min_depth_share must be in [0, 0.5]"),
            (0 < self.nms_iou <= 1, "nms_iou must be in (0, 1]"),
        ]
        return [f"[proposals] {message}" for ok, message in checks if not ok]


class _Regions:
    """Corner indices of many boxes in an integral image, for vectorized box means."""

    def __init__(self, boxes: np.ndarray, width: int, height: int):
        x0 = np.clip(np.round(boxes[:, 0]), 0, width).astype(np.intp)
        y0 = np.clip(np.round(boxes[:, 1]), 0, height).astype(np.intp)
        x1 = np.clip(np.round(boxes[:, 0] + boxes[:, 2]), 0, width).astype(np.intp)
        y1 = np.clip(np.round(boxes[:, 1] + boxes[:, 3]), 0, height).astype(np.intp)
        stride = width + 1
        self.corners = np.stack([y1 * stride + x1, y0 * stride + x1, y1 * stride + x0, y0 * stride + x0])
        area = ((x1 - x0) * (y1 - y0)).astype(np.float32)
        self.area = area
        self.inv_area = np.where(area > 0, 1.0 / np.maximum(area, 1), 0.0).astype(np.float32)

    def mean(self, ii: np.ndarray, sel: np.ndarray | None = None) -> np.ndarray:
        flat = ii.ravel()
        c = self.corners if sel is None else self.corners[:, sel]
        inv = self.inv_area if sel is None else self.inv_area[sel]
        return (flat[c[0]] - flat[c[1]] - flat[c[2]] + flat[c[3]]) * inv


class _WindowSet:
    """The person windows of one distance with their core and side bands."""

    def __init__(self, boxes: np.ndarray, width: int, height: int):
        self.boxes = boxes
        self.bottom = boxes[:, 1] + boxes[:, 3]
        w = boxes[:, 2]
        core = np.stack([boxes[:, 0] + 0.25 * w, boxes[:, 1], 0.5 * w, boxes[:, 3]], 1)
        left = np.stack([boxes[:, 0] - 0.5 * w, boxes[:, 1], 0.5 * w, boxes[:, 3]], 1)
        right = np.stack([boxes[:, 0] + w, boxes[:, 1], 0.5 * w, boxes[:, 3]], 1)
        self.core, self.left, self.right = (_Regions(b, width, height) for b in (core, left, right))

    def contrast(self, ii: np.ndarray, sel: np.ndarray | None = None) -> np.ndarray:
        """Core mean minus the mean of the two side bands."""
        return self.core.mean(ii, sel) - 0.5 * (self.left.mean(ii, sel) + self.right.mean(ii, sel))

    def surround_contrast(self, ii: np.ndarray) -> np.ndarray:
        """Core mean minus the mean over the visible part of the two side bands.

        A band cut off by the image border has no pixels, not black ones: counting it as
        zero would make every window at the border look like an object. A window with no
        visible surround at all has no contrast.
        """
        a_left, a_right = self.left.area, self.right.area
        total = a_left + a_right
        side = (self.left.mean(ii) * a_left + self.right.mean(ii) * a_right) / np.maximum(total, 1.0)
        return np.where(total > 0, self.core.mean(ii) - side, 0.0).astype(np.float32)


@dataclass(frozen=True)
class Ground:
    """Floor plane as inverse depth per image row: ``1/Z = slope * (v - cy) + offset`` (full-frame rows)."""

    slope: float
    offset: float

    @classmethod
    def level(cls, camera: Camera, height_m: float) -> "Ground":
        return cls(1.0 / (camera.fy * height_m), 0.0)

    def feet_row(self, camera: Camera, z: float) -> float:
        """The image row of the ground at distance ``z``."""
        return camera.cy + (1.0 / z - self.offset) / self.slope


class ProposalGenerator:
    """``gen(color, depth) -> (per_frame, 4) float32`` boxes x, y, w, h in full-frame pixels.

    The ground plane is the median of the floor fits of the frames seen so far, so feed
    one generator an instance's frames in order (a new generator per instance).
    """

    def __init__(self, config: ProposalConfig | dict | None, camera: Camera):
        self.cfg = config if isinstance(config, ProposalConfig) else ProposalConfig.from_dict(config)
        self.camera = camera
        self.scale = min(1.0, self.cfg.work_width / camera.width)
        self.work_size = (max(8, int(round(camera.width * self.scale))), max(8, int(round(camera.height * self.scale))))
        self.z = np.geomspace(self.cfg.min_distance_m, self.cfg.max_distance_m, self.cfg.distances)
        self._heights = camera.fy * self.cfg.person_height_m / self.z * self.scale  # work pixels
        ww, wh = self.work_size
        self._sets = [_WindowSet(b, ww, wh) for b in self._window_grid()]
        # per distance and aspect: the width and left edges of the windows on a ground line
        self._ground_xs = [
            [(w, _positions(-0.25 * w, ww - 0.75 * w, max(1.0, w * self.cfg.stride))) for w in (max(2.0, h * a) for a in self.cfg.aspects)]
            for h in self._heights
        ]
        self._fallback = _clip_boxes(self._fallback_windows(), ww, wh)
        self.default_ground = Ground.level(camera, self.cfg.camera_height_m)
        # camera heights searched until a floor is fitted: the fitter's range, a tenth of a person apart
        self._prior_heights = np.arange(0.3, 1.6 + 1e-9, 0.1 * self.cfg.person_height_m)
        self.ground = self.default_ground
        self._color_cache: tuple | None = None  # (ground key, boxes, window set) of the last frame
        self._fits: list[tuple[float, float]] = []
        self._pool: list[tuple[np.ndarray, np.ndarray]] = []  # sparse depth readings of the last frames
        self._rows = ((np.arange(wh) + 0.5) / self.scale - 0.5).astype(np.float32)  # full-frame row of each work row
        # ground-plane hypotheses: camera height 0.3-1.6 m, pitch -15..15 degrees
        heights, pitches = np.meshgrid(np.arange(0.3, 1.6001, 0.03), np.radians(np.arange(-15, 15.01, 1.0)))
        self._hyp_slope = (np.cos(pitches) / (camera.fy * heights)).ravel()
        self._hyp_offset = (np.sin(pitches) / heights).ravel()
        # each hypothesis' expected inverse-depth bin on every work row (none above its horizon)
        expected = self._hyp_slope[:, None] * (self._rows[None, :] - camera.cy) + self._hyp_offset[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            b = np.floor((np.log(expected) - _LOG_INV_MIN) / _LOG_INV_STEP)
        valid_b = np.isfinite(b) & (b >= 0) & (b < _INV_BINS)
        hyp, rows = np.nonzero(valid_b)
        # as a sparse 0/1 matrix over the raveled (row, bin) histogram: its product with the
        # votes sums each hypothesis' cells (integers, exact) without gathering the empty ones
        self._hyp_cells = scipy.sparse.csr_matrix(
            (np.ones(len(hyp), np.int64), (hyp, rows * _INV_BINS + b[hyp, rows].astype(np.intp))),
            shape=(len(valid_b), wh * _INV_BINS),
        )

    # --- candidate windows ---------------------------------------------------------
    def _window_grid(self) -> list[np.ndarray]:
        """Per distance: windows (work pixels, x, y, w, h) of person size over the whole frame.

        The depth cue searches these; its best windows are then fitted to their blob, so
        a coarse step is enough here.
        """
        ww, wh = self.work_size
        grids = []
        for h in self._heights:
            rows = []
            for aspect in self.cfg.aspects:
                w = max(2.0, h * aspect)
                xs = _positions(-0.25 * w, ww - 0.75 * w, max(1.0, w * self.cfg.stride * 1.5))
                ys = _positions(-0.3 * h, wh - 0.7 * h, max(1.0, h * self.cfg.stride))
                gx, gy = np.meshgrid(xs, ys)
                rows.append(np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, w), np.full(gx.size, h)], 1))
            grids.append(np.concatenate(rows))
        return grids

    def _ground_windows(self, k: int) -> np.ndarray:
        """Windows of distance ``k`` standing on the current ground line (a few heights around it)."""
        wh = self.work_size[1]
        h = self._heights[k]
        if len(self._fits) >= _TRUSTED_FITS:  # the fitted plane, give or take a few centimetres of gait and terrain
            feet = np.array([(self.ground.feet_row(self.camera, self.z[k]) + 0.5) * self.scale - 0.5])
            dy = np.array([-0.06, 0.0, 0.06])
        else:  # floor not seen often enough: every plausible camera height, a tenth of a person apart
            feet = (self.camera.cy + self.camera.fy * self._prior_heights / self.z[k] + 0.5) * self.scale - 0.5
            if self._fits:  # and the few planes seen so far
                feet = np.append(feet, (self.ground.feet_row(self.camera, self.z[k]) + 0.5) * self.scale - 0.5)
            dy = np.zeros(1)
        # a window counts when its person, standing on the line, is at least partly in view
        feet = feet[(feet - h >= -0.3 * h) & (feet - h <= wh - 0.5 * h)]
        tops = (feet[:, None] - h * (1 + dy[None, :])).ravel()
        if not len(tops):
            return np.zeros((0, 4))
        rows = []
        for w, xs in self._ground_xs[k]:  # top by top, as x runs
            n = len(tops) * len(xs)
            rows.append(np.stack([np.tile(xs, len(tops)), np.repeat(tops, len(xs)), np.full(n, w), np.full(n, h)], 1))
        return np.concatenate(rows)

    def _color_windows(self) -> tuple[np.ndarray, "_WindowSet | None"]:
        """The color windows of every distance for the current ground, with their bands.

        They depend only on the ground and on whether it is trusted yet, which stay put
        over many frames (always, before the first floor fit), so the last set is reused.
        """
        key = (len(self._fits) >= _TRUSTED_FITS, bool(self._fits), self.ground)
        if self._color_cache is None or self._color_cache[0] != key:
            # ground-plane prior: each window's bottom sits on the ground line of its distance
            boxes = np.concatenate([self._ground_windows(k) for k in range(len(self.z))])
            ws = _WindowSet(boxes, *self.work_size) if len(boxes) else None
            self._color_cache = (key, boxes, ws)
        return self._color_cache[1], self._color_cache[2]

    def _fallback_windows(self) -> np.ndarray:
        """Image-relative windows (fractions of the frame height), so every frame gets its full budget."""
        ww, wh = self.work_size
        rows = []
        for frac in (1.0, 0.8, 0.6, 0.45, 0.3):
            h = wh * frac
            w = h * self.cfg.aspects[0]
            gx, gy = np.meshgrid(_positions(0, ww - w, max(1.0, w * 0.5)), _positions(0, wh - h, max(1.0, h * 0.25)))
            rows.append(np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, w), np.full(gx.size, h)], 1))
        return np.concatenate(rows)

    # --- one frame -----------------------------------------------------------------
    def __call__(self, color: np.ndarray, depth: np.ndarray) -> np.ndarray:
        ww, wh = self.work_size
        small = cv2.resize(color, (ww, wh), interpolation=cv2.INTER_AREA)
        step = depth.shape[1] // ww
        if depth.shape == (wh * step, ww * step):  # what INTER_NEAREST reads at a whole-number scale
            depth_m = depth[::step, ::step].astype(np.float32)
        else:
            depth_m = cv2.resize(depth, (ww, wh), interpolation=cv2.INTER_NEAREST).astype(np.float32)
        depth_m *= np.float32(self.camera.depth_unit_m)
        valid = depth_m > 0
        q_depth = float(valid.mean())
        ycc = cv2.cvtColor(small, cv2.COLOR_BGR2YCrCb)
        q_color = float(np.clip((ycc[..., 0].mean() - 8.0) / 30.0, 0.0, 1.0))

        floor = self._fit_ground(depth_m, valid)
        if q_depth > 0.02:
            depth_boxes, depth_scores, depth_masks = self._depth_candidates(depth_m, valid & ~floor)
        else:
            depth_boxes, depth_scores, depth_masks = np.zeros((0, 4)), np.zeros(0), {}
        color_boxes, color_scores = self._color_candidates(ycc)

        # a crisp person-shaped blob makes depth worth more, however few its readings
        q_depth = max(q_depth, float(depth_scores.max(initial=0.0)))
        share = max(q_depth, 1e-3) / (max(q_depth, 1e-3) + max(q_color, 1e-3))
        share = float(np.clip(share, self.cfg.min_depth_share, 1 - self.cfg.min_depth_share))
        n = self.cfg.per_frame
        n_depth = int(round(n * share)) if len(depth_boxes) else 0
        chosen = np.zeros((0, 4))
        if n_depth:
            chosen = _greedy_nms(depth_boxes[:, :4], depth_scores, n_depth, self.cfg.nms_iou, chosen, depth_boxes[:, 4])
            chosen = self._refine(chosen, depth_masks)
        chosen = _greedy_nms(color_boxes, color_scores, n - len(chosen), self.cfg.nms_iou, chosen[:, :4])
        if len(chosen) < n:  # both cues exhausted: image-relative windows, then repeats
            chosen = _greedy_nms(self._fallback, np.zeros(len(self._fallback)), n - len(chosen), self.cfg.nms_iou, chosen)
        if len(chosen) < n:
            chosen = np.concatenate([chosen, np.resize(np.concatenate([chosen, self._fallback]), (n - len(chosen), 4))])
        boxes = (chosen[:n, :4] + np.array([0.5, 0.5, 0, 0])) / self.scale - np.array([0.5, 0.5, 0, 0])
        return _clip_boxes(boxes, self.camera.width, self.camera.height).astype(np.float32)

    def _fit_ground(self, depth_m: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Find the floor in the depth image, update the ground plane, return the floor pixels.

        On a flat floor the inverse depth grows linearly down the image; its slope and
        offset give camera height and pitch. Each row with enough readings votes, with
        its median inverse depth, for the plausible planes it lies on (camera 0.3-1.6 m
        high, pitch within 15 degrees); the best-supported plane, refined by least squares
        on its rows, is accepted when enough rows agree. The ground used is the median of
        the last accepted planes, so one odd frame (a wall filling the view) cannot move it.
        """
        cam = self.camera
        inv = np.where(valid, 1.0 / np.maximum(depth_m, 1e-3), np.inf).astype(np.float32)
        rows_idx, cols_idx = np.nonzero(valid)
        inv_valid = inv[rows_idx, cols_idx]
        if len(rows_idx) < _POOL_BELOW:
            # sunlight leaves a few scattered readings: pool those of the last frames (the
            # mount is rigid, so the floor stays where it was) until there are enough to vote
            self._pool.append((rows_idx, inv_valid))
            del self._pool[: -_POOL_FRAMES]
            rows_idx = np.concatenate([r for r, _ in self._pool])
            inv_valid = np.concatenate([y for _, y in self._pool])
        else:
            self._pool = []
        if len(rows_idx) >= _MIN_FLOOR_PIXELS:
            # votes: a histogram of (row, log inverse depth) over the valid pixels
            bins = np.floor((np.log(inv_valid) - _LOG_INV_MIN) / _LOG_INV_STEP).astype(np.intp)
            inside = (bins >= 0) & (bins < _INV_BINS)
            wh = valid.shape[0]
            hist = np.bincount(rows_idx[inside] * _INV_BINS + bins[inside], minlength=wh * _INV_BINS).reshape(wh, _INV_BINS)
            near = hist.copy()  # +-1 bin: within about 3-6 % of the expected depth
            near[:, 1:] += hist[:, :-1]
            near[:, :-1] += hist[:, 1:]
            support = self._hyp_cells @ near.ravel()  # (hypotheses,)
            best = int(np.argmax(support))
            cells = self._hyp_cells.indices[self._hyp_cells.indptr[best] : self._hyp_cells.indptr[best + 1]]
            rows_hit = (near.ravel()[cells] > 0).sum()
            if support[best] >= _MIN_FLOOR_PIXELS and rows_hit >= _MIN_FLOOR_ROWS:
                v = self._rows[rows_idx].astype(np.float64) - cam.cy
                y = inv_valid.astype(np.float64)
                e = self._hyp_slope[best] * v + self._hyp_offset[best]
                near = np.abs(y - e) <= 0.06 * np.maximum(e, 1e-6)
                slope, offset = np.polyfit(v[near], y[near], 1)
                pitch = np.arctan2(offset, slope * cam.fy) if slope > 0 else np.inf
                if slope > 0 and abs(pitch) <= np.radians(16) and 0.25 <= np.cos(pitch) / (slope * cam.fy) <= 1.7:
                    self._fits.append((float(slope), float(offset)))
                    del self._fits[: -_GROUND_MEMORY]
                    slope, offset = np.median(np.asarray(self._fits), axis=0)
                    self.ground = Ground(float(slope), float(offset))
        g = self.ground
        expected = g.slope * (self._rows - cam.cy) + g.offset
        with np.errstate(invalid="ignore"):
            return valid & (expected[:, None] > 0) & (np.abs(inv - expected[:, None]) <= 0.15 * np.maximum(expected[:, None], 0.05))

    def _depth_candidates(self, depth_m: np.ndarray, objects: np.ndarray):
        boxes, scores, masks = [], [], {}
        tol = self.cfg.depth_tolerance
        for k, (z, ws) in enumerate(zip(self.z, self._sets)):
            mask = (objects & (np.abs(depth_m - z) <= tol * z)).astype(np.uint8)
            if not mask.any():
                continue
            ii = cv2.integral(mask, sdepth=cv2.CV_32F)
            # a person stands in front of what is beside it; a wall seen at an angle has
            # nearer parts of itself on one side, so anything nearer beside the core counts against
            ii_near = cv2.integral((objects & (depth_m < (1 - tol) * z)).astype(np.uint8), sdepth=cv2.CV_32F)
            near = np.maximum(ws.left.mean(ii_near), ws.right.mean(ii_near))
            score = ws.contrast(ii) - near
            keep = np.flatnonzero(score > 0.15)
            if not len(keep):
                continue
            masks[k] = mask
            boxes.append(np.concatenate([ws.boxes[keep], np.full((len(keep), 1), k)], 1))
            scores.append(score[keep])
        if not boxes:
            return np.zeros((0, 5)), np.zeros(0), {}
        return np.concatenate(boxes), np.concatenate(scores), masks

    def _refine(self, chosen: np.ndarray, masks: dict[int, np.ndarray]) -> np.ndarray:
        """The chosen depth windows, led by the boxes of the blobs they found.

        A blob is the connected component (after closing the small gaps structured light
        leaves on limbs) that covers most of the window's core; its box, cut to a margin
        around the window so a wall or the floor it touches cannot run away with it,
        fits a person of any height or gait better than a window of fixed shape.
        """
        hh, ww = self.work_size[1], self.work_size[0]
        labelled: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        extra = []
        for x, y, w, h, k in chosen:
            k = int(k)
            if k not in labelled:
                closed = cv2.dilate(masks[k], _KERNEL3)
                _, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
                labelled[k] = (labels, stats)
            labels, stats = labelled[k]
            cx0, cx1 = int(max(0, x + 0.25 * w)), int(min(ww, x + 0.75 * w + 1))
            cy0, cy1 = int(max(0, y)), int(min(hh, y + h + 1))
            core = labels[cy0:cy1, cx0:cx1]
            if core.size == 0:
                continue
            counts = np.bincount(core.ravel(), minlength=len(stats))
            counts[0] = 0
            best = int(np.argmax(counts))
            if counts[best] == 0:
                continue
            bx, by, bw, bh = (float(v) for v in stats[best, :4])
            bx, by, bw, bh = bx + 1, by + 1, max(1.0, bw - 2), max(1.0, bh - 2)  # undo the dilation
            x0, y0 = max(bx, x - 0.5 * w), max(by, y - 0.25 * h)
            x1, y1 = min(bx + bw, x + 1.5 * w), min(by + bh, y + 1.25 * h)
            if x1 - x0 >= 2 and y1 - y0 >= 2:
                extra.append((x0, y0, x1 - x0, y1 - y0))
        refined = _clip_boxes(np.asarray(extra, dtype=np.float64).reshape(-1, 4), ww, hh)
        merged = _greedy_nms(refined, np.zeros(len(refined)), len(chosen), 0.85, np.zeros((0, 4)))
        return _greedy_nms(chosen[:, :4], np.zeros(len(chosen)), len(chosen) - len(merged), 0.85, merged)[: len(chosen)]

    def _color_candidates(self, ycc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        energy = _edge_energy(ycc[..., 0])
        chans = [cv2.integral(ycc[..., c], sdepth=cv2.CV_32F) for c in range(3)]
        ii_e = cv2.integral(energy, sdepth=cv2.CV_32F)
        scale_e = float(energy.mean()) + 1.0
        boxes, ws = self._color_windows()
        if not len(boxes):
            return np.zeros((0, 4)), np.zeros(0)
        contrast = np.zeros(len(boxes), np.float32)
        for c, ii in enumerate(chans):
            d = ws.surround_contrast(ii)
            contrast += d * d * (1.0 if c == 0 else 2.0)  # chroma counts double: shading changes luma
        edges = ws.surround_contrast(ii_e) / scale_e
        return boxes, np.sqrt(contrast) / 30.0 + 0.5 * edges


def _edge_energy(gray: np.ndarray) -> np.ndarray:
    """Sobel gradient magnitude, correctly rounded.

    Not ``cv2.magnitude``: its fast path is off by an ulp on some pixels, and on which
    ones depends on where the buffers sit in memory, so the same frame scored differently
    from run to run. The squares are integers well below 2**24, exact in float32, and
    ``np.sqrt`` rounds correctly on every code path.
    """
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    return np.sqrt(gx * gx + gy * gy)


def _positions(lo: float, hi: float, step: float) -> np.ndarray:
    """Evenly stepped positions from ``lo`` to ``hi``; the midpoint when the range is empty."""
    if hi < lo:
        return np.array([(lo + hi) / 2])
    return np.arange(lo, hi + 1e-6, step)


_NMS_BLOCK = 64  # candidates whose pairwise IoU is formed at once


def _greedy_nms(boxes, scores, n: int, iou: float, kept, extra=None) -> np.ndarray:
    """Add up to ``n`` boxes to ``kept``, best first, skipping any that overlaps a kept one.

    Boxes are compared clipped to nothing: callers pass what they will emit. ``extra``
    (one value per box) rides along as a fifth column.
    """
    kept = np.asarray(kept, dtype=np.float64)
    width = 4 if extra is None else 5
    kept = kept.reshape(-1, kept.shape[1] if kept.size else width)[:, :width] if kept.size else np.zeros((0, width))
    if n <= 0 or len(boxes) == 0:
        return kept
    # only the best few can be picked: suppression rarely removes more than a few per pick
    order = _best_first(np.asarray(scores), max(64, 16 * n))
    cand = np.asarray(boxes, dtype=np.float64)[order]
    alive = np.ones(len(cand), bool)
    if len(kept):
        alive &= iou_matrix(cand, kept[:, :4]).max(1) <= iou
    # Greedy picks, a block of candidates at a time: the IoU among a block's live boxes
    # in one matrix, the picks resolved on it, then the block's picks suppress every later
    # candidate in one product. The same comparisons as one pick at a time (same
    # arithmetic, same boxes), with a few numpy calls per block instead of per pick.
    picked: list[int] = []
    for start in range(0, len(cand), _NMS_BLOCK):
        stop = min(start + _NMS_BLOCK, len(cand))
        block = start + np.flatnonzero(alive[start:stop])
        if len(block) == 0:
            continue
        clash = ~(iou_matrix(cand[block], cand[block]) <= iou)
        free = np.ones(len(block), bool)
        new_picks = []
        for a in range(len(block)):
            if free[a]:
                new_picks.append(block[a])
                if len(picked) + len(new_picks) == n:
                    break
                free[a + 1 :] &= ~clash[a, a + 1 :]
        picked += new_picks
        if len(picked) == n or stop == len(cand):
            break
        alive[stop:] &= (iou_matrix(cand[new_picks], cand[stop:]) <= iou).all(0)
    new = cand[picked]
    if extra is not None:
        new = np.concatenate([new, np.asarray(extra, dtype=np.float64)[order][picked, None]], 1)
    return np.concatenate([kept, new]) if len(kept) else new


def _best_first(scores: np.ndarray, m: int) -> np.ndarray:
    """``np.argsort(-scores, kind="stable")[:m]`` without sorting the scores that cannot make the cut."""
    neg = -scores
    if len(neg) > m:
        cut = np.partition(neg, m - 1)[m - 1]
        if cut == cut:  # not NaN: every score up to the m-th best, ties in index order as a stable sort keeps them
            top = np.flatnonzero(neg <= cut)
            return top[np.argsort(neg[top], kind="stable")][:m]
    return np.argsort(neg, kind="stable")[:m]


def _clip_boxes(boxes: np.ndarray, width: float, height: float) -> np.ndarray:
    """x, y, w, h boxes cut to the image (at least one pixel wide and high)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    x0 = np.clip(boxes[:, 0], 0, width - 1)
    y0 = np.clip(boxes[:, 1], 0, height - 1)
    x1 = np.clip(boxes[:, 0] + boxes[:, 2], x0 + 1, None).clip(None, width)
    y1 = np.clip(boxes[:, 1] + boxes[:, 3], y0 + 1, None).clip(None, height)
    return np.stack([x0, y0, x1 - x0, y1 - y0], 1)


def proposal_recall(keys, iou_threshold: float = 0.5, dark_below: float = DARK_LUX_NORM) -> dict[str, float | int]:
    """Recall of labelled persons from a cache's key columns (frame, iou, has_person, lux_norm).

    A person counts as found in a frame when some proposal overlaps its box with IoU at
    least ``iou_threshold``; counts and recall overall, in bright and in dark frames.
    """
    per_frame = keys[keys["has_person"].astype(bool)].groupby("frame").agg(iou=("iou", "max"), lux=("lux_norm", "first"))
    hit = per_frame["iou"].to_numpy() >= iou_threshold
    dark = per_frame["lux"].to_numpy() < dark_below
    out: dict[str, float | int] = {}
    for name, sel in (("all", np.ones(len(hit), bool)), ("bright", ~dark), ("dark", dark)):
        n, k = int(sel.sum()), int(hit[sel].sum())
        out[f"persons_{name}"], out[f"found_{name}"] = n, k
        out[f"recall_{name}"] = k / n if n else float("nan")
    return out
