"""``peac methods``: the registered methods, what each consumes, and whether it can run."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from peac.cli.app import command, console


@command("methods")
def methods(
    config: Path = typer.Option(None, "--config", help="Experiment config whose [methods.NAME] tables apply (default: configs/experiment.toml)."),
    yolo_weights: Path = typer.Option(None, "--yolo-weights", help="Another YOLO than the default YOLOv3-tiny: darknet .weights (its .cfg beside it) or a YOLOv5/YOLOv8 ONNX file."),
    as_json: bool = typer.Option(False, "--json", help="Print the table as JSON."),
):
    """List every registered method (Table-1 order, then plug-ins) and why any cannot run."""
    from rich.table import Table
    from peac.baselines.registry import load_methods, method_table
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.train import params_for
    from peac.features import MODALITY_NAMES

    cfg = load_experiment_config(config)
    params = {name: params_for(cfg, name, yolo_weights) for name in load_methods()}
    rows = method_table(params)
    if as_json:
        console.print_json(json.dumps(rows))
        return
    table = Table(title="methods")
    for col in ("method", "reported as", "consumes", "modalities", "available"):
        table.add_column(col)
    for r in rows:
        table.add_row(
            r["name"], r["display_name"], r["consumes"],
            "all" if tuple(r["modalities"]) == MODALITY_NAMES else ", ".join(r["modalities"]) or "-",
            "yes" if r["available"] else f"no: {r['reason']}",
        )
    console.print(table)
