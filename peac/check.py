"""Validate a dataset root: every problem with its file, and a summary per scenario.

Two depths of image check:

- quick (default): each PNG's IHDR header (signature, size, bit depth, colour type,
  header CRC) and its closing IEND chunk. This catches missing, empty, non-PNG and
  truncated files, a depth image that is not single-channel 16-bit, and color and
  depth of different sizes, while reading 45 bytes per image.
- full (``full=True``): additionally every chunk's CRC, the whole zlib image stream
  inflated to exactly the size the header promises, and every row's filter byte;
  i.e. everything that can make decoding fail, such as damage in the middle of a file
  whose header and end are intact. Images in other formats than PNG are decoded by
  OpenCV in both modes.

Lux and box tables are read by the same readers as the index (``peac.index``), so
whatever ``peac check`` accepts, ``build_index`` accepts too.
"""

from __future__ import annotations

import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from peac.dataset import read_dataset_info
from peac.errors import PeacError
from peac.index import read_boxes_table, read_lux_table
from peac.layout import Layout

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


@dataclass
class CheckReport:
    root: Path
    full: bool
    problems: list[Problem]
    summary: pd.DataFrame
    images_checked: int = 0

    @property
    def ok(self) -> bool:
        """True when the data is usable: no problem was found."""
        return not self.problems


# --- PNG structure ---------------------------------------------------------------------
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
IEND_CHUNK = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
_COLOR_NAMES = {0: "grayscale", 2: "RGB", 3: "palette", 4: "grayscale+alpha", 6: "RGBA"}
# Adam7 passes: (x start, y start, x step, y step)
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))


@dataclass(frozen=True)
class ImageInfo:
    width: int
    height: int
    bit_depth: int
    color_type: int  # PNG colour type; -1 for a non-PNG image decoded by OpenCV
    channels: int

    def describe(self) -> str:
        kind = _COLOR_NAMES.get(self.color_type, f"{self.channels}-channel")
        return f"{self.bit_depth}-bit {kind}"


class ImageProblem(Exception):
    """An image that cannot be used; the message says why."""


def png_info(path: Path, full: bool = False) -> ImageInfo:
    """Size and pixel format from a PNG's header; raises ImageProblem if it is damaged.

    Quick: header and closing IEND chunk only. ``full``: every chunk and the image data.
    """
    try:
        with open(path, "rb") as fh:
            if full:
                data = fh.read()
                head, tail = data[:33], data[-12:]
            else:
                head = fh.read(33)
                size = os.fstat(fh.fileno()).st_size
                if size >= 45:
                    fh.seek(size - 12)
                tail = fh.read(12) if size >= 45 else b""
    except OSError as exc:
        raise ImageProblem(f"cannot be read ({exc.strerror})") from None
    if not head:
        raise ImageProblem("empty file")
    if not head.startswith(PNG_SIGNATURE[: len(head)]) or len(head) < 8:
        raise ImageProblem("not a PNG image")
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise ImageProblem("truncated PNG (no complete IHDR header)")
    if zlib.crc32(head[12:29]) != struct.unpack(">I", head[29:33])[0]:
        raise ImageProblem("damaged PNG header (IHDR CRC mismatch)")
    width, height, bit_depth, color_type, _comp, _filt, interlace = struct.unpack(">IIBBBBB", head[16:29])
    if color_type not in _CHANNELS or width == 0 or height == 0:
        raise ImageProblem(f"invalid PNG header (size {width}x{height}, colour type {color_type})")
    if tail != IEND_CHUNK:
        raise ImageProblem("truncated PNG (file does not end with an IEND chunk)")
    info = ImageInfo(width, height, bit_depth, color_type, _CHANNELS[color_type])
    if full:
        _verify_png_data(data, info, interlace)
    return info


def _verify_png_data(data: bytes, info: ImageInfo, interlace: int) -> None:
    """Every chunk CRC, the complete zlib stream, its exact length and the row filter bytes."""
    pos, idat = 8, []
    while pos < len(data):
        if pos + 12 > len(data):
            raise ImageProblem(f"truncated PNG (chunk header at byte {pos} incomplete)")
        length, ctype = struct.unpack(">I4s", data[pos : pos + 8])
        end = pos + 12 + length
        if end > len(data):
            raise ImageProblem(f"truncated PNG ({ctype.decode('latin-1')} chunk incomplete)")
        if zlib.crc32(data[pos + 4 : pos + 8 + length]) != struct.unpack(">I", data[end - 4 : end])[0]:
            raise ImageProblem(f"damaged PNG ({ctype.decode('latin-1')} chunk CRC mismatch at byte {pos})")
        if ctype == b"IDAT":
            idat.append(data[pos + 8 : pos + 8 + length])
        if ctype == b"IEND":
            break
        pos = end
    if not idat:
        raise ImageProblem("PNG has no image data (no IDAT chunk)")
    inflater = zlib.decompressobj()
    try:
        raw = inflater.decompress(b"".join(idat))
    except zlib.error as exc:
        raise ImageProblem(f"damaged PNG image data ({exc})") from None
    if not inflater.eof:
        raise ImageProblem("damaged PNG image data (compressed stream ends early)")
    bits = info.bit_depth * info.channels
    if interlace:
        passes = [
            ((info.width - x0 + dx - 1) // dx, (info.height - y0 + dy - 1) // dy) for x0, y0, dx, dy in _ADAM7
        ]
    else:
        passes = [(info.width, info.height)]
    rows, expected = [], 0
    for w, h in passes:
        if w and h:
            stride = 1 + (w * bits + 7) // 8
            rows.append(expected + np.arange(h) * stride)
            expected += h * stride
    if len(raw) != expected:
        raise ImageProblem(f"damaged PNG image data ({len(raw)} bytes where the header implies {expected})")
    filters = np.frombuffer(raw, np.uint8)[np.concatenate(rows)]
    if (filters > 4).any():
        raise ImageProblem("damaged PNG image data (invalid row filter)")


def image_info(path: Path, full: bool = False) -> ImageInfo:
    """Header information of any image the layout points at (PNG parsed, others decoded)."""
    if path.suffix.lower() == ".png":
        return png_info(path, full)
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ImageProblem("cannot be decoded (missing, truncated or not an image)")
    bit_depth = 16 if img.dtype == np.uint16 else 8 * img.dtype.itemsize
    channels = 1 if img.ndim == 2 else img.shape[2]
    return ImageInfo(img.shape[1], img.shape[0], bit_depth, {1: 0, 3: 2, 4: 6}.get(channels, -1), channels)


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


def check_instance(root: Path, scenario: int, instance: int, layout: Layout, full: bool = False) -> InstanceCheck:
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
    if lux is not None and len(lux):
        res.lux_min, res.lux_max = float(lux["lux"].min()), float(lux["lux"].max())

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
                info = image_info(path, full)
            except ImageProblem as exc:
                res.unreadable += 1
                res.problems.append(Problem(path, str(exc)))
                continue
            if which == "color":
                sizes[f] = (info.width, info.height)
                continue
            if info.channels != 1 or info.bit_depth != 16:
                res.problems.append(Problem(path, f"depth must be single-channel 16-bit, found {info.describe()}"))
            if f in sizes and sizes[f] != (info.width, info.height):
                cw, ch = sizes[f]
                res.problems.append(Problem(path, f"depth is {info.width}x{info.height} but its color image is {cw}x{ch}"))

    if boxes is not None:
        res.problems.extend(_box_problems(boxes, inst / layout.boxes_file, lux_frames if lux is not None else None, sizes))
        res.labelled = int(boxes["frame"].isin(all_frames).sum())
    return res


def _box_problems(boxes: pd.DataFrame, path: Path, lux_frames: set[int] | None, sizes: dict[int, tuple[int, int]]) -> list[Problem]:
    out = []
    frame = boxes["frame"].to_numpy()
    x, y, w, h = (boxes[c].to_numpy(np.float64) for c in ("x", "y", "w", "h"))
    size = np.array([sizes.get(int(f), (np.nan, np.nan)) for f in frame], dtype=np.float64).reshape(-1, 2)
    nonpos = (w <= 0) | (h <= 0)
    outside = ~nonpos & ((x < 0) | (y < 0) | (x + w > size[:, 0]) | (y + h > size[:, 1]))
    for k in np.flatnonzero(nonpos | outside):
        box = f"x={x[k]:g}, y={y[k]:g}, w={w[k]:g}, h={h[k]:g}"
        if nonpos[k]:
            out.append(Problem(path, f"frame {frame[k]}: box has non-positive size ({box})"))
        else:
            out.append(Problem(path, f"frame {frame[k]}: box ({box}) reaches outside the {size[k, 0]:g}x{size[k, 1]:g} image"))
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

    ``scenarios``: the scenario numbers that must be present (default: those the layout
    names, else whatever is there). ``workers``: threads checking instances in parallel.
    """
    root = Path(root)
    layout = layout or Layout.load()
    problems: list[Problem] = []
    if not root.is_dir():
        problems.append(Problem(root, "dataset root is not a folder"))
        return CheckReport(root, full, problems, pd.DataFrame(columns=SUMMARY_COLUMNS))
    try:
        read_dataset_info(root)
    except PeacError as exc:
        problems.append(Problem(root / "dataset.toml", str(exc).removeprefix(f"{root / 'dataset.toml'}: ")))

    present = layout.scenarios(root)
    expected = sorted(scenarios if scenarios is not None else layout.scenario_names or present)
    if not present:
        problems.append(Problem(root, f"no scenario folders found (looking for {layout.scenario_pattern!r}, see {layout.source})"))
    for s in expected:
        if s not in present:
            problems.append(Problem(layout.scenario_dir(root, s), "missing scenario folder"))

    jobs = []
    for s in sorted(set(expected) | set(present)):
        instances = layout.instances(root, s) if s in present else []
        if s in present and not instances:
            problems.append(Problem(layout.scenario_dir(root, s), f"empty scenario: no instance folders (looking for {layout.instance_pattern!r})"))
        jobs.extend((s, i) for i in instances)

    results = _run(root, jobs, layout, full, progress, workers)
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
    summary = pd.DataFrame(rows, columns=SUMMARY_COLUMNS).astype(
        {"scenario": np.int64, "instances": np.int64, "frames": np.int64, "labelled_frames": np.int64,
         "lux_min": np.float64, "lux_max": np.float64, "missing_files": np.int64, "unreadable_files": np.int64,
         "problems": np.int64}
    )
    return CheckReport(root, full, problems, summary, images_checked=sum(r.images for r in results))


def _run(root, jobs, layout, full, progress, workers) -> list[InstanceCheck]:
    # Reading headers is I/O and zlib work, both of which release the GIL: threads suffice.
    workers = workers or min(8, (os.cpu_count() or 1) * 2)
    from tqdm import tqdm

    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(check_instance, root, s, i, layout, full) for s, i in jobs]
        # disable=None: a bar on a terminal, nothing in logs and pipes
        bar = tqdm(total=len(futures), desc="checking instances", unit="instance", disable=None if progress else True, leave=False)
        out = []
        for fut in futures:  # in job order, so the report is the same on every run
            out.append(fut.result())
            bar.update()
        bar.close()
    return out


def summary_table(report: CheckReport):
    """The per-scenario summary as a rich Table."""
    from rich import box
    from rich.table import Table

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
