"""The frames' PNGs decoded without libpng: ISA-L's inflate and a compiled unfilter.

Decoding a 640x480 color frame through OpenCV costs about 7.3 ms on one core, a quarter of
extraction: zlib's inflate about 4.3 ms, libpng's row unfiltering most of the rest (the
synthetic frames use the Paeth and Average filters, which are sequential along a row).
ISA-L's inflate produces the same bytes in about 2 ms and the unfilter below, compiled by
numba and writing BGR (or native-order 16-bit) straight into the output, in about 2 ms more:
4.9 ms a color frame against OpenCV's 6.3-6.9, 0.8 ms a depth frame against 1.0-1.1 (one
core of an AMD EPYC, CPU time, busy machine).

PNG is lossless, so any correct decoder returns the same pixels; this one takes only the two
layouts the sensors write (8-bit RGB color read as BGR, 16-bit grey depth), non-interlaced,
with no chunk that could make OpenCV return something else (transparency, gamma, colour
profiles, EXIF, animation). Anything else, or any irregularity in the stream (a wrong length,
an unknown filter byte, inflate refusing it), returns None and the caller decodes with
OpenCV exactly as before, so what is accepted or refused, and how, does not change.

Both numba and ISA-L are optional (``peac[numba]``, ``peac[ros]``): without numba every frame
goes through OpenCV; without ISA-L the standard zlib inflates. numba's import and the kernel's
load cost about half a CPU second and 100 MB once per process, which only a few hundred frames
pay back, so ``read_frame`` leaves a process's first ``WARM_UP`` images to OpenCV (a follow
episode or a test reads a handful; an extraction worker thousands).
"""

from __future__ import annotations

import struct
import sys
import threading
import zlib

import numpy as np

from peac.validate import PNG_SIGNATURE

#: chunks that do not change the pixels OpenCV returns; any other sends the frame to OpenCV
_PLAIN_CHUNKS = frozenset({b"IHDR", b"IDAT", b"IEND", b"tEXt", b"zTXt", b"iTXt", b"pHYs", b"tIME"})
#: (bit depth, colour type, bytes per pixel) of each kind of frame this module decodes
_LAYOUTS = {"color": (8, 2, 3), "depth": (16, 0, 2)}

#: images a process decodes through OpenCV before ``read_frame`` loads the compiled kernel
WARM_UP = 400

_lock = threading.Lock()
_decoded = 0  # images this process has asked ``read_frame`` for
_kernel = None  # the compiled unfilter; False once numba turned out to be missing


def read_frame(data: bytes, kind: str) -> np.ndarray | None:
    """``decode_frame`` once this process has read ``WARM_UP`` images; None before (OpenCV
    decodes those): the same pixels either way."""
    global _decoded
    if _decoded < WARM_UP:
        _decoded += 1
        return None
    return decode_frame(data, kind)


def warm_up() -> None:
    """Load the kernel now and end the warm-up: for a process about to read many frames."""
    global _decoded
    _decoded = WARM_UP
    kernel = _compiled()
    if kernel is not None:  # the first call loads the machine code
        kernel(np.frombuffer(bytes(4), np.uint8), 1, 3, 3, np.zeros((1, 3), np.uint8))  # as decode_frame calls it


def decode_frame(data: bytes, kind: str) -> np.ndarray | None:
    """``kind`` "color": ``(H, W, 3)`` uint8 BGR; "depth": ``(H, W)`` uint16; None when this
    PNG is not one the fast path takes (the caller then decodes it with OpenCV)."""
    kernel = _compiled()
    bit_depth, color_type, bpp = _LAYOUTS[kind]
    if kernel is None or (kind == "depth" and sys.byteorder != "little"):
        return None
    parsed = _image_stream(data, bit_depth, color_type)
    if parsed is None:
        return None
    width, height, stream = parsed
    n = width * bpp
    raw = _inflate(stream, height * (n + 1))
    if raw is None:
        return None
    out = np.empty((height, width, 3), np.uint8) if kind == "color" else np.empty((height, width), np.uint16)
    # both layouts are the PNG bytes of a pixel in reverse: RGB -> BGR, big- -> little-endian
    if not kernel(np.frombuffer(raw, np.uint8), height, n, bpp, out.reshape(height, -1).view(np.uint8)):
        return None
    return out


def decoder() -> str:
    """Which decoder reads the frames here, for benchmarks and reports."""
    if _compiled() is None:
        return "OpenCV (numba missing)"
    try:
        import isal  # noqa: F401
    except ImportError:
        return "zlib inflate + compiled unfilter (ISA-L missing)"
    return "ISA-L inflate + compiled unfilter"


def _image_stream(data: bytes, bit_depth: int, color_type: int) -> tuple[int, int, bytes] | None:
    """Width, height and the concatenated IDAT data of a PNG of the given pixel layout, or None."""
    if not data.startswith(PNG_SIGNATURE) or len(data) < 45 or data[12:16] != b"IHDR":
        return None
    width, height, depth, ctype, compression, filtering, interlace = struct.unpack(">IIBBBBB", data[16:29])
    if (depth, ctype, compression, filtering, interlace) != (bit_depth, color_type, 0, 0, 0) or not width or not height:
        return None
    pos, idat = 8, []
    while pos + 12 <= len(data):
        length, name = struct.unpack(">I4s", data[pos : pos + 8])
        if name not in _PLAIN_CHUNKS:
            return None
        if name == b"IDAT":
            idat.append(data[pos + 8 : pos + 8 + length])
        elif name == b"IEND":
            return (width, height, b"".join(idat)) if idat else None
        pos += 12 + length
    return None


def _inflate(stream: bytes, size: int) -> bytes | None:
    """The zlib stream inflated, when it is whole, ends the data and holds exactly ``size``
    bytes; else None (OpenCV then decides, as it always did)."""
    try:
        from isal import isal_zlib as inflater
    except ImportError:
        inflater = zlib
    unpack = inflater.decompressobj()
    try:
        raw = unpack.decompress(stream, size + 1)
    except (zlib.error, inflater.error):
        return None
    return raw if len(raw) == size and unpack.eof and not unpack.unused_data else None


def _unfilter(raw, height, n, bpp, out):  # pragma: no cover - compiled by numba
    """PNG scanlines (a filter byte, then ``n`` bytes, per row) unfiltered into ``out``
    ``(height, n)`` with the ``bpp`` bytes of each pixel in reverse order; False on an
    unknown filter byte. The rows are rebuilt in int32 (no conversion in the Paeth
    predictor, 20 % faster than in bytes) and reduced modulo 256 as PNG's arithmetic is."""
    rows = np.zeros((2, n), np.int32)  # the row above (zeros above the first) and this one
    for y in range(height):
        prev, cur = rows[(y + 1) % 2], rows[y % 2]
        at = y * (n + 1)
        kind = raw[at]
        src = raw[at + 1 : at + 1 + n]
        if kind == 0:
            for i in range(n):
                cur[i] = src[i]
        elif kind == 1:  # Sub
            for i in range(bpp):
                cur[i] = src[i]
            for i in range(bpp, n):
                cur[i] = (src[i] + cur[i - bpp]) & 255
        elif kind == 2:  # Up
            for i in range(n):
                cur[i] = (src[i] + prev[i]) & 255
        elif kind == 3:  # Average
            for i in range(bpp):
                cur[i] = (src[i] + (prev[i] >> 1)) & 255
            for i in range(bpp, n):
                cur[i] = (src[i] + ((cur[i - bpp] + prev[i]) >> 1)) & 255
        elif kind == 4:  # Paeth
            for i in range(bpp):
                cur[i] = (src[i] + prev[i]) & 255
            for i in range(bpp, n):
                a, b, c = cur[i - bpp], prev[i], prev[i - bpp]
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                b_or_c = b if pb <= pc else c
                cur[i] = (src[i] + (a if (pa <= pb) & (pa <= pc) else b_or_c)) & 255
        else:
            return False
        dst = out[y]
        if bpp == 3:
            for i in range(0, n, 3):
                dst[i], dst[i + 1], dst[i + 2] = cur[i + 2], cur[i + 1], cur[i]
        elif bpp == 2:
            for i in range(0, n, 2):
                dst[i], dst[i + 1] = cur[i + 1], cur[i]
        else:
            for i in range(0, n, bpp):
                for j in range(bpp):
                    dst[i + j] = cur[i + bpp - 1 - j]
    return True


def _compiled():
    """The unfilter kernel, compiled on first use (cached on disk); None without numba."""
    global _kernel
    with _lock:
        if _kernel is None:
            _kernel = _compile() or False
    return _kernel or None


def _compile():
    try:
        from numba import njit
    except ImportError:
        return None
    try:
        return njit(cache=True, boundscheck=False, nogil=True)(_unfilter)
    except RuntimeError:  # nowhere writable for numba's disk cache: compile in memory only
        return njit(boundscheck=False, nogil=True)(_unfilter)
