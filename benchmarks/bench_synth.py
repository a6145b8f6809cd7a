"""Synthetic PEAC rendering cost: CPU seconds per frame of one process at each preset's resolution.

CPU time (``time.process_time``), not wall time, so that a busy machine inflates the
figure less; frames are spread over a whole run of the first instance of each scenario.
"""

from __future__ import annotations

import time

import numpy as np

from peac.synth import PRESETS
from peac.synth.camera import intrinsics
from peac.synth.render import Renderer
from peac.synth.scenes import build_scene

FRAMES = 12


def cpu_seconds_per_frame(width: int, height: int, scenario: int, frames: int = FRAMES) -> float:
    rng = np.random.default_rng([0, scenario, 1])
    n = 200
    scene = build_scene(scenario, 1, n, 5.0, 5, rng)
    renderer = Renderer(scene, intrinsics(width, height))
    renderer.frame(0, rng)  # warm up
    start = time.process_time()
    for k in np.linspace(1, n - 1, frames).astype(int):
        renderer.frame(int(k), rng)
    return (time.process_time() - start) / frames


def run() -> None:
    for name, preset in PRESETS.items():
        costs = [cpu_seconds_per_frame(preset.width, preset.height, s, 4 if name == "paper" else FRAMES) for s in (1, 2, 3)]
        print(
            f"synth {name:5s} {preset.width}x{preset.height}: "
            + ", ".join(f"scenario {s} {c:.3f}" for s, c in zip((1, 2, 3), costs))
            + " CPU s/frame (one process, rendering only)",
            flush=True,
        )
