"""Real ROS bags for the import tests, written with rosbags' own writers.

``write_recording`` writes a short Xtion-style recording: color and depth at ``fps`` on
the OpenNI topics (raw or compressed, depth in 16UC1 or 32FC1), a camera_info topic, and
a lux topic at its own slower rate; depth frames listed in ``drop_depth`` are left out
and the depth header times lag the color ones by ``depth_lag_ns``. It returns what the
bag holds (``Recording``), so tests can compare the imported root with the truth.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

T0_NS = 1_700_000_000 * 1_000_000_000  # a realistic epoch time for the first frame
COLOR_TOPIC = "/camera/rgb/image_raw"
DEPTH_TOPIC = "/camera/depth_registered/image_raw"
INFO_TOPIC = "/camera/rgb/camera_info"
LUX_TOPIC = "/lux"
FX, FY, CX, CY = 82.0, 82.5, 79.5, 59.5  # a 1.75 m person 2 m away is 72 px tall, as drawn


@dataclass
class Recording:
    path: Path
    size: tuple[int, int]
    fps: float
    color_stamps: list[int] = field(default_factory=list)
    depth_frames: list[int] = field(default_factory=list)  # color frame numbers that have depth
    lux_times: list[int] = field(default_factory=list)
    lux_values: list[float] = field(default_factory=list)
    boxes: dict[int, tuple[int, int, int, int]] = field(default_factory=dict)  # frame -> x, y, w, h

    def color(self, k: int) -> np.ndarray:
        return color_frame(k, self.size)

    def depth_mm(self, k: int) -> np.ndarray:
        return depth_frame_mm(k, self.size)

    def lux_at(self, t_ns: int) -> float:
        t = np.asarray(self.lux_times, dtype=np.float64) - self.lux_times[0]
        return float(np.interp(t_ns - self.lux_times[0], t, self.lux_values))


def person_box(k: int, size: tuple[int, int]) -> tuple[int, int, int, int]:
    w, h = size
    bw, bh = w // 5, int(h * 0.6)
    x = int((w - bw) * (0.2 + 0.6 * (k % 20) / 19))
    return x, int(h * 0.25), bw, bh


def color_frame(k: int, size: tuple[int, int]) -> np.ndarray:
    """BGR: a gradient room with a person-coloured block that walks across it."""
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([(xx * 3 + k) % 256, (yy * 2) % 256, (xx + yy + 5 * k) % 256], axis=-1).astype(np.uint8)
    x, y, bw, bh = person_box(k, size)
    img[y : y + bh, x : x + bw] = (40, 60, 200)
    return img


def depth_frame_mm(k: int, size: tuple[int, int]) -> np.ndarray:
    """Millimetres: a far wall, the person 2 m away, and a strip of missing readings (0)."""
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w]
    d = (4000 + 7 * xx + 3 * yy + 11 * k).astype(np.uint16)
    x, y, bw, bh = person_box(k, size)
    d[y : y + bh, x : x + bw] = 2000 + k
    d[:, :3] = 0
    return d


def _header(ts, kind: str, stamp_ns: int, frame_id: str):
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    t = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    return Header(seq=0, stamp=t, frame_id=frame_id) if kind == "ros1" else Header(stamp=t, frame_id=frame_id)


def image_msg(ts, kind, stamp_ns, img: np.ndarray, encoding: str, pad: int = 0):
    Image = ts.types["sensor_msgs/msg/Image"]
    h, w = img.shape[:2]
    row = img.reshape(h, -1).view(np.uint8)
    if pad:
        row = np.concatenate([row, np.zeros((h, pad), np.uint8)], axis=1)
    return Image(header=_header(ts, kind, stamp_ns, "camera_rgb_optical_frame"), height=h, width=w, encoding=encoding,
                 is_bigendian=0, step=row.shape[1], data=np.ascontiguousarray(row).reshape(-1))


def compressed_msg(ts, kind, stamp_ns, fmt: str, data: bytes):
    Compressed = ts.types["sensor_msgs/msg/CompressedImage"]
    return Compressed(header=_header(ts, kind, stamp_ns, "camera_rgb_optical_frame"), format=fmt,
                      data=np.frombuffer(data, np.uint8).copy())


def compressed_depth_16(depth_mm: np.ndarray) -> bytes:
    """What compressed_depth_image_transport writes for 16UC1: a 12-byte header, then a PNG."""
    return struct.pack("<iff", 0, 0.0, 0.0) + cv2.imencode(".png", depth_mm)[1].tobytes()


def compressed_depth_32(depth_m: np.ndarray, quantization: float = 100.0, depth_max: float = 10.0) -> bytes:
    """32FC1 compressedDepth: quantized inverse depth (A / d + B) in a 16-bit PNG behind the header."""
    quant_a = quantization * (quantization + 1.0)
    quant_b = 1.0 - quant_a / depth_max
    valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m < depth_max)
    inv = np.zeros(depth_m.shape, np.uint16)
    inv[valid] = (quant_a / depth_m[valid] + quant_b).astype(np.uint16)
    return struct.pack("<iff", 0, np.float32(quant_a), np.float32(quant_b)) + cv2.imencode(".png", inv)[1].tobytes()


def depth_message(ts, kind, stamp_ns, mm: np.ndarray, depth: str):
    if depth == "16UC1":
        return image_msg(ts, kind, stamp_ns, mm, "16UC1"), "sensor_msgs/msg/Image"
    metres = np.where(mm > 0, mm.astype(np.float32) / 1000.0, np.nan).astype(np.float32)
    if depth == "32FC1":
        return image_msg(ts, kind, stamp_ns, metres, "32FC1"), "sensor_msgs/msg/Image"
    if depth == "compressedDepth16":
        return compressed_msg(ts, kind, stamp_ns, "16UC1; compressedDepth png", compressed_depth_16(mm)), "sensor_msgs/msg/CompressedImage"
    if depth == "compressedDepth32":
        return compressed_msg(ts, kind, stamp_ns, "32FC1; compressedDepth png", compressed_depth_32(metres)), "sensor_msgs/msg/CompressedImage"
    raise ValueError(depth)


def color_message(ts, kind, stamp_ns, bgr: np.ndarray, color: str):
    if color == "bgr8":
        return image_msg(ts, kind, stamp_ns, bgr, "bgr8", pad=4), "sensor_msgs/msg/Image"
    if color == "rgb8":
        return image_msg(ts, kind, stamp_ns, bgr[..., ::-1].copy(), "rgb8"), "sensor_msgs/msg/Image"
    if color == "mono8":
        return image_msg(ts, kind, stamp_ns, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), "mono8"), "sensor_msgs/msg/Image"
    if color.startswith("raw:"):  # any encoding name on 3-channel bytes: for the unsupported-encoding error
        return image_msg(ts, kind, stamp_ns, bgr, color[4:]), "sensor_msgs/msg/Image"
    if color in ("png", "jpeg"):
        data = cv2.imencode(f".{'jpg' if color == 'jpeg' else 'png'}", bgr)[1].tobytes()
        return compressed_msg(ts, kind, stamp_ns, f"bgr8; {color} compressed bgr8", data), "sensor_msgs/msg/CompressedImage"
    raise ValueError(color)


DIST = (0.05, -0.12, 0.001, -0.002, 0.03)  # plumb_bob k1 k2 p1 p2 k3, as a calibration gives


def camera_info_msg(ts, kind, stamp_ns, size, k=None, dist=DIST):
    """``k``: the 9 values of K (default the fixed FX, FY, CX, CY camera)."""
    Info = ts.types["sensor_msgs/msg/CameraInfo"]
    Roi = ts.types["sensor_msgs/msg/RegionOfInterest"]
    w, h = size
    k = np.array([FX, 0, CX, 0, FY, CY, 0, 0, 1] if k is None else k, np.float64)
    r = np.eye(3).reshape(-1)
    p = np.array([k[0], 0, k[2], 0, 0, k[4], k[5], 0, 0, 0, 1, 0], np.float64)
    fields = dict(header=_header(ts, kind, stamp_ns, "camera_rgb_optical_frame"), height=h, width=w,
                  distortion_model="plumb_bob", binning_x=0, binning_y=0,
                  roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    d = np.array(dist, np.float64)
    if kind == "ros1":
        fields.update(D=d, K=k, R=r, P=p)
    else:
        fields.update(d=d, k=k, r=r, p=p)
    return Info(**fields)


def lux_message(ts, kind, stamp_ns, value: float, lux_type: str):
    if lux_type == "Illuminance":
        Ill = ts.types["sensor_msgs/msg/Illuminance"]
        return Ill(header=_header(ts, kind, stamp_ns, "tsl2561"), illuminance=value, variance=0.0), "sensor_msgs/msg/Illuminance"
    cls = ts.types[f"std_msgs/msg/{lux_type}"]
    return cls(data=value), f"std_msgs/msg/{lux_type}"


def lux_curve(t_s: float) -> float:
    """A swing from a dark drift to daylight."""
    return float(0.5 + 3000.0 * (0.5 + 0.5 * np.sin(t_s * 2.0)))


def write_recording(
    path: Path,
    kind: str = "ros1",  # ros1 | sqlite3 | mcap
    frames: int = 30,
    size: tuple[int, int] = (160, 120),
    fps: float = 30.0,
    color: str = "rgb8",
    depth: str = "16UC1",
    drop_depth: tuple[int, ...] = (),
    depth_lag_ns: int = 3_000_000,
    lux_hz: float = 7.0,
    lux_type: str = "Illuminance",
    lux_start_s: float = -0.2,
    lux_values: list[float] | None = None,
    camera_info: bool = True,
    topics: dict[str, str] | None = None,
    extra_topics: bool = True,
    depth_size: tuple[int, int] | None = None,
    first_frame: int = 0,
    k: list[float] | None = None,
    depth_info_k: list[float] | None = None,
    lux: bool = True,
    more_topics: int = 0,
    color_bytes: dict[int, bytes] | None = None,
) -> Recording:
    """Write one recording; messages go in receive order (depth arriving a little after color).

    ``k``: the color camera_info's K; ``depth_info_k``: also write a depth camera_info
    (``/camera/depth_registered/camera_info``) with this K; ``lux=False``: no lux topic;
    ``more_topics``: that many extra Float32 topics (a robot's diagnostics);
    ``color_bytes``: frame -> the data of a compressed color message in place of its image."""
    from rosbags.typesys import Stores, get_typestore

    topics = {"color": COLOR_TOPIC, "depth": DEPTH_TOPIC, "info": INFO_TOPIC, "lux": LUX_TOPIC, **(topics or {})}
    ts = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    rec = Recording(path=Path(path), size=size, fps=fps)
    period = round(1e9 / fps)
    events = []  # (receive time, order, topic, message, type)
    cam_k = k
    for k in range(first_frame, first_frame + frames):
        stamp = T0_NS + k * period
        rec.color_stamps.append(stamp)
        rec.boxes[k] = person_box(k, size)
        msg, typ = color_message(ts, kind, stamp, color_frame(k, size), color)
        if color_bytes and k in color_bytes:
            msg = compressed_msg(ts, kind, stamp, "bgr8; png compressed bgr8", color_bytes[k])
        events.append((stamp + 5_000_000, 0, topics["color"], msg, typ))
        if k not in drop_depth:
            rec.depth_frames.append(k)
            dstamp = stamp + depth_lag_ns
            msg, typ = depth_message(ts, kind, dstamp, depth_frame_mm(k, depth_size or size), depth)
            events.append((dstamp + 6_000_000, 1, topics["depth"], msg, typ))
        if camera_info and k % 10 == 0:
            events.append((stamp + 5_500_000, 2, topics["info"], camera_info_msg(ts, kind, stamp, size, cam_k), "sensor_msgs/msg/CameraInfo"))
        if depth_info_k is not None and k % 10 == 0:
            events.append((stamp + 5_600_000, 2, "/camera/depth_registered/camera_info",
                           camera_info_msg(ts, kind, stamp, depth_size or size, depth_info_k), "sensor_msgs/msg/CameraInfo"))
    n_lux = int((frames / fps - lux_start_s) * lux_hz) + 2 if lux else 0
    for j in range(n_lux):
        t_s = first_frame / fps + lux_start_s + j / lux_hz
        stamp = T0_NS + round(t_s * 1e9)
        value = lux_values[j] if lux_values is not None else lux_curve(t_s)
        rec.lux_times.append(stamp)
        rec.lux_values.append(value)
        msg, typ = lux_message(ts, kind, stamp, value, lux_type)
        events.append((stamp + 1_000_000, 3, topics["lux"], msg, typ))
    Float32 = ts.types["std_msgs/msg/Float32"]
    if extra_topics:  # a topic the importer must ignore
        events.append((T0_NS, 4, "/battery", Float32(data=12.5), "std_msgs/msg/Float32"))
    for j in range(more_topics):
        events.append((T0_NS + j, 5, f"/diagnostics/sensor_{j:04d}/temperature", Float32(data=30.0), "std_msgs/msg/Float32"))
    events.sort(key=lambda e: (e[0], e[1]))
    _write(rec.path, kind, ts, events)
    return rec


def _write(path: Path, kind: str, ts, events) -> None:
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        with Writer(path) as writer:
            conns = {}
            for recv, _, topic, msg, typ in events:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, typ, typestore=ts)
                writer.write(conns[topic], recv, ts.serialize_ros1(msg, typ))
        return
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for recv, _, topic, msg, typ in events:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            writer.write(conns[topic], recv, ts.serialize_cdr(msg, typ))
