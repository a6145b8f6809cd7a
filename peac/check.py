"""Validate a dataset root: every problem with its file, and a summary per scenario.

Two depths of image check (``peac.validate``, shared with ``peac extract``): quick
(default), each PNG's header and closing IEND chunk, 45 bytes per image; full
(``full=True``), additionally every chunk's CRC and the whole image stream. Images in
other formats than PNG are decoded by OpenCV in both modes. Every image must have the
size of ``dataset.toml``'s camera.

Lux and box tables are read by the same readers as the index (``peac.index``), so
whatever ``peac check`` accepts, ``build_index`` accepts too.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from rich import box
from rich.table import Table

from peac.dataset import read_dataset_info
from peac.errors import PeacError
from peac.index import has_lux, read_boxes_table, read_lux_table
from peac.layout import Layout
from peac.progress import track
from peac.validate import (  # noqa: F401  (ImageInfo, png_info: part of this module's interface)
    ImageInfo,
    ImageProblem,
    box_problems,
    camera_size_problem,
    depth_format_problem,
    image_info,
    png_info,
)

SUMMARY_COLUMNS = [
    "scenario", "name", "instances", "frames", "labelled_frames",
    "lux_min", "lux_max", "missing_files", "unreadable_files", "problems",
]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with one file (or folder)."""

    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


# The protocol trains on Scenario I and holds its last instances out (peac.split.make_split),
# so training needs two of them; Scenarios II and III are test-only.
TRAIN_SCENARIO = 1
MIN_TRAIN_INSTANCES = 2
ROMAN = {1: "I", 2: "II", 3: "III"}


def _names(scenarios) -> str:
    return ", ".join(ROMAN.get(s, str(s)) for s in scenarios)


def usable_stages(instances: dict[int, int], expected: list[int]) -> str:
    """Which stages a root with these instance counts per scenario can feed (one rule for
    ``peac check`` and ``peac import``): a root with only some scenarios is usable for the
    stages that need only those."""
    present = sorted(s for s, n in instances.items() if n > 0)
    if not present:
        return "no stage (no instance)"
    which = "all scenarios" if all(s in present for s in expected) else f"Scenario {_names(present)} only"
    if instances.get(TRAIN_SCENARIO, 0) < MIN_TRAIN_INSTANCES:
        have = instances.get(TRAIN_SCENARIO, 0)
        return (f"{which}: extract only (training needs at least {MIN_TRAIN_INSTANCES} Scenario "
                f"{_names([TRAIN_SCENARIO])} instances, this root has {have})")
    if which == "all scenarios":
        return f"all stages: extract, train on Scenario {_names([TRAIN_SCENARIO])} and evaluate on {_names(present)}"
    return f"{which}: extract, train on {_names([TRAIN_SCENARIO])} and evaluate on {_names(present)}"


@dataclass
class CheckReport:
    root: Path
    full: bool
    problems: list[Problem]
    summary: pd.DataFrame
    images_checked: int = 0
    absent: list[int] = field(default_factory=list)  # scenarios the layout names that the root does not hold
    expected: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what is usable but limited (instances without lux)

    @property
    def ok(self) -> bool:
        """True when the data is usable: no problem was found (absent scenarios are none; see ``stages``)."""
        return not self.problems

    @property
    def stages(self) -> str:
        """What the root can feed, e.g. "Scenario I only: extract, train on I and evaluate on I"."""
        counts = {int(r.scenario): int(r.instances) for r in self.summary.itertuples(index=False)}
        return usable_stages(counts, self.expected)


# --- one instance ----------------------------------------------------------------------
@dataclass
class InstanceCheck:
    """What one instance holds and what is wrong with it."""

    scenario: int
    frames: int = 0
    labelled: int = 0
    lux_min: float = np.nan
    lux_max: float = np.nan
    missing: int = 0
    unreadable: int = 0
    images: int = 0
    problems: list[Problem] = field(default_factory=list)
    without_lux: bool = False


def _table(reader, path: Path, layout: Layout, res: InstanceCheck, what: str) -> pd.DataFrame | None:
    if not path.is_file():
        res.missing += 1
        res.problems.append(Problem(path, f"missing {what} file"))
        return None
    try:
        return reader(path, layout)
    except PeacError as exc:
        res.unreadable += 1
        res.problems.append(Problem(path, str(exc).removeprefix(f"{path}: ")))
        return None


def _gaps(frames: np.ndarray) -> list[tuple[int, int]]:
    """(first missing, last missing) for every hole in a sorted array of frame numbers."""
    jumps = np.flatnonzero(np.diff(frames) > 1)
    return [(int(frames[j]) + 1, int(frames[j + 1]) - 1) for j in jumps]


def check_instance(root: Path, scenario: int, instance: int, layout: Layout, full: bool = False, camera=None) -> InstanceCheck:
    """Every problem of one instance; ``camera`` (dataset.toml's) fixes the size every image must have."""
    res = InstanceCheck(scenario)
    inst = layout.instance_dir(root, scenario, instance)
    if not any(inst.iterdir()):
        res.problems.append(Problem(inst, "empty instance: the folder holds no files"))
        return res
    lux = _table(read_lux_table, inst / layout.lux_file, layout, res, "lux")
    boxes = _table(read_boxes_table, inst / layout.boxes_file, layout, res, "box")
    color, depth = layout.frame_files(inst, "color"), layout.frame_files(inst, "depth")
    lux_frames = set(lux["frame"].tolist()) if lux is not None else set()
    all_frames = np.array(sorted(lux_frames | set(color) | set(depth)), dtype=np.int64)
    res.frames = len(all_frames)
    if res.frames == 0:
        res.problems.append(Problem(inst, "empty instance: no lux rows and no images"))
        return res
    for first, last in _gaps(all_frames):
        span = f"frame {first} is" if first == last else f"frames {first}-{last} are"
        res.problems.append(Problem(inst, f"frame numbers have a gap: {span} missing"))
    if lux is not None and has_lux(lux):
        res.lux_min, res.lux_max = float(lux["lux"].min()), float(lux["lux"].max())
    res.without_lux = lux is not None and len(lux) > 0 and not has_lux(lux)

    # images against lux rows
    sizes: dict[int, tuple[int, int]] = {}
    for which, files in (("color", color), ("depth", depth)):
        if lux is not None:
            for f in sorted(set(files) - lux_frames):
                res.problems.append(Problem(files[f], f"image of frame {f} has no row in {layout.lux_file}"))
            absent = sorted(lux_frames - set(files))
            res.missing += len(absent)
            pattern = layout.color_pattern if which == "color" else layout.depth_pattern
            folder = (inst / pattern).parent
            if absent and not files and not folder.is_dir():
                res.problems.append(Problem(folder, f"missing {which} folder ({len(absent)} frames in {layout.lux_file} have no {which} image)"))
            else:
                for f in absent:
                    path = layout.color_path(inst, f) if which == "color" else layout.depth_path(inst, f)
                    res.problems.append(Problem(path, f"missing {which} image of frame {f}"))
        for f, path in files.items():
            res.images += 1
            try:
                info = image_info(path)
                wrong_size = camera_size_problem(info.width, info.height, camera)
                if wrong_size is None and full:  # never inflate an image of the wrong size
                    info = image_info(path, full=True)
            except ImageProblem as exc:
                res.unreadable += 1
                res.problems.append(Problem(path, str(exc)))
                continue
            if which == "color":
                sizes[f] = (info.width, info.height)
            else:
                wrong_format = depth_format_problem(info)
                if wrong_format is not None:
                    res.problems.append(Problem(path, wrong_format))
                if f in sizes and sizes[f] != (info.width, info.height):  # the more telling of two size problems
                    cw, ch = sizes[f]
                    wrong_size = f"depth is {info.width}x{info.height} but its color image is {cw}x{ch}"
            if wrong_size is not None:
                res.problems.append(Problem(path, wrong_size))

    if boxes is not None:
        res.problems.extend(_box_problems(boxes, inst / layout.boxes_file, lux_frames if lux is not None else None, sizes))
        res.labelled = int(boxes["frame"].isin(all_frames).sum())
    return res


def _box_problems(boxes: pd.DataFrame, path: Path, lux_frames: set[int] | None, sizes: dict[int, tuple[int, int]]) -> list[Problem]:
    out = [Problem(path, message) for message in box_problems(boxes, sizes)]
    frame = boxes["frame"].to_numpy()
    if lux_frames is not None:
        for f in frame[~np.isin(frame, list(lux_frames))]:
            out.append(Problem(path, f"frame {f} has a box but no row in the lux file"))
    return out


# --- the whole root --------------------------------------------------------------------
def check_dataset(
    root: str | Path,
    layout: Layout | None = None,
    full: bool = False,
    *,
    scenarios: list[int] | None = None,
    progress: bool = False,
    workers: int | None = None,
) -> CheckReport:
    """Validate ``root``; never raises for bad data, every problem is in the report.

    ``scenarios``: the scenario numbers that must be present, a problem if one is not (as
    for a downloaded release). By default the layout's named scenarios are expected but
    each may be absent: the report's ``stages`` then says what the root can feed.
    ``workers``: threads checking instances in parallel.
    """
    root = Path(root)
    layout = layout or Layout.load()
    problems: list[Problem] = []
    if not root.is_dir():
        problems.append(Problem(root, "dataset root is not a folder"))
        return CheckReport(root, full, problems, pd.DataFrame(columns=SUMMARY_COLUMNS))
    camera = None
    try:
        camera = read_dataset_info(root).camera
    except PeacError as exc:
        problems.append(Problem(root / "dataset.toml", str(exc).removeprefix(f"{root / 'dataset.toml'}: ")))

    present = layout.scenarios(root)
    expected = sorted(scenarios if scenarios is not None else layout.scenario_names or present)
    if not present:
        problems.append(Problem(root, f"no scenario folders found (looking for {layout.scenario_pattern!r}, see {layout.source})"))
    absent = [s for s in expected if s not in present]
    if scenarios is not None:
        problems.extend(Problem(layout.scenario_dir(root, s), "missing scenario folder") for s in absent)

    jobs = []
    for s in sorted(set(expected) | set(present)):
        instances = layout.instances(root, s) if s in present else []
        if s in present and not instances:
            problems.append(Problem(layout.scenario_dir(root, s), f"empty scenario: no instance folders (looking for {layout.instance_pattern!r})"))
        jobs.extend((s, i) for i in instances)

    results = _run(root, jobs, layout, full, progress, workers, camera)
    rows = []
    for s in sorted(set(expected) | set(present)):
        mine = [r for (js, _), r in zip(jobs, results) if js == s]
        lo = [r.lux_min for r in mine if not np.isnan(r.lux_min)]
        hi = [r.lux_max for r in mine if not np.isnan(r.lux_max)]
        rows.append({
            "scenario": s,
            "name": layout.scenario_names.get(s, ""),
            "instances": len(mine),
            "frames": sum(r.frames for r in mine),
            "labelled_frames": sum(r.labelled for r in mine),
            "lux_min": min(lo) if lo else np.nan,
            "lux_max": max(hi) if hi else np.nan,
            "missing_files": sum(r.missing for r in mine) + (s not in present),
            "unreadable_files": sum(r.unreadable for r in mine),
            "problems": sum(len(r.problems) for r in mine),
        })
    for r in results:
        problems.extend(r.problems)
    dark = [layout.instance_dir(root, s, i) for (s, i), r in zip(jobs, results) if r.without_lux]
    notes = [without_lux_note(dark, root)] if dark else []
    summary = pd.DataFrame(rows, columns=SUMMARY_COLUMNS).astype(
        {"scenario": np.int64, "instances": np.int64, "frames": np.int64, "labelled_frames": np.int64,
         "lux_min": np.float64, "lux_max": np.float64, "missing_files": np.int64, "unreadable_files": np.int64,
         "problems": np.int64}
    )
    return CheckReport(root, full, problems, summary, images_checked=sum(r.images for r in results), absent=absent,
                       expected=expected, notes=notes)


def without_lux_note(instances: list[Path], root: Path) -> str:
    """One line naming the instances recorded without lux and what that means for the stages."""
    names = ", ".join(str(Path(p).relative_to(root)) if Path(p).is_relative_to(root) else str(p) for p in instances)
    return (f"note: {len(instances)} instance(s) recorded without lux ({names}): usable, but ROPA's light context "
            "and the light-split report sections say the context is missing for them")


def _run(root, jobs, layout, full, progress, workers, camera) -> list[InstanceCheck]:
    # Reading headers is I/O and zlib work, both of which release the GIL: threads suffice.
    workers = workers or min(8, (os.cpu_count() or 1) * 2)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(check_instance, root, s, i, layout, full, camera) for s, i in jobs]
        # in job order, so the report is the same on every run
        return [fut.result() for fut in track(futures, "checking instances", enabled=progress, unit="instances")]


def summary_table(report: CheckReport):
    """The per-scenario summary as a rich Table."""
    mode = "full decode" if report.full else "quick: headers and file ends"
    table = Table(title=f"{report.root} ({mode})", title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 1), collapse_padding=True)
    table.add_column("scen-\nario", justify="right", no_wrap=True)
    table.add_column("name", overflow="fold", min_width=10)
    for h in ("inst-\nances", "frames", "label-\nled", "lux\nmin", "lux\nmax", "missing\nfiles", "unread-\nable", "prob-\nlems"):
        table.add_column(h, justify="right", no_wrap=True)
    for row in report.summary.itertuples(index=False):
        table.add_row(
            str(row.scenario), row.name, str(row.instances), str(row.frames), str(row.labelled_frames),
            _lux(row.lux_min), _lux(row.lux_max), str(row.missing_files), str(row.unreadable_files), str(row.problems),
        )
    return table


def _lux(value: float) -> str:
    if np.isnan(value):
        return "-"
    return f"{value:.0f}" if value >= 1000 else f"{value:.3g}"
