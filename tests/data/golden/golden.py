"""Write the golden crops, and turn the published reference code's outputs into the golden vectors.

    python tests/data/golden/golden.py crops WORK     # tests/data/golden/crops.npz + plain copies in WORK
    ...                                               # run the reference code on WORK (README.md)
    python tests/data/golden/golden.py convert WORK   # WORK's outputs -> tests/data/golden/reference.npz

The crops are made here from fixed seeds (textures, gratings, edges, low-contrast, dark,
saturated, depth-like and flat images), one source image per crop, resampled with
``cv2.INTER_AREA`` to each descriptor's input size: HOG 32x64 BGR, LDB 64x64 grey, GIST
24x24 grey. The plain copies in WORK are what the reference programs read:

- ``gist_crops.txt``: one crop a line, 24 x 24 grey values row by row, space separated;
- ``lbp_crops.u8`` and ``hog_crops.u8``: the LDB and HOG crops as raw bytes, crop after crop,
  row by row (HOG pixels B, G, R).

``convert`` reads what they wrote:

- ``lmgist_b4.txt``, ``lmgist_b32.txt``: one crop a line, the 512 GIST values of ``LMgist.m``
  with boundary extension 4 and 32, in LMgist's order;
- ``ldb_bits.txt``: one crop a line, the 1,386 LDB bits of OpenABLE's ``Ldb.cpp`` as 0/1
  characters, in its order (bit ``i`` is bit ``i % 8`` of descriptor byte ``i // 8``);
- ``ldb_blurred.u8``: the 64x64 crops blurred as ``LDB::compute`` blurs them (a region of a copy
  with a reflect-101 border), raw bytes like the input;
- ``hog.txt``: one crop a line, the 756 values of OpenCV's C++ ``cv::HOGDescriptor``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
CROPS = HERE / "crops.npz"
REFERENCE = HERE / "reference.npz"
SIDE = 128  # source images are SIDE x SIDE before resampling to each input size
HOG_SIZE, LBP_SIZE, GIST_SIZE = (32, 64), (64, 64), (24, 24)  # width, height


def _smooth(rng, sigma, lo=0, hi=255):
    x = cv2.GaussianBlur(rng.random((SIDE, SIDE)), (0, 0), sigma)
    x = (x - x.min()) / (x.max() - x.min())
    return lo + (hi - lo) * x


def _grating(period, angle_deg, contrast=100.0):
    yy, xx = np.mgrid[0:SIDE, 0:SIDE].astype(np.float64)
    a = np.deg2rad(angle_deg)
    return 127.5 + contrast * np.sin(2 * np.pi * (xx * np.cos(a) + yy * np.sin(a)) / period)


def source_images() -> list[tuple[str, np.ndarray]]:
    """Twenty ``(name, SIDE x SIDE x 3 float image)`` sources, 0-255."""
    rng = np.random.default_rng(20261216)
    yy, xx = np.mgrid[0:SIDE, 0:SIDE].astype(np.float64)
    grey = []
    grey.append(("noise-smooth-2", _smooth(rng, 2.0)))
    grey.append(("noise-smooth-6", _smooth(rng, 6.0)))
    grey.append(("noise-raw", rng.integers(0, 256, (SIDE, SIDE)).astype(np.float64)))
    for period, angle in ((12, 0), (20, 45), (9, 90), (30, 135)):
        grey.append((f"grating-{period}px-{angle}deg", _grating(period, angle)))
    grey.append(("edge-vertical", np.where(xx < 50, 40.0, 200.0)))
    grey.append(("edge-horizontal", np.where(yy < 80, 220.0, 30.0)))
    grey.append(("edge-diagonal", np.where(xx + 0.6 * yy < 110, 60.0, 180.0) + _smooth(rng, 1.0, -8, 8)))
    grey.append(("low-contrast", _smooth(rng, 3.0, 120, 128)))
    grey.append(("two-levels", 100.0 + (_smooth(rng, 6.0, 0, 1) > 0.5)))
    grey.append(("dark", _smooth(rng, 2.5, 0, 12)))
    grey.append(("saturated", np.minimum(_smooth(rng, 4.0, 200, 300), 255.0)))
    person = np.full((SIDE, SIDE), 70.0) + _smooth(rng, 5.0, -15, 15)
    person[((xx - 64) / 11) ** 2 + ((yy - 22) / 13) ** 2 < 1] = 190
    person[36:118, 44:84] = 170
    person[60:118, 54:74] = 150
    grey.append(("person-silhouette", person))
    depth = np.full((SIDE, SIDE), 60.0)
    depth[20:128, 40:90] = 180.0
    depth[(rng.random((SIDE, SIDE)) < 0.04) | (xx < 8)] = 0.0  # holes, a shadow band
    grey.append(("depth-like", depth))
    grey.append(("checkerboard", np.where(((xx // 16) + (yy // 16)) % 2 == 0, 30.0, 230.0)))
    grey.append(("blob", 40 + 180 * np.exp(-((xx - 70) ** 2 + (yy - 55) ** 2) / (2 * 25.0**2))))
    grey.append(("ramp", 10 + 1.5 * xx + 0.4 * yy))
    grey.append(("flat", np.full((SIDE, SIDE), 90.0)))
    out = []
    for i, (name, g) in enumerate(grey):
        # colour: the grey image, tinted differently per crop, plus a shifted copy in one channel
        tint = 0.6 + 0.4 * rng.random(3)
        bgr = np.stack([g * tint[0], g * tint[1], np.roll(g, 3 + i, axis=1) * tint[2]], axis=-1)
        out.append((name, np.clip(bgr, 0, 255)))
    return out


def _resample(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return np.clip(np.round(cv2.resize(image, size, interpolation=cv2.INTER_AREA)), 0, 255).astype(np.uint8)


def make_crops() -> dict[str, np.ndarray]:
    names, hog, lbp, gist = [], [], [], []
    for name, bgr in source_images():
        grey = bgr[..., 1] if name in ("flat", "two-levels", "low-contrast") else bgr.mean(axis=2)
        names.append(name)
        hog.append(_resample(bgr, HOG_SIZE))
        lbp.append(_resample(grey, LBP_SIZE))
        gist.append(_resample(grey, GIST_SIZE))
    return {"names": np.array(names), "hog": np.stack(hog), "lbp": np.stack(lbp), "gist": np.stack(gist)}


def write_crops(work: Path) -> None:
    crops = make_crops()
    np.savez_compressed(CROPS, **crops)
    work.mkdir(parents=True, exist_ok=True)
    lines = [" ".join(str(int(v)) for v in c.ravel()) for c in crops["gist"]]
    (work / "gist_crops.txt").write_text("\n".join(lines) + "\n")
    (work / "lbp_crops.u8").write_bytes(np.ascontiguousarray(crops["lbp"]).tobytes())
    (work / "hog_crops.u8").write_bytes(np.ascontiguousarray(crops["hog"]).tobytes())
    print(f"wrote {CROPS} and the plain copies in {work}: {len(crops['names'])} crops")


def _rows(path: Path, width: int) -> np.ndarray:
    rows = np.array([[float(v) for v in line.split()] for line in path.read_text().splitlines() if line.strip()])
    if rows.ndim != 2 or rows.shape[1] != width:
        raise SystemExit(f"{path}: expected rows of {width} values, got shape {rows.shape}")
    return rows


def convert(work: Path) -> None:
    crops = np.load(CROPS)
    n = len(crops["names"])
    bits = np.array([[int(c) for c in line.strip()] for line in (work / "ldb_bits.txt").read_text().splitlines() if line.strip()])
    blurred = np.frombuffer((work / "ldb_blurred.u8").read_bytes(), np.uint8).reshape(crops["lbp"].shape)
    out = {
        # LMgist returns single precision: float32 keeps every value it wrote
        "gist_b4": _rows(work / "lmgist_b4.txt", 512).astype(np.float32),
        "gist_b32": _rows(work / "lmgist_b32.txt", 512).astype(np.float32),
        "ldb_bits": np.packbits(bits.astype(np.uint8), axis=1, bitorder="little"),
        "ldb_blurred": blurred,
        "hog": _rows(work / "hog.txt", 756).astype(np.float32),
    }
    for key in ("gist_b4", "gist_b32", "hog"):
        if len(out[key]) != n:
            raise SystemExit(f"{key}: {len(out[key])} rows for {n} crops")
    if bits.shape != (n, 1386):
        raise SystemExit(f"ldb_bits.txt: expected {n} lines of 1386 bits, got {bits.shape}")
    np.savez_compressed(REFERENCE, **out)
    print(f"wrote {REFERENCE}")


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("crops", "convert"):
        print(__doc__.strip().splitlines()[0] + "\nusage: golden.py crops|convert WORK", file=sys.stderr)
        return 2
    (write_crops if argv[0] == "crops" else convert)(Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
