"""The checks `peac check` and `peac extract` share, so both accept and refuse the same data.

- Image structure: each PNG's IHDR header (signature, size, bit depth, colour type,
  header CRC) and its closing IEND chunk (quick), or additionally every chunk's CRC, the
  whole zlib image stream inflated to exactly the size the header promises and every
  row's filter byte (full): everything that can make a decoder fail. ``peac extract``
  checks the header and every chunk's CRC on the bytes it is about to decode, so a
  damaged file is refused in one line before libpng can print its own, and a header
  claiming a huge image is refused before anything is allocated for it.
- Image size against the camera of ``dataset.toml``.
- Boxes against the image they are drawn in.

Lux and box tables are read by the same readers everywhere (``peac.index``).
"""

from __future__ import annotations

import os
import stat
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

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


# --- PNG structure ---------------------------------------------------------------------
def png_info(path: Path, full: bool = False) -> ImageInfo:
    """Size and pixel format from a PNG's header; raises ImageProblem if it is damaged.

    Quick: header and closing IEND chunk only (45 bytes read). ``full``: every chunk and the image data.
    """
    try:
        with open(path, "rb") as fh:
            if full:
                return png_info_bytes(fh.read(), full=True)
            head = fh.read(33)
            size = os.fstat(fh.fileno()).st_size
            if size >= 45:
                fh.seek(size - 12)
            tail = fh.read(12) if size >= 45 else b""
    except OSError as exc:
        raise ImageProblem(f"cannot be read ({exc.strerror})") from None
    info, _ = _png_header(head, tail)
    return info


def png_info_bytes(data: bytes, full: bool = True, inflate: bool = True) -> ImageInfo:
    """``png_info`` of a PNG already in memory. ``inflate=False`` (with ``full``): every
    chunk and its CRC, but not the image stream, which the decoder is about to inflate
    anyway; a twentieth of the cost, and what random damage breaks."""
    info, interlace = _png_header(data[:33], data[-12:] if len(data) >= 45 else b"")
    if full:
        _verify_png_data(data, info, interlace, inflate)
    return info


def _png_header(head: bytes, tail: bytes) -> tuple[ImageInfo, int]:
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
    return ImageInfo(width, height, bit_depth, color_type, _CHANNELS[color_type]), interlace


def _verify_png_data(data: bytes, info: ImageInfo, interlace: int, inflate: bool = True) -> None:
    """Every chunk CRC, and (``inflate``) the complete zlib stream, its exact length and the row filter bytes."""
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
    if not inflate:
        return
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
            rows.append((expected, h, stride))
            expected += h * stride
    inflater = zlib.decompressobj()
    try:
        # never inflate more than the header promises (plus one byte to see an overlong stream)
        raw = inflater.decompress(b"".join(idat), expected + 1)
    except zlib.error as exc:
        raise ImageProblem(f"damaged PNG image data ({exc})") from None
    if len(raw) > expected:
        raise ImageProblem(f"damaged PNG image data (more than the {expected} bytes the header implies)")
    if not inflater.eof:
        raise ImageProblem("damaged PNG image data (compressed stream ends early)")
    if len(raw) != expected:
        raise ImageProblem(f"damaged PNG image data ({len(raw)} bytes where the header implies {expected})")
    starts = np.concatenate([start + np.arange(h) * stride for start, h, stride in rows])
    if (np.frombuffer(raw, np.uint8)[starts] > 4).any():
        raise ImageProblem("damaged PNG image data (invalid row filter)")


def not_a_file_problem(path: Path) -> str | None:
    """Why ``path`` is not a regular file to read (a FIFO, a socket, a device, a folder), or None.

    Opening a FIFO blocks until someone writes to it, and a device can be endless: an image
    named like a frame is read only when it is a regular file (a link to one included)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None  # missing or unreadable: the read that follows says so
    if stat.S_ISREG(mode):
        return None
    kinds = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a device"),
             (stat.S_ISBLK, "a device"), (stat.S_ISDIR, "a folder"))
    kind = next((name for test, name in kinds if test(mode)), "a special file")
    return f"is {kind}, not an image file"


def image_info(path: Path, full: bool = False) -> ImageInfo:
    """Header information of any image the layout points at (PNG parsed, others decoded)."""
    problem = not_a_file_problem(path)
    if problem:
        raise ImageProblem(problem)
    if path.suffix.lower() == ".png":
        return png_info(path, full)
    import cv2

    try:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    if img is None:
        raise ImageProblem("cannot be decoded (missing, truncated or not an image)")
    bit_depth = 16 if img.dtype == np.uint16 else 8 * img.dtype.itemsize
    channels = 1 if img.ndim == 2 else img.shape[2]
    return ImageInfo(img.shape[1], img.shape[0], bit_depth, {1: 0, 3: 2, 4: 6}.get(channels, -1), channels)


# --- sizes and boxes ---------------------------------------------------------------------
def camera_size_problem(width: int, height: int, camera) -> str | None:
    """Why an image of ``width`` x ``height`` does not fit the dataset's camera (None if it does)."""
    if camera is None or (width, height) == (camera.width, camera.height):
        return None
    return f"image is {width}x{height} but dataset.toml's camera is {camera.width}x{camera.height}"


def depth_format_problem(info: ImageInfo) -> str | None:
    if info.channels != 1 or info.bit_depth != 16:
        return f"depth must be single-channel 16-bit, found {info.describe()}"
    return None


def box_problems(boxes: pd.DataFrame, sizes: dict[int, tuple[int, int]]) -> list[str]:
    """One message per box of non-positive size or reaching outside its frame's image.

    ``sizes``: frame -> (width, height) of its color image; a frame without a known size
    is checked for its sign only.
    """
    out = []
    frame = boxes["frame"].to_numpy()
    x, y, w, h = (boxes[c].to_numpy(np.float64) for c in ("x", "y", "w", "h"))
    size = np.array([sizes.get(int(f), (np.nan, np.nan)) for f in frame], dtype=np.float64).reshape(-1, 2)
    nonpos = (w <= 0) | (h <= 0)
    outside = ~nonpos & ((x < 0) | (y < 0) | (x + w > size[:, 0]) | (y + h > size[:, 1]))
    for k in np.flatnonzero(nonpos | outside):
        box = f"x={x[k]:g}, y={y[k]:g}, w={w[k]:g}, h={h[k]:g}"
        if nonpos[k]:
            out.append(f"frame {frame[k]}: box has non-positive size ({box})")
        else:
            out.append(f"frame {frame[k]}: box ({box}) reaches outside the {size[k, 0]:g}x{size[k, 1]:g} image")
    return out
