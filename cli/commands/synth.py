"""``peac synth OUT``: write a physically modelled synthetic PEAC dataset."""

from __future__ import annotations

from pathlib import Path

import typer

from peac.cli.app import command, console

# peac.synth loads when the command runs, not at start-up; tests/test_import_startup.py
# checks these names against peac.synth.PRESETS
PRESET_NAMES = ("mini", "small", "paper")


@command("synth")
def synth(
    out: Path = typer.Argument(..., help="Dataset root to write (created; an interrupted run resumes)."),
    preset: str = typer.Option("small", "--preset", help=f"Size: {', '.join(PRESET_NAMES)}."),
    seed: int = typer.Option(0, "--seed", help="Random seed: the same seed gives the same bytes."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Instances rendered in parallel (processes)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
):
    """Synthesize a PEAC dataset: mine drift, indoor-outdoor and all-day scenarios."""
    from peac.synth import synthesize
    from peac.synth.summary import summarize

    root = synthesize(out, preset=preset, seed=seed, jobs=jobs, progress=progress)
    s = summarize(root)
    console.print(
        f"synthetic PEAC ({preset}, seed {seed}) at {root}: {s['instances']} instances, "
        f"{s['frames']} frames, {s['labelled']} with a person, lux {s['lux_min']:.1f}-{s['lux_max']:.0f}",
        highlight=False,
    )
