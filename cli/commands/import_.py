"""``peac import bag`` and ``peac import labels``: real recordings and their annotations in."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from peac.cli.app import app, command, console, fail

# the importers (numpy, OpenCV, pandas, rosbags) load when a command runs, not at start-up

import_app = typer.Typer(help="Bring real recordings in: ROS bags to instances, annotation files to boxes.csv.",
                         no_args_is_help=True, rich_markup_mode=None)
app.add_typer(import_app, name="import")


def _say(text: str) -> None:
    console.print(text, markup=False, highlight=False, soft_wrap=True)


@command("bag", group=import_app)
def import_bag_command(
    bags: List[Path] = typer.Argument(..., help="One recording: a ROS 1 .bag (or its split files), a ROS 2 bag folder, or .db3/.mcap files."),
    out: Optional[Path] = typer.Option(None, "--out", help="Dataset root to write into (created; other instances are kept)."),
    scenario: Optional[int] = typer.Option(None, "--scenario", help="Scenario number (1 mine, 2 indoor-outdoor, 3 all day)."),
    instance: Optional[int] = typer.Option(None, "--instance", help="Instance number within the scenario."),
    list_topics: bool = typer.Option(False, "--list", help="List the bag's topics and which would be imported, then stop."),
    topics: Optional[Path] = typer.Option(None, "--topics", help="Topic config for another robot (default: configs/import.toml)."),
    color_topic: Optional[str] = typer.Option(None, "--color-topic", help="Color topic (sensor_msgs/Image or CompressedImage)."),
    depth_topic: Optional[str] = typer.Option(None, "--depth-topic", help="Depth topic (Image 16UC1/32FC1 or compressedDepth)."),
    lux_topic: Optional[str] = typer.Option(None, "--lux-topic", help="Lux topic (sensor_msgs/Illuminance or std_msgs/Float32/Float64)."),
    lux_constant: Optional[float] = typer.Option(None, "--lux-constant", help="No lux sensor: give every frame this light level (lux)."),
    tolerance: Optional[float] = typer.Option(None, "--tolerance", help="Pairing tolerance in seconds (default 1/60)."),
    every: int = typer.Option(1, "--every", help="Keep every K-th frame."),
    force: bool = typer.Option(False, "--force", help="Replace an instance imported from other bags or options."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar (on a terminal)."),
):
    """Import one ROS recording as ROOT/scenarioK/instance_NN, then run `peac check` on the root."""
    from peac.importers.bag import import_bag, list_bag
    from peac.importers.config import ImportConfig

    cfg = ImportConfig.load(topics).override(color=color_topic, depth=depth_topic, lux=lux_topic, tolerance_s=tolerance,
                                             lux_constant=lux_constant)
    if list_topics:
        _print_listing(list_bag(bags, cfg))
        return
    missing = [name for name, value in (("--out", out), ("--scenario", scenario), ("--instance", instance)) if value is None]
    if missing:
        raise fail(f"peac import bag: give {', '.join(missing)} (or --list to see the bag's topics)", 2)
    r = import_bag(bags, out, scenario, instance, cfg, every=every, force=force, progress=progress)
    if r.skipped:
        _say(f"{r.instance_dir}: already imported from these bags with these options, skipped ({r.frames} frames)")
    else:
        t = r.topics
        _say(f"{r.instance_dir}: {r.frames} frames in {r.seconds:.1f} s ({r.frames_per_second:.1f} frames/s), {r.fps:g} fps")
        lux = f"lux {t['lux']}: {r.lux_readings} readings" if t.get("lux") else f"lux: {r.lux_source}"
        _say(f"  color {t['color']}: {r.color_messages} messages; depth {t['depth']}: {r.depth_messages} messages; {lux}")
        _say(f"  dropped: {r.unpaired_color} color without depth, {r.unpaired_depth} depth without color, "
             f"{r.out_of_order} out of order, {r.every_dropped} by --every, {r.lux_dropped} outside the lux readings"
             + (f", {r.lux_invalid} invalid lux readings skipped" if r.lux_invalid else ""))
        cam = r.camera
        _say(f"  camera {cam['width']}x{cam['height']} fx={cam['fx']:.1f} fy={cam['fy']:.1f} cx={cam['cx']:.1f} "
             f"cy={cam['cy']:.1f} from {r.intrinsics}")
    for note in r.notes:
        _say(f"  note: {note}")
    _report_check(r.check)


def _print_listing(listing) -> None:
    from rich.table import Table

    table = Table(title=f"{listing.label}: {len(listing.rows)} topics over {listing.duration_s:.1f} s",
                  title_justify="left", box=None, pad_edge=False, padding=(0, 1))
    for head, justify in (("topic", "left"), ("type", "left"), ("messages", "right"), ("avg Hz", "right"), ("encoding", "left")):
        table.add_column(head, justify=justify, overflow="fold")
    for row in listing.rows:
        table.add_row(row.topic, row.msgtype, str(row.count), f"{row.rate_hz:.1f}", row.encoding)
    console.print(table)
    _say("would import:")
    for role, choice in listing.choice.items():
        _say(f"  {role:<12} {choice.topic or '-'}  ({choice.why})")


def _report_check(report) -> None:
    from peac.check import summary_table

    if report is None:
        return
    if len(report.summary):
        console.print(summary_table(report))
    for problem in report.problems:
        _say(str(problem))
    for note in report.notes:
        _say(note)
    if not report.ok:
        raise fail(f"{report.root}: {len(report.problems)} problem(s), the dataset is not usable", 2)
    _say(f"ok: {report.images_checked} images checked, the dataset is usable for {report.stages}")


@command("labels", group=import_app)
def import_labels_command(
    file: Path = typer.Argument(..., help="Annotation file (COCO JSON, CVAT XML, MOT gt.txt) or folder (YOLO .txt files)."),
    root: Path = typer.Option(..., "--root", help="Dataset root holding the instance."),
    scenario: int = typer.Option(..., "--scenario", help="Scenario number."),
    instance: int = typer.Option(..., "--instance", help="Instance number."),
    fmt: Optional[str] = typer.Option(None, "--format", help="coco, cvat, yolo or mot (default: from the name; see docs/recording.md)."),
    track: Optional[str] = typer.Option(None, "--track", help="Track id of the followed person when several are labelled."),
    label: str = typer.Option("person", "--label", help="Category, label or class name (or YOLO class number) of people in the file."),
    clip: bool = typer.Option(True, "--clip/--no-clip", help="Clip boxes running past the image edge (--no-clip refuses them)."),
    force: bool = typer.Option(False, "--force", help="Replace boxes.csv even when the file gives no box."),
):
    """Write the instance's boxes.csv from an annotation file (one person per frame)."""
    from peac.importers.labels import import_labels

    r = import_labels(file, root, scenario, instance, fmt.lower() if fmt else None, track=track, label=label,
                      clip=clip, force=force)
    which = f" (track {track})" if track else ""
    _say(f"{r.boxes_path}: {r.labelled} of {r.frames} frames have a box{which}")
    for note in r.notes:
        _say(f"  note: {note}")
