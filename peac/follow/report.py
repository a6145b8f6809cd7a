"""The ``follow`` stage of ``peac reproduce``: closed-loop runs into ``REPORT/follow/``.

The stage runs ``peac follow`` on the run ``peac reproduce`` trained, for a few methods and
two test instances per scenario; the report's section on it (``peac.report.following``)
reads what it wrote.
"""

from __future__ import annotations

from pathlib import Path

from peac.experiment.stamps import Stage, content_fingerprint
from peac.experiment.runs import read_run
from peac.follow.runner import FOLLOW_CSV, follow
from peac.report.following import FOLLOW_SUBDIR
from peac.report.page import render_report

STAGE_METHODS = ("ROPA", "Fusion", "mCNN", "HOG")
STAGE_RUNS = 2  # test instances per scenario


def follow_stage(run_dir: Path, report_dir: Path, jobs: int, progress: bool, run_fp, seed: int = 0):
    """The ``follow`` stage of ``peac reproduce``: up to date while the run and these settings are."""
    out = Path(report_dir) / FOLLOW_SUBDIR

    def methods() -> list[str]:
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
