"""The file names of a report folder, shared by the runners, the figures and report.md."""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path

TABLE1_CSV = "table1.csv"
TABLE1_MD = "table1.md"
PER_INSTANCE_CSV = "per_instance.csv"
RESULTS_FILE = "results.json"
REPORT_MD = "report.md"
WEIGHTS_DIR = "weights"
FIG6_CSV = "fig6_modalities.csv"
FIG6_CONTEXT_CSV = "fig6_context.csv"
LIGHT_CSV = "accuracy_vs_light.csv"
SWEEP_CSV = "fig7_sweep.csv"
SWEEP_FOLDS_CSV = "fig7_sweep_folds.csv"
SWEEP_JSON = "sweep.json"
ADAPTATION_CSV = "adaptation.csv"
TRANSITIONS_CSV = "transitions.csv"
FIGURES_DIR = "figures"
CLAIMS_CSV = "claims.csv"
HEADROOM_CSV = "headroom.csv"
HEADROOM_WEIGHTS_CSV = "headroom_weights.csv"
SENSORS_BY_LIGHT_CSV = "sensors_by_light.csv"
HEADROOM_PNG = "headroom.png"
SENSORS_BY_LIGHT_PNG = "sensors_by_light.png"

# The files of a report folder that `peac eval` writes, and so replaces or removes;
# everything else in the folder (a user's files, `peac sweep`'s) is carried over.
EVAL_OWNED = (
    TABLE1_CSV, TABLE1_MD, PER_INSTANCE_CSV, RESULTS_FILE, REPORT_MD, FIG6_CSV, LIGHT_CSV,
    ADAPTATION_CSV, TRANSITIONS_CSV,
    f"{WEIGHTS_DIR}/scenario*_instance*.csv", f"{WEIGHTS_DIR}/*/scenario*_instance*.csv",
    f"{FIGURES_DIR}/weights_*scenario*.png", f"{FIGURES_DIR}/adaptation.png",
    f"{FIGURES_DIR}/fig6_modalities.png", f"{FIGURES_DIR}/accuracy_vs_light.png",
    FIG6_CONTEXT_CSV, f"{FIGURES_DIR}/fig6_context.png",
    CLAIMS_CSV, HEADROOM_CSV, HEADROOM_WEIGHTS_CSV, SENSORS_BY_LIGHT_CSV,
    f"{FIGURES_DIR}/{HEADROOM_PNG}", f"{FIGURES_DIR}/{SENSORS_BY_LIGHT_PNG}",
)


def eval_owns(relative_path: str) -> bool:
    return any(fnmatch.fnmatchcase(relative_path, pattern) for pattern in EVAL_OWNED)


def read_results(report_dir: str | Path) -> dict | None:
    path = Path(report_dir) / RESULTS_FILE
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def weights_method(report_dir: str | Path) -> str:
    """The method whose weights the report's CSVs hold (results.json says; ROPA by default)."""
    results = read_results(report_dir)
    return (results or {}).get("weights_method") or "ROPA"
