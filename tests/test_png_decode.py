"""The fast PNG path returns OpenCV's pixels, or hands the frame back to OpenCV.

PNGs are built here row filter by row filter (the five of the PNG specification, each
computed from the original bytes as an encoder does), so every branch of the unfilter is
compared with libpng's on random pixels, including the wrap-around of the byte arithmetic.
"""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from peac import png_decode
from peac.index import read_color, read_depth
from peac.png_decode import decode_frame
from peac.validate import PNG_SIGNATURE

pytest.importorskip("numba")

COLOR_FLAGS = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _filtered(rows: np.ndarray, filters: list[int], bpp: int) -> bytes:
    """Scanlines ``(h, n)`` uint8 filtered row by row with ``filters`` (PNG spec, section 9)."""
    out = []
    prev = np.zeros(rows.shape[1], np.int32)
    for row, kind in zip(rows.astype(np.int32), filters):
        a = np.concatenate([np.zeros(bpp, np.int32), row[:-bpp]])
        c = np.concatenate([np.zeros(bpp, np.int32), prev[:-bpp]])
        b = prev
        if kind == 0:
            pred = np.zeros_like(row)
        elif kind == 1:
            pred = a
        elif kind == 2:
            pred = b
        elif kind == 3:
            pred = (a + b) >> 1
        else:
            pa, pb, pc = np.abs(b - c), np.abs(a - c), np.abs(a + b - 2 * c)
            pred = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
        out.append(bytes([kind]) + ((row - pred) % 256).astype(np.uint8).tobytes())
        prev = row
    return b"".join(out)


def make_png(img: np.ndarray, filters: list[int] | None = None, *, extra: list[tuple[bytes, bytes]] = (),
             stream: bytes | None = None, interlace: int = 0) -> bytes:
    """A PNG of an RGB ``(h, w, 3)`` uint8 or grey ``(h, w)`` uint8/uint16 image, with given row filters."""
    h, w = img.shape[:2]
    color_type = 2 if img.ndim == 3 else 0
    bit_depth = 16 if img.dtype == np.uint16 else 8
    channels = 3 if img.ndim == 3 else 1
    bpp = channels * bit_depth // 8
    rows = np.ascontiguousarray(img.astype(">u2") if bit_depth == 16 else img).view(np.uint8).reshape(h, w * bpp)
    filters = filters if filters is not None else [y % 5 for y in range(h)]
    data = stream if stream is not None else zlib.compress(_filtered(rows, filters, bpp), 6)
    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, interlace)
    chunks = [(b"IHDR", ihdr), *extra, (b"IDAT", data[: len(data) // 2]), (b"IDAT", data[len(data) // 2 :]), (b"IEND", b"")]
    return PNG_SIGNATURE + b"".join(_chunk(k, v) for k, v in chunks)


def _opencv(data: bytes, flags: int) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), flags)


@pytest.mark.parametrize("kind", [0, 1, 2, 3, 4, "mixed"])
def test_every_row_filter_gives_opencvs_color_pixels(kind):
    rng = np.random.default_rng(7)
    rgb = rng.integers(0, 256, (23, 17, 3), dtype=np.uint8)
    rgb[5:9] = 250  # flat runs and saturated values, where the predictors tie and the sums wrap
    filters = [y % 5 for y in range(23)] if kind == "mixed" else [kind] * 23
    data = make_png(rgb, filters)
    fast = decode_frame(data, "color")
    assert fast is not None and fast.dtype == np.uint8
    np.testing.assert_array_equal(fast, _opencv(data, COLOR_FLAGS))
    np.testing.assert_array_equal(fast, rgb[..., ::-1])


@pytest.mark.parametrize("kind", [0, 1, 2, 3, 4, "mixed"])
def test_every_row_filter_gives_opencvs_depth_values(kind):
    rng = np.random.default_rng(8)
    depth = rng.integers(0, 65536, (19, 21), dtype=np.uint16)
    depth[:, :4] = 0  # no reading
    filters = [y % 5 for y in range(19)] if kind == "mixed" else [kind] * 19
    data = make_png(depth, filters)
    fast = decode_frame(data, "depth")
    assert fast is not None and fast.dtype == np.uint16
    np.testing.assert_array_equal(fast, _opencv(data, cv2.IMREAD_UNCHANGED))
    np.testing.assert_array_equal(fast, depth)


def test_opencvs_own_pngs_decode_to_the_same_pixels():
    rng = np.random.default_rng(9)
    bgr = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (5, 5), 2)
    depth = (cv2.GaussianBlur(rng.random((48, 64)), (7, 7), 3) * 9000).astype(np.uint16)
    for level in (0, 1, 3, 9):
        png = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, level])[1].tobytes()
        np.testing.assert_array_equal(decode_frame(png, "color"), bgr)
        png = cv2.imencode(".png", depth, [cv2.IMWRITE_PNG_COMPRESSION, level])[1].tobytes()
        np.testing.assert_array_equal(decode_frame(png, "depth"), depth)


def _variants():
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (8, 6, 3), dtype=np.uint8)
    grey16 = rng.integers(0, 65536, (8, 6), dtype=np.uint16)
    stream = zlib.compress(_filtered(rgb.reshape(8, 18), [1] * 8, 3))
    bad_filter = bytearray(_filtered(rgb.reshape(8, 18), [1] * 8, 3))
    bad_filter[3 * 19] = 5
    return {
        "interlaced": (make_png(rgb, interlace=1), "color"),
        "transparency chunk": (make_png(rgb, extra=[(b"tRNS", b"\x00\x01\x00\x02\x00\x03")]), "color"),
        "gamma chunk": (make_png(rgb, extra=[(b"gAMA", struct.pack(">I", 45455))]), "color"),
        "16-bit color": (make_png(grey16[..., None].repeat(3, 2)), "color"),
        "grey as color": (make_png(rgb[..., 0]), "color"),
        "8-bit depth": (make_png(rgb[..., 0]), "depth"),
        "RGB as depth": (make_png(rgb), "depth"),
        "unknown row filter": (make_png(rgb, stream=zlib.compress(bytes(bad_filter))), "color"),
        "stream one row short": (make_png(rgb, stream=zlib.compress(_filtered(rgb.reshape(8, 18), [1] * 8, 3)[:-19])), "color"),
        "truncated stream": (make_png(rgb, stream=stream[:-6]), "color"),
        "data after the stream": (make_png(rgb, stream=stream + b"\x00\x00"), "color"),
        "not a PNG": (cv2.imencode(".jpg", rgb)[1].tobytes(), "color"),
    }


@pytest.mark.parametrize("case", list(_variants()))
def test_anything_else_is_left_to_opencv(case):
    data, kind = _variants()[case]
    assert decode_frame(data, kind) is None


def test_frames_read_the_same_with_and_without_the_fast_path(tmp_path, monkeypatch):
    rng = np.random.default_rng(5)
    bgr = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    depth = rng.integers(0, 9000, (30, 40), dtype=np.uint16)
    color_path, depth_path = tmp_path / "c.png", tmp_path / "d.png"
    cv2.imwrite(str(color_path), bgr)
    cv2.imwrite(str(depth_path), depth)
    monkeypatch.setattr(png_decode, "_decoded", png_decode.WARM_UP)  # past the warm-up
    fast = read_color(color_path), read_depth(depth_path)
    monkeypatch.setattr(png_decode, "_kernel", False)  # as without numba
    assert decode_frame(color_path.read_bytes(), "color") is None
    slow = read_color(color_path), read_depth(depth_path)
    for a, b in zip(fast, slow):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)


def test_a_process_reads_its_first_images_through_opencv(tmp_path, monkeypatch):
    path = tmp_path / "c.png"
    cv2.imwrite(str(path), np.random.default_rng(1).integers(0, 256, (6, 8, 3), dtype=np.uint8))
    calls = []
    monkeypatch.setattr(png_decode, "_decoded", 0)
    monkeypatch.setattr(png_decode, "decode_frame", lambda data, kind: calls.append(kind))
    images = [read_color(path) for _ in range(png_decode.WARM_UP + 2)]
    assert calls == ["color", "color"]  # the kernel only from the image after the warm-up on
    assert all(np.array_equal(img, images[0]) for img in images)
