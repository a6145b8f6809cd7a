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
    check: str = typer.Option(None, "--check", metavar="NAME", help="Run every check of the method contract on the method NAME (one that consumes features), one line per check; exit 1 if any fails."),
):
    """List every registered method (Table-1 order, then plug-ins) and why any cannot run; or check one."""
    from rich.table import Table
    from peac.baselines.registry import get_method, load_methods, method_table
    from peac.baselines.testing import check_registered
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.train import params_for
    from peac.features import MODALITY_NAMES

    cfg = load_experiment_config(config)
    if check is not None:
        results = check_registered(get_method(check), params_for(cfg, check, yolo_weights))
        for r in results:
            console.print(f"{r.check}: {r.status}" + (f": {r.message}" if r.message else ""), markup=False, highlight=False, soft_wrap=True)
        bad = [r for r in results if not r.ok]
        console.print(f"{check}: {len(results) - len(bad)} of {len(results)} checks hold", markup=False, highlight=False)
        if bad:
            raise typer.Exit(1)
        return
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
