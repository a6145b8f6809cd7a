"""``peac train``: fit the selected methods on the Scenario I training split."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from peac.cli.app import command, console


@command("train")
def train_command(
    cache: Path = typer.Option(..., "--cache", help="Feature cache (CACHE/ or CACHE/<hash>/) written by `peac extract`."),
    out: Path = typer.Option(..., "--out", help="Run folder to write the models, training log and config into."),
    methods: Optional[List[str]] = typer.Option(None, "--methods", "-m", help="Methods to train, e.g. ROPA,SRAL (default: all registered)."),
    config: Optional[Path] = typer.Option(None, "--config", help="Experiment config (default: configs/experiment.toml)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="Override one config value: TABLE.KEY=VALUE (repeatable)."),
    features: Optional[Path] = typer.Option(None, "--features", help="Feature config naming the cache (default: configs/features.toml)."),
    yolo_weights: Optional[Path] = typer.Option(None, "--yolo-weights", help="Another YOLO than the default YOLOv3-tiny: darknet .weights (its .cfg beside it) or a YOLOv5/YOLOv8 ONNX file."),
    sweep: Optional[Path] = typer.Option(None, "--sweep", help="Folder written by `peac sweep`: ROPA (CV) is trained with its chosen alpha, beta, feature_scale."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Methods trained at once (processes), the costliest first."),
):
    """Train every selected method on about 4,000 frames of Scenario I; write the models into RUN/."""
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.train import train

    cfg = load_experiment_config(config, set_ or [])
    result = train(cache, out, cfg, methods=methods, feature_config_path=features, yolo_weights=yolo_weights,
                   sweep=sweep, jobs=jobs)
    for name in result.trained:
        console.print(f"trained {name} in {result.seconds[name]:.1f} s", markup=False, highlight=False)
    for name, reason in result.not_run.items():
        console.print(f"not run {name}: {reason}", markup=False, highlight=False)
    console.print(f"{result.train_frames} training frames ({result.train_rows} proposal rows) -> {result.run_dir}",
                  markup=False, highlight=False)
