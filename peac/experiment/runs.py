"""A run folder (RUN/, written by ``peac train``): its file names and its readers.

Kept apart from ``train`` so that evaluation, which reads runs, does not import the
trainer (which imports the sweep, which imports evaluation's row columns).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from peac.atomic import read_json
from peac.baselines.registry import load_methods
from peac.errors import PeacError
from peac.experiment.config_check import check_report
from peac.names import plain_component

RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
LOG_FILE = "training_log.json"
MODELS_DIR = "models"
SWEEP_DIR = "sweep"
RUN_FORMAT = 1
YOLO_PARAM = "weights"  # the method parameter `--yolo-weights` sets


def read_run(run_dir: str | Path) -> dict[str, Any]:
    """RUN/run.json, checked field by field; a folder that is not a finished run, or a
    run.json of other shapes than ``peac train`` writes (hand-edited, tampered), is a PeacError."""
    path = Path(run_dir) / RUN_FILE
    run = read_json(path, "not a trained run (run.json missing; run `peac train` first)", where=run_dir)
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT:
        raise PeacError(f"run format {run.get('format') if isinstance(run, dict) else None!r}, this peac reads {RUN_FORMAT}", path=path)
    methods, order = run.get("methods"), run.get("method_order")
    names = [*(methods if isinstance(methods, dict) else []), *(order if isinstance(order, list) else [])]
    for name in names:  # before anything else: each names RUN/models/<name>/ and the report's folders
        if isinstance(name, str):
            plain_component(name, "method name", path)
    problem = _run_problem(run)
    if problem:
        raise PeacError(f"not a run peac wrote: {problem}; retrain it with `peac train`", path=path)
    return run


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _pairs(x: Any) -> bool:
    return isinstance(x, list) and all(isinstance(p, list) and len(p) == 2 and all(map(_is_int, p)) for p in x)


def _run_problem(run: dict[str, Any]) -> str | None:
    """What is wrong with a run.json's fields (None when each has the type train writes)."""
    if not isinstance(run.get("feature_config_hash"), str) or not run["feature_config_hash"]:
        return "'feature_config_hash' must be a non-empty string"
    modalities = run.get("modalities")
    if not (isinstance(modalities, list) and all(
            isinstance(m, list) and len(m) == 3 and isinstance(m[0], str) and isinstance(m[1], str) and _is_int(m[2])
            and m[2] >= 1 for m in modalities)):
        return "'modalities' must be a list of [name, image, width] triples"
    split = run.get("split")
    if not (isinstance(split, dict) and _pairs(split.get("train")) and _pairs(split.get("test"))
            and isinstance(split.get("rule"), str)):
        return "'split' must hold 'train' and 'test' lists of [scenario, instance] pairs and a 'rule'"
    for key in ("cache_dir", "dataset_root", "source", "yolo_weights"):
        if key in run and not isinstance(run[key], str):
            return f"{key!r} must be a string, not {run[key]!r}"
    for key in ("train_frames", "train_rows"):
        if key in run and not (_is_int(run[key]) and run[key] >= 0):
            return f"{key!r} must be a whole number >= 0, not {run[key]!r}"
    methods = run.get("methods")
    if not isinstance(methods, dict):
        return "'methods' must be a table of method name -> status"
    if not methods:  # a run of no method: nothing to score, Table 1 would have no row
        return "'methods' lists no method"
    known = load_methods()
    for name, status in methods.items():
        if not (isinstance(status, dict) and status.get("status") in ("trained", "not run")
                and isinstance(status.get("reason", ""), str) and isinstance(status.get("display_name", ""), str)):
            return f"method {name!r}: its status must be {{'status': 'trained' or 'not run', 'reason': text}}"
        if status["status"] == "trained" and name not in known:
            return f"method {name!r} is not a registered method (a plug-in? see `peac methods`)"
    order = run.get("method_order", list(methods))
    if not (isinstance(order, list) and all(isinstance(n, str) for n in order)
            and sorted(order) == sorted(methods) and len(set(order)) == len(order)):
        return "'method_order' must list each method of 'methods' once"
    if run.get("sweep") is not None and not isinstance(run["sweep"], dict):
        return f"'sweep' must be a table or null, not {run['sweep']!r}"
    return None


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """RUN/config.json: the experiment config, a table of tables (its values are checked where they are read)."""
    path = Path(run_dir) / CONFIG_FILE
    cfg = read_json(path, "run has no config.json (run `peac train` again)", where=run_dir)
    if not isinstance(cfg, dict):
        raise PeacError("not an experiment config (not a table)", path=path)
    for table, value in cfg.items():
        if not isinstance(value, dict):
            raise PeacError(f"not an experiment config: [{table}] is not a table", path=path)
    for name, params in cfg.get("methods", {}).items():
        if not isinstance(params, dict):
            raise PeacError(f"not an experiment config: [methods.{name}] is not a table", path=path)
    check_report(cfg, str(path))
    return cfg
