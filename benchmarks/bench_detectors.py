"""Frames per second of the pretrained frame detectors on one core at 320 x 240.

``python -m benchmarks detectors`` (part of ``make bench``). Per frame it times what
scoring does after the PNG is decoded: ``detect`` on the color frame and the matching of
that frame's proposals (``peac.baselines.matching.match_scores``, 30 proposals). The process is
pinned to one CPU with one OpenCV and one BLAS thread. Both wall-clock and CPU time of
the process are reported: on a shared machine the CPU time is the steadier figure.

Frames: ``PEAC_BENCH_ROOT=ROOT`` (a dataset root) gives its first
``PEAC_BENCH_DETECT_FRAMES`` (60) color frames of scenario 1; otherwise that many frames
rendered by ``peac synth`` (preset ``mini``) into a temporary folder. The network
detectors' cost does not depend on the content; HOG-SVM's does.
``PEAC_BENCH_YOLO=FILE`` adds YOLO. The target for SSDLite is 25 frames/s.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from benchmarks.bench_extract import _pin_one_core
from peac.baselines.matching import match_scores
from peac.baselines.registry import load_methods
from peac.index import build_index, read_color
from peac.synth import synthesize

TARGET_FPS = {"SSDLite": 25.0}
PROPOSALS = 30


def _frames(n: int, tmp: Path) -> tuple[list[np.ndarray], str]:
    root = os.environ.get("PEAC_BENCH_ROOT")
    name = root
    if not root:
        root, name = str(tmp / "mini"), "the synthetic preset mini"
        synthesize(root, preset="mini", seed=0, progress=False)
    index = build_index(root)
    index = index[index.scenario == 1].head(n)
    frames = [read_color(p) for p in index.color_path]
    frames = [cv2.resize(f, (320, 240)) if f.shape[:2] != (240, 320) else f for f in frames]
    return frames, f"{len(frames)} color frames of {name}, 320x240"


def run() -> None:
    _pin_one_core()
    n = int(os.environ.get("PEAC_BENCH_DETECT_FRAMES", "60"))
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        frames, what = _frames(n, Path(tmp))
    proposals = np.column_stack([rng.uniform(0, 240, PROPOSALS), rng.uniform(0, 120, PROPOSALS),
                                 rng.uniform(20, 80, PROPOSALS), rng.uniform(40, 120, PROPOSALS)])
    print(f"data: {what}; one core, 1 OpenCV thread; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"{'method':<28} {'wall ms/frame':>14} {'cpu ms/frame':>13} {'frames/s (cpu)':>15}  notes")
    for name, cls in load_methods().items():
        if cls.consumes != "frames":
            continue
        params = {"weights": os.environ.get("PEAC_BENCH_YOLO", "")} if "weights" in cls.defaults else {}
        reason = cls.availability({**cls.defaults, **params})
        if reason:
            print(f"{name:<28} {'-':>14} {'-':>13} {'-':>15}  not run: {reason}")
            continue
        method = cls(**params)
        if name == "HOG-SVM":
            method.upscale_ = 1.0  # as fitted on the synthetic presets, whose people are tall enough
        method.detect(frames[0])  # build the network once, outside the timing
        wall, cpu = time.perf_counter(), time.process_time()
        found = 0
        for image in frames:
            boxes, conf = method.detect(image)
            match_scores(proposals, boxes, conf, method.threshold, method.floor)
            found += int(np.sum(conf >= method.threshold))
        wall = (time.perf_counter() - wall) / len(frames)
        cpu = (time.process_time() - cpu) / len(frames)
        target = TARGET_FPS.get(name)
        note = f"{found} detections at its threshold"
        if target:
            note += f"; target {target:.0f} frames/s: {'met' if 1 / cpu >= target else 'NOT met'}"
        print(f"{method.display_name:<28} {wall * 1e3:>14.1f} {cpu * 1e3:>13.1f} {1 / cpu:>15.1f}  {note}", flush=True)
