"""Descriptor speed: frames/s per modality and in total, batched path vs the naive per-crop reference.

640x480 frames with 32 person-shaped boxes, one core: OpenCV and BLAS on one thread, and
times are the process's CPU time, so other load on a shared machine distorts them less.
The first modality to read an image also pays for its lazily built pyramid.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from peac.dataset import Camera
from peac.features import FeatureExtractor
from peac.features.crops import Pyramid, sample_patch
from peac.features.extractor import check_boxes, normalize_rows, one_blas_thread
from tests.reference_descriptors import (
    reference_depth_image,
    reference_gist,
    reference_hog,
    reference_ldb,
    reference_normalize,
)

WIDTH, HEIGHT, BOXES = 640, 480, 32
FAST_FRAMES, NAIVE_FRAMES = 30, 2


def make_frames(n: int, seed: int = 0):
    """Textured color, depth with a near person-sized block and holes, and 32 boxes per frame."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        color = cv2.GaussianBlur(rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8), (7, 7), 2.0)
        depth = np.full((HEIGHT, WIDTH), 4500, np.uint16) + rng.integers(0, 300, (HEIGHT, WIDTH)).astype(np.uint16)
        x0 = int(rng.integers(100, 500))
        depth[120:470, x0 : x0 + 90] = 1800
        depth[rng.random((HEIGHT, WIDTH)) < 0.05] = 0
        w = rng.uniform(30, 200, BOXES)
        h = np.minimum(w * rng.uniform(1.8, 2.6, BOXES), HEIGHT)
        boxes = np.stack([rng.uniform(-20, WIDTH - w / 2), rng.uniform(-20, HEIGHT - h / 2), w, h], 1)
        frames.append((color, depth, boxes))
    return frames


def time_fast(fx: FeatureExtractor, frames, camera) -> dict[str, float]:
    """Seconds per frame of the shared per-frame work and of each modality."""
    spent = {"frame prep": 0.0, **{m[0]: 0.0 for m in fx.modalities}}
    with one_blas_thread():
        for color, depth, boxes in frames:
            t0 = time.process_time()
            boxes = check_boxes(boxes)
            frame = fx.prepare(color, depth, camera)
            spent["frame prep"] += time.process_time() - t0
            for name, _, _ in fx.modalities:
                t0 = time.process_time()
                normalize_rows(fx.modality(name, frame, boxes))
                spent[name] += time.process_time() - t0
    return {k: v / len(frames) for k, v in spent.items()}


def time_naive(fx: FeatureExtractor, frames, camera) -> dict[str, float]:
    prm = fx.params
    spent = {"frame prep": 0.0, **{m[0]: 0.0 for m in fx.modalities}}
    descriptors = {
        "HOG": lambda im, b: reference_hog(sample_patch(im, b, prm.hog.window), prm.hog),
        "LBP": lambda im, b: reference_ldb(sample_patch(im, b, (prm.ldb.patch,) * 2), prm.ldb),
        "GIST": lambda im, b: reference_gist(sample_patch(im, b, prm.gist.patch), prm.gist),
    }
    for color, depth, boxes in frames:
        t0 = time.process_time()
        images = {
            "color": Pyramid(color),
            "grey": Pyramid(cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)),
            "depth": Pyramid(reference_depth_image(depth, camera.depth_unit_m, prm.depth)),
        }
        spent["frame prep"] += time.process_time() - t0
        for name, sensor, _ in fx.modalities:
            kind = name.removesuffix("-D")
            image = images["depth"] if sensor == "depth" else images["color" if kind == "HOG" else "grey"]
            t0 = time.process_time()
            for box in boxes:
                reference_normalize(descriptors[kind](image, box))
            spent[name] += time.process_time() - t0
    return {k: v / len(frames) for k, v in spent.items()}


def run() -> None:
    cv2.setNumThreads(1)
    fx = FeatureExtractor.from_config_file()
    camera = Camera(width=WIDTH, height=HEIGHT)
    frames = make_frames(FAST_FRAMES)
    time_fast(fx, frames[:3], camera)  # warm-up: lookup tables, FFT plans
    fast = time_fast(fx, frames, camera)
    with one_blas_thread():
        naive = time_naive(fx, frames[:NAIVE_FRAMES], camera)
    print(f"{WIDTH}x{HEIGHT}, {BOXES} boxes a frame, one core; fast over {FAST_FRAMES} frames, naive over {NAIVE_FRAMES}")
    print(f"{'step':<12}{'fast ms':>10}{'fast fps':>10}{'naive ms':>11}{'naive fps':>11}{'speed-up':>10}")
    for key in fast:
        f, n = fast[key], naive[key]
        print(f"{key:<12}{f * 1e3:>10.2f}{1 / f:>10.0f}{n * 1e3:>11.1f}{1 / n:>11.1f}{n / f:>9.0f}x")
    tf, tn = sum(fast.values()), sum(naive.values())
    print(f"{'total':<12}{tf * 1e3:>10.2f}{1 / tf:>10.1f}{tn * 1e3:>11.1f}{1 / tn:>11.2f}{tn / tf:>9.0f}x")
