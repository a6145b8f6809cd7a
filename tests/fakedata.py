"""Tiny datasets in the real on-disk layout, shared by every test (see docs/dataset-format.md).

``write_fake_dataset`` writes what a recorded PEAC root looks like, with a few
frames per instance; tests then damage single files to pin each error path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from peac.dataset import Camera, DatasetInfo, write_dataset_info
from peac.instance_writer import InstanceFolderWriter, opencv_png
from peac.layout import Layout


def write_fake_instance(
    root: Path,
    scenario: int,
    instance: int,
    n_frames: int = 5,
    size: tuple[int, int] = (64, 48),
    layout: Layout | None = None,
    seed: int = 0,
    lux: list[float] | None = None,
    boxes: dict[int, tuple[float, float, float, float]] | None = None,
    lux_sensor: bool = True,
) -> Path:
    """One instance: noisy color and 16-bit depth PNGs, lux.csv, boxes.csv, meta.json, written by
    the producers' writer (``peac.instance_writer``); ``lux_sensor=False``: recorded without lux."""
    layout = layout or Layout()
    w, h = size
    rng = np.random.default_rng(seed * 1000 + scenario * 100 + instance)
    inst = layout.instance_dir(root, scenario, instance)
    files = InstanceFolderWriter(inst, layout, png=opencv_png(None))  # in place: tests damage it next
    for _ in range(n_frames):
        color = rng.integers(0, 255, size=(h, w, 3), dtype=np.uint8)
        depth = rng.integers(500, 6000, size=(h, w), dtype=np.uint16)
        files.add(color, depth)
    lux = lux if lux is not None else [float(10 ** rng.uniform(-1, 4.5)) for _ in range(n_frames)]
    if boxes is None:
        boxes = {f: (w * 0.3, h * 0.2, w * 0.25, h * 0.6) for f in range(n_frames) if f % 4 != 3}
    files.finish([f / 30 for f in range(n_frames)], lux if lux_sensor else None,
                 {f: tuple(float(v) for v in box) for f, box in boxes.items()},
                 {"robot": "husky", "time_of_day": "12:00"})
    return inst


def write_fake_dataset(
    root: Path,
    instances: dict[int, int] | None = None,
    n_frames: int = 5,
    size: tuple[int, int] = (64, 48),
    source: str = "recorded",
    seed: int = 0,
) -> Path:
    """A root with ``instances[scenario]`` instances per scenario (default 2, 1, 1)."""
    instances = instances or {1: 2, 2: 1, 3: 1}
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    w, h = size
    write_dataset_info(root, DatasetInfo(source=source, camera=Camera(width=w, height=h, cx=w / 2 - 0.5, cy=h / 2 - 0.5)))
    for scenario, count in instances.items():
        for instance in range(1, count + 1):
            write_fake_instance(root, scenario, instance, n_frames=n_frames, size=size, seed=seed)
    return root
