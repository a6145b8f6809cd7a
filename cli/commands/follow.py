"""``peac follow``: closed-loop teammate following on the synthetic scenes of a trained run."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from peac.cli.app import command, console
from peac.errors import PeacError


@command("follow")
def follow_command(
    run: Path = typer.Option(..., "--run", help="Run folder written by `peac train` (on a synthetic dataset)."),
    out: Path = typer.Option(..., "--out", help="Folder for follow.csv, follow.md and follow_trajectories/."),
    methods: Optional[List[str]] = typer.Option(None, "--methods", "-m",
                                                help="Methods, e.g. ROPA,Fusion (default: every trained one; Oracle = the true box)."),
    scenarios: Optional[str] = typer.Option(None, "--scenarios", help="Scenarios to follow in, e.g. 1,3 (default: all of the test split)."),
    runs: Optional[int] = typer.Option(None, "--runs", help="At most this many test instances per scenario (default: all)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sensor noise along the closed-loop runs."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Runs in parallel (processes)."),
    record: Optional[Path] = typer.Option(None, "--record", help="Also write the frames as dataset roots RECORD/<method>/."),
):
    """Every method follows the person through every test instance, seeing what its own driving shows it."""
    from peac.follow import follow

    chosen = None
    if scenarios:
        try:
            chosen = [int(s) for s in scenarios.split(",") if s.strip()]
        except ValueError:
            raise PeacError(f"--scenarios must be numbers like 1,2,3, not {scenarios!r}") from None
    result = follow(run, out, methods=methods, scenarios=chosen, runs=runs, seed=seed, jobs=jobs, record=record,
                    progress=True)
    for name, reason in result.not_run.items():
        console.print(f"not run {name}: {reason}", markup=False, highlight=False)
    console.print((result.out / "follow.md").read_text(encoding="utf-8"), markup=False, highlight=False)
    console.print(f"{len(result.ran)} run(s) done, {len(result.skipped)} up to date -> {result.out / 'follow.csv'}",
                  markup=False, highlight=False)
