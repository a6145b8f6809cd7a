"""Closed-loop control step: ``python -m benchmarks follow`` (part of ``make bench``).

One step of ``peac follow`` at 320x240 (the ``small`` preset's frames): render color,
depth and lux from the robot's pose, propose, describe (six modalities), score with
ROPA, track and command the robot. The target is <= 0.1 s of CPU per step on one core.

The ROPA model is trained here, the way ``peac train`` trains it, on a short synthetic
dataset rendered and extracted for the purpose (``PEAC_BENCH_RUN=RUN`` uses a trained run
instead, e.g. one of the ``small`` preset). The process is pinned to one CPU with one
BLAS and one OpenCV thread; the figures are process CPU time per step, by part, over
the test instances of the run. The machine may be shared: treat them as noisy.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from benchmarks import cpus_restored

SIZE = (320, 240)
STEPS = int(os.environ.get("PEAC_BENCH_FOLLOW_STEPS", "40"))
TARGET_S = 0.1


def _run(folder: Path) -> Path:
    """A run with ROPA, trained on a short 320x240 synthetic dataset."""
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.train import train
    from peac.extract import extract_dataset
    from peac.synth import PRESETS, Preset, synthesize

    preset = Preset("bench-follow", SIZE[0], SIZE[1], 5.0, {1: 2, 2: 1, 3: 1}, (60, 60))
    PRESETS[preset.name] = preset
    root = synthesize(folder / "data", preset=preset.name, seed=0, progress=False)
    summary = extract_dataset(root, folder / "cache", progress=False)
    train(summary.cache_dir, folder / "run", load_experiment_config(), methods=["ROPA"], progress=False)
    return folder / "run"


def run() -> None:
    """The measurement on one pinned core; afterwards this process's CPUs and OpenCV threads
    are as they were (``python -m benchmarks`` runs the next benchmark in the same process)."""
    with cpus_restored():
        _measure()


def _measure() -> None:
    import cv2
    from threadpoolctl import threadpool_limits

    from peac.workers import pin_threads
    from peac.follow.controller import ControllerParams
    from peac.follow.perception import open_run
    from peac.follow.runner import Episode, _method, run_episode
    from peac.follow.tracker import TrackerParams

    if hasattr(os, "sched_getaffinity"):
        pin_threads(sorted(os.sched_getaffinity(0))[0])
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(1):
        start = time.perf_counter()
        run_dir = Path(os.environ["PEAC_BENCH_RUN"]) if os.environ.get("PEAC_BENCH_RUN") else _run(Path(tmp))
        inputs = open_run(run_dir)
        print(f"follow: set-up (render, extract and train ROPA, or open the run) {time.perf_counter() - start:.0f} s; "
              f"{inputs.preset.width}x{inputs.preset.height}", flush=True)
        method = _method(inputs, "ROPA")
        parts: dict[str, float] = {}
        steps = 0
        seen = set()
        for s, i in inputs.test:
            if s in seen:
                continue  # one instance per scenario
            seen.add(s)
            timings: dict[str, float] = {}
            traj = run_episode(inputs, Episode("ROPA", s, i), method, 0, Path(tmp) / "scratch", TrackerParams(),
                               ControllerParams(), steps=STEPS, timings=timings)
            n = len(traj)
            total = sum(timings.values()) / n
            print(f"follow: scenario {s} instance {i}: {total:.3f} CPU s/step over {n} steps ("
                  + ", ".join(f"{k} {v / n:.3f}" for k, v in timings.items()) + ")", flush=True)
            for k, v in timings.items():
                parts[k] = parts.get(k, 0.0) + v
            steps += n
        total = sum(parts.values()) / max(steps, 1)
        print(f"follow: one control step at {SIZE[0]}x{SIZE[1]}, one core: {total:.3f} CPU s (target <= {TARGET_S} s: "
              f"{'met' if total <= TARGET_S else 'NOT met'}); "
              + ", ".join(f"{k} {v / steps:.3f}" for k, v in parts.items()), flush=True)
