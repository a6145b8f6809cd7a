"""``peac extract``: proposals and six feature modalities of every frame, cached as parquet."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import typer

from peac.cli.app import command, console, err_console, one_line


def _pct(value: float) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{100 * value:.1f}%"


@command("extract")
def extract_command(
    root: Path = typer.Argument(..., help="Dataset root (see docs/dataset-format.md)."),
    cache: Path = typer.Option(..., "--cache", help="Cache folder; features go to CACHE/<feature-config-hash>/."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Worker processes on this machine (one instance each at a time)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Run on a Dask cluster instead, e.g. tcp://HOST:8786."),
    force: bool = typer.Option(False, "--force", help="Rebuild every instance, even those up to date."),
    layout: Optional[Path] = typer.Option(None, "--layout", help="Layout config of the root (default: configs/layout.toml)."),
    features: Optional[Path] = typer.Option(None, "--features", help="Feature config (default: configs/features.toml)."),
):
    """Propose person regions in every frame, compute HOG, LBP, GIST on color and depth, cache them.

    Reruns skip instances whose cache is up to date; an interrupted run resumes.
    """
    from rich.table import Table
    from peac.extract import extract_dataset

    summary = extract_dataset(root, cache, jobs=jobs, scheduler=scheduler, force=force, layout=layout, feature_config_path=features)
    for r in summary.failed:
        err_console.print(f"error: {one_line(r.reason)}", markup=False, highlight=False, soft_wrap=True)

    table = Table(title="proposal recall (IoU >= threshold) per scenario")
    for name in ("scenario", "instances", "persons", "recall", "bright", "dark"):
        table.add_column(name, justify="right")
    for row in summary.recall_by_scenario().itertuples(index=False):
        table.add_row(
            str(row.scenario), str(row.instances), str(row.persons_all),
            _pct(row.recall_all), _pct(row.recall_bright), _pct(row.recall_dark),
        )
    console.print(table)
    rate = summary.frames_written() / summary.seconds if summary.seconds > 0 else 0.0
    console.print(
        f"{summary.count('written')} written, {summary.count('skipped')} up to date, {summary.count('failed')} failed "
        f"({summary.frames_written()} frames in {summary.seconds:.1f} s, {rate:.1f} frames/s) -> {summary.cache_dir}",
        markup=False, highlight=False,
    )
    if summary.failed:
        raise typer.Exit(2)
