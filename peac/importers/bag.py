"""``peac import bag``: one ROS recording (a bag, or its split files) becomes one instance.

The bag is streamed once, in receive order, through ``rosbags`` (ROS 1 ``.bag``, ROS 2
sqlite3 and MCAP; no ROS install needed). Color and depth messages are paired by header
time (``peac.importers.sync``); each kept pair is decoded and written as two PNGs at
once, so only the messages inside the pairing window are ever held in memory. Lux
readings are small and kept; at the end every frame gets the lux interpolated at its
time between the neighbouring readings.

Each role's topic is the first one of ``configs/import.toml`` the bag holds, else the one
candidate of the right type and name (``pick_topics``; ``list_bag`` shows the choice for
``--list``). Only the messages of the chosen topics are deserialized.

Lux is optional: a bag without a lux topic is imported with empty lux cells (or every
frame given ``--lux-constant``), as ``meta.json`` records; the stages that need lux then
say that the context is missing.

The instance is written by ``peac.instance_writer`` into a hidden folder beside its final
place and swapped in whole when complete (an existing one, with ``force``, goes only then),
so an instance folder is always whole; an interrupted import removes that hidden folder, and
one killed outright leaves it for the next write into that scenario to remove. One import
of an instance runs at a time (``_instance_lock``). Rerunning an import that is already
done (same bags, by name, size and content fingerprint, same topics and options) skips
it: importing a set of recordings is resumable one instance at a time.
"""

from __future__ import annotations

import contextlib
import hashlib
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

from peac.check import check_dataset
from peac.dataset import Camera, DatasetInfo, dataset_toml, read_dataset_info, write_dataset_info
from peac.errors import PeacError
from peac.importers import images
from peac.importers.config import ImportConfig
from peac.importers.sync import Pair, Pairer
from peac.instance_writer import InstanceFolderWriter, write_instance
from peac.layout import Layout
from peac.progress import progress_bar

IMPORT_VERSION = "1"  # bump when the same bag would give other files
NO_LUX = "none: the bag has no lux topic (stages that need lux report the context missing)"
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
    lux_source: str = ""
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

    class RoleReader(AnyReader):
        """``AnyReader`` that does not parse the bag's message definitions.

        AnyReader registers the definition of every connection when it opens a bag, and
        refuses the whole bag if one does not parse (a ROS 2 service event type from
        ``ros2 bag record --all-services``, say). The import deserializes only
        sensor_msgs and std_msgs types, whose layouts the stock typestore of the bag's
        ROS generation holds, so it uses that typestore and leaves the others unread.
        """

        def _open(self) -> None:
            for reader in self.readers:
                self.stack.enter_context(reader)
            self.connections = [c for reader in self.readers for c in reader.connections]
            self.typestore = self.default_typestore

    return RoleReader, Stores, get_typestore


def read_errors() -> tuple[type[BaseException], ...]:
    """The exceptions rosbags raises on a damaged bag."""
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError, EOFError, struct.error, zlib.error)


LFS_POINTER = b"version https://git-lfs"


def bag_kind(path: Path) -> str:
    """``"ros1"`` or ``"ros2"`` from the file's first bytes; anything else is a one-line error."""
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2"
        stores = sorted(p.name for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
        if stores:
            raise PeacError(f"a ROS 2 bag folder without metadata.yaml (it holds {', '.join(stores[:3])}): "
                            "rebuild it with `ros2 bag reindex FOLDER`, or give the .mcap/.db3 file itself", path=path)
        raise PeacError("not a ROS bag: a folder without metadata.yaml (a ROS 2 bag folder has one)", path=path)
    if not path.exists():
        raise PeacError("no such file", path=path)
    with open(path, "rb") as fh:
        head = fh.read(32)
    if head.startswith(LFS_POINTER):
        raise PeacError("a Git LFS pointer, not the bag itself: fetch the file with `git lfs pull`", path=path)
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


MAX_LISTED = 12  # topics named in an error; the rest are counted


def _types_of(info) -> list[str]:
    """The message types of a topic (a topic recorded with two types has both)."""
    if info.msgtype is not None:
        return [info.msgtype]
    return sorted({c.msgtype for c in info.connections})


def _describe_type(info) -> str:
    types = _types_of(info)
    return types[0] if len(types) == 1 else f"{len(types)} types: {', '.join(types)}"


def _topic_list(topics: dict, first: tuple[str, ...] = ()) -> str:
    """The bag's topics for an error: image, depth and lux candidates first, then a count."""
    wanted = set(first) or {t for types in ROLE_TYPES.values() for t in types}
    likely = sorted(n for n, info in topics.items() if wanted & set(_types_of(info)))
    shown = likely[:MAX_LISTED]
    text = ", ".join(f"{n} ({_describe_type(topics[n])})" for n in shown) or "no image, depth or lux topic"
    rest = len(topics) - len(shown)
    return text + (f", and {rest} other topic(s)" if rest else "")


_NOT_COLOR = {"depth", "disparity", "ir", "infra", "infra1", "infra2", "confidence", "mask", "thermal", "compresseddepth"}
_REGISTERED = ("registered", "aligned", "depth_to_rgb", "depth_to_color", "_rect")
_LUX_WORDS = ("lux", "illum", "light")


def _words(topic: str) -> set[str]:
    return {w for part in topic.lower().split("/") for w in part.split("_") if w}


def _candidates(topics: dict, role: str) -> list[str]:
    """Topics that could fill ``role`` by their type and name (for auto-detection and --list)."""
    out = []
    for name, info in topics.items():
        types = set(_types_of(info))
        if len(types) != 1 or not types & set(ROLE_TYPES[role]):
            continue
        words = _words(name)
        if role == "color" and not words & _NOT_COLOR:
            out.append(name)
        elif role == "depth" and ("depth" in name.lower() or "compresseddepth" in words):
            out.append(name)
        elif role == "lux" and ("sensor_msgs/msg/Illuminance" in types or any(w in name.lower() for w in _LUX_WORDS)):
            out.append(name)
        elif role == "camera_info":
            out.append(name)
    return sorted(out)


def _narrow(role: str, names: list[str]) -> tuple[list[str], str]:
    """The preferred candidates and why: raw over a compressed copy of the same stream, registered depth."""
    why = "the only candidate"
    base = {n for n in names if not n.endswith(("/compressed", "/compressedDepth"))}
    raw = [n for n in names if n in base or n.rsplit("/", 1)[0] not in base]
    if len(raw) < len(names):
        names, why = raw, "the raw stream rather than its compressed copy"
    if role == "depth":
        reg = [n for n in names if any(k in n.lower() for k in _REGISTERED)]
        if reg and len(reg) < len(names):
            names, why = reg, "depth registered to color"
    return names, why


def _namespace(topic: str) -> str:
    """``/camera/color/image_raw/compressed`` -> ``/camera/color``."""
    if topic.endswith(("/compressed", "/compressedDepth")):
        topic = topic.rsplit("/", 1)[0]
    return topic.rsplit("/", 1)[0]


@dataclass
class TopicChoice:
    topic: str | None
    why: str


def pick_topics(topics: dict, cfg: ImportConfig, label: str, *, strict: bool = True) -> dict[str, TopicChoice]:
    """The topic of each role and why: the first configured one the bag holds, else the one
    candidate of the right type and name. camera_info and lux are optional (a bag without a
    lux topic is imported without lux, or with ``cfg.lux_constant``). With ``strict`` a color or
    depth role without a topic, a named topic the bag lacks, or several candidates for a role
    are a one-line error."""
    chosen: dict[str, TopicChoice] = {}
    for role in ("color", "depth", "lux", "camera_info", "depth_info"):
        if role == "lux" and cfg.lux_constant is not None:
            chosen[role] = TopicChoice(None, f"--lux-constant {cfg.lux_constant:g}")
            continue
        if role in ("camera_info", "depth_info"):
            chosen[role] = _info_topic(topics, cfg, chosen, role)
            continue
        configured = getattr(cfg, role)
        topic = next((t for t in configured if t in topics), None)
        if topic is not None:
            types = _types_of(topics[topic])
            if strict and (len(types) != 1 or types[0] not in ROLE_TYPES[role]):
                raise PeacError(f"{role} topic {topic} carries {_describe_type(topics[topic])}, expected "
                                f"{' or '.join(ROLE_TYPES[role])}", path=label)
            first = topic == configured[0] and cfg.source_of(role) == "option"
            chosen[role] = TopicChoice(topic, "given by " + OPTION[role] if first else f"listed in {cfg.source}")
            continue
        if role in cfg.given:  # a topic the user named and the bag lacks: no guessing
            if strict:
                raise PeacError(f"no {role} topic {configured[0]} (given by {OPTION[role]}) in the bag; it has "
                                f"{_topic_list(topics, ROLE_TYPES[role])}", path=label)
            chosen[role] = TopicChoice(None, f"{configured[0]} (given by {OPTION[role]}) is not in the bag")
            continue
        found, why = _narrow(role, _candidates(topics, role))
        if role != "color" and chosen.get("color") and chosen["color"].topic in found:
            found = [t for t in found if t != chosen["color"].topic]
        if len(found) == 1:
            chosen[role] = TopicChoice(found[0], f"found by type and name: {why}")
            continue
        if role == "lux" and not found:
            chosen[role] = TopicChoice(None, "no candidate: imported without lux (--lux-constant LUX gives a light level)")
            continue
        chosen[role] = TopicChoice(None, "no candidate" if not found else f"{len(found)} candidates: {', '.join(found[:MAX_LISTED])}")
        if not strict:
            continue
        looked = ", ".join(configured) or "none configured"
        if found:
            raise PeacError(f"no {role} topic of {cfg.source} in the bag and {len(found)} candidates "
                            f"({', '.join(found[:MAX_LISTED])}): name one with {OPTION[role]} "
                            "(`peac import bag BAG --list` shows them all)", path=label)
        raise PeacError(f"no {role} topic: looked for {looked}; the bag has {_topic_list(topics, ROLE_TYPES[role])}. "
                        f"Name it with {OPTION[role]} or in a --topics file", path=label)
    if strict and chosen["color"].topic == chosen["depth"].topic:
        raise PeacError(f"the color and depth topics are the same ({chosen['color'].topic})", path=label)
    return chosen


def _info_topic(topics: dict, cfg: ImportConfig, chosen: dict, role: str) -> TopicChoice:
    """The color camera's camera_info (configured, else beside the color topic), or the depth camera's."""
    infos = {n for n, i in topics.items() if _types_of(i) == [CAMERA_INFO]}
    if role == "camera_info":
        topic = next((t for t in cfg.camera_info if t in infos), None)
        if topic is not None:
            return TopicChoice(topic, f"listed in {cfg.source}")
    image = chosen.get("color" if role == "camera_info" else "depth")
    if image is None or image.topic is None:
        return TopicChoice(None, "no image topic")
    beside = f"{_namespace(image.topic)}/camera_info"
    if beside in infos and not (role == "depth_info" and beside == chosen["camera_info"].topic):
        return TopicChoice(beside, f"beside {image.topic}")
    return TopicChoice(None, f"none beside {image.topic}")


def choose_topics(reader, cfg: ImportConfig, label: str) -> dict[str, str | None]:
    """The topic of each role (see ``pick_topics``)."""
    return {role: c.topic for role, c in pick_topics(reader.topics, cfg, label).items()}


def _stamp_ns(msg, recv: int) -> int:
    """Header time in ns; the receive time where a driver leaves the header stamp at zero."""
    header = getattr(msg, "header", None)
    if header is None:
        return recv
    ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return ns if ns > 0 else recv


def _field(info, upper: str):
    value = getattr(info, upper, None)
    return getattr(info, upper.lower()) if value is None else value


def camera_from_info(info, width: int, height: int, where: str = "camera_info") -> Camera | None:
    """Intrinsics from ``sensor_msgs/CameraInfo`` (K), rescaled if it was given for another size.

    None for an all-zero K, which is how drivers publish an uncalibrated camera (REP 104).
    Any other K that is not a pinhole camera (a focal length that is not positive and
    finite, a principal point that is not finite) is a one-line error naming ``where``.
    """
    k = [float(v) for v in _field(info, "K")]
    if len(k) != 9:
        raise PeacError(f"{where}: K has {len(k)} values, not 9")
    if not any(k):
        return None
    fx, cx, fy, cy = k[0], k[2], k[4], k[5]
    if not all(math.isfinite(v) for v in (fx, fy, cx, cy)) or fx <= 0 or fy <= 0:
        raise PeacError(f"{where}: K is not a pinhole camera's (fx={fx:g}, fy={fy:g}, cx={cx:g}, cy={cy:g}; focal lengths "
                        "must be positive): recalibrate, or drop the camera_info topic from the import to use default intrinsics")
    iw, ih = int(info.width) or width, int(info.height) or height
    sx, sy = width / iw, height / ih
    return Camera(width=width, height=height, fx=fx * sx, fy=fy * sy, cx=(cx + 0.5) * sx - 0.5, cy=(cy + 0.5) * sy - 0.5)


def distortion_from_info(info) -> dict:
    """The distortion model and coefficients of a ``CameraInfo`` (kept in dataset.toml, not applied)."""
    d = [float(v) for v in _field(info, "D")]
    return {"distortion_model": str(info.distortion_model), "distortion": [v if math.isfinite(v) else 0.0 for v in d]}


def default_camera(width: int, height: int) -> Camera:
    """The Xtion's default intrinsics (``peac.dataset.Camera``) scaled to the image size."""
    d = Camera()
    sx, sy = width / d.width, height / d.height
    return Camera(width=width, height=height, fx=d.fx * sx, fy=d.fy * sy, cx=(d.cx + 0.5) * sx - 0.5, cy=(d.cy + 0.5) * sy - 0.5)


# --- the root and the instance ---------------------------------------------------------
FINGERPRINT_BLOCKS = 16  # blocks of FINGERPRINT_BYTES read spread over each file
FINGERPRINT_BYTES = 1 << 16


def fingerprint(files: list[Path]) -> str:
    """SHA-256 of each file's size and 16 blocks of 64 KiB spread over it, first and last included.

    Two recordings of the same name and size differ in their message data and their
    time-stamped index, so this tells them apart while reading about 1 MB per file,
    where hashing a whole bag of gigabytes would take seconds per rerun.
    """
    digest = hashlib.sha256()
    for f in files:
        size = f.stat().st_size
        digest.update(f"{f.name}\0{size}\0".encode())
        with open(f, "rb") as fh:
            span = max(size - FINGERPRINT_BYTES, 0)
            for j in range(FINGERPRINT_BLOCKS):
                fh.seek(span * j // (FINGERPRINT_BLOCKS - 1))
                digest.update(fh.read(FINGERPRINT_BYTES))
    return digest.hexdigest()


def _identity(paths: list[Path], cfg: ImportConfig, every: int) -> dict:
    """What makes an import the same import: rerunning one with this identity skips it."""
    bags = []
    for p in paths:
        files = sorted(x for x in p.iterdir() if x.is_file()) if p.is_dir() else [p]
        bags.append({"path": p.name, "bytes": sum(f.stat().st_size for f in files), "fingerprint": fingerprint(files)})
    return {
        "version": IMPORT_VERSION,
        "bags": bags,
        "every": every,
        "tolerance_s": cfg.tolerance_s,
        "lux_hold_s": cfg.lux_hold_s,
        "lux_constant": cfg.lux_constant,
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


def _describe_record(record: dict | None, identity: dict) -> str:
    """What the existing instance was imported from, for the refusal."""
    if record is None:
        return "not made by peac import"
    try:
        old = record["identity"]["bags"]
        text = f"imported from {', '.join(b['path'] for b in old)}"
        same_files = [(b["path"], b["bytes"]) for b in old] == [(b["path"], b["bytes"]) for b in identity["bags"]]
    except (KeyError, TypeError):
        return "imported by another peac version"
    if same_files and [b.get("fingerprint") for b in old] != [b["fingerprint"] for b in identity["bags"]]:
        text += ", a file of the same name and size but other content" if all(b.get("fingerprint") for b in old) \
            else ", by a peac without content fingerprints"
    return text


def _camera_text(c: Camera) -> str:
    return f"{c.width}x{c.height} fx={c.fx:.1f} fy={c.fy:.1f} cx={c.cx:.1f} cy={c.cy:.1f}"


def _same_camera(a: Camera, b: Camera) -> bool:
    return all(math.isclose(getattr(a, k), getattr(b, k), rel_tol=5e-3, abs_tol=0.5) for k in ("fx", "fy", "cx", "cy"))


class _PairDecoder:
    """Decodes the kept pairs into frames, checks their sizes, and hands them to the instance's writer."""

    def __init__(self, files: InstanceFolderWriter, topics: dict, types: dict, label: str, root_info: DatasetInfo | None,
                 every: int):
        self.files, self.topics, self.types, self.label = files, topics, types, label
        self.root_info, self.every = root_info, every
        self.stamps: list[int] = []
        self.recvs: list[int] = []
        self.size: tuple[int, int] | None = None
        self.seen = 0
        self.every_dropped = 0
        self.lux_clock: str | None = None  # "header" or "receive": the clock the lux readings carry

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
        self.files.add(color, depth)
        self.stamps.append(pair.stamp)
        self.recvs.append(pair.recv)


def _interpolate_lux(writer: _PairDecoder, lux_t: list[int], lux_v: list[float], hold_ns: int, label: str, lux_topic: str):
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


@contextlib.contextmanager
def _instance_lock(final: Path):
    """Hold ``.instance_NN.lock`` beside the instance: one import of an instance at a time.

    An advisory ``flock``, dropped by the kernel however its owner dies, so a lock file
    left behind (``kill -9``) is never stale; a finished import removes its file before
    releasing it.
    """
    import fcntl

    path = final.parent / f".{final.name}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            raise PeacError(f"another `peac import bag` is writing this instance (pid {owner}); wait for it to "
                            "finish, or import into another --instance", path=final) from None
        except OSError:
            pass  # no locking on this file system: proceed as before
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        try:
            yield
        finally:
            with contextlib.suppress(OSError):
                path.unlink()  # still ours: another import that opened it meanwhile was refused
    finally:
        os.close(fd)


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
    named = Layout.load().scenario_names
    if named and scenario not in named:
        raise PeacError(f"--scenario {scenario}: PEAC has scenarios {', '.join(str(k) for k in sorted(named))} "
                        f"({'; '.join(f'{k} {v}' for k, v in sorted(named.items()))})", path="peac import bag")
    kinds = {p: bag_kind(p) for p in paths}
    if len(set(kinds.values())) > 1:
        raise PeacError("mixes ROS 1 and ROS 2 bags; give the files of one recording", path=_label(paths))
    if kinds[paths[0]] == "ros2" and any(p.is_dir() for p in paths) and len(paths) > 1:
        raise PeacError("a ROS 2 bag folder holds all its split files; give the folder alone", path=_label(paths))
    if len(set(p.resolve() for p in paths)) < len(paths):
        raise PeacError("the same bag is given twice; give each split file once", path=_label(paths))
    _rosbags()
    root = Path(root)
    root_info = _check_root(root, layout)
    final = layout.instance_dir(root, scenario, instance)
    label = _label(paths)
    identity = _identity(paths, cfg, every)
    result = ImportResult(instance_dir=final)
    created = [d for d in (root, final.parent) if not d.exists()]  # removed again if the import fails
    final.parent.mkdir(parents=True, exist_ok=True)
    try:
        with _instance_lock(final):
            return _import_locked(paths, root, root_info, final, label, identity, kinds, cfg, layout, every, force,
                                  progress, check, result, start)
    except BaseException:
        for d in reversed(created):
            with contextlib.suppress(OSError):
                d.rmdir()  # only if still empty
        raise


def _import_locked(paths, root, root_info, final, label, identity, kinds, cfg, layout, every, force, progress, check,
                   result, start) -> ImportResult:
    """The import proper, with the instance's lock held: skip, refuse, or build and place it."""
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
            what = _describe_record(record, identity)
            raise PeacError(f"instance already exists ({what}); choose another --instance, or --force to replace it", path=final)

    # an interruption (Ctrl-C, SIGTERM) or an error leaves no half-built instance
    with write_instance(final, layout, png=images.encode_png, lux_decimals=4) as files:
        title = f"import {final.parent.name}/{final.name}"
        record = _stream(paths, label, kinds[paths[0]], cfg, files, title, root_info, every, progress, result)
        record["identity"] = identity
        times, lux = record.pop("_timestamps"), record.pop("_lux")
        files.finish(times, lux, {}, {"import": record})  # `peac import labels` fills boxes.csv
        if final.exists():
            result.notes += _carry_labels(final, files.folder, layout)
        if root_info is None:
            _write_root_info(root, record)
        elif not _same_camera(root_info.camera, Camera(**record["camera"])):
            result.notes.append("this recording's camera differs from the root's dataset.toml "
                                f"({_camera_text(Camera(**record['camera']))} here, {_camera_text(root_info.camera)} "
                                "there); the root's intrinsics are kept")
    result.seconds = time.perf_counter() - start
    result.check = _check(root, layout, progress) if check else None
    return result


def _open_reader(paths: list[Path], kind: str, label: str):
    """An open reader of the recording (see ``_rosbags``); damaged bags are one-line errors."""
    RoleReader, Stores, get_typestore = _rosbags()
    typestore = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    try:
        reader = RoleReader(paths, default_typestore=typestore)
        reader.open()
    except read_errors() as exc:
        raise PeacError(f"cannot read the bag ({' '.join(str(exc).split())[:300]})", path=label) from None
    return reader


def _stream(paths, label, kind, cfg, files, title, root_info, every, progress, result) -> dict:
    """Read the bag once; write the frames into ``files``; return the import record (without identity)."""
    errors = read_errors()
    reader = _open_reader(paths, kind, label)
    try:
        choice = pick_topics(reader.topics, cfg, label)
        topics = {role: c.topic for role, c in choice.items()}
        result.topics = {role: t for role, t in topics.items() if role != "depth_info"}
        result.notes += [f"{role} topic {c.topic}: {c.why}" for role, c in choice.items()
                         if c.topic is not None and c.why.startswith("found")]
        types = {role: reader.topics[t].msgtype for role, t in topics.items() if t is not None}
        role_of: dict[str, list[str]] = {}
        for role, t in topics.items():
            if t is not None:
                role_of.setdefault(t, []).append(role)
        conns = [c for c in reader.connections if c.topic in role_of]
        total = sum(c.msgcount for c in conns if c.topic == topics["color"] and c.msgcount > 0) or None
        pairer = Pairer(round(cfg.tolerance_s * 1e9), round(cfg.window_s * 1e9))
        writer = _PairDecoder(files, topics, types, label, root_info, every)
        lux_t: list[int] = []
        lux_v: list[float] = []
        infos: dict[str, object] = {}
        lux_field = LUX_FIELDS[types["lux"]] if topics["lux"] else None
        bar = progress_bar(progress, title, total, unit="frames", transient=True)
        try:
            for conn, recv, raw in reader.messages(connections=conns):
                roles = role_of[conn.topic]
                msg = reader.deserialize(raw, conn.msgtype)
                role = roles[0]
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
                    for r in roles:
                        if r in ("camera_info", "depth_info") and r not in infos:
                            infos[r] = msg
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
    n = len(writer.stamps)
    if cfg.lux_constant is not None:
        first, last, lux = 0, n - 1, np.full(n, cfg.lux_constant)
        lux_source = f"constant {cfg.lux_constant:g} lux (--lux-constant: no lux sensor)"
    elif topics["lux"] is None:
        first, last, lux = 0, n - 1, None
        lux_source = NO_LUX
        result.notes.append("the bag has no lux topic: imported without lux, so ROPA's light context is missing for "
                            "this instance (--lux-topic names one, --lux-constant LUX gives a light level)")
    else:
        if not lux_t:
            bad = f" ({result.lux_invalid} invalid: negative or not a number)" if result.lux_invalid else ""
            raise PeacError(f"lux topic {topics['lux']} has no readings{bad}", path=label)
        hold = round(cfg.lux_hold_s * 1e9)
        first, last, lux = _interpolate_lux(writer, lux_t, lux_v, hold, label, topics["lux"])
        lux_source = f"topic {topics['lux']}"
    files.keep(first, last)
    result.lux_dropped = n - (last - first + 1)
    stamps = np.asarray(writer.stamps[first : last + 1], dtype=np.int64)
    result.frames = len(stamps)
    steps = np.diff(stamps)
    fps = round(1e9 / float(np.median(steps)), 3) if len(steps) else 30.0 / every
    w, h = writer.size
    camera, intrinsics, distortion = default_camera(w, h), "default (the bag has no camera_info topic)", {}
    if "camera_info" in infos:
        where = f"{label}: camera_info {topics['camera_info']}"
        found = camera_from_info(infos["camera_info"], w, h, where)
        if found is None:
            intrinsics = f"default (camera_info {topics['camera_info']} has K = 0: uncalibrated)"
            result.notes.append(f"camera_info {topics['camera_info']} has K = 0 (an uncalibrated camera): the Xtion's "
                                "default intrinsics are used, scaled to the image size")
        else:
            camera, intrinsics = found, f"camera_info ({topics['camera_info']})"
            distortion = distortion_from_info(infos["camera_info"])
    depth_camera = None
    if "depth_info" in infos:
        info = infos["depth_info"]
        with contextlib.suppress(PeacError):
            depth_camera = camera_from_info(info, int(info.width) or w, int(info.height) or h, "depth camera_info")
        if depth_camera is not None:
            depth_camera = {**asdict(depth_camera), **distortion_from_info(info), "topic": topics["depth_info"]}
            if not _same_camera(camera, Camera(**{k: depth_camera[k] for k in ("width", "height", "fx", "fy", "cx", "cy")})):
                result.notes.append(f"the depth camera's intrinsics ({topics['depth_info']}) differ from the color "
                                    "camera's: is the depth registered to color? Boxes cut from unregistered depth do not line up")
    result.camera, result.intrinsics, result.fps, result.lux_source = asdict(camera), intrinsics, fps, lux_source
    return {
        "topics": topics,
        "types": types,
        "frames": result.frames,
        "start_time_ns": int(stamps[0]),
        "fps": fps,
        "camera": asdict(camera),
        "distortion": distortion,
        "depth_camera": depth_camera,
        "intrinsics": intrinsics,
        "lux_source": lux_source,
        "lux_clock": writer.lux_clock,
        "counts": {
            "color_messages": result.color_messages, "depth_messages": result.depth_messages,
            "unpaired_color": result.unpaired_color, "unpaired_depth": result.unpaired_depth,
            "out_of_order": result.out_of_order, "every_dropped": result.every_dropped,
            "lux_readings": result.lux_readings, "lux_invalid": result.lux_invalid, "lux_dropped": result.lux_dropped,
        },
        "_timestamps": ((stamps - stamps[0]) / 1e9).tolist(),
        "_lux": None if lux is None else lux.tolist(),
    }


@dataclass
class TopicRow:
    topic: str
    msgtype: str
    count: int
    rate_hz: float  # messages over the bag's duration
    encoding: str  # an image's encoding or a compressed image's format, from its first message


@dataclass
class BagListing:
    label: str
    duration_s: float
    rows: list[TopicRow]
    choice: dict[str, TopicChoice]


def list_bag(paths: list[str | Path], cfg: ImportConfig | None = None) -> BagListing:
    """``peac import bag BAG --list``: every topic, and which would fill each role and why."""
    paths = [Path(p) for p in paths]
    cfg = cfg or ImportConfig.load()
    if not paths:
        raise PeacError("give at least one bag", path="peac import bag")
    kinds = {bag_kind(p) for p in paths}
    if len(kinds) > 1:
        raise PeacError("mixes ROS 1 and ROS 2 bags; give the files of one recording", path=_label(paths))
    label = _label(paths)
    reader = _open_reader(paths, kinds.pop(), label)
    try:
        topics = reader.topics
        duration = reader.duration / 1e9 if reader.message_count else 0.0
        rows = []
        for name, info in sorted(topics.items()):
            encoding = ""
            if set(_types_of(info)) & {IMAGE, COMPRESSED}:
                encoding = _first_encoding(reader, info)
            rate = info.msgcount / duration if duration > 0 else float("nan")
            rows.append(TopicRow(name, _describe_type(info), int(info.msgcount), rate, encoding))
        choice = pick_topics(topics, cfg, label, strict=False)
    finally:
        reader.close()
    return BagListing(label, duration, rows, choice)


def _first_encoding(reader, info) -> str:
    conns = [c for c in info.connections if c.msgtype in (IMAGE, COMPRESSED)]
    try:
        for conn, _recv, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            return str(msg.encoding if conn.msgtype == IMAGE else msg.format)
    except read_errors():
        return "unreadable"
    return ""


def _frame_times(path: Path) -> list[str]:
    """The frame and timestamp cells of a lux.csv, to tell whether two instances hold the same frames."""
    try:
        return [",".join(line.split(",")[:2]) for line in path.read_text(encoding="utf-8").splitlines()[1:]]
    except (OSError, UnicodeDecodeError):
        return []


def _carry_labels(old: Path, new: Path, layout: Layout) -> list[str]:
    """With ``--force``, the replaced instance's boxes go over to the new one when its frames
    are the same frames (same numbers and times): re-importing must not wipe the labels."""
    boxes = old / layout.boxes_file
    try:
        labelled = sum(1 for line in boxes.read_text(encoding="utf-8").splitlines()[1:] if line.strip())
    except (OSError, UnicodeDecodeError):
        return []
    if not labelled:
        return []
    if _frame_times(old / layout.lux_file) == _frame_times(new / layout.lux_file):
        shutil.copyfile(boxes, new / layout.boxes_file)
        return [f"the replaced instance's {layout.boxes_file} ({labelled} boxes) is kept: the frames are the same"]
    return [f"the replaced instance's {layout.boxes_file} ({labelled} boxes) does not fit the new frames and is "
            "replaced by an empty one: import the labels again"]


def _write_root_info(root: Path, record: dict) -> None:
    extra = {"intrinsics": record["intrinsics"]}
    if record.get("distortion"):  # kept for reference: the frames are used as recorded, not undistorted
        extra["camera_distortion_model"] = record["distortion"]["distortion_model"]
        extra["camera_distortion"] = record["distortion"]["distortion"]
    if record.get("depth_camera"):
        extra["depth_camera"] = record["depth_camera"]
    info = DatasetInfo(name=root.resolve().name, version="1.0", source="recorded", fps=float(record["fps"]),
                       camera=Camera(**record["camera"]), extra=extra)
    write_dataset_info(root, info)


def _fill_from_record(result: ImportResult, record: dict) -> None:
    counts = record.get("counts", {})
    for key, value in counts.items():
        if hasattr(result, key):
            setattr(result, key, value)
    result.frames = int(record.get("frames", 0))
    result.topics = dict(record.get("topics", {}))
    result.camera, result.intrinsics, result.fps = record.get("camera"), record.get("intrinsics", ""), record.get("fps", float("nan"))
    result.lux_source = record.get("lux_source", "")


def _check(root: Path, layout: Layout, progress: bool):
    named = Layout.load()  # the shipped layout: same patterns, plus the scenario names for the summary
    return check_dataset(root, named, progress=progress)  # the rule of `peac check`: absent scenarios are allowed
