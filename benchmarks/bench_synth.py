"""Synthetic PEAC rendering speed: frames per second of one process at each preset's resolution."""

from __future__ import annotations

import time

import numpy as np

from peac.synth import PRESETS
from peac.synth.camera import intrinsics
from peac.synth.render import Renderer
from peac.synth.scenes import build_scene

FRAMES = 12


def frames_per_second(width: int, height: int, scenario: int, frames: int = FRAMES) -> float:
    rng = np.random.default_rng([0, scenario, 1])
    scene = build_scene(scenario, 1, 60, 5.0, 5, rng)
    renderer = Renderer(scene, intrinsics(width, height))
    renderer.frame(0, rng)  # warm up
    start = time.perf_counter()
    for k in range(1, frames + 1):
        renderer.frame(k * 4, rng)
    return frames / (time.perf_counter() - start)


def run() -> None:
    for name, preset in PRESETS.items():
        rates = [frames_per_second(preset.width, preset.height, s, 6 if name == "paper" else FRAMES) for s in (1, 2, 3)]
        print(
            f"synth {name:5s} {preset.width}x{preset.height}: "
            + ", ".join(f"scenario {s} {r:.1f} frames/s" for s, r in zip((1, 2, 3), rates))
            + " (one process, rendering only)",
            flush=True,
        )
