"""``peac reproduce``: every stage in order, each skipped when its output is up to date.

Stages: synthesize (only when no data is given or found), check, extract, sweep, train,
eval, follow. The sweep runs before training because ``ROPA (CV)`` is trained with its choice
(Scenario I training instances only); follow is closed-loop following, on synthetic data only
(``peac.follow.report``). Under the output folder (default: the current directory):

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

from peac.config import config_hash
from peac.fetch import default_root
from peac.errors import PeacError
from peac.report.names import RESULTS_FILE, SWEEP_CSV, SWEEP_JSON, TABLE1_CSV
from peac.experiment.stamps import Stage, content_fingerprint, files_under, run_stage, stat_fingerprint
from peac.experiment.train import RUN_FILE

DATA_ENV = "PEAC_DATA"
STAGES = ("synthesize", "check", "extract", "sweep", "train", "eval", "follow")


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
    from peac.dataset import read_dataset_info

    return _is_root(root) and read_dataset_info(root).synthetic


def _file_stat(path: Path | None) -> str:
    if path is None:
        return ""
    p = Path(path)
    return stat_fingerprint([p]) if p.is_file() else f"missing:{p}"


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
    from peac.experiment.protocol import load_experiment_config

    cfg = cfg if cfg is not None else load_experiment_config()
    out = Path(out)
    root, synthesize_it = find_data(out, Path(data) if data is not None else None, preset)
    name = root.name if root.name else "data"
    cache_root = out / "cache" / name
    stamps = cache_root / "stamps"
    run_dir, report_dir = out / "runs" / name, out / "reports" / name
    sweep_dir = out / "sweeps" / name
    result = ReproduceResult(root=root, cache=cache_root, run=run_dir, report=report_dir)
    state: dict[str, Any] = {}

    def dataset_fp() -> str:
        from peac.index import root_fingerprint
        from peac.layout import Layout

        return root_fingerprint(root, Layout.load()) if _is_root(root) else None

    def cache_dir() -> Path:
        from peac.cache import feature_cache_dir

        if "cache_dir" not in state:
            state["cache_dir"] = Path(feature_cache_dir(cache_root.resolve()))
        return state["cache_dir"]

    def cache_fp() -> str | None:
        files = files_under(cache_dir(), "scenario*/instance_*.parquet") if cache_dir().is_dir() else []
        return stat_fingerprint(files, cache_dir()) if files else None

    def run_fp() -> str | None:
        return content_fingerprint(files_under(run_dir / "models") + [run_dir / RUN_FILE], run_dir) if (run_dir / RUN_FILE).is_file() else None

    def report_fp() -> str | None:
        files = [report_dir / RESULTS_FILE, report_dir / TABLE1_CSV]
        return content_fingerprint(files, report_dir) if all(f.is_file() for f in files) else None

    def sweep_fp() -> str | None:
        files = [sweep_dir / SWEEP_CSV, sweep_dir / SWEEP_JSON]
        return content_fingerprint(files, sweep_dir) if all(f.is_file() for f in files) else None

    def do_synth():
        from peac.synth import synthesize

        synthesize(root, preset=preset, seed=seed, jobs=jobs, progress=progress)

    def do_check():
        from peac.check import check_dataset

        report = check_dataset(root, progress=progress)
        if not report.ok:
            raise PeacError(f"the dataset has {len(report.problems)} problem(s) (run `peac check`); first: {report.problems[0]}",
                            path=root)

    def do_extract():
        from peac.extract import extract_dataset

        summary = extract_dataset(root, cache_root, jobs=jobs, progress=progress)
        if summary.failed:
            first = summary.failed[0]
            raise PeacError(f"{len(summary.failed)} instance(s) failed to extract; first: {first.reason}", path=cache_root)

    def do_train():
        from peac.experiment.train import train

        train(cache_dir(), run_dir, cfg, methods=methods, yolo_weights=yolo_weights, progress=progress, sweep=sweep_dir)

    def do_eval():
        from peac.experiment.evaluation import evaluate

        result.table = evaluate(run_dir, cache_dir(), report_dir, yolo_weights=yolo_weights, progress=progress).table

    def do_sweep():
        from peac.experiment.sweep import sweep

        sweep(cache_dir(), sweep_dir, cfg, progress=progress)

    experiment = config_hash(cfg, 16)
    stages = []
    if synthesize_it:
        stages.append(Stage("synthesize", lambda: {"preset": preset, "seed": seed, "root": str(root.resolve())},
                            dataset_fp, do_synth))
    stages += [
        Stage("check", lambda: {"dataset": dataset_fp()}, dataset_fp, do_check),
        Stage("extract", lambda: {"dataset": dataset_fp(), "cache": cache_dir().name}, cache_fp, do_extract),
        Stage("sweep", lambda: {"cache": cache_fp(), "config": config_hash({k: cfg.get(k) for k in ("protocol", "sweep", "methods", "metrics")}, 16)},
              sweep_fp, do_sweep),
        Stage("train", lambda: {"cache": cache_fp(), "config": experiment, "methods": sorted(methods or []),
                                "yolo": _file_stat(yolo_weights), "sweep": sweep_fp()}, run_fp, do_train),
        Stage("eval", lambda: {"cache": cache_fp(), "run": run_fp(), "yolo": _file_stat(yolo_weights)}, report_fp, do_eval),
    ]
    if synthesize_it or _synthetic(root):  # closed-loop following re-renders the synthetic scenes
        from peac.follow.report import follow_stage

        stages.append(follow_stage(run_dir, report_dir, jobs, progress, run_fp))
    for stage in stages:
        log(f"stage {stage.name} ...")
        start = time.perf_counter()
        result.ran[stage.name] = run_stage(stage, stamps)
        result.seconds[stage.name] = time.perf_counter() - start
        log(f"stage {stage.name}: {'done' if result.ran[stage.name] else 'up to date, skipped'} ({result.seconds[stage.name]:.1f} s)")
    if result.table is None and (report_dir / TABLE1_CSV).is_file():
        import pandas as pd

        result.table = pd.read_csv(report_dir / TABLE1_CSV, keep_default_na=False, na_values=[""])
    return result
