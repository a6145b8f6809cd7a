"""``peac sweep``: Fig. 7, cross-validated accuracy over a grid of alpha, beta and feature_scale."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from peac.cli.app import command, console


@command("sweep")
def sweep_command(
    cache: Path = typer.Option(..., "--cache", help="Feature cache (CACHE/ or CACHE/<hash>/) written by `peac extract`."),
    out: Path = typer.Option(..., "--out", help="Folder for fig7_sweep.csv, sweep.json (the choice `peac train --sweep` reads) and figures/fig7_sweep.png (a report folder adds Fig. 7 to report.md)."),
    config: Optional[Path] = typer.Option(None, "--config", help="Experiment config (default: configs/experiment.toml)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="Override one value, e.g. sweep.alphas=[0.1,1] (repeatable)."),
    features: Optional[Path] = typer.Option(None, "--features", help="Feature config naming the cache (default: configs/features.toml)."),
):
    """Cross-validate over Scenario I training instances (folds by instance) for each alpha, beta, feature_scale."""
    from rich.table import Table
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.sweep import sweep

    cfg = load_experiment_config(config, set_ or [])
    result = sweep(cache, out, cfg, feature_config_path=features)
    best = result.best
    full = result.grid
    grid = full[full["feature_scale"] == best["feature_scale"]]
    betas = sorted(grid["beta"].unique())
    table = Table(title=f"Fig. 7: {grid['method'].iloc[0]} frame accuracy (%), {int(grid['folds'].iloc[0])}-fold CV by instance, "
                        f"feature_scale = {best['feature_scale']:g}")
    table.add_column("alpha \\ beta", justify="right")
    for b in betas:
        table.add_column(f"{b:g}", justify="right")
    for a, g in grid.groupby("alpha", sort=True):
        acc = dict(zip(g["beta"], g["frame_accuracy"]))
        table.add_row(f"{a:g}", *(f"{100 * acc[b]:.2f}" if b in acc else "-" for b in betas))
    console.print(table)
    line = full[(full["alpha"] == best["alpha"]) & (full["beta"] == best["beta"])].sort_values("feature_scale")
    console.print(f"at alpha={best['alpha']:g} beta={best['beta']:g}, by feature_scale: "
                  + ", ".join(f"{k:g}: {100 * a:.2f}" for k, a in zip(line["feature_scale"], line["frame_accuracy"])),
                  markup=False, highlight=False)
    console.print(f"best: alpha={best['alpha']:g} beta={best['beta']:g} feature_scale={best['feature_scale']:g} "
                  f"({100 * best['frame_accuracy']:.2f}%) -> {result.out_dir}", markup=False, highlight=False)
