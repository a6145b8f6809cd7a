"""Writing one instance of a dataset root: the counterpart of the readers in ``peac.index``.

Every producer of a dataset root (``peac synth``, ``peac import bag``, ``peac import labels``,
the recorder of ``peac follow``, the tests' fake data) writes an instance's files here, so the
tables' headers and number formats, the PNG frames and ``meta.json`` are written in one place:

- ``staged_instance(final)``: the instance is built in a hidden folder beside its final place
  and swapped in whole (``peac.atomic.staged_folder``); an error, Ctrl-C or SIGTERM removes
  the hidden folder, a run killed outright leaves it to ``remove_dead_stagings``, which every
  producer calls for the scenario folders it writes into (one rule: its pid no longer runs
  and no live writer holds it).
- ``InstanceFolderWriter``: the frames, one at a time, then the tables and ``meta.json``, into
  a folder (the staging folder; the tests' fake data writes in place).
- ``write_boxes``: ``boxes.csv`` alone, replaced atomically (``peac import labels``).

An instance recorded without a lux sensor has empty lux cells (``lux_column`` left blank on
every row): the frame numbers and times stay, and the stages that need lux say the context is
missing (``peac.index.read_lux_table``).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Callable, Iterable, Iterator, Mapping, Sequence

import cv2
import numpy as np

from peac.atomic import clean_stale, fsync_tree, remove_stale, staged_folder, write_text
from peac.diskfull import full_disk_error, is_full
from peac.errors import PeacError
from peac.layout import Layout

PngEncoder = Callable[[np.ndarray], bytes]
Box = Sequence[float]
LEGACY_PARTIAL = ".partial-"  # the staging name before staged_folder: .instance_NN.partial-PID


def opencv_png(level: int | None = 3) -> PngEncoder:
    """PNG bytes of a BGR (OpenCV order) color or a 16-bit depth image, deflate ``level``
    (None: OpenCV's own default settings)."""
    params = [] if level is None else [cv2.IMWRITE_PNG_COMPRESSION, level]

    def encode(img: np.ndarray) -> bytes:
        ok, buf = cv2.imencode(".png", img, params)
        if not ok:
            raise ValueError(f"cannot encode a {img.dtype} image of shape {img.shape} as PNG")
        return buf.tobytes()

    return encode


def lux_header(layout: Layout) -> str:
    return f"{layout.lux_frame_column},{layout.lux_time_column},{layout.lux_column}"


def boxes_header(layout: Layout) -> str:
    return ",".join((layout.boxes_frame_column, *layout.box_columns))


def _box_cell(v) -> str:
    """A pixel coordinate: a whole-pixel extent (a rendered mask's) as an integer, else 2 decimals."""
    return str(int(v)) if isinstance(v, (int, np.integer)) else f"{float(v):.2f}"


def boxes_text(boxes: Mapping[int, Box] | Iterable[tuple[int, Box]], layout: Layout | None = None) -> str:
    """``boxes.csv`` of boxes (x, y, w, h in pixels) by frame, in frame order, as the layout spells it."""
    layout = layout or Layout()
    items = sorted(boxes.items() if isinstance(boxes, Mapping) else boxes, key=lambda fb: fb[0])
    rows = [boxes_header(layout)]
    for frame, (x, y, w, h) in items:
        if layout.box_format == "xyxy":
            w, h = x + w, y + h
        rows.append(f"{int(frame)},{_box_cell(x)},{_box_cell(y)},{_box_cell(w)},{_box_cell(h)}")
    return "\n".join(rows) + "\n"


def lux_text(times_s: Sequence[float], lux: Sequence[float] | None, decimals: int = 4, layout: Layout | None = None) -> str:
    """``lux.csv``: frame k at ``times_s[k]`` with ``lux[k]``; ``lux`` None: no lux sensor (empty cells)."""
    layout = layout or Layout()
    if lux is not None and len(lux) != len(times_s):
        raise ValueError(f"{len(lux)} lux values for {len(times_s)} frames")
    rows = [lux_header(layout)]
    for k, t in enumerate(times_s):
        rows.append(f"{k},{t:.6f}," + ("" if lux is None else f"{lux[k]:.{decimals}f}"))
    return "\n".join(rows) + "\n"


def meta_text(meta: Mapping) -> str:
    """``meta.json``: sorted keys, indented, a final newline, so equal content gives equal bytes."""
    return json.dumps(meta, indent=2, sort_keys=True, allow_nan=False) + "\n"


def write_boxes(instance_dir: Path, boxes: Mapping[int, Box] | Iterable[tuple[int, Box]], layout: Layout | None = None) -> Path:
    """Replace an existing instance's ``boxes.csv`` atomically; returns its path."""
    layout = layout or Layout()
    target = Path(instance_dir) / layout.boxes_file
    write_text(target, boxes_text(boxes, layout))
    return target


class InstanceFolderWriter:
    """One instance's files in ``folder`` (a staging folder: ``staged_instance``): frames first
    (``add``), numbered from 0, then the tables and ``meta.json`` (``finish``).

    ``png`` encodes the frames as the producer's frames come (``opencv_png``: BGR; the bag
    importer's encoder takes RGB); ``lux_decimals`` is how many decimals ``lux.csv`` keeps.
    """

    def __init__(self, folder: Path, layout: Layout | None = None, png: PngEncoder | None = None, lux_decimals: int = 4):
        self.folder, self.layout = Path(folder), layout or Layout()
        self.png = png or opencv_png()
        self.lux_decimals = lux_decimals
        self.frames = 0
        self.finished = False
        for pattern in (self.layout.color_pattern, self.layout.depth_pattern):
            (self.folder / pattern.format(frame=0)).parent.mkdir(parents=True, exist_ok=True)

    def add(self, color: np.ndarray, depth: np.ndarray) -> int:
        """Write the next frame's color and depth images; returns its number."""
        k = self.frames
        for path, img in ((self.layout.color_path(self.folder, k), color), (self.layout.depth_path(self.folder, k), depth)):
            try:
                data = self.png(img)
            except ValueError as exc:  # an image the encoder cannot write (its shape or type)
                raise PeacError(str(exc), path=path) from None
            try:
                with open(path, "wb") as fh:
                    fh.write(data)
            except OSError as exc:
                if is_full(exc):  # named by where it goes (staged_folder: the instance, not its staging)
                    raise full_disk_error(exc, path) from None
                raise
        self.frames += 1
        return k

    def keep(self, first: int, last: int) -> None:
        """Keep only frames ``first..last``, renumbered from 0 (an importer drops the frames
        outside its lux readings once it knows them)."""
        layout, folder = self.layout, self.folder
        for k in list(range(first)) + list(range(last + 1, self.frames)):
            layout.color_path(folder, k).unlink()
            layout.depth_path(folder, k).unlink()
        if first:
            for k in range(first, last + 1):  # ascending: each target was freed before
                os.replace(layout.color_path(folder, k), layout.color_path(folder, k - first))
                os.replace(layout.depth_path(folder, k), layout.depth_path(folder, k - first))
        self.frames = last - first + 1

    def finish(self, times_s: Sequence[float], lux: Sequence[float] | None, boxes: Mapping[int, Box],
               meta: Mapping, tables: Mapping[str, str] | None = None) -> None:
        """``lux.csv`` (``lux`` None: recorded without lux), ``boxes.csv``, any producer's own
        ``tables`` (name -> text) and ``meta.json`` (``staged_instance`` flushes them to disk)."""
        if len(times_s) != self.frames:
            raise ValueError(f"{len(times_s)} frame times for {self.frames} frames")
        layout, folder = self.layout, self.folder
        files = {layout.lux_file: lux_text(times_s, lux, self.lux_decimals, layout),
                 layout.boxes_file: boxes_text(boxes, layout), **(tables or {}), layout.meta_file: meta_text(meta)}
        for name, text in files.items():
            (folder / name).write_text(text, encoding="utf-8")
        self.finished = True


def owned_by_writer(layout: Layout, tables: Iterable[str] = ()) -> Callable[[str], bool]:
    """The files of an instance its writer replaces (the frames, the tables, meta.json and the
    producer's own ``tables``); any other file a user put in the instance folder is carried
    over to the new version."""
    frame_dirs = tuple(p.rpartition("/")[0] + "/" for p in (layout.color_pattern, layout.depth_pattern) if "/" in p)
    names = {layout.lux_file, layout.boxes_file, layout.meta_file, *tables}

    def owned(rel: str) -> bool:
        return rel in names or rel.startswith(frame_dirs)

    return owned


@contextlib.contextmanager
def staged_instance(final: Path, layout: Layout | None = None, tables: Iterable[str] = ()) -> Iterator[Path]:
    """A hidden folder beside the instance folder ``final`` to build it in; swapped in whole when
    the block ends without an exception (a previous version goes only then), removed otherwise.
    ``tables``: the producer's own files besides the layout's (synth's truth.csv)."""
    layout = layout or Layout()
    final = Path(final)
    remove_dead_stagings(final.parent)
    with staged_folder(final, owned_by_writer(layout, tables)) as stage:
        yield stage
        fsync_tree(stage)


@contextlib.contextmanager
def write_instance(final: Path, layout: Layout | None = None, png: PngEncoder | None = None,
                   lux_decimals: int = 4, tables: Iterable[str] = ()) -> Iterator[InstanceFolderWriter]:
    """``staged_instance`` with an ``InstanceFolderWriter`` in it; the block must ``finish`` it."""
    with staged_instance(final, layout, tables) as stage:
        writer = InstanceFolderWriter(stage, layout, png, lux_decimals)
        yield writer
        if not writer.finished:
            raise RuntimeError(f"the writer of {final} was not finished")


def remove_dead_stagings(scenario_dir: Path) -> None:
    """Remove what dead writers left in a scenario folder: half-built instances (and a previous
    version a swap had moved aside: put back if its instance is missing). Those of live writers
    stay."""
    try:
        names = sorted(os.listdir(scenario_dir))
    except (FileNotFoundError, NotADirectoryError):
        return
    targets = set()
    for name in names:
        for tag in (".new-", ".old-"):
            if name.startswith(".") and tag in name:
                targets.add(name[1:name.rindex(tag)])
    for target in sorted(targets):
        clean_stale(Path(scenario_dir) / target)
    remove_stale(scenario_dir, f".*{LEGACY_PARTIAL}", wildcard=True)
