"""Closed-loop control steps: ``python -m benchmarks follow`` (part of ``make bench``).

Steps of ``peac follow`` at 320x240 (the ``small`` preset's frames): render color, depth and
lux from each robot's pose, propose, describe, score, track and command the robot. Two
figures, in process CPU time per step:

- one method alone (ROPA): the target is <= 0.1 s per step on one core;
- the methods of the ``peac reproduce`` follow stage side by side, as ``peac follow`` runs
  them (``run_episodes``: a frame the robots see alike is rendered, proposed and described
  once), against the sum of each alone: what sharing the frames saves.

The models are trained here, the way ``peac train`` trains them, on a short synthetic
dataset rendered and extracted for the purpose: ROPA, Fusion and HOG, with the Oracle
(``PEAC_BENCH_RUN=RUN`` uses a trained run instead, e.g. the ``small`` preset's, and its
methods of the follow stage: ROPA, Fusion, mCNN, HOG). The process is pinned to one CPU
with one BLAS and one OpenCV thread; the figures are over the first ``PEAC_BENCH_FOLLOW_STEPS``
steps of one test instance per scenario. The machine may be shared: treat them as noisy.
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
TRAINED_HERE = ("ROPA", "Fusion", "HOG")


def _run(folder: Path) -> Path:
    """A run with ROPA, Fusion and HOG, trained on a short 320x240 synthetic dataset."""
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.train import train
    from peac.extract import extract_dataset
    from peac.synth import PRESETS, Preset, synthesize

    preset = Preset("bench-follow", SIZE[0], SIZE[1], 5.0, {1: 2, 2: 1, 3: 1}, (60, 60))
    PRESETS[preset.name] = preset
    root = synthesize(folder / "data", preset=preset.name, seed=0, progress=False)
    summary = extract_dataset(root, folder / "cache", progress=False)
    train(summary.cache_dir, folder / "run", load_experiment_config(), methods=list(TRAINED_HERE), progress=False)
    return folder / "run"


def run() -> None:
    """The measurement on one pinned core; afterwards this process's CPUs and OpenCV threads
    are as they were (``python -m benchmarks`` runs the next benchmark in the same process)."""
    with cpus_restored():
        _measure()


def _measure() -> None:
    import cv2
    from threadpoolctl import threadpool_limits

    from peac.follow.controller import ControllerParams
    from peac.follow.perception import open_run
    from peac.follow.episodes import ORACLE, run_episodes
    from peac.follow.runner import _method
    from peac.follow.stage import STAGE_METHODS
    from peac.follow.tracker import TrackerParams
    from peac.workers import pin_threads

    if hasattr(os, "sched_getaffinity"):
        pin_threads(sorted(os.sched_getaffinity(0))[0])
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(1):
        start = time.perf_counter()
        run_dir = Path(os.environ["PEAC_BENCH_RUN"]) if os.environ.get("PEAC_BENCH_RUN") else _run(Path(tmp))
        inputs = open_run(run_dir)
        print(f"follow: set-up (render, extract and train, or open the run) {time.perf_counter() - start:.0f} s; "
              f"{inputs.preset.width}x{inputs.preset.height}", flush=True)
        trained = inputs.trained()
        names = [m for m in STAGE_METHODS if m in trained] + ([] if os.environ.get("PEAC_BENCH_RUN") else [ORACLE])
        methods = {m: _method(inputs, m) for m in names}
        instances = sorted({s: (s, i) for s, i in sorted(inputs.test, reverse=True)}.values())  # the first of each scenario

        def cpu(chosen: list[str], parts: dict | None = None) -> tuple[float, int]:
            """CPU seconds of the runs of ``chosen`` side by side, over every instance, and their steps."""
            spent, steps = 0.0, 0
            for s, i in instances:
                timings: dict[str, float] = {}
                trajs = run_episodes(inputs, s, i, {m: methods[m] for m in chosen}, 0, TrackerParams(), ControllerParams(),
                                     steps=STEPS, timings=timings)
                spent += sum(timings.values())
                steps += len(next(iter(trajs.values())))
                for k, v in timings.items():
                    if parts is not None:
                        parts[k] = parts.get(k, 0.0) + v
            return spent, steps

        s, i = instances[0]  # one step of each first: a method's first call (torch's) is not a step's cost
        run_episodes(inputs, s, i, methods, 0, TrackerParams(), ControllerParams(), steps=1)
        alone: dict[str, float] = {}
        for m in names:
            parts: dict[str, float] = {}
            spent, steps = cpu([m], parts)
            alone[m] = spent / steps
            print(f"follow: {m} alone: {alone[m]:.3f} CPU s/step over {steps} steps ("
                  + ", ".join(f"{k} {v / steps:.3f}" for k, v in parts.items()) + ")", flush=True)
        parts = {}
        spent, steps = cpu(names, parts)
        together, apart = spent / steps, sum(alone.values())
        print(f"follow: {', '.join(names)} side by side: {together:.3f} CPU s per step of all {len(names)} "
              f"({', '.join(f'{k} {v / steps:.3f}' for k, v in parts.items())}); each alone: {apart:.3f} in sum; "
              f"{apart / together:.2f}x", flush=True)
        if "ROPA" in alone:
            one = alone["ROPA"]
            print(f"follow: one control step of ROPA at {SIZE[0]}x{SIZE[1]}, one core: {one:.3f} CPU s "
                  f"(target <= {TARGET_S} s: {'met' if one <= TARGET_S else 'NOT met'})", flush=True)
