"""How long ``peac check`` takes on a dataset of the ``paper`` preset's size.

``python -m benchmarks check`` (part of ``make bench``). Builds, in a temporary folder,
``PEAC_BENCH_INSTANCES`` (60) instances of ``PEAC_BENCH_FRAMES`` (1000) frames, each a
640 x 480 color and 16-bit depth PNG (one flat frame of each, copied: the quick check
reads 45 bytes per file, so pixel content does not change its cost, and flat frames keep
the root at a few hundred MiB instead of the real ~50 GiB), then times:

- the quick check (headers and file ends) over the whole root, twice: the first pass
  reads files the OS has just written (warm page cache), like a rerun;
- the full check (every image inflated and verified) on ``PEAC_BENCH_FULL_FRAMES`` (200)
  frames of textured images that compress like camera frames, and the whole root's
  full-check time extrapolated from it.

The machine may be shared: treat the figures as noisy.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from peac.check import check_dataset
from peac.dataset import DatasetInfo, write_dataset_info


def _frames(seed: int = 0):
    """A color and a depth frame with smooth structure plus sensor-like noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:480, 0:640].astype(np.float32)
    base = 100 + 60 * np.sin(xx / 37) * np.cos(yy / 23)
    color = np.clip(base[..., None] + rng.normal(0, 6, (480, 640, 3)), 0, 255).astype(np.uint8)
    depth = np.clip(2000 + 800 * np.sin(xx / 90) + rng.normal(0, 15, (480, 640)), 0, 65535).astype(np.uint16)
    return color, depth


def _write_root(root: Path, instances: int, frames: int, color_png: bytes, depth_png: bytes) -> None:
    write_dataset_info(root, DatasetInfo(source="synthetic"))
    lux = "".join(f"{f},{f / 30:.6f},{100.0 + f:.1f}\n" for f in range(frames))
    boxes = "".join(f"{f},200,100,120,300\n" for f in range(frames))
    per_scenario = max(1, instances // 3)
    for k in range(instances):
        inst = root / f"scenario{k // per_scenario + 1}" / f"instance_{k % per_scenario + 1:02d}"
        for sub, data in (("color", color_png), ("depth", depth_png)):
            (inst / sub).mkdir(parents=True)
            for f in range(frames):
                (inst / sub / f"{f:06d}.png").write_bytes(data)
        (inst / "lux.csv").write_text("frame,timestamp_s,lux\n" + lux)
        (inst / "boxes.csv").write_text("frame,x,y,w,h\n" + boxes)


def run() -> None:
    instances = int(os.environ.get("PEAC_BENCH_INSTANCES", 60))
    frames = int(os.environ.get("PEAC_BENCH_FRAMES", 1000))
    full_frames = int(os.environ.get("PEAC_BENCH_FULL_FRAMES", 200))
    flat = (np.full((480, 640, 3), 90, np.uint8), np.full((480, 640), 2000, np.uint16))
    color_png, depth_png = (cv2.imencode(".png", img)[1].tobytes() for img in flat)
    tmp = Path(tempfile.mkdtemp(prefix="peac-bench-check-"))
    try:
        root = tmp / "paper"
        start = time.perf_counter()
        _write_root(root, instances, frames, color_png, depth_png)
        print(f"wrote {instances} instances x {frames} frames x 2 PNGs in {time.perf_counter() - start:.1f} s")
        for attempt in (1, 2):
            start = time.perf_counter()
            report = check_dataset(root)
            took = time.perf_counter() - start
            assert report.ok, report.problems[:3]
            print(f"quick check, pass {attempt}: {report.images_checked} images in {took:.2f} s "
                  f"({report.images_checked / took:,.0f} images/s)")

        # four instances, so the full check runs in parallel across instances as on a real root
        small = tmp / "full"
        textured = [_frames(seed) for seed in range(4)]
        _write_root(small, 4, 0, b"", b"")
        per = max(1, full_frames // 4)
        for k, inst in enumerate(sorted(small.glob("scenario*/instance_*"))):
            for f in range(per):
                c, d = textured[(f + k) % 4]
                cv2.imwrite(str(inst / "color" / f"{f:06d}.png"), c)
                cv2.imwrite(str(inst / "depth" / f"{f:06d}.png"), d)
            (inst / "lux.csv").write_text("frame,timestamp_s,lux\n" + "".join(f"{f},{f / 30:.6f},100\n" for f in range(per)))
            (inst / "boxes.csv").write_text("frame,x,y,w,h\n")
        scenarios = sorted({int(p.name.removeprefix("scenario")) for p in small.glob("scenario*")})
        for mode in (False, True):
            start = time.perf_counter()
            report = check_dataset(small, full=mode, scenarios=scenarios)
            took = time.perf_counter() - start
            assert report.ok, report.problems[:3]
            rate = report.images_checked / took
            label = "full" if mode else "quick"
            print(f"{label} check of {report.images_checked} textured 640x480 images "
                  f"({sum(p.stat().st_size for p in small.rglob('*.png')) / 2**20:.0f} MiB): {took:.2f} s "
                  f"-> {instances * frames * 2 / rate:.0f} s for {instances * frames * 2:,} images")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
