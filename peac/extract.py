"""The extraction driver: dataset root -> feature cache, one parquet file per instance.

``extract`` plans every instance (index rows, source fingerprints), skips those whose
cache file already records exactly the same inputs, and runs the rest in this process,
in local worker processes (``jobs``) or on a Dask cluster (``scheduler``). Frames stream
through one at a time; each file is written under a temporary name and renamed, so an
interrupted run leaves only complete files and the next run picks up where it stopped.
A bad frame fails its instance only: the summary says why, the other instances finish,
and nothing already cached is touched.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import hashlib
import multiprocessing as mp
import os
import queue as queue_mod
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from peac import png_decode, proposals
from peac.atomic import atomic_path
from peac.cache import (
    SCHEMA_VERSION,
    FeatureFileWriter,
    cache_hash,
    digest_path,
    instance_path,
    iou_threshold,
    load_feature_config,
    read_instance_table,
    read_meta,
    record_dataset_root,
    resolve_feature_config,
    verify_instance_file,
)
from peac.check import check_instance
from peac.dataset import Camera, read_dataset_info
from peac.errors import PeacError
from peac.features import FeatureExtractor
from peac.index import instance_index, read_color, read_depth
from peac.jsonable import jsonable
from peac.layout import Layout
from peac.lock import exclusive
from peac.boxes import box_iou
from peac.context import proposal_context
from peac.proposals import ProposalGenerator, proposal_recall
from peac.progress import progress_bar
from peac.workers import core_slots, one_core_worker
from peac.scheduler import check_scheduler_address, import_distributed

ExtractorFactory = Callable[[dict], Any]


@dataclass
class InstanceResult:
    """What happened to one instance: written, skipped (up to date) or failed (with the reason)."""

    scenario: int
    instance: int
    status: str
    reason: str = ""
    rows: int = 0
    frames: int = 0
    path: str = ""
    recall: dict[str, float | int] = field(default_factory=dict)


@dataclass
class ExtractSummary:
    cache_dir: Path
    config_hash: str
    instances: list[InstanceResult]
    seconds: float = 0.0

    @property
    def failed(self) -> list[InstanceResult]:
        return [r for r in self.instances if r.status == "failed"]

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.instances)

    def frames_written(self) -> int:
        return sum(r.frames for r in self.instances if r.status == "written")

    def table(self) -> pd.DataFrame:
        """One row per instance: status, rows, frames, recall overall / bright / dark, reason."""
        rows = []
        for r in self.instances:
            rec = r.recall or {}
            rows.append(
                {
                    "scenario": r.scenario, "instance": r.instance, "status": r.status, "rows": r.rows, "frames": r.frames,
                    "recall": rec.get("recall_all", np.nan), "recall_bright": rec.get("recall_bright", np.nan),
                    "recall_dark": rec.get("recall_dark", np.nan), "reason": r.reason,
                }
            )
        return pd.DataFrame(rows)

    def recall_by_scenario(self) -> pd.DataFrame:
        """Recall of labelled persons per scenario, overall and in bright and dark frames."""
        rows = []
        for s in sorted({r.scenario for r in self.instances}):
            done = [r.recall for r in self.instances if r.scenario == s and r.recall]
            row: dict[str, Any] = {"scenario": s, "instances": len(done)}
            for part in ("all", "bright", "dark"):
                n = sum(int(rec[f"persons_{part}"]) for rec in done)
                k = sum(int(rec[f"found_{part}"]) for rec in done)
                row[f"persons_{part}"] = n
                row[f"recall_{part}"] = k / n if n else np.nan
            rows.append(row)
        return pd.DataFrame(rows)


@dataclass
class InstanceJob:
    """Everything a worker needs for one instance (picklable, for processes and Dask)."""

    scenario: int
    instance: int
    target: str
    index: pd.DataFrame
    camera: Camera
    feature_config: dict
    meta: dict
    extractor_factory: ExtractorFactory | None = None


# --- planning --------------------------------------------------------------------------------
def _stat(path: Path) -> str:
    try:
        st = os.stat(path)
    except OSError:
        return "missing"
    return f"{st.st_size}:{st.st_mtime_ns}"


def source_fingerprints(root: Path, inst_dir: Path, index: pd.DataFrame, layout: Layout) -> dict[str, str]:
    """Size and modification time of every file the instance's rows come from.

    The tables are listed one by one; the color and depth frames are folded into one
    digest each, so the metadata stays small however long the instance is.
    """
    out = {
        "dataset.toml": _stat(root / "dataset.toml"),
        layout.lux_file: _stat(inst_dir / layout.lux_file),
        layout.boxes_file: _stat(inst_dir / layout.boxes_file),
    }
    for column, name in (("color_path", "color"), ("depth_path", "depth")):
        h = hashlib.sha256()
        for p in index[column]:
            h.update(f"{os.path.relpath(p, inst_dir)}={_stat(Path(p))}\n".encode())
        out[name] = f"{len(index)}:{h.hexdigest()[:24]}"
    return out


def _default_factory(descriptors: dict):
    return FeatureExtractor(descriptors)


def extract_dataset(
    root: str | Path,
    cache_root: str | Path,
    jobs: int = 1,
    scheduler: str | None = None,
    force: bool = False,
    layout: str | Path | Layout | None = None,
    feature_config_path: str | Path | None = None,
    progress: bool = True,
    extractor_factory: ExtractorFactory | None = None,
) -> ExtractSummary:
    """Extract proposals and features of every instance under ``root`` into the cache.

    ``jobs`` worker processes (1: this process) or the Dask cluster at ``scheduler``
    run the instances; ``force`` rebuilds even up-to-date files. ``extractor_factory``
    (descriptors table -> object with ``version``, ``modalities`` and ``compute``) swaps
    in other descriptors; it must be picklable for ``jobs > 1`` and Dask. One run at a
    time writes a cache: a second one on the same ``cache_root`` is refused (``peac.lock``).
    """
    if not Path(root).is_dir():
        raise PeacError("dataset root is not a folder", path=Path(root).resolve())
    if jobs < 1:
        raise PeacError(f"--jobs must be at least 1, not {jobs}", path=Path(root).resolve())
    if scheduler:  # before the lock, which creates the cache folder
        check_scheduler_address(scheduler)
        import_distributed()
    with exclusive(cache_root):
        return _extract(root, cache_root, jobs, scheduler, force, layout, feature_config_path, progress, extractor_factory)


def _extract(root, cache_root, jobs, scheduler, force, layout, feature_config_path, progress, extractor_factory) -> ExtractSummary:
    started = time.perf_counter()
    root = Path(root).resolve()
    layout = layout if isinstance(layout, Layout) else Layout.load(layout)
    info = read_dataset_info(root)
    source = str(feature_config_path or "configs/features.toml")
    raw_config = load_feature_config(feature_config_path)
    factory = extractor_factory or _default_factory
    fx = factory(raw_config["descriptors"])
    feature_config = resolve_feature_config(raw_config, fx, source=source)
    modalities = [(str(n), str(s), int(w)) for n, s, w in fx.modalities]
    chash = cache_hash(feature_config, fx.version)
    cache_dir = Path(cache_root).resolve() / chash

    pairs = [(s, i) for s in layout.scenarios(root) for i in layout.instances(root, s)]
    if not pairs:
        raise PeacError("no scenario or instance folders found (see configs/layout.toml)", path=root)
    common = {
        "cache_schema": SCHEMA_VERSION,
        "config_hash": chash,
        "feature_config": feature_config,
        "modalities": [list(m) for m in modalities],
        "dims": {n: w for n, _, w in modalities},
        "extractor_version": str(fx.version),
        "proposals_version": proposals.VERSION,
        "dataset_source": info.source,
        "dataset_name": info.name,
        "dataset_version": info.version,
        "camera": asdict(info.camera),
        "layout": {k: v for k, v in sorted(vars(layout).items()) if k != "source"},
    }
    results: dict[tuple[int, int], InstanceResult] = {}
    todo: list[InstanceJob] = []
    thr = iou_threshold(feature_config)
    for s, i in pairs:
        target = instance_path(cache_dir, s, i)
        try:
            index = instance_index(root, s, i, layout)
        except PeacError as exc:
            results[(s, i)] = InstanceResult(s, i, "failed", str(exc))
            continue
        inst_dir = layout.instance_dir(root, s, i)
        meta = dict(common, scenario=s, instance=i, frames=len(index), sources=source_fingerprints(root, inst_dir, index, layout))
        meta = jsonable(meta)  # as it reads back from the file (tuples become lists), for comparison
        if not force and target.is_file() and _meta_or_none(target) == meta and _intact(target, s, i):
            results[(s, i)] = _skipped(s, i, target, len(index), thr)
            continue
        refused = _validation_problem(root, s, i, layout, info.camera)
        if refused:
            results[(s, i)] = InstanceResult(s, i, "failed", refused, frames=len(index))
            continue
        todo.append(InstanceJob(s, i, str(target), index, info.camera, feature_config, meta, extractor_factory))

    total = sum(len(j.index) for j in todo)
    with progress_bar(progress and total > 0, "extract", total, unit="frames") as bar:
        advance = bar.advance
        if not todo:
            done: list[InstanceResult] = []
        elif scheduler:
            done = _run_dask(todo, scheduler, advance)
        elif jobs == 1 or len(todo) == 1:
            done = [run_job(j, advance) for j in todo]
        else:
            done = _run_processes(todo, jobs, advance)
    for r in done:
        results[(r.scenario, r.instance)] = r
    record_dataset_root(cache_dir, root)
    ordered = [results[p] for p in pairs]
    return ExtractSummary(cache_dir=cache_dir, config_hash=chash, instances=ordered, seconds=time.perf_counter() - started)


def _validation_problem(root: Path, s: int, i: int, layout: Layout, camera: Camera) -> str:
    """What ``peac check`` finds wrong with one instance (its first problem), or ""; one
    validation for both commands, so extract never accepts what check refuses."""
    problems = check_instance(root, s, i, layout, camera=camera).problems
    if not problems:
        return ""
    more = f" (and {len(problems) - 1} more problem(s): `peac check` lists them)" if len(problems) > 1 else ""
    return f"{problems[0]}{more}"


def _meta_or_none(path: Path):
    try:
        return read_meta(path)
    except PeacError:
        return None


def _intact(target: Path, s: int, i: int) -> bool:
    """An up-to-date file is trusted only when its bytes match its digest and it holds this
    instance: a damaged or copied one is rebuilt."""
    try:
        verify_instance_file(target, s, i)
    except PeacError:
        return False
    return True


def _skipped(s: int, i: int, target: Path, frames: int, thr: float) -> InstanceResult:
    keys = read_instance_table(target, ["frame", "iou", "has_person", "lux_norm"]).to_pandas()
    return InstanceResult(s, i, "skipped", "up to date", rows=len(keys), frames=frames, path=str(target), recall=proposal_recall(keys, thr))


# --- one instance ------------------------------------------------------------------------------
_EXTRACTORS: dict[str, Any] = {}


def _extractor_for(job: InstanceJob):
    """One extractor per process and config (building the filter banks once)."""
    key = job.meta["config_hash"]
    if key not in _EXTRACTORS:
        factory = job.extractor_factory or _default_factory
        _EXTRACTORS[key] = factory(job.feature_config["descriptors"])
    return _EXTRACTORS[key]


def _read_frame(row, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    # each is checked against the camera's size before it is decoded
    return read_color(row.color_path, camera), read_depth(row.depth_path, camera)


def frame_rows(job: InstanceJob, row, boxes: np.ndarray, thr: float) -> dict[str, np.ndarray]:
    """The key columns of one frame's proposals."""
    k = len(boxes)
    if row.has_box:
        iou = box_iou(boxes, (row.box_x, row.box_y, row.box_w, row.box_h)).astype(np.float32)
    else:
        iou = np.zeros(k, np.float32)
    return {
        "scenario": np.full(k, job.scenario, np.int64),
        "instance": np.full(k, job.instance, np.int64),
        "frame": np.full(k, int(row.frame), np.int64),
        "proposal": np.arange(k, dtype=np.int64),
        "timestamp_s": np.full(k, float(row.timestamp_s)),
        "x": boxes[:, 0], "y": boxes[:, 1], "w": boxes[:, 2], "h": boxes[:, 3],
        "iou": iou,
        "label": (iou >= thr).astype(np.int8),
        "has_person": np.full(k, bool(row.has_box)),
        "lux": np.full(k, float(row.lux)),
        "lux_norm": np.full(k, float(row.lux_norm)),
    }


def _check_features(feats: dict, modalities, k: int, row) -> dict[str, np.ndarray]:
    out = {}
    for name, _, width in modalities:
        block = feats.get(name)
        if block is None or np.shape(block) != (k, width):
            raise PeacError(f"descriptor {name} gave shape {np.shape(block)}, expected {(k, width)}", path=row.color_path)
        block = np.asarray(block, dtype=np.float32)
        if not np.isfinite(block).all():
            raise PeacError(f"descriptor {name} gave NaN or inf values", path=row.color_path)
        out[name] = block
    return out


def run_job(job: InstanceJob, report: Callable[[int], None] | None = None) -> InstanceResult:
    """Extract one instance into its cache file; a bad input fails this instance only."""
    target = Path(job.target)
    thr = iou_threshold(job.feature_config)
    try:
        fx = _extractor_for(job)
        gen = ProposalGenerator(job.feature_config["proposals"], job.camera)
        modalities = [(str(n), str(s), int(w)) for n, s, w in fx.modalities]
        if 2 * len(job.index) >= png_decode.WARM_UP:  # images enough to pay for the fast decoder's load at once
            png_decode.warm_up()
        _remove_stale_temporaries(target)
        recall_keys = []
        with atomic_path(target) as tmp:
            with FeatureFileWriter(tmp, modalities, job.meta, target=target) as writer:
                for row in job.index.itertuples(index=False):
                    color, depth = _read_frame(row, job.camera)
                    boxes = gen(color, depth)
                    try:
                        computed = fx.compute(color, depth, boxes, job.camera)
                    except PeacError as exc:  # name the frame the descriptors refused
                        raise PeacError(f"frame {int(row.frame)}: {exc}", path=row.color_path) from None
                    feats = _check_features(computed, modalities, len(boxes), row)
                    keys = frame_rows(job, row, boxes, thr) | proposal_context(color, depth, boxes)
                    writer.write(keys, feats)
                    recall_keys.append({c: keys[c][:1] for c in ("frame", "has_person", "lux_norm")} | {"iou": keys["iou"].max(initial=0)[None]})
                    if report is not None:
                        report(1)
            rows = writer.rows
    except PeacError as exc:
        return InstanceResult(job.scenario, job.instance, "failed", str(exc), frames=len(job.index))
    keys = pd.DataFrame({c: np.concatenate([k[c] for k in recall_keys]) for c in ("frame", "iou", "has_person", "lux_norm")}) if recall_keys else pd.DataFrame(columns=["frame", "iou", "has_person", "lux_norm"])
    return InstanceResult(
        job.scenario, job.instance, "written", rows=rows, frames=len(job.index), path=str(target), recall=proposal_recall(keys, thr)
    )


def _remove_stale_temporaries(target: Path) -> None:
    """Temporary files a killed run left beside ``target`` (never complete, never read)."""
    if target.parent.is_dir():
        for stale in [*target.parent.glob(f".{target.name}.*.tmp"), *target.parent.glob(f".{digest_path(target).name}.*.tmp")]:
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()


# --- local processes ----------------------------------------------------------------------------
_QUEUE = None


def _init_worker(q, slots=None, parent_pid=None) -> None:
    global _QUEUE
    one_core_worker(slots, parent_pid)
    _QUEUE = q


class _Throttled:
    """Sends frame counts at most every ``every`` seconds (and at the end)."""

    def __init__(self, send: Callable[[int], None], every: float = 0.2):
        self.send, self.every, self.pending, self.last = send, every, 0, time.monotonic()

    def __call__(self, n: int) -> None:
        self.pending += n
        now = time.monotonic()
        if now - self.last >= self.every:
            self.flush()
            self.last = now

    def flush(self) -> None:
        if self.pending:
            self.send(self.pending)
            self.pending = 0


def _process_task(job: InstanceJob) -> InstanceResult:
    report = _Throttled(_QUEUE.put) if _QUEUE is not None else None
    try:
        return run_job(job, report)
    finally:
        if report is not None:
            report.flush()


def _run_processes(todo: list[InstanceJob], jobs: int, advance) -> list[InstanceResult]:
    ctx = mp.get_context("spawn")  # a clean interpreter per worker: no inherited threads or locks
    q = ctx.Queue()
    order = sorted(todo, key=lambda j: -len(j.index))  # longest first: shorter makespan
    results = []
    workers = min(jobs, len(todo))
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                initargs=(q, core_slots(ctx, workers), os.getpid())) as pool:
        pending = {pool.submit(_process_task, j) for j in order}
        while pending:
            finished, pending = cf.wait(pending, timeout=0.1)
            _drain(q, advance)
            results += [f.result() for f in finished]
    _drain(q, advance)
    return results


def _drain(q, advance) -> None:
    while True:
        try:
            advance(q.get_nowait())
        except queue_mod.Empty:
            return


# --- Dask ----------------------------------------------------------------------------------------
def _dask_task(job: InstanceJob, queue_name: str) -> InstanceResult:
    from distributed import Queue

    q = Queue(queue_name)
    report = _Throttled(q.put, every=0.5)
    try:
        return run_job(job, report)
    finally:
        report.flush()


def _run_dask(todo: list[InstanceJob], scheduler: str, advance) -> list[InstanceResult]:
    distributed = import_distributed()
    try:
        client = distributed.Client(scheduler, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise PeacError(f"cannot reach the Dask scheduler ({exc})", path=scheduler) from None
    try:
        name = f"peac-extract-{uuid.uuid4().hex}"
        q = distributed.Queue(name, client=client)
        order = sorted(todo, key=lambda j: -len(j.index))
        futures = [client.submit(_dask_task, j, name, pure=False, key=f"peac-extract-{j.scenario}-{j.instance}-{uuid.uuid4().hex[:8]}") for j in order]
        while not all(f.done() for f in futures):
            for n in q.get(batch=True):
                advance(n)
            time.sleep(0.1)
        for n in q.get(batch=True):
            advance(n)
        return client.gather(futures)
    finally:
        client.close()
