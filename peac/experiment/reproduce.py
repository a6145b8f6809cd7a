"""``peac reproduce``: every stage in order, each skipped when its output is up to date.

Stages: synthesize (only when no data is given or found), check, extract, sweep, train,
eval, follow. The sweep runs before training because ``ROPA (CV)`` is trained with its choice
(Scenario I training instances only); follow is closed-loop following, on synthetic data only
(``peac.follow.stage``). Under the output folder (default: the current directory):

    data/synthetic-<preset>/     the synthetic dataset, when one is made
    cache/<name>/                feature cache of dataset <name> (one folder per feature config)
    cache/<name>/stamps/         one stamp per stage (peac.experiment.stamps)
    sweeps/<name>/               the cross-validated grid (Fig. 7) and its choice, sweep.json
    runs/<name>/                 trained models (with a copy of the sweep they were trained from)
    reports/<name>/              the report, with Fig. 7, the adaptation section and follow/ (closed loop)

Data is looked for in this order: ``--data ROOT``; ``OUT/data`` if it is a dataset root;
``$PEAC_DATA`` if it is one; where ``peac fetch`` unpacks the release by default
(``$PEAC_DATA/PEAC`` or the user data dir's ``PEAC``); else the ``preset`` synthetic
dataset is made in ``OUT/data/synthetic-<preset>``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from peac.cache import feature_cache_dir
from peac.check import check_dataset
from peac.config import config_hash
from peac.dataset import read_dataset_info
from peac.errors import PeacError
from peac.extract import extract_dataset
from peac.fetch import default_root
from peac.follow.stage import follow_stage
from peac.index import root_fingerprint
from peac.layout import Layout
from peac.report.names import RESULTS_FILE, SWEEP_CSV, SWEEP_JSON, TABLE1_CSV
from peac.synth import synthesize
from peac.experiment.evaluation import evaluate
from peac.experiment.protocol import load_experiment_config
from peac.experiment.stamps import Stage, content_fingerprint, files_under, run_stage, stat_fingerprint
from peac.experiment.sweep import sweep
from peac.experiment.runs import RUN_FILE
from peac.experiment.train import train

DATA_ENV = "PEAC_DATA"


@dataclass
class ReproduceResult:
    root: Path
    cache: Path
    run: Path
    report: Path
    ran: dict[str, bool] = field(default_factory=dict)      # stage -> ran (False: up to date)
    seconds: dict[str, float] = field(default_factory=dict)
    table: Any = None


def _is_root(path: Path) -> bool:
    return (path / "dataset.toml").is_file()


def find_data(out: Path, data: Path | None, preset: str) -> tuple[Path, bool]:
    """(dataset root, whether it must be synthesized)."""
    if data is not None:
        if not _is_root(Path(data)):
            raise PeacError("not a dataset root (no dataset.toml)", path=data)
        return Path(data), False
    if _is_root(out / "data"):
        return out / "data", False
    env = os.environ.get(DATA_ENV)
    if env and _is_root(Path(env)):
        return Path(env), False
    # where `peac fetch` unpacks the release by default ($PEAC_DATA or the user data dir)
    fetched = default_root()
    if _is_root(fetched):
        return fetched, False
    return out / "data" / f"synthetic-{preset}", True


def _synthetic(root: Path) -> bool:
    return _is_root(root) and read_dataset_info(root).synthetic


def _file_stat(path: Path | None) -> str:
    if path is None:
        return ""
    p = Path(path)
    return stat_fingerprint([p]) if p.is_file() else f"missing:{p}"


@dataclass
class Context:
    """One ``reproduce`` call: its settings and folders, what the stages share."""

    root: Path
    synthesize: bool                      # the dataset is made here (no data was given or found)
    out: Path
    preset: str
    seed: int
    jobs: int
    cfg: dict[str, Any]
    methods: list[str] | None
    yolo_weights: str | Path | None
    progress: bool
    result: ReproduceResult | None = None
    _cache_dir: Path | None = None
    _follow: Stage | None = None

    @property
    def name(self) -> str:
        return self.root.name if self.root.name else "data"

    @property
    def cache_root(self) -> Path:
        return self.out / "cache" / self.name

    @property
    def stamps(self) -> Path:
        return self.cache_root / "stamps"

    @property
    def run_dir(self) -> Path:
        return self.out / "runs" / self.name

    @property
    def report_dir(self) -> Path:
        return self.out / "reports" / self.name

    @property
    def sweep_dir(self) -> Path:
        return self.out / "sweeps" / self.name

    def cache_dir(self) -> Path:
        """The feature config's folder of the cache (resolved once: the config does not change)."""
        if self._cache_dir is None:
            self._cache_dir = Path(feature_cache_dir(self.cache_root.resolve()))
        return self._cache_dir

    def follow(self) -> Stage:
        """The closed-loop stage, which ``peac.follow.stage`` defines."""
        if self._follow is None:
            self._follow = follow_stage(self.run_dir, self.report_dir, self.jobs, self.progress, lambda: run_fp(self))
        return self._follow


# --- fingerprints of what the stages write (None: missing) -------------------------------
def dataset_fp(c: Context) -> str | None:
    return root_fingerprint(c.root, Layout.load()) if _is_root(c.root) else None


def cache_fp(c: Context) -> str | None:
    files = files_under(c.cache_dir(), "scenario*/instance_*.parquet") if c.cache_dir().is_dir() else []
    return stat_fingerprint(files, c.cache_dir()) if files else None


def sweep_fp(c: Context) -> str | None:
    files = [c.sweep_dir / SWEEP_CSV, c.sweep_dir / SWEEP_JSON]
    return content_fingerprint(files, c.sweep_dir) if all(f.is_file() for f in files) else None


def run_fp(c: Context) -> str | None:
    if not (c.run_dir / RUN_FILE).is_file():
        return None
    return content_fingerprint(files_under(c.run_dir / "models") + [c.run_dir / RUN_FILE], c.run_dir)


def report_fp(c: Context) -> str | None:
    files = [c.report_dir / RESULTS_FILE, c.report_dir / TABLE1_CSV]
    return content_fingerprint(files, c.report_dir) if all(f.is_file() for f in files) else None


# --- the stages ---------------------------------------------------------------------------
def run_synthesize(c: Context) -> None:
    synthesize(c.root, preset=c.preset, seed=c.seed, jobs=c.jobs, progress=c.progress)


def run_check(c: Context) -> None:
    report = check_dataset(c.root, progress=c.progress)
    if not report.ok:
        raise PeacError(f"the dataset has {len(report.problems)} problem(s) (run `peac check`); first: {report.problems[0]}",
                        path=c.root)


def run_extract(c: Context) -> None:
    summary = extract_dataset(c.root, c.cache_root, jobs=c.jobs, progress=c.progress)
    if summary.failed:
        first = summary.failed[0]
        raise PeacError(f"{len(summary.failed)} instance(s) failed to extract; first: {first.reason}", path=c.cache_root)


def run_sweep(c: Context) -> None:
    sweep(c.cache_dir(), c.sweep_dir, c.cfg, progress=c.progress)


def run_train(c: Context) -> None:
    train(c.cache_dir(), c.run_dir, c.cfg, methods=c.methods, yolo_weights=c.yolo_weights, progress=c.progress,
          sweep=c.sweep_dir, jobs=c.jobs)


def run_eval(c: Context) -> None:
    c.result.table = evaluate(c.run_dir, c.cache_dir(), c.report_dir, yolo_weights=c.yolo_weights,
                              progress=c.progress, jobs=c.jobs).table


# What each stage's stamp records: a stage is skipped while these and its output are unchanged.
def synthesize_inputs(c: Context) -> dict:
    return {"preset": c.preset, "seed": c.seed, "root": str(c.root.resolve())}


def check_inputs(c: Context) -> dict:
    return {"dataset": dataset_fp(c)}


def extract_inputs(c: Context) -> dict:
    return {"dataset": dataset_fp(c), "cache": c.cache_dir().name}


def sweep_inputs(c: Context) -> dict:
    return {"cache": cache_fp(c), "config": config_hash({k: c.cfg.get(k) for k in ("protocol", "sweep", "methods", "metrics")}, 16)}


def train_inputs(c: Context) -> dict:
    return {"cache": cache_fp(c), "config": config_hash(c.cfg, 16), "methods": sorted(c.methods or []),
            "yolo": _file_stat(c.yolo_weights), "sweep": sweep_fp(c)}


def eval_inputs(c: Context) -> dict:
    return {"cache": cache_fp(c), "run": run_fp(c), "yolo": _file_stat(c.yolo_weights)}


@dataclass(frozen=True)
class StageSpec:
    """One row of ``STAGES``: a stage runs when ``applies``, and is skipped while its stamp's
    ``inputs`` and the fingerprint of its ``output`` match what is there now."""

    name: str
    reads: str
    writes: str
    inputs: Callable[[Context], dict]
    output: Callable[[Context], str | None]
    run: Callable[[Context], None]
    applies: Callable[[Context], bool] = lambda c: True

    def stage(self, c: Context) -> Stage:
        return Stage(self.name, lambda: self.inputs(c), lambda: self.output(c), lambda: self.run(c))


STAGES: tuple[StageSpec, ...] = (
    StageSpec("synthesize", "preset, seed", "data/synthetic-<preset>/", synthesize_inputs, dataset_fp, run_synthesize,
              applies=lambda c: c.synthesize),
    StageSpec("check", "the dataset", "nothing (fails on a problem)", check_inputs, dataset_fp, run_check),
    StageSpec("extract", "the dataset", "cache/<name>/<hash>/", extract_inputs, cache_fp, run_extract),
    StageSpec("sweep", "the cache; protocol, sweep, methods, metrics config", "sweeps/<name>/", sweep_inputs, sweep_fp,
              run_sweep),
    StageSpec("train", "the cache, the config, the sweep, YOLO weights", "runs/<name>/", train_inputs, run_fp, run_train),
    StageSpec("eval", "the cache, the run, YOLO weights", "reports/<name>/", eval_inputs, report_fp, run_eval),
    # closed-loop following re-renders the synthetic scenes: synthetic data only
    StageSpec("follow", "the run (its stamp: peac.follow.stage)", "reports/<name>/follow/",
              lambda c: c.follow().inputs(), lambda c: c.follow().outputs(), lambda c: c.follow().run(),
              applies=lambda c: c.synthesize or _synthetic(c.root)),
)
STAGE_NAMES = tuple(spec.name for spec in STAGES)


def reproduce(
    out: str | Path = ".",
    data: str | Path | None = None,
    preset: str = "small",
    jobs: int = 1,
    cfg: dict[str, Any] | None = None,
    methods: list[str] | None = None,
    yolo_weights: str | Path | None = None,
    seed: int = 0,
    progress: bool = True,
    log: Callable[[str], None] = lambda _msg: None,
) -> ReproduceResult:
    """Run every stage of ``STAGES`` that applies, in order, each skipped when up to date."""
    cfg = cfg if cfg is not None else load_experiment_config()
    out = Path(out)
    root, synthesize_it = find_data(out, Path(data) if data is not None else None, preset)
    c = Context(root=root, synthesize=synthesize_it, out=out, preset=preset, seed=seed, jobs=jobs, cfg=cfg,
                methods=methods, yolo_weights=yolo_weights, progress=progress)
    result = c.result = ReproduceResult(root=root, cache=c.cache_root, run=c.run_dir, report=c.report_dir)
    stages = [spec.stage(c) for spec in STAGES if spec.applies(c)]
    for stage in stages:
        log(f"stage {stage.name} ...")
        start = time.perf_counter()
        result.ran[stage.name] = run_stage(stage, c.stamps)
        result.seconds[stage.name] = time.perf_counter() - start
        log(f"stage {stage.name}: {'done' if result.ran[stage.name] else 'up to date, skipped'} ({result.seconds[stage.name]:.1f} s)")
    if result.table is None and (c.report_dir / TABLE1_CSV).is_file():
        result.table = pd.read_csv(c.report_dir / TABLE1_CSV, keep_default_na=False, na_values=[""])
    return result
