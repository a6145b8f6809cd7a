"""The report's "Following, closed loop" section and the ``peac reproduce`` stage that fills it.

The stage runs ``peac follow`` on the run ``peac reproduce`` trained, for a few methods and
two test instances per scenario, into ``REPORT/follow/``; ``follow_section`` puts its means
beside the open-loop frame accuracy of ``results.json``.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from peac.report.tables import ROMAN

FOLLOW_SUBDIR = "follow"
STAGE_METHODS = ("ROPA", "Fusion", "mCNN", "HOG")
STAGE_RUNS = 2  # test instances per scenario


def follow_section(report_dir: str | Path) -> list[str]:
    """Markdown lines of the section ([] when the follow stage has not run)."""
    from peac.report.names import read_results
    from peac.follow.runner import FOLLOW_CSV, TRAJ_DIR, scenario_means

    report_dir = Path(report_dir)
    csv = report_dir / FOLLOW_SUBDIR / FOLLOW_CSV
    if not csv.is_file():
        return []
    table = pd.read_csv(csv)
    if table.empty:
        return []
    means = scenario_means(table)
    results = read_results(report_dir) or {}
    lines = [
        "## Following, closed loop", "",
        "Each method drives the robot (`peac follow`): every step the frame is rendered from where the robot's own "
        "decisions took it, so a miss costs the next frames their view. Open-loop frame accuracy (Table 1) is beside. "
        "Correct detections: steps where the tracked proposal is the person (IoU >= the labels' threshold). Lost: no "
        "correct detection for more than 2 s; in band: 1.5-3 m from the person; completes: within 8 m at the end. "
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


def follow_stage(run_dir: Path, report_dir: Path, jobs: int, progress: bool, run_fp, seed: int = 0):
    """The ``follow`` stage of ``peac reproduce``: up to date while the run and these settings are."""
    from peac.report.page import render_report
    from peac.experiment.stamps import Stage, content_fingerprint
    from peac.follow.runner import FOLLOW_CSV, follow

    out = Path(report_dir) / FOLLOW_SUBDIR

    def methods() -> list[str]:
        from peac.experiment.train import read_run

        info = read_run(run_dir)
        return [m for m in STAGE_METHODS if info["methods"].get(m, {}).get("status") == "trained"]

    def run() -> None:
        chosen = methods()
        if chosen:
            follow(run_dir, out, methods=chosen, runs=STAGE_RUNS, seed=seed, jobs=jobs, progress=progress)
            render_report(report_dir)  # the report gains its closed-loop section

    def output_fp():
        return content_fingerprint([out / FOLLOW_CSV], out) if (out / FOLLOW_CSV).is_file() else None

    return Stage("follow", lambda: {"run": run_fp(), "methods": STAGE_METHODS, "runs": STAGE_RUNS, "seed": seed},
                 output_fp, run)
