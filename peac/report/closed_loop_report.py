"""The report's "Following, closed loop" section, read from the files ``peac follow`` wrote.

``REPORT/follow/follow.csv`` (one row per run: method, scenario, instance, then the figures of
``peac.follow.metrics``) and the trajectory plots beside it; ``follow_section`` puts their means
beside the open-loop frame accuracy of ``results.json``, and names the protocol's
``metrics.max_gap_s`` (recorded there), which defines a loss in both loops. The follow stage
writes those files (``peac.follow``), this module only reads them, so the report needs
nothing of the loop.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from peac.report.metrics import Settings
from peac.report.names import read_results
from peac.report.tables import ROMAN

FOLLOW_SUBDIR = "follow"      # REPORT/follow/: the follow stage's output folder
FOLLOW_CSV = "follow.csv"     # one row per run
TRAJ_DIR = "follow_trajectories"
RUN_KEYS = ("method", "scenario", "instance")


def scenario_means(table: pd.DataFrame) -> pd.DataFrame:
    """Mean of every figure per method and scenario (booleans as shares), in the table's method order."""
    order = list(dict.fromkeys(table["method"]))
    num = table.copy()
    for col in ("ever_lost", "completes"):
        num[col] = num[col].astype(float)
    g = num.groupby(["method", "scenario"], sort=False)
    means = g[[c for c in table.columns if c not in RUN_KEYS and c != "steps"]].mean()
    means.insert(0, "runs", g.size())
    means = means.reset_index()
    means["_o"] = means["method"].map({m: i for i, m in enumerate(order)})
    return means.sort_values(["_o", "scenario"], kind="stable").drop(columns="_o").reset_index(drop=True)


def follow_section(report_dir: str | Path) -> list[str]:
    """Markdown lines of the section ([] when the follow stage has not run)."""
    report_dir = Path(report_dir)
    csv = report_dir / FOLLOW_SUBDIR / FOLLOW_CSV
    if not csv.is_file():
        return []
    table = pd.read_csv(csv)
    if table.empty:
        return []
    means = scenario_means(table)
    results = read_results(report_dir) or {}
    # the follow stage and eval read the one setting from the same run's config
    max_gap_s = float(results.get("protocol", {}).get("metrics", {}).get("max_gap_s", Settings.max_gap_s))
    lines = [
        "## Following, closed loop", "",
        "Each method drives the robot (`peac follow`): every step the frame is rendered from where the robot's own "
        "decisions took it, so a miss costs the next frames their view. Open-loop frame accuracy (Table 1) is beside. "
        "Correct detections: steps where the tracked proposal is the person (IoU >= the labels' threshold). Lost: no "
        f"correct detection for more than {max_gap_s:g} s (`metrics.max_gap_s`, as the open-loop losses); in band: "
        "1.5-3 m from the person; completes: within 8 m at the end. "
        f"Means over {int(means['runs'].max())} test instance(s) per scenario; definitions in docs/follow.md; "
        f"per run: `{FOLLOW_SUBDIR}/{FOLLOW_CSV}`.", "",
        "| Method | Scenario | Frame acc., open loop (%) | Correct detections, closed loop (%) | Time to first loss (s) "
        "| In band (%) | Losses | Collisions | Completes (%) |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    methods = results.get("methods", {})
    for r in means.itertuples(index=False):
        summ = methods.get(r.method, {}).get("scenarios", {}).get(str(int(r.scenario)), {})
        acc = summ.get("frame_accuracy", {}).get("mean") if isinstance(summ.get("frame_accuracy"), dict) else None
        name = methods.get(r.method, {}).get("display_name", r.method)
        lines.append(
            f"| {name} | {ROMAN.get(int(r.scenario), r.scenario)} | {'-' if acc is None else f'{100 * acc:.2f}'} "
            f"| {100 * r.correct_detections:.1f} | {r.time_to_first_loss_s:.1f} | {100 * r.in_band:.1f} | {r.losses:.2f} "
            f"| {r.collisions:.2f} | {100 * r.completes:.0f} |"
        )
    lines.append("")
    first = table["method"].iloc[0]
    for s in sorted(table["scenario"].unique()):
        inst = int(table.loc[(table["method"] == first) & (table["scenario"] == s), "instance"].min())
        rel = f"{FOLLOW_SUBDIR}/{TRAJ_DIR}/{first}/scenario{int(s)}_instance{inst:02d}.png"
        if (report_dir / rel).is_file():
            lines += [f"![{first}, Scenario {ROMAN.get(int(s), s)}, instance {inst}]({rel})", ""]
    return lines
