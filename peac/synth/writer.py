"""Writing a synthetic dataset root: per instance, in parallel, resumable, deterministic.

Each instance is rendered into a hidden temporary folder beside its final place and
renamed into place when complete (``peac.instance_writer``), so a folder with an instance's
final name is always whole; an interrupted run resumes with the instances not yet written. Every instance
draws from its own random stream, seeded by (seed, scenario, instance), so the bytes
do not depend on the number of processes or the order they finish in.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import queue
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from peac.atomic import write_json
from peac.dataset import DatasetInfo, dataset_toml, read_dataset_info, write_dataset_info
from peac.errors import PeacError
from peac.instance_writer import InstanceFolderWriter, opencv_png, remove_dead_stagings, staged_instance
from peac.layout import Layout
from peac.progress import progress_bar
from peac.synth.camera import intrinsics
from peac.synth.presets import Preset, get_preset
from peac.synth.render import Renderer
from peac.synth.scenes import Scene, build_scene

SYNTH_VERSION = "3"
MARKER = ".peac-synth.json"  # what a partly written root is being synthesized as
TRUTH_FILE = "truth.csv"
TRUTH_HEADER = "frame,distance_m,lateral_m,visible_fraction,person_lux,true_lux,inside"
PNG_LEVEL = 3  # deflate level of the frames
LUX_DECIMALS = 3


@dataclass(frozen=True)
class Job:
    scenario: int
    instance: int
    n_frames: int


def instance_rng(seed: int, scenario: int, instance: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(scenario), int(instance)])


def plan(preset: Preset, seed: int) -> list[Job]:
    """Every instance of the preset, with its frame count (the first draw of its own stream)."""
    jobs = []
    for scenario, count in sorted(preset.instances.items()):
        for instance in range(1, count + 1):
            rng = instance_rng(seed, scenario, instance)
            jobs.append(Job(scenario, instance, int(rng.integers(preset.frames[0], preset.frames[1] + 1))))
    return jobs


def instance_scene(preset: Preset, seed: int, scenario: int, instance: int) -> tuple[Scene, np.random.Generator]:
    """The scene of one instance and its random stream, positioned where the frames' noise starts."""
    rng = instance_rng(seed, scenario, instance)
    n_frames = int(rng.integers(preset.frames[0], preset.frames[1] + 1))
    return build_scene(scenario, instance, n_frames, preset.fps, preset.instances[scenario], rng), rng


def render_instance(root: Path, preset: Preset, seed: int, job: Job, on_frame=None) -> Path:
    """Render one instance into a hidden folder, then swap it into place (``staged_instance``)."""
    layout = Layout()
    final = layout.instance_dir(root, job.scenario, job.instance)
    scene, rng = instance_scene(preset, seed, job.scenario, job.instance)
    n_frames = len(scene.traj.t)
    assert n_frames == job.n_frames
    camera = intrinsics(preset.width, preset.height)
    renderer = Renderer(scene, camera)
    with staged_instance(final, layout, tables=(TRUTH_FILE,)) as stage:  # the instance appears whole or not at all
        files = InstanceFiles(stage, preset.fps, layout)
        for k in range(n_frames):
            files.add(k, renderer.frame(k, rng))
            if on_frame is not None:
                on_frame()
        files.finish(dict(scene.meta, frames=n_frames, fps=preset.fps, preset=preset.name, seed=int(seed)))
    return final


class InstanceFiles:
    """A rendered instance's files in the folder being built (``staged_instance``): the frames,
    lux and boxes through ``InstanceFolderWriter``, and the renderer's ground truth as
    ``truth.csv`` (``finish``)."""

    def __init__(self, folder: Path, fps: float, layout: Layout | None = None):
        self.fps = float(fps)
        self.writer = InstanceFolderWriter(folder, layout, opencv_png(PNG_LEVEL), LUX_DECIMALS)
        self.lux: list[float] = []
        self.boxes: dict[int, tuple[int, int, int, int]] = {}
        self.truth_rows = [TRUTH_HEADER]

    def add(self, k: int, f) -> None:
        """Frame ``k`` (a ``peac.synth.render.Frame``), the next one."""
        if self.writer.add(f.color, f.depth) != k:
            raise ValueError(f"frame {k} is not the next frame ({self.writer.frames - 1})")
        self.lux.append(f.lux)
        if f.box is not None:
            self.boxes[k] = f.box
        t = f.truth
        self.truth_rows.append(
            f"{k},{t['distance_m']:.3f},{t['lateral_m']:.3f},{t['visible_fraction']:.4f},"
            f"{t['person_lux']:.3f},{t['true_lux']:.3f},{int(t['inside'])}"
        )

    def finish(self, meta: dict) -> None:
        """The tables and ``meta.json``."""
        times = [k / self.fps for k in range(len(self.lux))]
        self.writer.finish(times, self.lux, self.boxes, meta, {TRUTH_FILE: "\n".join(self.truth_rows) + "\n"})



def _check_root(root: Path, preset: Preset, seed: int) -> None:
    """Refuse a root that holds something else than this preset and seed."""
    want = {"preset": preset.name, "seed": int(seed), "synth_version": SYNTH_VERSION}
    marker = root / MARKER
    if marker.is_file():
        try:
            have = json.loads(marker.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise PeacError("unreadable synthesis marker; delete the folder to start over", path=marker) from None
        _compare(have, want, marker)
        return
    if dataset_toml(root).is_file():
        info = read_dataset_info(root)
        if not info.synthetic:
            raise PeacError("holds a recorded dataset; synthesize into another folder", path=dataset_toml(root))
        _compare({k: info.extra.get(k) for k in want}, want, dataset_toml(root))
        return
    if root.exists() and any(root.iterdir()):
        raise PeacError("folder is not empty and is not a synthetic PEAC dataset; choose an empty folder", path=root)


def _compare(have: dict, want: dict, path: Path) -> None:
    diff = [f"{k} {have.get(k)!r} (asked for {want[k]!r})" for k in want if have.get(k) != want[k]]
    if diff:
        raise PeacError(f"already holds a synthetic dataset with {', '.join(diff)}; use another folder or the same settings", path=path)


def synthesize(out: Path, preset: str = "small", seed: int = 0, jobs: int = 1, progress: bool = True) -> Path:
    """Write a complete synthetic PEAC root at ``out`` (resuming a partial one); returns ``out``."""
    p = get_preset(preset)
    root = Path(out)
    if jobs < 1:
        raise PeacError(f"--jobs must be at least 1, not {jobs}")
    if seed < 0:  # numpy's generators take no negative seed
        raise PeacError(f"--seed must be 0 or more, not {seed}")
    if root.exists() and not root.is_dir():
        raise PeacError("exists and is not a folder", path=root)
    _check_root(root, p, seed)
    layout = Layout()
    todo = [j for j in plan(p, seed) if not layout.instance_dir(root, j.scenario, j.instance).is_dir()]
    if not todo and dataset_toml(root).is_file():
        return root  # complete already: nothing to do
    root.mkdir(parents=True, exist_ok=True)
    if not (root / MARKER).is_file():
        write_json(root / MARKER, {"preset": p.name, "seed": int(seed), "synth_version": SYNTH_VERSION})
    for s in p.instances:
        remove_dead_stagings(layout.scenario_dir(root, s))  # a dead run's, never a running one's
    total = sum(j.n_frames for j in todo)
    with progress_bar(progress and total > 0, f"synth {p.name}", total, unit="frames") as bar:
        if jobs == 1 or len(todo) <= 1:
            for job in todo:
                render_instance(root, p, seed, job, on_frame=lambda: bar.advance(1))
        else:
            _run_parallel(root, p, seed, todo, jobs, bar)
    info = DatasetInfo(
        name="PEAC-synthetic",
        version=SYNTH_VERSION,
        source="synthetic",
        fps=p.fps,
        camera=intrinsics(p.width, p.height),
        extra={"preset": p.name, "seed": int(seed), "synth_version": SYNTH_VERSION},
    )
    write_dataset_info(root, info)
    return root


_progress_queue = None


def _init_worker(q) -> None:
    global _progress_queue
    _progress_queue = q
    cv2.setNumThreads(1)


def _worker(root: Path, preset: Preset, seed: int, job: Job) -> Job:
    render_instance(root, preset, seed, job, on_frame=lambda: _progress_queue.put(1))
    return job


def _run_parallel(root: Path, p: Preset, seed: int, todo: list[Job], jobs: int, bar) -> None:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)), mp_context=ctx, initializer=_init_worker, initargs=(q,)) as pool:
        pending = {pool.submit(_worker, root, p, seed, job) for job in sorted(todo, key=lambda j: -j.n_frames)}
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(q, bar)
                for fut in done:
                    fut.result()  # re-raise a worker's error here
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
        _drain(q, bar)


def _drain(q, bar) -> None:
    n = 0
    try:
        while True:
            q.get_nowait()
            n += 1
    except queue.Empty:
        pass
    if n:
        bar.advance(n)
