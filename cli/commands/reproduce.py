"""``peac reproduce``: the whole benchmark, each stage skipped when up to date."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from peac.cli.app import command, console, err_console


@command("reproduce")
def reproduce_command(
    data: Optional[Path] = typer.Option(None, "--data", help="Dataset root (default: OUT/data, then $PEAC_DATA, else synthesize)."),
    out: Path = typer.Option(Path("."), "--out", help="Base folder for data/, cache/, runs/, reports/ (default: here)."),
    preset: str = typer.Option("small", "--preset", help="Synthetic preset made when no data is found: mini, small or paper."),
    jobs: int = typer.Option(2, "--jobs", "-j", help="Worker processes for synthesis, extraction, training, scoring and following."),
    methods: Optional[List[str]] = typer.Option(None, "--methods", "-m", help="Methods to train (default: all registered)."),
    config: Optional[Path] = typer.Option(None, "--config", help="Experiment config (default: configs/experiment.toml)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="Override one config value: TABLE.KEY=VALUE (repeatable)."),
    yolo_weights: Optional[Path] = typer.Option(None, "--yolo-weights", help="Another YOLO than the default YOLOv3-tiny: darknet .weights (its .cfg beside it) or a YOLOv5/YOLOv8 ONNX file."),
    seed: int = typer.Option(0, "--seed", help="Seed of the synthetic dataset."),
):
    """Synthesize (if no data), check, extract, sweep, train, eval: everything, resumable."""
    from peac.report.tables import table1_rich
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.reproduce import reproduce

    cfg = load_experiment_config(config, set_ or [])

    def log(message: str) -> None:
        err_console.print(message, markup=False, highlight=False)

    result = reproduce(out, data=data, preset=preset, jobs=jobs, cfg=cfg, methods=methods,
                       yolo_weights=yolo_weights, seed=seed, log=log)
    if result.table is not None:
        console.print(table1_rich(result.table, title="Table 1: frame accuracy (%)"))
    total = sum(result.seconds.values())
    console.print(f"report -> {result.report / 'report.md'} ({total:.0f} s)", markup=False, highlight=False)
