"""``peac import bag``: one ROS recording (a bag, or its split files) becomes one instance.

The bag is streamed once, in receive order, through ``rosbags`` (ROS 1 ``.bag``, ROS 2
sqlite3 and MCAP; no ROS install needed). Color and depth messages are paired by header
time (``peac.importers.sync``); each kept pair is decoded and written as two PNGs at
once, so only the messages inside the pairing window are ever held in memory. Lux
readings are small and kept; at the end every frame gets the lux interpolated at its
time between the neighbouring readings.

The instance is written into a hidden folder beside its final place and renamed into
place when complete (an existing one, with ``force``, is swapped out only then), so an
instance folder is always whole; an interrupted import leaves nothing but that hidden
folder, which the next run removes. Rerunning an import that is already done (same
bags, topics and options) skips it: importing a set of recordings is resumable one
instance at a time.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import struct
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from peac.atomic import fsync_tree, remove_stale
from peac.check import check_dataset
from peac.dataset import Camera, DatasetInfo, dataset_toml, read_dataset_info, write_dataset_info
from peac.errors import PeacError
from peac.importers import images
from peac.importers.config import ImportConfig
from peac.importers.sync import Pair, Pairer
from peac.layout import Layout
from peac.progress import progress_bar

IMPORT_VERSION = "1"  # bump when the same bag would give other files
PARTIAL = ".partial"
ROS_MISSING = "importing ROS bags needs the rosbags and isal packages: install them with pip install 'peac[ros]'"

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
LUX_FIELDS = {"sensor_msgs/msg/Illuminance": "illuminance", "std_msgs/msg/Float32": "data", "std_msgs/msg/Float64": "data"}
ROLE_TYPES = {
    "color": (IMAGE, COMPRESSED),
    "depth": (IMAGE, COMPRESSED),
    "camera_info": (CAMERA_INFO,),
    "lux": tuple(LUX_FIELDS),
}
OPTION = {"color": "--color-topic", "depth": "--depth-topic", "lux": "--lux-topic", "camera_info": "[topics] camera_info"}

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass
class ImportResult:
    """What one import did; ``check`` is ``peac check`` on the root afterwards."""

    instance_dir: Path
    skipped: bool = False
    frames: int = 0
    color_messages: int = 0
    depth_messages: int = 0
    unpaired_color: int = 0
    unpaired_depth: int = 0
    out_of_order: int = 0
    every_dropped: int = 0
    lux_readings: int = 0
    lux_invalid: int = 0
    lux_dropped: int = 0
    topics: dict[str, str | None] = field(default_factory=dict)
    camera: dict | None = None
    intrinsics: str = ""
    fps: float = float("nan")
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    check: object | None = None

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


# --- opening bags ----------------------------------------------------------------------
def _rosbags():
    try:
        import isal  # noqa: F401  (the PNG writer's deflate)
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise PeacError(ROS_MISSING) from None
    return AnyReader, Stores, get_typestore


def read_errors() -> tuple[type[BaseException], ...]:
    """The exceptions rosbags raises on a damaged bag."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError, EOFError, struct.error, zlib.error)


def bag_kind(path: Path) -> str:
    """``"ros1"`` or ``"ros2"`` from the file's first bytes; anything else is a one-line error."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2"
        raise PeacError("not a ROS bag: a folder without metadata.yaml (a ROS 2 bag folder has one)", path=path)
    if not path.exists():
        raise PeacError("no such file", path=path)
    with open(path, "rb") as fh:
        head = fh.read(16)
    want = {ROS1_MAGIC: ("ros1", ".bag"), MCAP_MAGIC: ("ros2", ".mcap"), SQLITE_MAGIC: ("ros2", ".db3")}
    for magic, (kind, suffix) in want.items():
        if head[: len(magic)] == magic:
            if path.suffix != suffix:
                raise PeacError(f"looks like a {kind.upper()} bag but is not named *{suffix}; rename it", path=path)
            return kind
    if head.startswith(b"#ROSBAG"):
        raise PeacError(f"unsupported ROS bag version {head[8:12].decode('latin-1')!r} (only 2.0; migrate it with rosbag fix)", path=path)
    raise PeacError("not a ROS bag (expected a ROS 1 .bag file, a ROS 2 bag folder, or a .db3 or .mcap file)", path=path)


def _label(paths: list[Path]) -> str:
    return str(paths[0]) if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} split file(s))"


def _topic_list(reader) -> str:
    return ", ".join(f"{name} ({info.msgtype})" for name, info in sorted(reader.topics.items())) or "no topics"


def choose_topics(reader, cfg: ImportConfig, label: str) -> dict[str, str | None]:
    """The topic of each role: the first configured one the bag holds (camera_info is optional)."""
    have = reader.topics
    chosen: dict[str, str | None] = {}
    for role in ("color", "depth", "lux", "camera_info"):
        candidates = getattr(cfg, role)
        topic = next((t for t in candidates if t in have), None)
        if topic is None:
            if role == "camera_info":
                chosen[role] = None
                continue
            looked = ", ".join(candidates) or "none configured"
            raise PeacError(f"no {role} topic: looked for {looked}; the bag has {_topic_list(reader)}. "
                            f"Name it with {OPTION[role]} or in a --topics file", path=label)
        msgtype = have[topic].msgtype
        if msgtype not in ROLE_TYPES[role]:
            raise PeacError(f"{role} topic {topic} carries {msgtype}, expected {' or '.join(ROLE_TYPES[role])}", path=label)
        chosen[role] = topic
    if chosen["color"] == chosen["depth"]:
        raise PeacError(f"the color and depth topics are the same ({chosen['color']})", path=label)
    return chosen


def _stamp_ns(msg, recv: int) -> int:
    """Header time in ns; the receive time where a driver leaves the header stamp at zero."""
    header = getattr(msg, "header", None)
    if header is None:
        return recv
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else recv


def camera_from_info(info, width: int, height: int) -> Camera:
    """Intrinsics from ``sensor_msgs/CameraInfo`` (K), rescaled if it was given for another size."""
    k = getattr(info, "K", None)
    if k is None:
        k = info.k
    k = [float(v) for v in k]
    fx, cx, fy, cy = k[0], k[2], k[4], k[5]
    iw, ih = int(info.width) or width, int(info.height) or height
    sx, sy = width / iw, height / ih
    return Camera(width=width, height=height, fx=fx * sx, fy=fy * sy, cx=(cx + 0.5) * sx - 0.5, cy=(cy + 0.5) * sy - 0.5)


def default_camera(width: int, height: int) -> Camera:
    """The Xtion's default intrinsics (``peac.dataset.Camera``) scaled to the image size."""
    d = Camera()
    sx, sy = width / d.width, height / d.height
    return Camera(width=width, height=height, fx=d.fx * sx, fy=d.fy * sy, cx=(d.cx + 0.5) * sx - 0.5, cy=(d.cy + 0.5) * sy - 0.5)


# --- the root and the instance ---------------------------------------------------------
def _identity(paths: list[Path], cfg: ImportConfig, every: int) -> dict:
    """What makes an import the same import: rerunning one with this identity skips it."""
    bags = []
    for p in paths:
        files = sorted(x for x in p.iterdir() if x.is_file()) if p.is_dir() else [p]
        bags.append({"path": p.name, "bytes": sum(f.stat().st_size for f in files)})
    return {
        "version": IMPORT_VERSION,
        "bags": bags,
        "every": every,
        "tolerance_s": cfg.tolerance_s,
        "lux_hold_s": cfg.lux_hold_s,
        "topics_wanted": {r: list(getattr(cfg, r)) for r in ("color", "depth", "camera_info", "lux")},
    }


def _read_record(meta: Path) -> dict | None:
    try:
        return json.loads(meta.read_text(encoding="utf-8")).get("import")
    except (OSError, ValueError, AttributeError):
        return None


def _check_root(root: Path, layout: Layout) -> DatasetInfo | None:
    """The root's dataset.toml if it has one; refuses a synthetic root or a foreign folder."""
    if root.exists() and not root.is_dir():
        raise PeacError("exists and is not a folder", path=root)
    if dataset_toml(root).is_file():
        info = read_dataset_info(root)
        if info.synthetic:
            raise PeacError("holds a synthetic dataset; import recordings into another folder", path=dataset_toml(root))
        return info
    if root.is_dir():
        names = {layout.scenario_dir(root, s).name for s in layout.scenarios(root)}
        foreign = [e.name for e in root.iterdir() if not e.name.startswith(".") and e.name not in names]
        if foreign:
            raise PeacError(f"folder is not empty and is not a dataset root (holds {', '.join(sorted(foreign)[:3])}); "
                            "choose an empty folder or an imported root", path=root)
    return None


def _same_camera(a: Camera, b: Camera) -> bool:
    return all(math.isclose(getattr(a, k), getattr(b, k), rel_tol=5e-3, abs_tol=0.5) for k in ("fx", "fy", "cx", "cy"))


class _InstanceWriter:
    """Decodes and writes kept pairs as numbered PNGs into the temporary instance folder."""

    def __init__(self, tmp: Path, layout: Layout, topics: dict, types: dict, label: str, root_info: DatasetInfo | None, every: int):
        self.tmp, self.layout, self.topics, self.types, self.label = tmp, layout, topics, types, label
        self.root_info, self.every = root_info, every
        self.stamps: list[int] = []
        self.recvs: list[int] = []
        self.size: tuple[int, int] | None = None
        self.seen = 0
        self.every_dropped = 0
        self.lux_clock: str | None = None  # "header" or "receive": the clock the lux readings carry
        for sub in ("color", "depth"):
            (tmp / sub).mkdir(parents=True, exist_ok=True)

    def _decode(self, role: str, msg) -> np.ndarray:
        try:
            if self.types[role] == COMPRESSED:
                return images.color_from_compressed(msg) if role == "color" else images.depth_from_compressed(msg)
            return images.color_from_image(msg) if role == "color" else images.depth_from_image(msg)
        except images.ImageError as exc:
            raise PeacError(f"{role} topic {self.topics[role]}: {exc}", path=self.label) from None

    def add(self, pair: Pair) -> None:
        k = self.seen
        self.seen += 1
        if k % self.every:
            self.every_dropped += 1
            return
        color, depth = self._decode("color", pair.color), self._decode("depth", pair.depth)
        ch, cw = color.shape[:2]
        if depth.shape != (ch, cw):
            raise PeacError(f"color images are {cw}x{ch} ({self.topics['color']}) but depth images are "
                            f"{depth.shape[1]}x{depth.shape[0]} ({self.topics['depth']}); PEAC needs depth registered to color "
                            "(record the depth_registered topic)", path=self.label)
        if self.size is None:
            self.size = (cw, ch)
            if self.root_info is not None and (self.root_info.camera.width, self.root_info.camera.height) != self.size:
                cam = self.root_info.camera
                raise PeacError(f"this recording's images are {cw}x{ch} but the root's camera is {cam.width}x{cam.height} "
                                "(dataset.toml); import it into another root", path=self.label)
        elif self.size != (cw, ch):
            raise PeacError(f"image size changes mid-recording, from {self.size[0]}x{self.size[1]} to {cw}x{ch}", path=self.label)
        n = len(self.stamps)
        for path, img in ((self.layout.color_path(self.tmp, n), color), (self.layout.depth_path(self.tmp, n), depth)):
            try:
                data = images.encode_png(img)
            except images.ImageError as exc:
                raise PeacError(str(exc), path=path) from None
            with open(path, "wb") as fh:
                fh.write(data)
        self.stamps.append(pair.stamp)
        self.recvs.append(pair.recv)


def _interpolate_lux(writer: _InstanceWriter, lux_t: list[int], lux_v: list[float], hold_ns: int, label: str, lux_topic: str):
    """(first kept frame, last kept frame, lux at each kept frame)."""
    t = np.asarray(lux_t, dtype=np.int64)
    v = np.asarray(lux_v, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    clock = np.asarray(writer.recvs if writer.lux_clock == "receive" else writer.stamps, dtype=np.int64)
    keep = (clock >= t[0] - hold_ns) & (clock <= t[-1] + hold_ns)
    if not keep.any():
        span = (clock[-1] - clock[0]) / 1e9
        raise PeacError(f"no frame lies within {hold_ns / 1e9:g} s of the lux readings on {lux_topic} "
                        f"({len(t)} readings over {(t[-1] - t[0]) / 1e9:.1f} s, frames over {span:.1f} s, "
                        f"{(t[0] - clock[0]) / 1e9:+.1f} s apart): do the camera and lux sensor share a clock?", path=label)
    idx = np.flatnonzero(keep)
    first, last = int(idx[0]), int(idx[-1])
    # relative times keep the interpolation exact in float64
    lux = np.interp((clock[first : last + 1] - t[0]).astype(np.float64), (t - t[0]).astype(np.float64), v)
    return first, last, lux


def _renumber(tmp: Path, layout: Layout, n: int, first: int, last: int) -> None:
    """Keep frames first..last as 0..last-first (frames outside the lux readings go)."""
    for k in list(range(first)) + list(range(last + 1, n)):
        layout.color_path(tmp, k).unlink()
        layout.depth_path(tmp, k).unlink()
    if first:
        for k in range(first, last + 1):  # ascending: each target was freed before
            os.replace(layout.color_path(tmp, k), layout.color_path(tmp, k - first))
            os.replace(layout.depth_path(tmp, k), layout.depth_path(tmp, k - first))



def _place(tmp: Path, final: Path) -> None:
    """Rename the finished instance into place; an old one is swapped out only now."""
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)


# --- the import ------------------------------------------------------------------------
def import_bag(
    paths: list[str | Path],
    root: str | Path,
    scenario: int,
    instance: int,
    cfg: ImportConfig | None = None,
    *,
    every: int = 1,
    force: bool = False,
    progress: bool = False,
    check: bool = True,
) -> ImportResult:
    """Import one recording into ``ROOT/scenarioK/instance_NN``; see the module docstring."""
    start = time.perf_counter()
    paths = [Path(p) for p in paths]
    cfg = cfg or ImportConfig.load()
    layout = Layout()
    if not paths:
        raise PeacError("give at least one bag", path="peac import bag")
    if every < 1:
        raise PeacError(f"--every must be at least 1, not {every}", path="peac import bag")
    if scenario < 1 or instance < 1:
        raise PeacError(f"scenario and instance numbers start at 1 (got {scenario}, {instance})", path="peac import bag")
    kinds = {p: bag_kind(p) for p in paths}
    if len(set(kinds.values())) > 1:
        raise PeacError("mixes ROS 1 and ROS 2 bags; give the files of one recording", path=_label(paths))
    if kinds[paths[0]] == "ros2" and any(p.is_dir() for p in paths) and len(paths) > 1:
        raise PeacError("a ROS 2 bag folder holds all its split files; give the folder alone", path=_label(paths))
    AnyReader, Stores, get_typestore = _rosbags()
    root = Path(root)
    root_info = _check_root(root, layout)
    final = layout.instance_dir(root, scenario, instance)
    label = _label(paths)
    identity = _identity(paths, cfg, every)
    result = ImportResult(instance_dir=final)

    if final.exists():
        record = _read_record(final / layout.meta_file)
        if record is not None and record.get("identity") == identity and not force:
            result.skipped = True
            _fill_from_record(result, record)
            if root_info is None:  # interrupted between the instance and dataset.toml
                _write_root_info(root, record)
            result.seconds = time.perf_counter() - start
            result.check = _check(root, layout, progress) if check else None
            return result
        if not force:
            what = f"imported from {', '.join(b['path'] for b in record['identity']['bags'])}" if record else "not made by peac import"
            raise PeacError(f"instance already exists ({what}); choose another --instance, or --force to replace it", path=final)

    created = [d for d in (root, final.parent) if not d.exists()]  # removed again if the import fails
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(final.parent, f".{final.name}{PARTIAL}-")  # a dead import's, never a running one's
    tmp = final.parent / f".{final.name}{PARTIAL}-{os.getpid()}"
    try:
        record = _stream(paths, label, kinds[paths[0]], cfg, layout, tmp, root_info, every, progress, result,
                         AnyReader, Stores, get_typestore)
        record["identity"] = identity
        _write_tables(tmp, layout, record, final.name)
        fsync_tree(tmp)
        if root_info is None:
            _write_root_info(root, record)
        elif not _same_camera(root_info.camera, Camera(**record["camera"])):
            result.notes.append("this recording's camera_info differs from the root's dataset.toml; the root's intrinsics are kept")
        _place(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty
        raise
    result.seconds = time.perf_counter() - start
    result.check = _check(root, layout, progress) if check else None
    return result


def _stream(paths, label, kind, cfg, layout, tmp, root_info, every, progress, result, AnyReader, Stores, get_typestore) -> dict:
    """Read the bag once; write the frames; return the import record (without identity)."""
    errors = read_errors()
    typestore = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader(paths, default_typestore=typestore)
        reader.open()
    except errors as exc:
        raise PeacError(f"cannot read the bag ({exc})", path=label) from None
    try:
        topics = choose_topics(reader, cfg, label)
        result.topics = dict(topics)
        types = {role: reader.topics[t].msgtype for role, t in topics.items() if t is not None}
        role_of = {t: role for role, t in topics.items() if t is not None}
        conns = [c for c in reader.connections if c.topic in role_of]
        total = sum(c.msgcount for c in conns if c.topic == topics["color"] and c.msgcount > 0) or None
        pairer = Pairer(round(cfg.tolerance_s * 1e9), round(cfg.window_s * 1e9))
        writer = _InstanceWriter(tmp, layout, topics, types, label, root_info, every)
        lux_t: list[int] = []
        lux_v: list[float] = []
        info = None
        lux_field = LUX_FIELDS[types["lux"]]
        bar = progress_bar(progress, f"import {tmp.parent.name}/{tmp.name.split(PARTIAL)[0].lstrip('.')}", total,
                           unit="frames", transient=True)
        try:
            for conn, recv, raw in reader.messages(connections=conns):
                role = role_of[conn.topic]
                msg = reader.deserialize(raw, conn.msgtype)
                if role == "color":
                    pairs = pairer.add_color(_stamp_ns(msg, recv), recv, msg)
                    result.color_messages += 1
                    bar.advance()
                elif role == "depth":
                    pairs = pairer.add_depth(_stamp_ns(msg, recv), recv, msg)
                    result.depth_messages += 1
                else:
                    if role == "lux":
                        value = float(getattr(msg, lux_field))
                        if writer.lux_clock is None:
                            header = getattr(msg, "header", None)
                            writer.lux_clock = "header" if header is not None and _stamp_ns(msg, 0) > 0 else "receive"
                        if math.isfinite(value) and value >= 0:
                            lux_t.append(_stamp_ns(msg, recv) if writer.lux_clock == "header" else recv)
                            lux_v.append(value)
                        else:
                            result.lux_invalid += 1
                    elif info is None:
                        info = msg
                    pairs = pairer.tick(recv)
                for pair in pairs:
                    writer.add(pair)
            for pair in pairer.finish():
                writer.add(pair)
        except errors as exc:
            raise PeacError(f"cannot read the bag ({exc})", path=label) from None
        finally:
            bar.close()
    finally:
        reader.close()

    result.unpaired_color = pairer.unpaired_color
    result.unpaired_depth = pairer.unpaired_depth
    result.out_of_order = pairer.out_of_order
    result.every_dropped = writer.every_dropped
    result.lux_readings = len(lux_t)
    if not writer.stamps:
        raise PeacError(f"no color frame has a depth frame within {cfg.tolerance_s * 1000:.1f} ms "
                        f"({result.color_messages} color messages on {topics['color']}, {result.depth_messages} depth "
                        f"messages on {topics['depth']})", path=label)
    if not lux_t:
        bad = f" ({result.lux_invalid} invalid: negative or not a number)" if result.lux_invalid else ""
        raise PeacError(f"lux topic {topics['lux']} has no readings{bad}", path=label)
    hold = round(cfg.lux_hold_s * 1e9)
    first, last, lux = _interpolate_lux(writer, lux_t, lux_v, hold, label, topics["lux"])
    n = len(writer.stamps)
    _renumber(tmp, layout, n, first, last)
    result.lux_dropped = n - (last - first + 1)
    stamps = np.asarray(writer.stamps[first : last + 1], dtype=np.int64)
    result.frames = len(stamps)
    steps = np.diff(stamps)
    fps = round(1e9 / float(np.median(steps)), 3) if len(steps) else 30.0 / every
    w, h = writer.size
    if info is not None:
        camera, intrinsics = camera_from_info(info, w, h), f"camera_info ({topics['camera_info']})"
    else:
        camera, intrinsics = default_camera(w, h), "default (the bag has no camera_info topic)"
    result.camera, result.intrinsics, result.fps = asdict(camera), intrinsics, fps
    return {
        "topics": topics,
        "types": types,
        "frames": result.frames,
        "start_time_ns": int(stamps[0]),
        "fps": fps,
        "camera": asdict(camera),
        "intrinsics": intrinsics,
        "lux_clock": writer.lux_clock,
        "counts": {
            "color_messages": result.color_messages, "depth_messages": result.depth_messages,
            "unpaired_color": result.unpaired_color, "unpaired_depth": result.unpaired_depth,
            "out_of_order": result.out_of_order, "every_dropped": result.every_dropped,
            "lux_readings": result.lux_readings, "lux_invalid": result.lux_invalid, "lux_dropped": result.lux_dropped,
        },
        "_timestamps": ((stamps - stamps[0]) / 1e9).tolist(),
        "_lux": lux.tolist(),
    }


def _write_tables(tmp: Path, layout: Layout, record: dict, name: str) -> None:
    ts, lux = record.pop("_timestamps"), record.pop("_lux")
    rows = ["frame,timestamp_s,lux"] + [f"{k},{t:.6f},{v:.4f}" for k, (t, v) in enumerate(zip(ts, lux))]
    (tmp / layout.lux_file).write_text("\n".join(rows) + "\n", encoding="utf-8")
    (tmp / layout.boxes_file).write_text("frame,x,y,w,h\n", encoding="utf-8")  # `peac import labels` fills it
    meta = {"import": record}
    (tmp / layout.meta_file).write_text(json.dumps(meta, indent=2, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")


def _write_root_info(root: Path, record: dict) -> None:
    info = DatasetInfo(name=root.resolve().name, version="1.0", source="recorded", fps=float(record["fps"]),
                       camera=Camera(**record["camera"]), extra={"intrinsics": record["intrinsics"]})
    write_dataset_info(root, info)


def _fill_from_record(result: ImportResult, record: dict) -> None:
    counts = record.get("counts", {})
    for key, value in counts.items():
        if hasattr(result, key):
            setattr(result, key, value)
    result.frames = int(record.get("frames", 0))
    result.topics = dict(record.get("topics", {}))
    result.camera, result.intrinsics, result.fps = record.get("camera"), record.get("intrinsics", ""), record.get("fps", float("nan"))


def _check(root: Path, layout: Layout, progress: bool):
    named = Layout.load()  # the shipped layout: same patterns, plus the scenario names for the summary
    return check_dataset(root, named, scenarios=layout.scenarios(root), progress=progress)
