"""``peac train``: fit the selected methods on the Scenario I training split.

RUN/ receives
- ``models/<NAME>/``: each trained method (``Method.save``);
- ``run.json``: what eval needs and checks: the feature config hash and modality layout
  trained on, the split, the number of training frames and rows, and per method whether it
  was trained or why not;
- ``config.json``: the exact experiment config used (defaults, file and ``--set`` merged);
- ``training_log.json``: per method the solver's figures (objective per iteration,
  iterations) and the wall time; the only file of a run with timings in it;
- ``sweep/``: with ``--sweep``, a copy of the sweep whose choice ``ROPA (CV)`` was trained
  with (``fig7_sweep*.csv``, ``sweep.json``), so eval can report Fig. 7 and the chosen values
  (a sweep given from RUN/sweep itself is read where it is).

RUN/ is built beside the previous run and swapped in whole (``peac.atomic.staged_folder``),
under a lock beside it (``.RUN.lock``, while it runs): an interrupted retrain leaves the previous run
complete, and two trains into one folder cannot mix. Only the files the previous train wrote
(its run.json's ``files``) are replaced or dropped; anything else in RUN/ is carried over.
"""

from __future__ import annotations

import concurrent.futures as cf
import fnmatch
import json
import multiprocessing as mp
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from peac.atomic import atomic_open, read_json, staged_folder, swappable, write_json
from peac.baselines.registry import get_method, load_methods
from peac.cache.naming import check_feature_config
from peac.errors import PeacError
from peac.lock import exclusive
from peac.lux import context_missing
from peac.names import plain_component
from peac.report.names import SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON
from peac.experiment.data import MethodInputs, TrainingSet, load_training_set
from peac.progress import progress_bar
from peac.workers import core_slots, one_core_worker
from peac.experiment.protocol import Protocol, method_params
from peac.experiment.runs import CONFIG_FILE, LOG_FILE, MODELS_DIR, RUN_FILE, RUN_FORMAT, SWEEP_DIR, YOLO_PARAM
from peac.experiment.sweep import SWEEP_FORMAT
from ropa.statistics import GramCache

CV_METHOD = "ROPA (CV)"


@dataclass
class TrainResult:
    run_dir: Path
    trained: list[str] = field(default_factory=list)
    not_run: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    train_frames: int = 0
    train_rows: int = 0


def choose_methods(names: Iterable[str] | None) -> list[str]:
    """The registry names asked for (all registered ones by default), in Table-1 order."""
    registry = list(load_methods())
    if not names:
        return [plain_component(n, "registered method name", "the method registry") for n in registry]  # RUN/models/<name>/
    asked = []
    for n in names:
        for part in str(n).split(","):
            if part.strip():
                plain_component(part.strip(), "method name", "--methods")  # it names RUN/models/<name>/
                get_method(part.strip())  # an unknown name is a PeacError listing the known ones
                asked.append(part.strip())
    if not asked:  # `--methods ''`: a run of nothing would only fail later, in eval
        raise PeacError(f"--methods names no method; known: {', '.join(registry)}")
    return [n for n in registry if n in asked]


def params_for(cfg: dict[str, Any], name: str, yolo_weights: str | Path | None) -> dict[str, Any]:
    """``[methods.NAME]`` plus, for a method that takes ``weights``, the ``--yolo-weights`` file."""
    params = method_params(cfg, name)
    if yolo_weights is not None and YOLO_PARAM in get_method(name).defaults:
        params[YOLO_PARAM] = str(Path(yolo_weights).resolve())
    return params


def train(
    cache: str | Path,
    out: str | Path,
    cfg: dict[str, Any],
    methods: Iterable[str] | None = None,
    feature_config_path: str | Path | None = None,
    yolo_weights: str | Path | None = None,
    progress: bool = True,
    sweep: str | Path | None = None,
    jobs: int = 1,
) -> TrainResult:
    """Train ``methods`` (default: every registered one) and write RUN/ as described above.

    ``sweep`` is a folder written by ``peac sweep`` (or its ``sweep.json``): ``ROPA (CV)`` is
    trained with the values it chose; without it that row is not run. ``jobs`` > 1 trains
    that many methods at once, each in a process on one core (``peac.workers``), the
    costliest first (``Method.train_cost``); every method is fitted alone on the same rows
    either way, and no method's model depends on its thread count, so the models are the
    same files.
    """
    if jobs < 1:
        raise PeacError(f"--jobs must be at least 1, not {jobs}")
    protocol = Protocol.from_config(cfg)
    training = TrainingSet.open(cache, protocol, feature_config_path)
    names = choose_methods(methods)
    run_dir = Path(out)

    swappable(run_dir)  # `--out .` and the like are refused before any work
    with exclusive(run_dir, "`peac train`", beside=True, option="--out"):
        previous = written_before(run_dir)
        # the new run is built beside the old one and swapped in whole: until then RUN/ is the
        # previous complete run, and files train did not write are carried over, never deleted
        with staged_folder(run_dir, owned=lambda rel: rel in previous or rel in RUN_OWNED) as stage:
            result = _train_into(Path(stage), run_dir, previous, training, protocol, names, cfg, yolo_weights,
                                 progress, sweep, jobs)
    result.run_dir = run_dir
    return result


# The files of RUN/ that train always writes (besides those a run.json lists under "files").
RUN_OWNED = (RUN_FILE, CONFIG_FILE, LOG_FILE)
# What a run written before runs listed their files owned: each method's saved files, the sweep's copy.
_LEGACY_OWNED = (f"{MODELS_DIR}/*/method.json", f"{MODELS_DIR}/*/arrays.npz", f"{MODELS_DIR}/*/ropa.npz",
                 f"{SWEEP_DIR}/{SWEEP_CSV}", f"{SWEEP_DIR}/{SWEEP_FOLDS_CSV}", f"{SWEEP_DIR}/{SWEEP_JSON}")


def written_before(run_dir: Path) -> set[str]:
    """The files of RUN/ an earlier ``peac train`` wrote (its run.json lists them), which this one
    replaces or drops; anything else in RUN/ is someone else's."""
    try:
        info = json.loads((run_dir / RUN_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()  # no run here (yet): nothing in the folder is train's
    files = info.get("files") if isinstance(info, dict) else None
    if isinstance(files, list) and all(isinstance(f, str) for f in files):
        return set(files)
    # a run from before runs listed their files: what train always wrote there
    return {p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*")
            if not p.is_symlink() and p.is_file()
            and any(fnmatch.fnmatchcase(p.relative_to(run_dir).as_posix(), pat) for pat in _LEGACY_OWNED)}


def _train_into(stage: Path, run_dir: Path, previous: set[str], training: TrainingSet, protocol, names, cfg, yolo_weights,
                progress, sweep, jobs) -> TrainResult:
    # run.json records the key columns only; the features are read where they are fitted
    features, cache_dir, split, n_frames = training.keys, training.cache_dir, training.split, training.frames

    choice = read_sweep_choice(sweep, features.config_hash, protocol) if sweep is not None else None
    dark = training.without_lux

    carried = _inodes(stage)
    models = stage / MODELS_DIR
    _keep_sweep(choice, stage / SWEEP_DIR, run_dir / SWEEP_DIR, previous)
    result = TrainResult(run_dir=run_dir, train_frames=n_frames, train_rows=int(len(features.y)))
    status: dict[str, dict[str, Any]] = {}
    logs: dict[str, Any] = {}
    todo: dict[str, dict[str, Any]] = {}
    for name in names:
        cls = get_method(name)
        params = params_for(cfg, name, yolo_weights)
        if name == CV_METHOD and choice is not None:
            params.update(choice["params"])
        method = cls(**params)
        reason = cls.availability({**cls.defaults, **params})
        if not reason and cls.needs_lux and dark:
            reason = f"{context_missing(dark)} (training), which it needs"
        if reason:
            result.not_run[name] = reason
            status[name] = {"status": "not run", "reason": reason, "display_name": method.display_name}
        else:
            todo[name] = params
            status[name] = {"status": "trained", "reason": "", "display_name": method.display_name}
    # X^T X of the training rows, computed by the first fit that needs it, read by the others:
    # in memory within a process, and as a file in a folder of this train's for other processes
    with progress_bar(progress, "training", total=len(todo)) as bar, \
            tempfile.TemporaryDirectory(prefix="peac-statistics-") as shared:
        if jobs == 1 or len(todo) <= 1:
            rows = training.rows() if todo else None
            inputs = MethodInputs(cache_root=Path(cache_dir).parent, statistics=GramCache(shared))
            sharing = [n for n in todo if get_method(n).shares_gram]
            for name, params in todo.items():
                bar.describe(f"training {name}")
                logs[name] = fit_and_save(name, params, str(models / name), rows, inputs)
                if sharing and name == sharing[-1]:
                    inputs.statistics = GramCache(shared)  # the group is done: the (d, d) matrix leaves memory
                bar.advance()
        else:
            # the methods that share X^T X in one task; the costliest task first, so the longest
            # does not start last (stable: Table-1 order otherwise)
            order = sorted(share_groups(todo), key=lambda g: -sum(float(get_method(n).train_cost) for n in g))
            ctx = mp.get_context("spawn")  # a clean interpreter per worker: no inherited threads or locks
            workers = min(jobs, len(order))
            loader = (core_slots(ctx, workers), os.getpid(), str(cache_dir), [tuple(x) for x in split.train],
                      protocol.train_frames, shared)
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_trainer,
                                        initargs=loader) as pool:
                futures = {pool.submit(fit_group, [(n, todo[n], str(models / n)) for n in group]): group
                           for group in order}
                bar.describe(f"training {len(todo)} methods, {workers} at a time")
                try:
                    for fut in cf.as_completed(futures):
                        logs.update(fut.result())
                        bar.advance(len(futures[fut]))
                except BaseException:
                    pool.shutdown(wait=False, cancel_futures=True)  # a failed fit stops the rest from starting
                    raise
    for name in todo:
        result.trained.append(name)
        result.seconds[name] = logs[name]["seconds"]
    logs = {name: logs[name] for name in todo}

    write_json(stage / CONFIG_FILE, cfg)
    write_json(stage / LOG_FILE, {"methods": logs})
    written = sorted({rel for rel, ino in _inodes(stage).items() if carried.get(rel) != ino} | set(RUN_OWNED))
    origin = features.provenance
    write_json(stage / RUN_FILE, {
        "format": RUN_FORMAT,
        "feature_config_hash": features.config_hash,
        "modalities": [list(m) for m in origin.modalities],
        "cache_dir": str(Path(cache_dir).resolve()),
        "dataset_root": str(origin.dataset_root or ""),
        "source": origin.dataset_source,
        "split": split.as_dict(),
        "train_frames": n_frames,
        "train_rows": int(len(features.y)),
        "methods": status,
        "method_order": names,  # JSON keys are sorted; this keeps Table-1 order
        "yolo_weights": str(Path(yolo_weights).resolve()) if yolo_weights else "",
        "sweep": None if choice is None else {k: choice[k] for k in ("method", "chosen", "frame_accuracy", "folds")},
        "files": written,  # what this train wrote, so the next one replaces these and nothing else
    })
    return result


_WORKER: dict[str, Any] = {}  # a training worker's rows, loaded once by _init_trainer


def _init_trainer(slots, parent_pid: int, cache_dir: str, instances: list, train_frames: int, shared: str) -> None:
    one_core_worker(slots, parent_pid)
    features = load_training_set(Path(cache_dir), instances, train_frames)
    _WORKER.update(features=features, inputs=MethodInputs(cache_root=Path(cache_dir).parent, statistics=GramCache(shared)))


def share_groups(names: Iterable[str]) -> list[list[str]]:
    """The methods in tasks: those that share X^T X (``Method.shares_gram``) together, so it is
    computed once for them and held in memory; every other method alone (one that reads the
    matrix too, as ROPA+'s refit does, finds it in the run's statistics folder). Table-1 order
    within and across."""
    names = list(names)
    shared = [n for n in names if get_method(n).shares_gram]
    return [shared if shared and n == shared[0] else [n] for n in names if n not in shared[1:]]


def fit_group(group: list[tuple[str, dict[str, Any], str]]) -> dict[str, dict[str, Any]]:
    """``fit_and_save`` for each (name, params, target) in turn in this worker, their X^T X
    computed once (the worker's ``GramCache``, dropped from memory after the group)."""
    try:
        return {name: fit_and_save(name, params, target) for name, params, target in group}
    finally:
        _WORKER["inputs"].statistics = GramCache(_WORKER["inputs"].statistics.folder)


def fit_and_save(name: str, params: dict[str, Any], target: str, features=None, inputs=None) -> dict[str, Any]:
    """Fit method ``name`` with ``params`` on the training rows (a worker's own when not
    given), save it into ``target``; its training log (with the wall time of the fit)."""
    features = features if features is not None else _WORKER["features"]
    inputs = inputs if inputs is not None else _WORKER["inputs"]
    cls = get_method(name)
    method = cls(**params)
    start = time.perf_counter()
    method.fit(inputs(features, cls.consumes))
    seconds = time.perf_counter() - start
    method.save(Path(target))
    return {"seconds": seconds, **_solver_log(method)}


def read_sweep_choice(sweep: str | Path, config_hash: str, protocol: Protocol) -> dict[str, Any]:
    """The choice of a ``peac sweep`` folder (or its sweep.json), checked against this training set."""
    path = Path(sweep)
    path = path / SWEEP_JSON if path.is_dir() else path
    info = read_json(path, "no sweep result here (run `peac sweep` first)", where=path)
    if not isinstance(info, dict) or info.get("format") != SWEEP_FORMAT:
        raise PeacError(f"sweep format {info.get('format') if isinstance(info, dict) else None!r}, "
                        f"this peac reads {SWEEP_FORMAT}", path=path)
    try:
        chosen = {k: float(info["chosen"][k]) for k in ("alpha", "beta", "feature_scale")}
        method, folds, acc = str(info["method"]), int(info["folds"]), float(info["frame_accuracy"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PeacError(f"incomplete sweep result ({exc})", path=path) from None
    if method != "ROPA":
        raise PeacError(f"the sweep searched {method}; {CV_METHOD} needs a sweep of ROPA (sweep.method = 'ROPA')", path=path)
    # a sweep that recorded no feature config is refused too: its choice cannot be trusted here
    check_feature_config(info.get("feature_config_hash", "(none recorded)"), config_hash, "the sweep", "rerun `peac sweep`",
                         verb="ran on", against="this cache is", path=path)
    if int(info.get("train_frames", -1)) != protocol.train_frames:
        raise PeacError(f"the sweep used protocol.train_frames = {info.get('train_frames')}, this training uses "
                        f"{protocol.train_frames}; rerun `peac sweep` with the same protocol", path=path)
    by = f"{folds}-fold CV over Scenario I training instances ({100 * acc:.2f}%)"
    return {"method": method, "chosen": chosen, "frame_accuracy": acc, "folds": folds, "folder": path.parent,
            "params": {**chosen, "chosen_by": by}}


def _keep_sweep(choice: dict[str, Any] | None, target: Path, run_sweep: Path, previous: set[str]) -> None:
    """A copy of the sweep's files in the new run (none without a sweep: an earlier run's is not
    carried over). A sweep given from RUN/sweep itself that train did not write stays as it is."""
    if choice is None:
        return
    here = Path(os.path.realpath(choice["folder"])) == Path(os.path.realpath(run_sweep))
    for name in (SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON):
        src = choice["folder"] / name
        if here and f"{SWEEP_DIR}/{name}" not in previous:
            continue  # the user's own file, carried over into the new run as it is
        if src.is_file():
            with atomic_open(target / name, "wb") as fh:
                fh.write(src.read_bytes())


def _inodes(folder: Path) -> dict[str, int]:
    """Every file under ``folder`` (relative POSIX path) and its inode: what a step wrote is what changed."""
    return {p.relative_to(folder).as_posix(): p.lstat().st_ino for p in folder.rglob("*") if p.is_symlink() or p.is_file()}


def _solver_log(method) -> dict[str, Any]:
    """The method's own log, plus the objective per iteration of a ROPA-based model."""
    log = dict(method.training_log())
    model = getattr(method, "model_", None)
    if model is not None and "objective" not in log and getattr(model, "objective_", None) is not None:
        log["objective"] = [float(v) for v in model.objective_]
    return log
