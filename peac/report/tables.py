"""Table 1 as data (a DataFrame), and its renderings: CSV, Markdown, rich.

Results are data; rendering is a separate step. Every CSV goes through ``write_csv``
(fixed float format, "\\n" line ends, atomic), so equal results give equal bytes.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rich import box
from rich.table import Table

from peac.atomic import atomic_open
from peac.report.metrics import HEADLINE, Metric, registered_metrics

SCENARIOS = (1, 2, 3)
ROMAN = {1: "I", 2: "II", 3: "III", 4: "IV", 5: "V"}
FLOAT_FORMAT = "%.6f"


def write_csv(path: str | Path, df: pd.DataFrame) -> None:
    with atomic_open(path, "w") as fh:
        df.to_csv(fh, index=False, float_format=FLOAT_FORMAT, na_rep="", lineterminator="\n")


def scenario_label(s: int) -> str:
    return f"Scenario {ROMAN.get(int(s), s)}"


def table1(
    summaries: dict[str, dict[int, dict[str, Any]]],
    status: dict[str, dict[str, str]],
    paper: dict[str, list[float]],
    scenarios: tuple[int, ...] = SCENARIOS,
) -> pd.DataFrame:
    """One row per method (in ``status`` order): frame accuracy in % per scenario (mean and
    bootstrap interval over instances), then the paper's reported figures as a separate block,
    then, per registered metric with ``table1`` set (other than frame accuracy), its mean and
    interval per scenario times the metric's ``scale`` (``scenarioS_<name>_mean`` and so on).

    ``summaries[method][scenario]`` is ``metrics.summarize`` output; ``status[method]`` has
    ``status`` ("trained" or "not run"), ``reason`` and ``display_name``.
    """
    rows = []
    for name, st in status.items():
        row: dict[str, Any] = {
            "method": name,
            "display_name": st.get("display_name", name),
            "status": "ok" if st["status"] == "trained" else "not run",
            "reason": st.get("reason", ""),
        }
        for s in scenarios:
            summ = summaries.get(name, {}).get(s)
            fa = summ["frame_accuracy"] if summ else None
            row[f"scenario{s}_mean_pct"] = _pct(fa["mean"]) if fa else np.nan
            row[f"scenario{s}_ci_low_pct"] = _pct(fa["ci_low"]) if fa else np.nan
            row[f"scenario{s}_ci_high_pct"] = _pct(fa["ci_high"]) if fa else np.nan
            row[f"scenario{s}_instances"] = summ["n_instances"] if summ else 0
        reported = paper.get(name)
        for k, s in enumerate(scenarios):
            value = reported[k] if reported is not None and k < len(reported) else np.nan
            row[f"paper_scenario{s}_pct"] = float(value)
        for metric in table1_metrics():
            for s in scenarios:
                summ = (summaries.get(name, {}).get(s) or {}).get(metric.name)
                for stat in ("mean", "ci_low", "ci_high"):
                    row[f"scenario{s}_{metric.name}_{stat}"] = _scaled(summ[stat], metric) if summ else np.nan
        rows.append(row)
    df = pd.DataFrame(rows)
    for s in scenarios:
        df[f"scenario{s}_instances"] = df[f"scenario{s}_instances"].astype(np.int64)
    return df


def table1_metrics() -> list[Metric]:
    """The registered metrics that Table 1 shows beside frame accuracy (its headline)."""
    return [m for m in registered_metrics() if m.table1 and m.name != HEADLINE]


def _scaled(x: float | None, metric: Metric) -> float:
    return float("nan") if x is None or (isinstance(x, float) and math.isnan(x)) else metric.scale * float(x)


def _pct(x: float) -> float:
    return float("nan") if x is None or (isinstance(x, float) and math.isnan(x)) else 100.0 * float(x)


def _cell(mean: float, lo: float, hi: float) -> str:
    if np.isnan(mean):
        return "-"
    return f"{mean:.2f} [{lo:.1f}, {hi:.1f}]"


def _metric_cell(r: dict, metric: Metric, s: int) -> str:
    mean, lo, hi = (r[f"scenario{s}_{metric.name}_{stat}"] for stat in ("mean", "ci_low", "ci_high"))
    return "-" if np.isnan(mean) else f"{mean:{metric.fmt}} [{lo:{metric.fmt}}, {hi:{metric.fmt}}]"


def _paper_cell(value: float) -> str:
    return "-" if np.isnan(value) else f"{value:.2f}"


def table1_cells(df: pd.DataFrame, scenarios: tuple[int, ...] = SCENARIOS) -> tuple[list[str], list[list[str]]]:
    """Header and text cells shared by the Markdown and the terminal table."""
    more = table1_metrics()
    header = ["Method"] + [f"{ROMAN[s]} (this run)" for s in scenarios] + [f"{ROMAN[s]} (paper)" for s in scenarios]
    header += [f"{ROMAN[s]}: {m.label}" for m in more for s in scenarios]
    body = []
    for r in df.to_dict("records"):
        if r["status"] != "ok":
            ours = [f"not run: {r['reason']}"] + [""] * (len(scenarios) - 1)
            others = [""] * (len(more) * len(scenarios))
        else:
            ours = [_cell(r[f"scenario{s}_mean_pct"], r[f"scenario{s}_ci_low_pct"], r[f"scenario{s}_ci_high_pct"]) for s in scenarios]
            others = [_metric_cell(r, m, s) for m in more for s in scenarios]
        body.append([r["display_name"]] + ours + [_paper_cell(r[f"paper_scenario{s}_pct"]) for s in scenarios] + others)
    return header, body


def table1_markdown(df: pd.DataFrame, scenarios: tuple[int, ...] = SCENARIOS) -> str:
    header, body = table1_cells(df, scenarios)
    esc = [[c.replace("|", "\\|") for c in row] for row in body]
    lines = [
        "| " + " | ".join(header) + " |",
        "| " + " | ".join(["---"] + ["---:"] * (len(header) - 1)) + " |",
        *("| " + " | ".join(row) + " |" for row in esc),
    ]
    return "\n".join(lines) + "\n"


TABLE1_CAPTION = (
    "Frame accuracy (%) per scenario: mean over test instances [bootstrap 95% interval over instances]. "
    "The (paper) columns are the figures Siva & Zhang report in their Table 1, for reference only; "
    "they were measured on the recorded PEAC data with the authors' own features and implementations."
)


def table1_rich(df: pd.DataFrame, title: str = "Table 1", scenarios: tuple[int, ...] = SCENARIOS):
    """A compact terminal table (fits 80 columns): reasons for not-run rows go in the caption."""
    notes = [f"{r['method']}: {r['reason']}" for r in df.to_dict("records") if r["status"] != "ok"]
    caption = "mean [95% interval] over test instances; paper = the paper's Table 1 (I / II / III)"
    table = Table(title=title, caption="\n".join([caption] + [f"not run: {n}" for n in notes]), box=box.SIMPLE_HEAD,
                  caption_justify="left", padding=(0, 1))
    table.add_column("Method", style="bold", no_wrap=True)
    for s in scenarios:
        table.add_column(ROMAN[s], justify="right", no_wrap=True)
    table.add_column("paper", justify="right", style="dim", no_wrap=True)
    for r in df.to_dict("records"):
        if r["status"] != "ok":
            ours = ["not run"] + [""] * (len(scenarios) - 1)
        else:
            ours = [_short_cell(r[f"scenario{s}_mean_pct"], r[f"scenario{s}_ci_low_pct"], r[f"scenario{s}_ci_high_pct"])
                    for s in scenarios]
        paper = [r[f"paper_scenario{s}_pct"] for s in scenarios]
        paper_text = "-" if all(np.isnan(p) for p in paper) else " / ".join("-" if np.isnan(p) else f"{p:.1f}" for p in paper)
        table.add_row(r["method"], *ours, paper_text)
    return table


def _short_cell(mean: float, lo: float, hi: float) -> str:
    return "-" if np.isnan(mean) else f"{mean:.1f} [{lo:.0f}-{hi:.0f}]"
