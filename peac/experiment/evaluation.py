"""``peac eval``: score every trained method on the test instances and write the report.

Three steps, each callable alone: ``score`` (the run's methods x the test proposal rows ->
``Scores``, nothing written), ``summarize`` (frame decisions, the registered metrics, Table 1,
accuracy against light, the adaptation section and results.json -> ``Summary``, under the
run's protocol or another) and ``write_report`` (the files below, the figures, report.md).
``evaluate`` is the three in a row.

REPORT/ receives (all CSVs and JSON byte-identical for the same run and cache):
- ``table1.md``, ``table1.csv``: frame accuracy per method and scenario, paper block beside;
- ``per_instance.csv``: every per-instance figure of every method;
- ``results.json``: every figure, machine-readable;
- ``weights/<method>/scenarioS_instanceNN.csv``: per frame of each test run, for every method
  exposing sensor weights, its sensor shares, calibration factor and the sensor
  representativeness of its chosen proposal (``peac.report.adaptation``);
- ``adaptation.csv``, ``transitions.csv``: those per lux bin, and after large changes of
  light, against Fusion on the same frames;
- ``fig7_sweep*.csv``, ``sweep.json``: the sweep the run's ``ROPA (CV)`` was trained with
  (owned by the report: an earlier run's are not kept beside this one's results);
- ``fig6_modalities.csv``: modality importance and calibration;
- ``fig6_context.csv``: per method that learns one (ROPA+), how strongly each context
  variable recalibrates each modality;
- ``accuracy_vs_light.csv``: frame accuracy per bin of normalized lux, per method;
- ``claims.csv``: the paper's claims checked on the run (``peac.report.claims``);
- ``headroom.csv``, ``headroom_weights.csv``, ``sensors_by_light.csv``: what re-weighting the
  sensors could gain, for every method whose score splits by sensor (``peac.report.headroom``);
- ``figures/*.png`` drawn from those CSVs, and ``report.md``.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from peac.atomic import atomic_open, atomic_path, clean_stale, read_json, staged_folder, swappable, write_json, write_text
from peac.baselines.registry import get_method, load_method
from peac.cache.load import cached_instances, load_features
from peac.cache.naming import check_feature_config, resolve_cache_dir
from peac.errors import PeacError
from peac.names import plain_component
from peac.jsonable import jsonable
from peac.lux import context_missing, instances_without_lux
from peac.report import metrics
from peac.report.adaptation import REFERENCE, Adaptation, frame_weights, sensor_rows, summarize_adaptation, write_adaptation
from peac.report.figures import redraw
from peac.report.findings import Findings, summarize_findings, write_findings
from peac.report.headroom import part_rows
from peac.report.names import (FIG6_CONTEXT_CSV, FIG6_CSV, LIGHT_CSV, PER_INSTANCE_CSV, RESULTS_FILE, SWEEP_CSV,
                               SWEEP_FOLDS_CSV, SWEEP_JSON, TABLE1_CSV, TABLE1_MD, eval_owns)
from peac.report.page import render_report
from peac.report.tables import SCENARIOS, TABLE1_CAPTION, table1, table1_markdown, write_csv
from peac.experiment.data import MethodInputs
from peac.progress import progress_bar
from peac.workers import core_slots, one_core_worker
from peac.experiment.protocol import Protocol
from peac.split import Split
from peac.experiment.runs import MODELS_DIR, SWEEP_DIR, YOLO_PARAM, read_run, read_run_config
from peac.experiment.training_parts import training_parts

ROW_COLUMNS = ["scenario", "instance", "frame", "proposal", "timestamp_s", "lux", "lux_norm", "has_person", "iou", "label"]
DECISION_COLUMNS = ["scenario", "instance", "frame", "lux_norm", "correct"]
SCORES_FORMAT = 1
SCORE_PREFIX = "score:"  # the scores' columns in scores.parquet, beside the row columns


@dataclass
class EvalResult:
    report_dir: Path
    table: pd.DataFrame
    source: str


@dataclass
class Scores:
    """What scoring a run gives, before any figure: every test proposal row with each trained
    method's score, the per-row sensor weights of the adaptive methods, and what the report
    takes from the models themselves (Fig. 6, modality weights). Nothing here is written."""

    run_dir: Path
    info: dict[str, Any]                  # the run's run.json
    cfg: dict[str, Any]                   # the run's config.json
    rows: pd.DataFrame                    # ROW_COLUMNS of every test proposal row, test instances in split order
    scores: pd.DataFrame                  # one column per trained method (Table-1 order), aligned with ``rows``
    sensor_rows: dict[str, pd.DataFrame] = field(default_factory=dict)   # ``adaptation.sensor_rows``, aligned too
    display_names: dict[str, str] = field(default_factory=dict)
    modality_weights: dict[str, Any] = field(default_factory=dict)
    fig6: pd.DataFrame | None = None      # modality importance and calibration of ``report.weights_method``
    context_map: pd.DataFrame | None = None
    # per method whose score splits by sensor: ``headroom.part_rows``, aligned with ``rows``; and its
    # Scenario I training rows with their scores and parts (``training_parts``)
    sensor_parts: dict[str, pd.DataFrame] = field(default_factory=dict)
    train_parts: dict[str, pd.DataFrame] = field(default_factory=dict)

    @property
    def protocol(self) -> Protocol:
        return Protocol.from_config(self.cfg, source=str(self.run_dir / "config.json"))

    @property
    def split(self) -> Split:
        return Split.from_dict(self.info["split"])

    @property
    def weights_method(self) -> str:
        return _weights_method(self.cfg)

    def save(self, folder: str | Path) -> Path:
        """Write the scores into ``folder`` (``scores.json``, ``scores.parquet``, per adaptive
        method ``sensor_rows_K.parquet``, ``fig6.parquet``, ``context_map.parquet``), so they
        can be summarized again later (``Scores.load``) without the models or the cache; the
        run folder is still where the report's sweep (Fig. 7) is copied from."""
        folder = Path(folder)
        table = self.rows.copy()
        for name in self.scores.columns:
            table[SCORE_PREFIX + name] = self.scores[name].to_numpy()
        _write_parquet(folder / "scores.parquet", table)
        adaptive = list(self.sensor_rows)
        for k, name in enumerate(adaptive):
            _write_parquet(folder / f"sensor_rows_{k}.parquet", self.sensor_rows[name])
        for old in list(folder.glob("sensor_parts_*.parquet")) + list(folder.glob("train_parts_*.parquet")):
            old.unlink()
        split_methods = list(self.sensor_parts)
        for k, name in enumerate(split_methods):
            _write_parquet(folder / f"sensor_parts_{k}.parquet", self.sensor_parts[name])
            if name in self.train_parts:
                _write_parquet(folder / f"train_parts_{k}.parquet", self.train_parts[name])
        for name, frame in (("fig6", self.fig6), ("context_map", self.context_map)):
            if frame is not None:
                _write_parquet(folder / f"{name}.parquet", frame)
            else:
                (folder / f"{name}.parquet").unlink(missing_ok=True)
        write_json(folder / "scores.json", jsonable({
            "format": SCORES_FORMAT, "run_dir": str(self.run_dir), "info": self.info, "cfg": self.cfg,
            "methods": list(self.scores.columns), "adaptive": adaptive, "display_names": self.display_names,
            "modality_weights": self.modality_weights, "split_methods": split_methods,
        }, digits=10))
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> "Scores":
        """Scores written by ``save``; a folder without them is a PeacError."""
        folder = Path(folder)
        meta = read_json(folder / "scores.json", "no saved scores here (Scores.save writes them)", where=folder)
        if not isinstance(meta, dict) or meta.get("format") != SCORES_FORMAT:
            raise PeacError(f"scores format {meta.get('format') if isinstance(meta, dict) else None!r}, "
                            f"this peac reads {SCORES_FORMAT}", path=folder / "scores.json")
        for name in [*meta.get("methods", []), *meta.get("adaptive", [])]:
            plain_component(name, "method name", folder / "scores.json")  # it names the report's weights/<name>/
        table = pd.read_parquet(folder / "scores.parquet")
        optional = {name: pd.read_parquet(folder / f"{name}.parquet") if (folder / f"{name}.parquet").is_file() else None
                    for name in ("fig6", "context_map")}
        return cls(
            run_dir=Path(meta["run_dir"]), info=meta["info"], cfg=meta["cfg"],
            rows=table[ROW_COLUMNS],
            scores=pd.DataFrame({name: table[SCORE_PREFIX + name].to_numpy() for name in meta["methods"]}),
            sensor_rows={name: pd.read_parquet(folder / f"sensor_rows_{k}.parquet") for k, name in enumerate(meta["adaptive"])},
            display_names=meta["display_names"], modality_weights=meta["modality_weights"],
            fig6=optional["fig6"], context_map=optional["context_map"],
            sensor_parts={name: pd.read_parquet(folder / f"sensor_parts_{k}.parquet")
                          for k, name in enumerate(meta.get("split_methods", []))},
            train_parts={name: pd.read_parquet(folder / f"train_parts_{k}.parquet")
                         for k, name in enumerate(meta.get("split_methods", []))
                         if (folder / f"train_parts_{k}.parquet").is_file()},
        )


@dataclass
class Summary:
    """Every table and figure of a report as data, ready to be written (``write_report``)."""

    per_instance: pd.DataFrame
    table: pd.DataFrame                   # Table 1
    scenarios: tuple[int, ...]            # Table 1's scenario columns
    light: pd.DataFrame                   # accuracy against light
    adaptation: Adaptation
    fig6: pd.DataFrame | None
    context_map: pd.DataFrame | None
    results: dict[str, Any]               # results.json
    sweep_dir: Path | None                # the run's copy of its sweep (Fig. 7), copied into the report
    findings: Findings | None = None      # the paper's claims checked, the headroom of adaptation


def evaluate(
    run: str | Path,
    cache: str | Path,
    out: str | Path,
    yolo_weights: str | Path | None = None,
    progress: bool = True,
    jobs: int = 1,
) -> EvalResult:
    """Score ``run`` on its test instances (``jobs`` at once), summarize and write the report into ``out``."""
    clean_stale(swappable(out))  # `--out .` is refused before any work; what killed evals left is removed
    summary = summarize(score(run, cache, yolo_weights=yolo_weights, progress=progress, jobs=jobs))
    write_report(summary, out)
    return EvalResult(report_dir=Path(out), table=summary.table, source=summary.results["source"])


def score(
    run: str | Path,
    cache: str | Path,
    yolo_weights: str | Path | None = None,
    progress: bool = True,
    jobs: int = 1,
) -> Scores:
    """Every trained method of ``run`` on every test proposal row of ``cache``; ``jobs`` > 1
    scores that many test instances at once (processes on one core each, ``peac.workers``),
    joined in split order: the same values as one process (no method's scores depend on
    its thread count)."""
    if jobs < 1:
        raise PeacError(f"--jobs must be at least 1, not {jobs}")
    run_dir = Path(run)
    info = read_run(run_dir)
    cfg = read_run_config(run_dir)
    protocol = Protocol.from_config(cfg, source=str(run_dir / "config.json"))  # a damaged config fails before any scoring
    want_hash = info["feature_config_hash"]
    cache_dir = resolve_cache_dir(cache, want_hash=want_hash)
    split = Split.from_dict(info["split"])
    have = set(cached_instances(cache_dir))
    lacking = [x for x in split.test if x not in have]
    if lacking:
        s, i = lacking[0]
        raise PeacError(f"lacks test instance scenario {s} instance {i} of the run's split ({len(lacking)} missing); "
                        "extract the whole dataset", path=cache_dir)

    dark = instances_without_lux(load_features(cache_dir, instances=split.test, modalities=[]).keys)
    info = without_lux_methods(info, dark)

    parallel = jobs > 1 and len(split.test) > 1
    # in parallel each worker loads the models; the parent then loads none (it asks a worker
    # what the report shows of them)
    methods = {} if parallel else load_trained(run_dir, info, yolo_weights)
    inputs = MethodInputs(cache_root=Path(cache_dir).parent)
    row_parts: list[pd.DataFrame] = []
    score_parts: dict[str, list[np.ndarray]] = {name: [] for name in trained_names(info)}
    weight_parts: dict[str, list[pd.DataFrame]] = {}
    split_parts: dict[str, list[pd.DataFrame]] = {}

    def keep(part: tuple) -> None:
        rows, scored, weights, parts = part
        row_parts.append(rows)
        for name, values in scored.items():
            score_parts[name].append(values)
        for name, table in weights.items():
            weight_parts.setdefault(name, []).append(table)
        for name, table in parts.items():
            split_parts.setdefault(name, []).append(table)

    with progress_bar(progress, "evaluating", total=len(split.test)) as bar:
        if not parallel:
            for s, i in split.test:
                bar.describe(f"evaluating scenario {s} instance {i}")
                keep(score_instance(s, i, methods, cache_dir, info, inputs))
                bar.advance()
            shown = describe_methods(methods, cfg)
            train_parts = training_parts(methods, list(split_parts), Path(cache_dir), split, protocol, inputs,
                                         ROW_COLUMNS, progress=progress)
        else:
            ctx = mp.get_context("spawn")  # a clean interpreter per worker: no inherited threads or locks
            tasks = score_tasks(split.test, trained_names(info))
            workers = min(jobs, len(tasks))
            with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_scorer,
                                        initargs=(core_slots(ctx, workers), os.getpid(), str(run_dir), str(cache_dir),
                                                  yolo_weights and str(yolo_weights), dark)) as pool:
                futures = {pool.submit(score_instance, s, i, names=names): (s, i, k) for s, i, k, names in tasks}
                described = pool.submit(describe_methods, None, cfg)
                # the split methods' parts on the training frames, by a worker (it holds the models),
                # queued behind the scoring: it starts while the last parts are scored
                trained_parts = pool.submit(_worker_training_parts, trained_names(info), str(cache_dir), split, protocol)
                bar.describe(f"evaluating {len(split.test)} test instances in {len(futures)} parts, {workers} at a time")
                per_instance = len(futures) / len(split.test)
                done: dict[tuple[int, int], dict[int, tuple]] = {}
                try:
                    for fut in cf.as_completed(futures):
                        s, i, k = futures[fut]
                        done.setdefault((s, i), {})[k] = fut.result()
                        bar.advance(1 / per_instance)
                    for s, i in split.test:  # joined in split order, each instance's parts in Table-1 order
                        keep(join_parts([done[(s, i)][k] for k in sorted(done[(s, i)])]))
                    shown = described.result()
                    train_parts = {name: table for name, table in trained_parts.result().items() if name in split_parts}
                except BaseException:
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise

    return Scores(
        run_dir=run_dir,
        info=info,
        cfg=cfg,
        rows=pd.concat(row_parts, ignore_index=True) if row_parts else pd.DataFrame(columns=ROW_COLUMNS),
        scores=pd.DataFrame({name: np.concatenate(parts) if parts else np.empty(0) for name, parts in score_parts.items()}),
        sensor_rows={name: pd.concat(parts, ignore_index=True) for name, parts in weight_parts.items()},
        **shown,
        sensor_parts={name: pd.concat(parts, ignore_index=True) for name, parts in split_parts.items()},
        train_parts=train_parts,
    )


def score_tasks(instances: list[tuple[int, int]], names: list[str]) -> list[tuple[int, int, int, list[str]]]:
    """The parallel scoring's tasks (scenario, instance, part, method names), costliest first:
    each method that reads frames (the detectors, mCNN: most of the time) is a part of its own,
    the methods on features one part; so two workers end together, not one instance apart.
    ``part`` numbers an instance's parts in Table-1 order."""
    alone = [[n] for n in names if get_method(n).consumes != "features"]
    together = [n for n in names if get_method(n).consumes == "features"]
    groups = sorted(alone + ([together] if together else []), key=lambda g: names.index(g[0]))
    cost = {k: sum(float(get_method(n).score_cost) for n in g) for k, g in enumerate(groups)}
    order = sorted(range(len(groups)), key=lambda k: -cost[k])
    return [(s, i, k, groups[k]) for k in order for s, i in instances]


def join_parts(parts: list[tuple]) -> tuple:
    """One instance's ``score_instance`` parts (in part order) as one: the rows of the first,
    every part's scores, sensor rows and sensor parts in order."""
    rows = parts[0][0]
    scored, weights, split = {}, {}, {}
    for part_rows_, part_scores, part_weights, part_split in parts:
        if not part_rows_.equals(rows):
            raise RuntimeError("the parts of one instance were scored on different rows")
        scored.update(part_scores)
        weights.update(part_weights)
        split.update(part_split)
    return rows, scored, weights, split


def _worker_training_parts(names: list[str], cache_dir: str, split, protocol: Protocol) -> dict[str, pd.DataFrame]:
    """``training_parts`` with a scoring worker's methods and inputs."""
    return training_parts(_WORKER["methods"], names, Path(cache_dir), split, protocol, _WORKER["inputs"], ROW_COLUMNS,
                          progress=False)


def describe_methods(methods: dict[str, Any] | None, cfg: dict) -> dict[str, Any]:
    """What the report shows of the trained models themselves (a scoring worker's when not given)."""
    methods = methods if methods is not None else _WORKER["methods"]
    return {
        "display_names": {name: method.display_name for name, method in methods.items()},
        "modality_weights": {name: method.modality_weights() for name, method in methods.items()},
        "fig6": _fig6_table(methods.get(_weights_method(cfg))),
        "context_map": _context_map(methods),
    }


def without_lux_methods(info: dict[str, Any], dark: list[tuple[int, int]]) -> dict[str, Any]:
    """``info`` (run.json) with the trained methods that need lux marked not run when test instances
    ``dark`` were recorded without it (the reason names them); ``info`` itself when none were."""
    if not dark:
        return info
    methods = dict(info["methods"])
    for name in trained_names(info):
        if get_method(name).needs_lux:
            methods[name] = {**methods[name], "status": "not run",
                             "reason": f"{context_missing(dark)} (test), which it needs"}
    return {**info, "methods": methods, "context_missing": context_missing(dark)}


def trained_names(info: dict[str, Any]) -> list[str]:
    """The run's trained methods, in Table-1 order."""
    order = info.get("method_order") or list(info["methods"])
    return [name for name in order if info["methods"][name]["status"] == "trained"]


def load_trained(run_dir: Path, info: dict[str, Any], yolo_weights: str | Path | None) -> dict[str, Any]:
    """The run's trained methods, in Table-1 order."""
    methods: dict[str, Any] = {}
    for name in trained_names(info):
        methods[name] = load_method(run_dir / MODELS_DIR / name, expected_hash=info["feature_config_hash"])
        if yolo_weights is not None and YOLO_PARAM in methods[name].params:
            methods[name].params[YOLO_PARAM] = str(Path(yolo_weights).resolve())
    return methods


_WORKER: dict[str, Any] = {}  # a scoring worker's methods and cache, loaded once by _init_scorer


def _init_scorer(slots, parent_pid: int, run_dir: str, cache_dir: str, yolo_weights: str | None,
                 dark: list[tuple[int, int]]) -> None:
    one_core_worker(slots, parent_pid)
    info = without_lux_methods(read_run(Path(run_dir)), dark)
    _WORKER.update(methods=load_trained(Path(run_dir), info, yolo_weights), cache_dir=Path(cache_dir), info=info,
                   inputs=MethodInputs(cache_root=Path(cache_dir).parent))


def score_instance(s: int, i: int, methods: dict[str, Any] | None = None, cache_dir: Path | None = None,
                   info: dict[str, Any] | None = None, inputs: MethodInputs | None = None, names: list[str] | None = None,
                   ) -> tuple[pd.DataFrame, dict[str, np.ndarray], dict[str, pd.DataFrame], dict[str, pd.DataFrame]]:
    """One test instance: its ROW_COLUMNS, each method's scores, each adaptive method's
    ``sensor_rows`` and each split method's ``headroom.part_rows`` (with a scoring worker's
    methods, cache, run and inputs when not given; of the methods ``names`` only, if given:
    when none of them reads features, only the rows' keys are read)."""
    methods = methods if methods is not None else _WORKER["methods"]
    cache_dir = cache_dir if cache_dir is not None else _WORKER["cache_dir"]
    info = info if info is not None else _WORKER["info"]
    inputs = inputs if inputs is not None else _WORKER["inputs"]
    if names is not None:
        methods = {name: methods[name] for name in names}
    keys_only = bool(methods) and all(m.consumes != "features" for m in methods.values())
    fs = load_features(cache_dir, instances=[(s, i)], modalities=[] if keys_only else None)
    if not keys_only:
        _check_layout(fs, info, cache_dir)
    rows = fs.keys[ROW_COLUMNS].reset_index(drop=True)
    scored: dict[str, np.ndarray] = {}
    weights: dict[str, pd.DataFrame] = {}
    parts: dict[str, pd.DataFrame] = {}
    for name, method in methods.items():
        data = inputs(fs, method.consumes)
        scored[name] = np.asarray(method.score(data))
        per_row = sensor_rows(name, method, data, rows, others=weights)
        if per_row is not None:
            weights[name] = per_row
        per_sensor = part_rows(method, data, len(rows))
        if per_sensor is not None:
            parts[name] = per_sensor
    return rows, scored, weights, parts


def summarize(scores: Scores, protocol: Protocol | None = None) -> Summary:
    """Frame decisions, per-instance metrics, Table 1, accuracy against light, the adaptation
    section and results.json from ``scores``; ``protocol`` (default: the run's) sets the IoU
    threshold, the gap of a loss, the bootstrap and the lux bins, so saved scores can be
    summarized again under other settings without rescoring."""
    protocol = protocol if protocol is not None else scores.protocol
    info, cfg, split = scores.info, scores.cfg, scores.split
    names = list(scores.scores.columns)
    status = {name: dict(info["methods"][name]) for name in (info.get("method_order") or list(info["methods"]))}

    per_instance: list[pd.DataFrame] = []
    frames_by_method: dict[str, list[pd.DataFrame]] = {name: [] for name in names}
    weight_tables: dict[str, list[pd.DataFrame]] = {name: [] for name in scores.sensor_rows}
    rows_by_instance = scores.rows.groupby(["scenario", "instance"], sort=False).indices
    for s, i in split.test:
        at = rows_by_instance.get((s, i), np.empty(0, dtype=np.int64))
        rows = scores.rows.iloc[at].reset_index(drop=True)
        for name in names:
            rows["score"] = scores.scores[name].to_numpy()[at]
            frames = metrics.frame_decisions(rows, protocol.iou_threshold)
            inst = metrics.instance_metrics(rows, frames, protocol.max_gap_s, protocol.iou_threshold)
            inst.insert(0, "method", name)
            per_instance.append(inst)
            frames_by_method[name].append(frames[DECISION_COLUMNS])
            if name in scores.sensor_rows:
                weight_tables[name].append(frame_weights(scores.sensor_rows[name].iloc[at].reset_index(drop=True), frames))

    columns = ["method"] + metrics.instance_columns()
    per_inst = pd.concat(per_instance, ignore_index=True) if per_instance else pd.DataFrame(columns=columns)
    summaries: dict[str, dict[int, dict]] = {}
    for name in names:
        mine = per_inst[per_inst["method"] == name]
        summaries[name] = {
            int(s): metrics.summarize(g, protocol.bootstrap_samples, protocol.confidence, protocol.seed)
            for s, g in mine.groupby("scenario", sort=True)
        }
    for name in names:
        status[name]["display_name"] = scores.display_names[name]
    scenarios = tuple(sorted(set(SCENARIOS) | set(split.test_scenarios())))
    paper = cfg.get("paper", {}).get("table1", {})
    table = table1(summaries, status, paper, scenarios)

    light = _light_table(frames_by_method, protocol.light_bins)
    ref_parts = frames_by_method.get(REFERENCE) or []
    adaptation = summarize_adaptation({name: pd.concat(parts, ignore_index=True) for name, parts in weight_tables.items()},
                                      pd.concat(ref_parts, ignore_index=True) if ref_parts else None, protocol.light_bins)
    # the run's sweep only if its run.json says it was trained with one: a folder left there is not this run's
    sweep_dir = scores.run_dir / SWEEP_DIR if info.get("sweep") else None
    results = {
        "source": info.get("source", "unknown"),
        "dataset_root": info.get("dataset_root", ""),
        "feature_config_hash": info["feature_config_hash"],
        "modalities": info["modalities"],
        "protocol": {**cfg.get("protocol", {}), "metrics": cfg.get("metrics", {})},
        "split": split.as_dict(),
        "train_frames": info.get("train_frames"),
        "train_rows": info.get("train_rows"),
        "weights_method": scores.weights_method if scores.fig6 is not None else None,
        "adaptation": adaptation.info,
        "sweep": _sweep_info(sweep_dir),
        **({"context_missing": info["context_missing"]} if info.get("context_missing") else {}),
        "method_order": list(status),
        "methods": {
            name: {
                "status": status[name]["status"],
                "reason": status[name].get("reason", ""),
                "display_name": status[name].get("display_name", name),
                "scenarios": {str(s): v for s, v in summaries.get(name, {}).items()},
                "modality_weights": scores.modality_weights.get(name),
            }
            for name in status
        },
        "per_instance": per_inst.to_dict("records"),
        "accuracy_vs_light": light.to_dict("records"),
        "fig6": scores.fig6.to_dict("records") if scores.fig6 is not None else None,
        "paper_table1": paper,
    }
    findings = summarize_findings(scores.rows, scores.scores, scores.sensor_parts, scores.train_parts, per_inst,
                                  adaptation.tables, cfg, scores.display_names, protocol.iou_threshold,
                                  protocol.light_bins, protocol.bootstrap_samples, protocol.confidence, protocol.seed)
    results.update(findings.info)
    return Summary(per_instance=per_inst, table=table, scenarios=scenarios, light=light, adaptation=adaptation, fig6=scores.fig6,
                   context_map=scores.context_map, results=results, sweep_dir=sweep_dir, findings=findings)


def write_report(summary: Summary, out: str | Path) -> Path:
    """Write ``summary`` into the report folder ``out``, draw its figures and render report.md.

    The report is built in a folder beside ``out``, then swapped in whole, so an interrupted
    eval leaves the previous report as it was; only the report's own files (``EVAL_OWNED``)
    are replaced, anything else in ``out`` is kept."""
    with staged_folder(out, owned=_report_owns) as stage:
        stage = Path(stage)
        write_adaptation(stage, summary.adaptation)  # first, as when eval wrote the weights while scoring
        write_csv(stage / PER_INSTANCE_CSV, summary.per_instance)
        write_csv(stage / TABLE1_CSV, summary.table)
        write_text(stage / TABLE1_MD, table1_markdown(summary.table, summary.scenarios) + "\n" + TABLE1_CAPTION + "\n")
        write_csv(stage / LIGHT_CSV, summary.light)
        _copy_sweep(summary.sweep_dir, stage)
        if summary.fig6 is not None:
            write_csv(stage / FIG6_CSV, summary.fig6)
        if summary.context_map is not None:
            write_csv(stage / FIG6_CONTEXT_CSV, summary.context_map)
        else:
            (stage / FIG6_CONTEXT_CSV).unlink(missing_ok=True)
        write_findings(stage, summary.findings)
        write_json(stage / RESULTS_FILE, jsonable(summary.results, digits=10))
        redraw(stage)
        render_report(stage)
    return Path(out)


# Fig. 7 in a report is the evaluated run's sweep: an earlier run's must not stay beside this one's results
_SWEEP_OWNED = (SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON, "figures/fig7_sweep.png")


def _report_owns(relative_path: str) -> bool:
    return eval_owns(relative_path) or relative_path in _SWEEP_OWNED


def _write_parquet(path: Path, frame: pd.DataFrame) -> None:
    with atomic_path(path) as tmp:
        frame.to_parquet(tmp, index=False)


def _weights_method(cfg: dict) -> str:
    """The method whose modality weights Fig. 6 shows (``report.weights_method``)."""
    return cfg.get("report", {}).get("weights_method", "ROPA")


def _check_layout(fs, info: dict, cache_dir: Path) -> None:
    trained = [list(m) for m in info["modalities"]]
    have = [list(m) for m in fs.modalities]
    if have != trained:
        names = lambda ms: ", ".join(f"{m[0]}({m[2]})" for m in ms)  # noqa: E731
        raise PeacError(f"holds modalities {names(have)}, the run was trained on {names(trained)}; retrain on this cache",
                        path=cache_dir)
    check_feature_config(info["feature_config_hash"], fs.config_hash, "the run", "retrain on this cache",
                         against="the cache holds", path=cache_dir)


def _copy_sweep(src: Path | None, out: Path) -> None:
    """The run's sweep (the choice ``ROPA (CV)`` was trained with) into the report, for Fig. 7."""
    if src is None or not (src / SWEEP_JSON).is_file():
        return
    for name in (SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON):
        if (src / name).is_file():
            with atomic_open(out / name, "wb") as fh:
                fh.write((src / name).read_bytes())


def _sweep_info(src: Path | None) -> dict | None:
    """What results.json records of the run's sweep (None without one)."""
    if src is None or not (src / SWEEP_JSON).is_file():
        return None
    info = read_json(src / SWEEP_JSON, "no sweep result", where=src)
    return {k: info.get(k) for k in ("method", "chosen", "frame_accuracy", "folds", "grid")}


def _light_table(frames_by_method: dict[str, list[pd.DataFrame]], bins: int) -> pd.DataFrame:
    parts = []
    for name, frames in frames_by_method.items():
        if frames:
            t = metrics.accuracy_by_light(pd.concat(frames, ignore_index=True), bins)
            t.insert(0, "method", name)
            parts.append(t)
    cols = ["method", "lux_low", "lux_high", "n_frames", "frame_accuracy"]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=cols)


def _fig6_table(method) -> pd.DataFrame | None:
    model = getattr(method, "model_", None)
    if model is None:
        return None
    layout = list(method.modalities_) or [tuple(m) for m in getattr(model, "modalities_", [])]
    importance = np.asarray(_values(model.modality_importance(), layout), dtype=np.float64)
    calibration = np.asarray(_values(model.modality_calibration(), layout), dtype=np.float64)
    return pd.DataFrame({
        "modality": [m[0] for m in layout],
        "sensor": [m[1] for m in layout],
        "importance": importance,
        "calibration": calibration,
    })


def _context_map(methods: dict) -> pd.DataFrame | None:
    """Long table (method, modality, sensor, context, calibration) of every model with a
    per-(modality, context variable) calibration map (``context_calibration``)."""
    parts = []
    for name, method in methods.items():
        model = getattr(method, "model_", None)
        if model is None or not hasattr(model, "context_calibration"):
            continue
        cal = np.asarray(model.context_calibration(), dtype=np.float64)
        for j, (mod, sensor, _) in enumerate(model.modalities_):
            for v, ctx in enumerate(model.context_names_):
                parts.append({"method": name, "modality": mod, "sensor": sensor, "context": ctx, "calibration": cal[j, v]})
    return pd.DataFrame(parts) if parts else None


def _values(values, layout) -> list[float]:
    if isinstance(values, dict):
        return [float(values[m[0]]) for m in layout]
    return [float(v) for v in np.asarray(values).reshape(-1)]
