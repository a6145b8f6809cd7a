"""A run folder (RUN/, written by ``peac train``): its file names and its readers.

Kept apart from ``train`` so that evaluation, which reads runs, does not import the
trainer (which imports the sweep, which imports evaluation's row columns).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from peac.atomic import read_json
from peac.errors import PeacError
from peac.names import plain_component

RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
LOG_FILE = "training_log.json"
MODELS_DIR = "models"
SWEEP_DIR = "sweep"
RUN_FORMAT = 1
YOLO_PARAM = "weights"  # the method parameter `--yolo-weights` sets


def read_run(run_dir: str | Path) -> dict[str, Any]:
    """RUN/run.json; a folder that is not a finished run is a PeacError."""
    path = Path(run_dir) / RUN_FILE
    run = read_json(path, "not a trained run (run.json missing; run `peac train` first)", where=run_dir)
    if not isinstance(run, dict) or run.get("format") != RUN_FORMAT:
        raise PeacError(f"run format {run.get('format') if isinstance(run, dict) else None!r}, this peac reads {RUN_FORMAT}", path=path)
    methods = run.get("methods")
    if not isinstance(methods, dict) or not isinstance(run.get("method_order") or [], list):
        raise PeacError("run.json lists no methods (a damaged run; train it again)", path=path)
    for name in [*methods, *(run.get("method_order") or [])]:
        plain_component(name, "method name", path)  # it names RUN/models/<name>/ and the report's folders
    return run


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG_FILE
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PeacError("run has no config.json (run `peac train` again)", path=run_dir) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PeacError(f"not valid JSON ({exc})", path=path) from None
