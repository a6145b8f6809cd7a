"""``peac import bag`` and ``peac import labels``: real recordings and their annotations in."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from peac.check import summary_table
from peac.cli.app import app, command, console, fail
from peac.importers.bag import import_bag
from peac.importers.config import ImportConfig
from peac.importers.labels import import_labels

import_app = typer.Typer(help="Bring real recordings in: ROS bags to instances, annotation files to boxes.csv.",
                         no_args_is_help=True, rich_markup_mode=None)
app.add_typer(import_app, name="import")


def _say(text: str) -> None:
    console.print(text, markup=False, highlight=False, soft_wrap=True)


@command("bag", group=import_app)
def import_bag_command(
    bags: List[Path] = typer.Argument(..., help="One recording: a ROS 1 .bag (or its split files), a ROS 2 bag folder, or .db3/.mcap files."),
    out: Path = typer.Option(..., "--out", help="Dataset root to write into (created; other instances are kept)."),
    scenario: int = typer.Option(..., "--scenario", help="Scenario number (1 mine, 2 indoor-outdoor, 3 all day)."),
    instance: int = typer.Option(..., "--instance", help="Instance number within the scenario."),
    topics: Optional[Path] = typer.Option(None, "--topics", help="Topic config for another robot (default: configs/import.toml)."),
    color_topic: Optional[str] = typer.Option(None, "--color-topic", help="Color topic (sensor_msgs/Image or CompressedImage)."),
    depth_topic: Optional[str] = typer.Option(None, "--depth-topic", help="Depth topic (Image 16UC1/32FC1 or compressedDepth)."),
    lux_topic: Optional[str] = typer.Option(None, "--lux-topic", help="Lux topic (sensor_msgs/Illuminance or std_msgs/Float32/Float64)."),
    tolerance: Optional[float] = typer.Option(None, "--tolerance", help="Pairing tolerance in seconds (default 1/60)."),
    every: int = typer.Option(1, "--every", help="Keep every K-th frame."),
    force: bool = typer.Option(False, "--force", help="Replace an instance imported from other bags or options."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar (on a terminal)."),
):
    """Import one ROS recording as ROOT/scenarioK/instance_NN, then run `peac check` on the root."""
    cfg = ImportConfig.load(topics).override(color=color_topic, depth=depth_topic, lux=lux_topic, tolerance_s=tolerance)
    r = import_bag(bags, out, scenario, instance, cfg, every=every, force=force, progress=progress)
    if r.skipped:
        _say(f"{r.instance_dir}: already imported from these bags with these options, skipped ({r.frames} frames)")
    else:
        t = r.topics
        _say(f"{r.instance_dir}: {r.frames} frames in {r.seconds:.1f} s ({r.frames_per_second:.1f} frames/s), {r.fps:g} fps")
        _say(f"  color {t['color']}: {r.color_messages} messages; depth {t['depth']}: {r.depth_messages} messages; "
             f"lux {t['lux']}: {r.lux_readings} readings")
        _say(f"  dropped: {r.unpaired_color} color without depth, {r.unpaired_depth} depth without color, "
             f"{r.out_of_order} out of order, {r.every_dropped} by --every, {r.lux_dropped} outside the lux readings"
             + (f", {r.lux_invalid} invalid lux readings skipped" if r.lux_invalid else ""))
        cam = r.camera
        _say(f"  camera {cam['width']}x{cam['height']} fx={cam['fx']:.1f} fy={cam['fy']:.1f} cx={cam['cx']:.1f} "
             f"cy={cam['cy']:.1f} from {r.intrinsics}")
    for note in r.notes:
        _say(f"  note: {note}")
    _report_check(r.check)


def _report_check(report) -> None:
    if report is None:
        return
    if len(report.summary):
        console.print(summary_table(report))
    for problem in report.problems:
        _say(str(problem))
    if not report.ok:
        raise fail(f"{report.root}: {len(report.problems)} problem(s), the dataset is not usable", 2)
    _say(f"ok: {report.images_checked} images checked, the dataset is usable")


@command("labels", group=import_app)
def import_labels_command(
    file: Path = typer.Argument(..., help="Annotation file (COCO JSON, CVAT XML, MOT gt.txt) or folder (YOLO .txt files)."),
    root: Path = typer.Option(..., "--root", help="Dataset root holding the instance."),
    scenario: int = typer.Option(..., "--scenario", help="Scenario number."),
    instance: int = typer.Option(..., "--instance", help="Instance number."),
    fmt: str = typer.Option(..., "--format", help="coco, cvat, yolo or mot (see docs/recording.md for how frames are matched)."),
    track: Optional[str] = typer.Option(None, "--track", help="Track id of the followed person when several are labelled."),
    label: str = typer.Option("person", "--label", help="Category, label or class name of people in the file."),
):
    """Write the instance's boxes.csv from an annotation file (one person per frame)."""
    r = import_labels(file, root, scenario, instance, fmt.lower(), track=track, label=label)
    which = f" (track {track})" if track else ""
    _say(f"{r.boxes_path}: {r.labelled} of {r.frames} frames have a box{which}")
