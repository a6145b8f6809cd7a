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
  person class is ``label``'s place in ``classes.txt``, ``obj.names`` or the ``names`` of a
  YOLOv8 ``data.yaml``, looked for beside the files and up to two folders above
  (``labels/train/`` under the dataset's root); a number given as ``label`` is the class
  itself. With no names file, only ``person`` is known: COCO's class 0.
- ``mot`` (MOTChallenge ``gt.txt``): ``frame, id, left, top, width, height, conf, class,
  visibility``; MOT frames count from 1, so MOT frame 1 is our frame 0. Rows with conf 0
  (ignored in ground truth) are left out; where a class column is given, only pedestrians
  (1), persons on a vehicle (2) and static persons (7) are people. The track id is ``id``.

One person per frame: with several, ``--track ID`` picks the teammate, and without it a
frame with more than one person is an error that lists those frames. A box for a frame
the instance does not have is an error; nothing is written then. A box running past the
image edge (MOT ground truth keeps the whole person of someone half out of view) is
clipped to the image and counted; one whose part inside the image is less than
``MIN_VISIBLE`` of it is dropped and counted; ``clip=False`` refuses any box reaching out
by more than the pixel annotation tools round to.

A result with no box never replaces a ``boxes.csv`` that has boxes, unless ``force``: a
wrong ``--label`` or class file must not wipe good labels. Files the readers cannot make
sense of are a one-line error naming the file, whatever is wrong inside them.
"""

from __future__ import annotations

import csv
import json
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from peac.check import ImageProblem, image_info
from peac.errors import PeacError
from peac.index import read_lux_table
from peac.instance_writer import write_boxes
from peac.layout import Layout

FORMATS = ("coco", "cvat", "yolo", "mot")
EDGE_SLACK_PX = 1.0  # with clip=False, boxes reaching this far past the border are clipped to it (tool rounding)
MIN_VISIBLE = 0.25  # a clipped box keeping less than this fraction of its area inside the image is dropped
MOT_PERSON_CLASSES = {1, 2, 7}
CLASS_FILES = ("classes.txt", "obj.names", "data.yaml")
TEXT = "utf-8-sig"  # UTF-8, with or without the byte-order mark Windows editors write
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
    clipped: int = 0  # boxes cut to the image
    hidden: int = 0  # boxes dropped: less than MIN_VISIBLE of them inside the image
    notes: list[str] = field(default_factory=list)


def frame_from_name(name: str, path: Path) -> int:
    """The last number in a file name without its folders and extension."""
    stem = Path(name.replace("\\", "/")).stem
    numbers = _DIGITS.findall(stem)
    if not numbers:
        raise PeacError(f"image name {name!r} holds no frame number", path=path)
    return int(numbers[-1])


def _track(value) -> str | None:
    """A track id as text; ``1``, ``1.0`` and ``"1.0"`` are all track ``"1"``."""
    if value is None or value == "":
        return None
    if isinstance(value, str):
        value = value.strip()
        try:
            number = float(value)
        except ValueError:
            return value
        value = number
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return str(value).strip()


def detect_format(path: Path) -> str:
    """The label format from the file: a folder is YOLO, ``.json`` COCO, ``.xml`` CVAT, ``.txt`` MOT."""
    if path.is_dir():
        return "yolo"
    by_suffix = {".json": "coco", ".xml": "cvat", ".txt": "mot", ".csv": "mot"}
    fmt = by_suffix.get(path.suffix.lower())
    if fmt is None:
        raise PeacError(f"cannot tell the label format from the name; give --format ({', '.join(FORMATS)})", path=path)
    return fmt


# --- formats ---------------------------------------------------------------------------
def _hashable(value):
    """A JSON value usable as a key: COCO ids are numbers or strings, anything else is no id."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(f"id {json.dumps(value)[:40]} is not a number or a string")
    return value


def read_coco(path: Path, label: str, size_of) -> list[Box]:
    try:
        doc = json.loads(path.read_text(encoding=TEXT))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise PeacError(f"not valid COCO JSON ({exc})", path=path) from None
    if not isinstance(doc, dict) or not all(isinstance(doc.get(k), list) for k in ("images", "annotations")):
        raise PeacError("not a COCO annotation file (no images and annotations lists)", path=path)
    if not all(isinstance(x, dict) for k in ("images", "annotations", "categories") for x in doc.get(k) or []):
        raise PeacError("not a COCO annotation file (images, annotations and categories must be lists of objects)", path=path)
    images: dict = {}
    for im in doc["images"]:
        if "id" not in im:
            raise PeacError(f"image {im.get('file_name')!r} has no id", path=path)
        if _hashable(im["id"]) in images:  # an annotation would land on whichever came last
            raise PeacError(f"two images have id {im['id']!r} ({images[_hashable(im['id'])].get('file_name')!r} and "
                            f"{im.get('file_name')!r}): their annotations cannot be told apart", path=path)
        images[_hashable(im["id"])] = im
    cats = {_hashable(c.get("id")): str(c.get("name", "")) for c in doc.get("categories") or []}
    anns = doc["annotations"]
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
            if _hashable(ann["category_id"]) not in wanted or ann.get("iscrowd", 0):
                continue
            im = images[_hashable(ann["image_id"])]
            x, y, w, h = (float(v) for v in ann["bbox"])
        except (KeyError, TypeError, ValueError) as exc:
            raise PeacError(f"annotation {k}: malformed ({exc!r})", path=path) from None
        attrs = ann.get("attributes") if isinstance(ann.get("attributes"), dict) else {}
        if not isinstance(im.get("file_name", ""), (str, int)):
            raise PeacError(f"annotation {k}: its image's file_name is not a name", path=path)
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

    seen = {el.attrib.get("label", "") for el in root.iter() if el.tag in ("track", "box")}
    seen |= {(el.findtext("name") or "").strip() for el in root.iter("label")}  # meta/task/labels/label/name
    if label.lower() not in {n.lower() for n in seen} and seen - {""}:
        raise PeacError(f"no label named {label!r} (labels: {', '.join(sorted(seen - {''})[:20])}); name it with --label", path=path)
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


def yaml_names(text: str, path: Path) -> list[str]:
    """The ``names`` of a YOLOv8 ``data.yaml``: a flow list, a block list or an ``id: name`` map."""
    lines = text.splitlines()
    for k, line in enumerate(lines):
        if not line.startswith("names:"):
            continue
        rest = line[len("names:"):].split(" #")[0].strip()
        if rest.startswith("["):
            flow = rest
            j = k
            while "]" not in flow and j + 1 < len(lines):
                j += 1
                flow += lines[j].strip()
            return [_unquote(v) for v in flow.strip("[]").split(",") if v.strip()]
        if rest:
            break
        items: dict[int, str] = {}
        for row in lines[k + 1:]:
            if not row.strip() or row.lstrip().startswith("#"):
                continue
            if not row[0].isspace() and not row.startswith("-"):
                break
            entry = row.strip()
            if entry.startswith("-"):
                items[len(items)] = _unquote(entry[1:])
            elif ":" in entry:
                key, value = entry.split(":", 1)
                if not key.strip().isdigit():
                    break
                items[int(key)] = _unquote(value)
        if items and sorted(items) == list(range(len(items))):
            return [items[i] for i in range(len(items))]
        break
    raise PeacError("no class names list (names: [...], a list, or 0: name lines) in this data.yaml", path=path)


def _unquote(value: str) -> str:
    return value.split(" #")[0].strip().strip("'\"").strip()


def _yolo_person_class(folder: Path, label: str) -> tuple[int, str]:
    """(class number of ``label``, where it was found)."""
    places = [folder, folder.parent, folder.parent.parent]
    if label.strip().isdigit():
        return int(label), "given as a number by --label"
    for where in places:
        for name in CLASS_FILES:
            f = where / name
            if f.is_file():
                text = f.read_text(encoding=TEXT)
                names = yaml_names(text, f) if name == "data.yaml" else [x.strip() for x in text.splitlines() if x.strip()]
                lowered = [n.lower() for n in names]
                if label.lower() not in lowered:
                    raise PeacError(f"no class named {label!r} (classes: {', '.join(names[:40]) or 'none'}); "
                                    "name it with --label (a name or a class number)", path=f)
                return lowered.index(label.lower()), str(f)
    if label.lower() == "person":
        return 0, "class 0, COCO's person (no class names file found)"
    looked = ", ".join(str(w / n) for w in dict.fromkeys(places) for n in CLASS_FILES)
    raise PeacError(f"no class named {label!r}: no class names file found (looked for {looked}); "
                    "add one, or give the class number with --label", path=folder)


def read_yolo(path: Path, label: str, size_of) -> list[Box]:
    if not path.is_dir():
        raise PeacError("YOLO labels are a folder of .txt files, one per frame", path=path)
    person, _where = _yolo_person_class(path, label)
    files = sorted(p for p in path.glob("*.txt") if p.name not in CLASS_FILES)
    if not files:
        raise PeacError("no .txt label files in the folder", path=path)
    out = []
    for f in files:
        frame = frame_from_name(f.name, f)
        try:
            text = f.read_text(encoding=TEXT)
        except UnicodeDecodeError as exc:
            raise PeacError(f"not a text file ({exc})", path=f) from None
        for n, line in enumerate(text.splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) not in (5, 6):
                raise PeacError(f"line {n}: expected 'class cx cy w h [track]', found {len(parts)} values", path=f)
            try:
                cls, cx, cy, w, h = int(float(parts[0])), *(float(v) for v in parts[1:5])
            except (ValueError, OverflowError):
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
        with open(path, newline="", encoding=TEXT) as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise PeacError(f"not a text file ({exc})", path=path) from None
    except csv.Error as exc:
        raise PeacError(f"not a comma-separated MOT file ({exc})", path=path) from None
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
        if len(values) >= 8 and values[7] != -1 and values[7] not in MOT_PERSON_CLASSES:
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
    fmt: str | None = None,
    *,
    track: str | None = None,
    label: str = "person",
    clip: bool = True,
    force: bool = False,
) -> LabelsResult:
    """Write ``boxes.csv`` of one instance from an annotation file (see the module docstring)."""
    path = Path(file)
    if not path.exists():
        raise PeacError("no such file", path=path)
    fmt = detect_format(path) if fmt is None else fmt
    if fmt not in READERS:
        raise PeacError(f"unknown label format {fmt!r} (known: {', '.join(FORMATS)})", path=path)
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

    try:
        boxes = READERS[fmt](path, label, size_of)
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError, IndexError, RecursionError) as exc:
        # whatever else a file from another tool holds: one line, not a traceback
        raise PeacError(f"not a {fmt} annotation file this importer understands ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:160]})", path=path) from None
    missing = sorted({b.frame for b in boxes} - known)
    if missing:
        raise PeacError(f"labels for frames that do not exist in {inst.name}: {ranges(missing)} "
                        f"(it has frames {ranges(frames) if frames else 'none'})", path=path)
    tracks = sorted({b.track for b in boxes if b.track is not None}, key=lambda t: (len(t), t))
    if track is not None:
        track = _track(track)
        if not tracks:
            raise PeacError(f"--track {track}: the file has no track ids", path=path)
        if track not in tracks:
            raise PeacError(f"no track {track} (tracks: {', '.join(tracks[:40])}{' ...' if len(tracks) > 40 else ''})", path=path)
        boxes = [b for b in boxes if b.track == track]

    out: dict[int, tuple[float, float, float, float]] = {}
    outside, clipped, hidden = [], 0, 0
    kept: dict[int, list[tuple[Box, tuple[float, float, float, float]]]] = {}
    for b in boxes:
        width, height = size_of(b.frame, required=True)
        x1, y1, x2, y2 = b.x, b.y, b.x + b.w, b.y + b.h
        if not all(math.isfinite(v) for v in (x1, y1, x2, y2)) or b.w <= 0 or b.h <= 0:
            outside.append(b.frame)
            continue
        slack = math.inf if clip else EDGE_SLACK_PX
        if x1 < -slack or y1 < -slack or x2 > width + slack or y2 > height + slack:
            outside.append(b.frame)
            continue
        cx1, cy1, cx2, cy2 = max(x1, 0.0), max(y1, 0.0), min(x2, float(width)), min(y2, float(height))
        inside = max(cx2 - cx1, 0.0) * max(cy2 - cy1, 0.0)
        beyond = x1 < -EDGE_SLACK_PX or y1 < -EDGE_SLACK_PX or x2 > width + EDGE_SLACK_PX or y2 > height + EDGE_SLACK_PX
        if inside < MIN_VISIBLE * b.w * b.h:
            hidden += 1  # mostly out of view: not the person's appearance
            continue
        clipped += beyond
        kept.setdefault(b.frame, []).append((b, (cx1, cy1, cx2, cy2)))
    crowded = [f for f, bs in kept.items() if len(bs) > 1]
    if crowded:
        hint = f" (tracks {', '.join(tracks[:40])})" if tracks and track is None else ""
        fix = "pick the teammate with --track ID" if track is None else "the track has more than one box in a frame"
        raise PeacError(f"more than one {label} in frames {ranges(crowded)}{hint}: {fix}", path=path)
    if outside:
        b = next(b for b in boxes if b.frame == outside[0])
        width, height = size_of(outside[0])
        how = " (--no-clip)" if not clip else ""
        raise PeacError(f"boxes outside the {width}x{height} image{how} or of no size in frames {ranges(outside)} "
                        f"(frame {outside[0]}: x={b.x:g}, y={b.y:g}, w={b.w:g}, h={b.h:g})", path=path)
    for f in sorted(kept):
        width, height = size_of(f, required=True)
        cx1, cy1, cx2, cy2 = kept[f][0][1]
        x1, y1 = round(cx1, 2), round(cy1, 2)
        w, h = min(round(cx2 - x1, 2), width - x1), min(round(cy2 - y1, 2), height - y1)
        if w <= 0 or h <= 0:
            hidden += 1
            continue
        out[f] = (float(x1), float(y1), float(w), float(h))
    target = inst / layout.boxes_file
    labelled = len(out)
    if labelled == 0 and not force:
        have = _box_rows(target)
        if have:
            raise PeacError(f"no {label} box matched ({len(boxes)} read, {hidden} mostly outside the image); "
                            f"{target} holds {have} box(es) and is kept: check --label, --track and the format, "
                            "or --force to replace it with no boxes", path=path)
    write_boxes(inst, out, layout)
    result = LabelsResult(target, len(frames), labelled, len(boxes), tracks, clipped=clipped, hidden=hidden)
    if clipped:
        result.notes.append(f"{clipped} box(es) ran past the image edge and were clipped to it")
    if hidden:
        result.notes.append(f"{hidden} box(es) dropped: less than {MIN_VISIBLE:.0%} of them inside the image")
    if not labelled:
        result.notes.append(f"no {label} box matched: check --label, --track and --format")
    return result


def _box_rows(path: Path) -> int:
    """How many boxes a ``boxes.csv`` holds (0 if it is missing or unreadable)."""
    try:
        with open(path, encoding=TEXT) as fh:
            return sum(1 for line in fh if line.strip()) - 1
    except (OSError, UnicodeDecodeError):
        return 0
