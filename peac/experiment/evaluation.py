"""``peac eval``: score every trained method on the test instances and write the report.

REPORT/ receives (all CSVs and JSON byte-identical for the same run and cache):
- ``table1.md``, ``table1.csv``: frame accuracy per method and scenario, paper block beside;
- ``per_instance.csv``: every per-instance figure of every method;
- ``results.json``: every figure, machine-readable;
- ``weights/<method>/scenarioS_instanceNN.csv``: per frame of each test run, for every method
  exposing sensor weights, its sensor shares, calibration factor and the sensor
  representativeness of its chosen proposal (``peac.report.adaptation``);
- ``adaptation.csv``, ``transitions.csv``: those per lux bin, and after large changes of
  light, against Fusion on the same frames;
- ``fig7_sweep*.csv``, ``sweep.json``: the sweep the run's ``ROPA (CV)`` was trained with;
- ``fig6_modalities.csv``: modality importance and calibration;
- ``fig6_context.csv``: per method that learns one (ROPA+), how strongly each context
  variable recalibrates each modality;
- ``accuracy_vs_light.csv``: frame accuracy per bin of normalized lux, per method;
- ``figures/*.png`` drawn from those CSVs, and ``report.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from peac.atomic import staged_folder, write_json, write_text
from peac.errors import PeacError
from peac.report import metrics
from peac.report.adaptation import AdaptationSection
from peac.report.figures import redraw
from peac.report.names import FIG6_CONTEXT_CSV, FIG6_CSV, LIGHT_CSV, PER_INSTANCE_CSV, RESULTS_FILE, TABLE1_CSV, TABLE1_MD, WEIGHTS_DIR, eval_owns
from peac.report.page import render_report
from peac.report.tables import SCENARIOS, TABLE1_CAPTION, table1, table1_markdown, write_csv
from peac.experiment.data import MethodInputs, cached_instances, resolve_cache_dir
from peac.progress import progress_bar
from peac.experiment.protocol import Protocol, Split
from peac.experiment.train import MODELS_DIR, SWEEP_DIR, YOLO_PARAM, read_run, read_run_config

ROW_COLUMNS = ["scenario", "instance", "frame", "proposal", "timestamp_s", "lux", "lux_norm", "has_person", "iou", "label"]


@dataclass
class EvalResult:
    report_dir: Path
    table: pd.DataFrame
    source: str


def evaluate(
    run: str | Path,
    cache: str | Path,
    out: str | Path,
    yolo_weights: str | Path | None = None,
    progress: bool = True,
) -> EvalResult:
    """Write the report of ``run`` into ``out``: built in a folder beside it, then swapped in whole,
    so an interrupted eval leaves the previous report as it was; only the report's own files
    (``EVAL_OWNED``) are replaced, anything else in ``out`` is kept."""
    with staged_folder(out, owned=eval_owns) as stage:
        result = _evaluate_into(run, cache, stage, yolo_weights, progress)
    return replace(result, report_dir=Path(out))


def _evaluate_into(
    run: str | Path,
    cache: str | Path,
    out: str | Path,
    yolo_weights: str | Path | None = None,
    progress: bool = True,
) -> EvalResult:
    from peac.baselines.registry import load_method
    from peac.cache import load_features

    run_dir, out = Path(run), Path(out)
    info = read_run(run_dir)
    cfg = read_run_config(run_dir)
    protocol = Protocol.from_config(cfg, source=str(run_dir / "config.json"))
    want_hash = info["feature_config_hash"]
    cache_dir = resolve_cache_dir(cache, want_hash=want_hash)
    split = Split.from_dict(info["split"])
    have = set(cached_instances(cache_dir))
    lacking = [x for x in split.test if x not in have]
    if lacking:
        s, i = lacking[0]
        raise PeacError(f"lacks test instance scenario {s} instance {i} of the run's split ({len(lacking)} missing); "
                        "extract the whole dataset", path=cache_dir)

    order = info.get("method_order") or list(info["methods"])
    status = {name: dict(info["methods"][name]) for name in order}
    methods: dict[str, Any] = {}
    for name, st in status.items():
        if st["status"] == "trained":
            methods[name] = load_method(run_dir / MODELS_DIR / name, expected_hash=want_hash)
            if yolo_weights is not None and YOLO_PARAM in methods[name].params:
                methods[name].params[YOLO_PARAM] = str(Path(yolo_weights).resolve())
    weights_name = cfg.get("report", {}).get("weights_method", "ROPA")
    weights_model = getattr(methods.get(weights_name), "model_", None)
    inputs = MethodInputs(cache_root=Path(cache_dir).parent)

    per_instance, frames_by_method = [], {name: [] for name in methods}
    section = AdaptationSection(out, protocol.light_bins)
    with progress_bar(progress, "evaluating", total=len(split.test)) as bar:
        for s, i in split.test:
            bar.describe(f"evaluating scenario {s} instance {i}")
            fs = load_features(cache_dir, instances=[(s, i)])
            _check_layout(fs, info, cache_dir)
            rows = fs.keys[ROW_COLUMNS].copy()
            for name, method in methods.items():
                data = inputs(fs, method.consumes)
                rows["score"] = method.score(data)
                frames = metrics.frame_decisions(rows, protocol.iou_threshold)
                inst = metrics.instance_metrics(rows, frames, protocol.max_gap_s)
                inst.insert(0, "method", name)
                per_instance.append(inst)
                frames_by_method[name].append(frames[["scenario", "instance", "frame", "lux_norm", "correct"]])
                section.add(name, method, data, rows, frames)
            bar.advance()

    columns = ["method"] + metrics.INSTANCE_COLUMNS
    per_inst = pd.concat(per_instance, ignore_index=True) if per_instance else pd.DataFrame(columns=columns)
    write_csv(out / PER_INSTANCE_CSV, per_inst)

    summaries: dict[str, dict[int, dict]] = {}
    for name in methods:
        mine = per_inst[per_inst["method"] == name]
        summaries[name] = {
            int(s): metrics.summarize(g, protocol.bootstrap_samples, protocol.confidence, protocol.seed)
            for s, g in mine.groupby("scenario", sort=True)
        }
    for name, method in methods.items():
        status[name]["display_name"] = method.display_name
    scenarios = tuple(sorted(set(SCENARIOS) | set(split.test_scenarios())))
    paper = cfg.get("paper", {}).get("table1", {})
    table = table1(summaries, status, paper, scenarios)
    write_csv(out / TABLE1_CSV, table)
    write_text(out / TABLE1_MD, table1_markdown(table, scenarios) + "\n" + TABLE1_CAPTION + "\n")

    light = _light_table(frames_by_method, protocol.light_bins)
    write_csv(out / LIGHT_CSV, light)
    adaptation = section.write(frames_by_method)
    sweep_info = _copy_sweep(run_dir / SWEEP_DIR, out)
    fig6 = _fig6_table(methods.get(weights_name))
    if fig6 is not None:
        write_csv(out / FIG6_CSV, fig6)

    context_map = _context_map(methods)
    if context_map is not None:
        write_csv(out / FIG6_CONTEXT_CSV, context_map)
    else:
        (out / FIG6_CONTEXT_CSV).unlink(missing_ok=True)

    results = {
        "source": info.get("source", "unknown"),
        "dataset_root": info.get("dataset_root", ""),
        "feature_config_hash": want_hash,
        "modalities": info["modalities"],
        "protocol": {**cfg.get("protocol", {}), "metrics": cfg.get("metrics", {})},
        "split": split.as_dict(),
        "train_frames": info.get("train_frames"),
        "train_rows": info.get("train_rows"),
        "weights_method": weights_name if weights_model is not None else None,
        "adaptation": adaptation,
        "sweep": sweep_info,
        "method_order": list(status),
        "methods": {
            name: {
                "status": status[name]["status"],
                "reason": status[name].get("reason", ""),
                "display_name": status[name].get("display_name", name),
                "scenarios": {str(s): v for s, v in summaries.get(name, {}).items()},
                "modality_weights": methods[name].modality_weights() if name in methods else None,
            }
            for name in status
        },
        "per_instance": per_inst.to_dict("records"),
        "accuracy_vs_light": light.to_dict("records"),
        "fig6": fig6.to_dict("records") if fig6 is not None else None,
        "paper_table1": paper,
    }
    write_json(out / RESULTS_FILE, _clean(results))
    redraw(out)
    render_report(out)
    return EvalResult(report_dir=out, table=table, source=results["source"])


def _check_layout(fs, info: dict, cache_dir: Path) -> None:
    trained = [list(m) for m in info["modalities"]]
    have = [list(m) for m in fs.modalities]
    if have != trained:
        names = lambda ms: ", ".join(f"{m[0]}({m[2]})" for m in ms)  # noqa: E731
        raise PeacError(f"holds modalities {names(have)}, the run was trained on {names(trained)}; retrain on this cache",
                        path=cache_dir)
    if fs.config_hash != info["feature_config_hash"]:
        raise PeacError(f"holds feature config {fs.config_hash}, the run was trained on {info['feature_config_hash']}",
                        path=cache_dir)


def _copy_sweep(src: Path, out: Path) -> dict | None:
    """The run's sweep (the choice ``ROPA (CV)`` was trained with) into the report, for Fig. 7."""
    from peac.atomic import atomic_open, read_json
    from peac.report.names import SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON

    if not (src / SWEEP_JSON).is_file():
        return None
    for name in (SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON):
        if (src / name).is_file():
            with atomic_open(out / name, "wb") as fh:
                fh.write((src / name).read_bytes())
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


def _clean(obj):
    """JSON-safe and stable: NaN -> null, numpy scalars -> Python, floats rounded to 10 digits."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return None if not np.isfinite(f) else round(f, 10)
    return obj
