"""``peac eval``: score a trained run on the test instances and write the report."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from peac.cli.app import command, console


@command("eval")
def eval_command(
    run: Path = typer.Option(..., "--run", help="Run folder written by `peac train`."),
    cache: Path = typer.Option(..., "--cache", help="Feature cache the run was trained on (CACHE/ or CACHE/<hash>/)."),
    out: Path = typer.Option(..., "--out", help="Report folder: table1.md/.csv, results.json, figures, report.md."),
    yolo_weights: Optional[Path] = typer.Option(None, "--yolo-weights", help="The YOLO weights file (darknet or ONNX), if it moved since training."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Test instances scored at once (processes); the same scores as one."),
):
    """Table 1, per-instance figures, sensor and modality weights, accuracy against light, the paper's claims checked, the headroom of adaptation, report.md."""
    from peac.report.tables import table1_rich
    from peac.experiment.evaluation import evaluate

    result = evaluate(run, cache, out, yolo_weights=yolo_weights, jobs=jobs)
    console.print(table1_rich(result.table, title=f"Table 1: frame accuracy (%), {result.source} data"))
    console.print(f"report -> {result.report_dir / 'report.md'}", markup=False, highlight=False)
