"""``peac check ROOT``: validate a dataset root and print a summary per scenario."""

from __future__ import annotations

from pathlib import Path

import typer

from peac.cli.app import command, console, fail, one_line


@command("check")
def check(
    root: Path = typer.Argument(..., help="Dataset root (the folder holding dataset.toml)."),
    layout_file: Path = typer.Option(None, "--layout", help="Layout config for differently named recordings (default: configs/layout.toml)."),
    full: bool = typer.Option(False, "--full", help="Decode every image fully instead of reading headers and file ends."),
):
    """Validate a dataset root: list every problem with its file; exit 0 when usable, 2 when not."""
    from peac.check import check_dataset, summary_table
    from peac.layout import Layout

    report = check_dataset(root, Layout.load(layout_file), full=full, progress=True)
    if len(report.summary):
        console.print(summary_table(report))
    for problem in report.problems:
        console.print(one_line(str(problem)), markup=False, highlight=False, soft_wrap=True)
    for note in report.notes:
        console.print(one_line(note), markup=False, highlight=False, soft_wrap=True)
    if not report.ok:
        raise fail(f"{root}: {len(report.problems)} problem(s), the dataset is not usable", 2)
    console.print(f"ok: {report.images_checked} images checked, the dataset is usable for {report.stages}", markup=False, highlight=False)
