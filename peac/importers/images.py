"""ROS image messages to PEAC frames: color as RGB ``uint8``, depth as ``uint16`` millimetres.

Handles ``sensor_msgs/Image`` (REP 118 encodings: 16UC1 in millimetres, 32FC1 in metres
with NaN for no reading), ``sensor_msgs/CompressedImage`` (JPEG or PNG, as written by
image_transport's ``compressed`` plugin) and the ``compressedDepth`` plugin's PNG behind
its 12-byte configuration header. Functions raise ``ImageError`` with a message the
importer prefixes with the bag and topic.

Color comes out in RGB, PNG's own channel order, so raw ``rgb8`` frames (the Xtion's)
go to the PNG writer without a copy.
"""

from __future__ import annotations

import struct

import cv2
import numpy as np

COLOR_ENCODINGS = ("rgb8", "bgr8", "mono8", "rgba8", "bgra8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
COMPRESSED_DEPTH_HEADER = 12  # compressed_depth_image_transport's ConfigHeader: int32 format, float32[2]

# PNG encoding of imported frames, chosen for speed (benchmarks/bench_import.py): the
# "up" row filter (one vectorized subtraction) and ISA-L's deflate at level 1 take about
# 5 ms of CPU for a 640x480 color and depth pair, where OpenCV's fastest PNG settings take
# about 13 ms, for files of the same size. Lossless: the pixels read back are the pixels.
DEFLATE_LEVEL = 1
MAX_DEPTH_MM = 65535
# A compressed image is sized from its header before it is decoded: a hostile or broken
# message claiming 20000x20000 pixels would otherwise take gigabytes. No RGB-D camera
# comes near this (the largest, Azure Kinect's color camera, has 4096x3072 = 12.6 Mpx).
MAX_PIXELS = 50_000_000


class ImageError(ValueError):
    """A message that cannot be turned into a frame; the text says why."""


def _bytes(data) -> np.ndarray:
    """A message's ``data`` (a uint8 array from rosbags, or bytes) as a flat uint8 array."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, np.uint8)
    return np.asarray(data, dtype=np.uint8).reshape(-1)


def _raw_array(msg, channels: int, dtype: np.dtype) -> np.ndarray:
    """The pixels of a ``sensor_msgs/Image`` as HxW(xC), honouring ``step`` and byte order."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dtype).itemsize
    row = w * channels * itemsize
    data = _bytes(msg.data)
    if h == 0 or w == 0:
        raise ImageError(f"empty image ({w}x{h})")
    if step < row or data.size < step * (h - 1) + row:
        raise ImageError(f"image data too short: {data.size} bytes for {w}x{h} {msg.encoding} with step {step}")
    if step * h > data.size:  # the last row may come without its padding
        data = np.concatenate([data, np.zeros(step * h - data.size, np.uint8)])
    rows = data[: step * h].reshape(h, step)[:, :row]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    arr = np.ascontiguousarray(rows).view(dt).reshape((h, w, channels) if channels > 1 else (h, w))
    return arr if dt.isnative else arr.astype(dt.newbyteorder("="))


def color_from_image(msg) -> np.ndarray:
    """``sensor_msgs/Image`` -> HxWx3 RGB (or HxW grey for mono8) ``uint8``."""
    enc = str(msg.encoding)
    if enc == "rgb8":
        return _raw_array(msg, 3, np.uint8)
    if enc == "bgr8":
        return cv2.cvtColor(_raw_array(msg, 3, np.uint8), cv2.COLOR_BGR2RGB)
    if enc == "mono8":
        return _raw_array(msg, 1, np.uint8)
    if enc == "bgra8":
        return cv2.cvtColor(_raw_array(msg, 4, np.uint8), cv2.COLOR_BGRA2RGB)
    if enc == "rgba8":
        return cv2.cvtColor(_raw_array(msg, 4, np.uint8), cv2.COLOR_RGBA2RGB)
    raise ImageError(f"unsupported color encoding {enc!r} (supported: {', '.join(COLOR_ENCODINGS)})")


def metres_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Float metres -> ``uint16`` millimetres; NaN, infinite, <= 0 and out-of-range become 0 (no reading)."""
    mm = np.asarray(depth_m, dtype=np.float32) * np.float32(1000.0)
    valid = np.isfinite(mm) & (mm > 0) & (mm < MAX_DEPTH_MM + 0.5)
    out = np.zeros(mm.shape, np.uint16)
    out[valid] = np.rint(mm[valid]).astype(np.uint16)
    return out


def depth_from_image(msg) -> np.ndarray:
    """``sensor_msgs/Image`` -> HxW ``uint16`` millimetres, 0 = no reading."""
    enc = str(msg.encoding)
    if enc in ("16UC1", "mono16"):
        return _raw_array(msg, 1, np.uint16)
    if enc == "32FC1":
        return metres_to_mm(_raw_array(msg, 1, np.float32))
    raise ImageError(f"unsupported depth encoding {enc!r} (supported: {', '.join(DEPTH_ENCODINGS)}, compressedDepth)")


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def compressed_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR or a JPEG's start-of-frame marker; None if not found."""
    if data[:8] == PNG_SIGNATURE and len(data) >= 24 and data[12:16] == b"IHDR":
        return struct.unpack(">II", data[16:24])
    if data[:2] != b"\xff\xd8":
        return None
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        (length,) = struct.unpack(">H", data[pos + 2 : pos + 4])
        if marker in _JPEG_SOF and pos + 9 <= len(data):
            h, w = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return w, h
        pos += 2 + length
    return None


def _decode(data: np.ndarray | bytes, what: str) -> np.ndarray:
    raw = data if isinstance(data, bytes) else bytes(memoryview(data)[: 1 << 18])
    size = compressed_size(raw)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise ImageError(f"the {what} image claims {size[0]}x{size[1]} pixels, more than any RGB-D camera "
                         f"({MAX_PIXELS // 1_000_000} Mpx at most); not decoded")
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except (cv2.error, MemoryError) as exc:
        raise ImageError(f"cannot decode the {what} data ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})") from None
    if img is None:
        raise ImageError(f"cannot decode the {what} data (not a JPEG or PNG image, or damaged)")
    return img


def color_from_compressed(msg) -> np.ndarray:
    """``sensor_msgs/CompressedImage`` (JPEG or PNG) -> RGB or grey ``uint8``."""
    fmt = str(msg.format)
    if "compresseddepth" in fmt.lower():
        raise ImageError(f"a compressedDepth image ({fmt!r}) on the color topic")
    img = _decode(_bytes(msg.data), "compressed color")
    if img.dtype != np.uint8:
        raise ImageError(f"compressed color image is {img.dtype}, not 8-bit")
    if img.ndim == 3:  # OpenCV decodes to BGR(A)
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    return img


def depth_from_compressed(msg) -> np.ndarray:
    """``sensor_msgs/CompressedImage`` of depth -> ``uint16`` millimetres.

    ``compressedDepth`` (format ``"16UC1; compressedDepth[ png]"`` or ``"32FC1; ..."``): a
    12-byte header then a PNG. 16UC1 holds millimetres as they are; 32FC1 holds quantized
    inverse depth, ``depth_m = A / (v - B)`` with ``A, B`` from the header and 0 = no reading.
    A plain 16-bit PNG (``compressed`` plugin on a 16UC1 image) is read as millimetres.
    """
    fmt = str(msg.format)
    data = _bytes(msg.data)
    encoding = fmt.split(";")[0].strip()
    if "compresseddepth" in fmt.lower():
        rest = fmt.lower().split("compresseddepth", 1)[1].strip()
        if rest and rest != "png":
            raise ImageError(f"unsupported compressedDepth codec {rest!r} in {fmt!r} (supported: png)")
        raw = data.tobytes()
        if raw[:8] == PNG_SIGNATURE:  # drivers before the header was introduced
            header, png = None, raw
        elif raw[COMPRESSED_DEPTH_HEADER : COMPRESSED_DEPTH_HEADER + 8] == PNG_SIGNATURE:
            header, png = raw[:COMPRESSED_DEPTH_HEADER], raw[COMPRESSED_DEPTH_HEADER:]
        else:
            raise ImageError("compressedDepth data is not a PNG behind a 12-byte header")
        img = _decode(png, "compressedDepth")
        if img.dtype != np.uint16 or img.ndim != 2:
            raise ImageError(f"compressedDepth PNG is {img.dtype} with {1 if img.ndim == 2 else img.shape[2]} channels, not 16-bit grey")
        if encoding in ("16UC1", "mono16"):
            return img
        if encoding == "32FC1":
            if header is None:
                raise ImageError("32FC1 compressedDepth without its quantization header")
            _fmt, quant_a, quant_b = struct.unpack("<iff", header)
            inv = img.astype(np.float32)
            with np.errstate(divide="ignore", invalid="ignore"):
                metres = np.where(img > 0, np.float32(quant_a) / (inv - np.float32(quant_b)), np.nan)
            return metres_to_mm(metres)
        raise ImageError(f"unsupported compressedDepth encoding {encoding!r} (supported: 16UC1, 32FC1)")
    img = _decode(data, "compressed depth")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise ImageError(f"compressed depth ({fmt!r}) is not a 16-bit single-channel PNG; use the compressedDepth transport")
    return img


def _chunk(kind: bytes, data: bytes, crc32) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc32(data, crc32(kind)) & 0xFFFFFFFF)


def encode_png(img: np.ndarray) -> bytes:
    """A PNG of HxW grey or HxWx3 RGB ``uint8``, or HxW ``uint16`` (the "up" filter, ISA-L deflate)."""
    from isal import isal_zlib

    if img.ndim == 2:
        channels, color_type = 1, 0
    elif img.ndim == 3 and img.shape[2] == 3:
        channels, color_type = 3, 2
    else:
        raise ImageError(f"cannot write an image of shape {img.shape} as PNG")
    if img.dtype == np.uint16:
        bit_depth, rows = 16, img.astype(">u2")  # PNG stores 16-bit samples big-endian
    elif img.dtype == np.uint8:
        bit_depth, rows = 8, img
    else:
        raise ImageError(f"cannot write {img.dtype} pixels as PNG")
    h, w = img.shape[:2]
    rows = np.ascontiguousarray(rows).view(np.uint8).reshape(h, w * channels * bit_depth // 8)
    filtered = np.empty((h, rows.shape[1] + 1), np.uint8)
    filtered[:, 0] = 2  # filter type "up": each byte minus the byte above it
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])
    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, 0)
    idat = isal_zlib.compress(filtered.data, DEFLATE_LEVEL)
    crc = isal_zlib.crc32
    return PNG_SIGNATURE + _chunk(b"IHDR", ihdr, crc) + _chunk(b"IDAT", idat, crc) + _chunk(b"IEND", b"", crc)
