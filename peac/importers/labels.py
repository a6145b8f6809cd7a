"""``peac import labels``: person boxes from common annotation formats into ``boxes.csv``.

How each format names its frames (our frames are the instance's ``color/000123.png``):

- ``coco`` (COCO JSON): annotations of the category named ``label`` (default ``person``),
  ``iscrowd`` ones left out; an image's frame is the last number in its ``file_name``
  (``000123.png``, ``color/000123.png`` and ``frame_000123.jpg`` are all frame 123). The
  track id, for ``--track``, is an annotation's ``track_id`` (or ``attributes.track_id``,
  as CVAT writes it, or ``instance_id``).
- ``cvat`` (CVAT for video 1.1 XML): every ``<box>`` of every ``<track>`` labelled
  ``label``; the frame is the box's ``frame`` attribute (the task must hold the instance's
  frames from 0, without a start frame or a frame step); ``outside="1"`` means the person
  has left the view (no box), ``occluded="1"`` boxes are kept (the person is there, partly
  hidden). The track id is the track's ``id``. CVAT for images 1.1 (``<image name=...>``)
  is read too, its frames numbered from the image name as in COCO.
- ``yolo``: a folder of ``.txt`` files, one per frame, each line ``class cx cy w h``
  normalized to [0, 1] by the image size, with an optional sixth column that is the track
  id (as tracker exports write it); the frame is the last number in the file name. The
  person class is ``label``'s line number in ``classes.txt`` or ``obj.names`` beside the
  files (or in the folder above), else class 0 (COCO's person).
- ``mot`` (MOTChallenge ``gt.txt``): ``frame, id, left, top, width, height, conf, class,
  visibility``; MOT frames count from 1, so MOT frame 1 is our frame 0. Rows with conf 0
  (ignored in ground truth) are left out; where a class column is given, only pedestrians
  (1), persons on a vehicle (2) and static persons (7) are people. The track id is ``id``.

One person per frame: with several, ``--track ID`` picks the teammate, and without it a
frame with more than one person is an error that lists those frames. A box for a frame
the instance does not have, or a box reaching outside the image (by more than the one
pixel annotation tools round to), is an error; nothing is written then.
"""

from __future__ import annotations

import csv
import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from peac.atomic import write_text
from peac.check import ImageProblem, image_info
from peac.errors import PeacError
from peac.index import read_lux_table
from peac.layout import Layout

FORMATS = ("coco", "cvat", "yolo", "mot")
EDGE_SLACK_PX = 1.0  # boxes reaching this far past the border are clipped to it (tool rounding)
MOT_PERSON_CLASSES = {1, 2, 7}
CLASS_FILES = ("classes.txt", "obj.names")
_DIGITS = re.compile(r"(\d+)")


@dataclass(frozen=True)
class Box:
    frame: int
    x: float
    y: float
    w: float
    h: float
    track: str | None = None


@dataclass
class LabelsResult:
    boxes_path: Path
    frames: int  # frames in the instance
    labelled: int  # frames given a box
    read: int  # person boxes read from the file
    tracks: list[str]


def frame_from_name(name: str, path: Path) -> int:
    """The last number in a file name without its folders and extension."""
    stem = Path(name.replace("\\", "/")).stem
    numbers = _DIGITS.findall(stem)
    if not numbers:
        raise PeacError(f"image name {name!r} holds no frame number", path=path)
    return int(numbers[-1])


def _track(value) -> str | None:
    if value is None or value == "":
        return None
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return str(value).strip()


# --- formats ---------------------------------------------------------------------------
def read_coco(path: Path, label: str, size_of) -> list[Box]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        images = {im["id"]: im for im in doc["images"]}
        cats = {c["id"]: str(c.get("name", "")) for c in doc.get("categories", [])}
        anns = doc["annotations"]
    except (ValueError, UnicodeDecodeError) as exc:
        raise PeacError(f"not valid COCO JSON ({exc})", path=path) from None
    except (KeyError, TypeError) as exc:
        raise PeacError(f"not a COCO annotation file (no {exc} list)", path=path) from None
    wanted = {cid for cid, name in cats.items() if name.lower() == label.lower()}
    if not wanted:
        raise PeacError(f"no category named {label!r} (categories: {', '.join(sorted(set(cats.values()))) or 'none'}); "
                        "name it with --label", path=path)
    for im in images.values():
        if "width" in im and "height" in im:
            frame = frame_from_name(str(im.get("file_name", "")), path)
            have = size_of(frame, required=False)
            if have is not None and have != (int(im["width"]), int(im["height"])):
                raise PeacError(f"image {im.get('file_name')!r} was labelled at {im['width']}x{im['height']} "
                                f"but frame {frame} is {have[0]}x{have[1]}", path=path)
    out = []
    for k, ann in enumerate(anns):
        try:
            if ann["category_id"] not in wanted or ann.get("iscrowd", 0):
                continue
            im = images[ann["image_id"]]
            x, y, w, h = (float(v) for v in ann["bbox"])
        except (KeyError, TypeError, ValueError) as exc:
            raise PeacError(f"annotation {k}: malformed ({exc!r})", path=path) from None
        attrs = ann.get("attributes") if isinstance(ann.get("attributes"), dict) else {}
        track = _track(ann.get("track_id", attrs.get("track_id", ann.get("instance_id"))))
        out.append(Box(frame_from_name(str(im.get("file_name", "")), path), x, y, w, h, track))
    return out


def read_cvat(path: Path, label: str, size_of) -> list[Box]:
    try:
        tree = ET.parse(path)
    except (ET.ParseError, UnicodeDecodeError) as exc:
        raise PeacError(f"not valid XML ({exc})", path=path) from None
    root = tree.getroot()
    if root.tag != "annotations":
        raise PeacError(f"not a CVAT annotation file (root element <{root.tag}>, expected <annotations>)", path=path)
    task = root.find("meta/task")
    task = task if task is not None else root.find("meta/job")
    if task is not None:
        start = (task.findtext("start_frame") or "0").strip()
        step = (task.findtext("frame_filter") or "").strip()
        if start not in ("", "0") or step not in ("", "step=1"):
            raise PeacError(f"the task starts at frame {start} with frame filter {step!r}: its frame numbers are not "
                            "the instance's; export a task made of all the instance's frames", path=path)

    def box(el, frame: int, track: str | None) -> Box:
        try:
            x1, y1, x2, y2 = (float(el.attrib[k]) for k in ("xtl", "ytl", "xbr", "ybr"))
        except (KeyError, ValueError) as exc:
            raise PeacError(f"frame {frame}: box without valid corners ({exc})", path=path) from None
        return Box(frame, x1, y1, x2 - x1, y2 - y1, track)

    out = []
    for tr in root.iter("track"):
        if tr.attrib.get("label", "").lower() != label.lower():
            continue
        for el in tr.iter("box"):
            if el.attrib.get("outside", "0") == "1":
                continue
            try:
                frame = int(el.attrib["frame"])
            except (KeyError, ValueError):
                raise PeacError(f"track {tr.attrib.get('id')}: a box without a frame number", path=path) from None
            out.append(box(el, frame, _track(tr.attrib.get("id"))))
    for im in root.iter("image"):
        frame = frame_from_name(im.attrib.get("name", ""), path)
        if "width" in im.attrib and "height" in im.attrib:
            have = size_of(frame, required=False)
            want = (int(float(im.attrib["width"])), int(float(im.attrib["height"])))
            if have is not None and have != want:
                raise PeacError(f"image {im.attrib.get('name')!r} was labelled at {want[0]}x{want[1]} but frame {frame} "
                                f"is {have[0]}x{have[1]}", path=path)
        for el in im.iter("box"):
            if el.attrib.get("label", "").lower() == label.lower():
                out.append(box(el, frame, _track(el.attrib.get("group_id"))))
    return out


def _yolo_person_class(folder: Path, label: str) -> int:
    for where in (folder, folder.parent):
        for name in CLASS_FILES:
            f = where / name
            if f.is_file():
                names = [line.strip().lower() for line in f.read_text(encoding="utf-8").splitlines() if line.strip()]
                if label.lower() not in names:
                    raise PeacError(f"no class named {label!r} (classes: {', '.join(names)}); name it with --label", path=f)
                return names.index(label.lower())
    return 0


def read_yolo(path: Path, label: str, size_of) -> list[Box]:
    if not path.is_dir():
        raise PeacError("YOLO labels are a folder of .txt files, one per frame", path=path)
    person = _yolo_person_class(path, label)
    files = sorted(p for p in path.glob("*.txt") if p.name not in CLASS_FILES)
    if not files:
        raise PeacError("no .txt label files in the folder", path=path)
    out = []
    for f in files:
        frame = frame_from_name(f.name, f)
        for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) not in (5, 6):
                raise PeacError(f"line {n}: expected 'class cx cy w h [track]', found {len(parts)} values", path=f)
            try:
                cls, cx, cy, w, h = int(float(parts[0])), *(float(v) for v in parts[1:5])
            except ValueError:
                raise PeacError(f"line {n}: not numbers", path=f) from None
            if cls != person:
                continue
            width, height = size_of(frame, required=True, where=f)
            out.append(Box(frame, (cx - w / 2) * width, (cy - h / 2) * height, w * width, h * height,
                           _track(parts[5]) if len(parts) == 6 else None))
    return out


def read_mot(path: Path, label: str, size_of) -> list[Box]:
    out = []
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise PeacError(f"not a text file ({exc})", path=path) from None
    for n, row in enumerate(rows, 1):
        if not row or not "".join(row).strip():
            continue
        if len(row) < 6:
            raise PeacError(f"line {n}: expected 'frame, id, left, top, width, height, ...', found {len(row)} values", path=path)
        try:
            values = [float(v) for v in row]
        except ValueError:
            raise PeacError(f"line {n}: not numbers", path=path) from None
        frame, track, x, y, w, h = values[:6]
        if len(values) >= 7 and values[6] == 0:
            continue  # ground truth's "ignore" flag
        if len(values) >= 8 and values[7] != -1 and int(values[7]) not in MOT_PERSON_CLASSES:
            continue
        if frame < 1 or not frame.is_integer():
            raise PeacError(f"line {n}: MOT frame numbers are whole numbers from 1, found {frame:g}", path=path)
        out.append(Box(int(frame) - 1, x, y, w, h, _track(track)))
    return out


READERS = {"coco": read_coco, "cvat": read_cvat, "yolo": read_yolo, "mot": read_mot}


# --- from boxes to boxes.csv -----------------------------------------------------------
def ranges(frames) -> str:
    """``[1, 2, 3, 7]`` -> ``"1-3, 7"`` (at most eight ranges, then a count)."""
    frames = sorted(set(int(f) for f in frames))
    spans, start = [], None
    for i, f in enumerate(frames):
        if start is None:
            start = f
        if i + 1 == len(frames) or frames[i + 1] != f + 1:
            spans.append(f"{start}" if start == f else f"{start}-{f}")
            start = None
    more = f" and {len(spans) - 8} more" if len(spans) > 8 else ""
    return ", ".join(spans[:8]) + more


def import_labels(
    file: str | Path,
    root: str | Path,
    scenario: int,
    instance: int,
    fmt: str,
    *,
    track: str | None = None,
    label: str = "person",
) -> LabelsResult:
    """Write ``boxes.csv`` of one instance from an annotation file (see the module docstring)."""
    path = Path(file)
    if fmt not in READERS:
        raise PeacError(f"unknown label format {fmt!r} (known: {', '.join(FORMATS)})", path=path)
    if not path.exists():
        raise PeacError("no such file", path=path)
    layout = Layout()
    inst = layout.instance_dir(Path(root), scenario, instance)
    if not inst.is_dir():
        raise PeacError("no such instance (import its bag first)", path=inst)
    frames = read_lux_table(inst / layout.lux_file, layout)["frame"].tolist()
    known = set(frames)
    sizes: dict[int, tuple[int, int] | None] = {}

    def size_of(frame: int, required: bool = True, where: Path | None = None):
        if frame not in sizes:
            try:
                info = image_info(layout.color_path(inst, frame))
                sizes[frame] = (info.width, info.height)
            except ImageProblem:
                sizes[frame] = None
        if sizes[frame] is None and required:
            raise PeacError(f"labels for frame {frame}, which the instance does not have (frames "
                            f"{ranges(frames) if frames else 'none'})", path=where or path)
        return sizes[frame]

    boxes = READERS[fmt](path, label, size_of)
    missing = sorted({b.frame for b in boxes} - known)
    if missing:
        raise PeacError(f"labels for frames that do not exist in {inst.name}: {ranges(missing)} "
                        f"(it has frames {ranges(frames) if frames else 'none'})", path=path)
    tracks = sorted({b.track for b in boxes if b.track is not None}, key=lambda t: (len(t), t))
    if track is not None:
        if not tracks:
            raise PeacError(f"--track {track}: the file has no track ids", path=path)
        if str(track) not in tracks:
            raise PeacError(f"no track {track} (tracks: {', '.join(tracks)})", path=path)
        boxes = [b for b in boxes if b.track == str(track)]
    per_frame: dict[int, list[Box]] = {}
    for b in boxes:
        per_frame.setdefault(b.frame, []).append(b)
    crowded = [f for f, bs in per_frame.items() if len(bs) > 1]
    if crowded:
        hint = f" (tracks {', '.join(tracks)})" if tracks and track is None else ""
        fix = "pick the teammate with --track ID" if track is None else "the track has more than one box in a frame"
        raise PeacError(f"more than one {label} in frames {ranges(crowded)}{hint}: {fix}", path=path)

    rows, outside = ["frame,x,y,w,h"], []
    for f in sorted(per_frame):
        b = per_frame[f][0]
        width, height = size_of(f, required=True)
        x1, y1, x2, y2 = b.x, b.y, b.x + b.w, b.y + b.h
        if not all(math.isfinite(v) for v in (x1, y1, x2, y2)) or b.w <= 0 or b.h <= 0 \
                or x1 < -EDGE_SLACK_PX or y1 < -EDGE_SLACK_PX or x2 > width + EDGE_SLACK_PX or y2 > height + EDGE_SLACK_PX:
            outside.append(f)
            continue
        x1, y1 = round(max(x1, 0.0), 2), round(max(y1, 0.0), 2)
        w, h = round(min(x2, width) - x1, 2), round(min(y2, height) - y1, 2)
        w, h = min(w, width - x1), min(h, height - y1)
        if w <= 0 or h <= 0:
            outside.append(f)
            continue
        rows.append(f"{f},{x1:.2f},{y1:.2f},{w:.2f},{h:.2f}")
    if outside:
        b = per_frame[outside[0]][0]
        width, height = size_of(outside[0])
        raise PeacError(f"boxes outside the {width}x{height} image or of no size in frames {ranges(outside)} "
                        f"(frame {outside[0]}: x={b.x:g}, y={b.y:g}, w={b.w:g}, h={b.h:g})", path=path)
    target = inst / layout.boxes_file
    write_text(target, "\n".join(rows) + "\n")
    return LabelsResult(target, len(frames), len(rows) - 1, len(boxes), tracks)
