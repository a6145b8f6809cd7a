"""Straightforward per-crop reference implementations of the six descriptors.

Each function follows the written definition one crop at a time, with loops and double
precision, and shares no code with the batched path in ``peac.features`` beyond the crop
rule (``peac.features.crops``) and parameter classes. The tests pin the batched path
against these.
"""

from __future__ import annotations

import math
from itertools import combinations

import cv2
import numpy as np
import scipy.ndimage

from peac.features.crops import Pyramid, sample_patch
from peac.features.depth_image import DepthParams
from peac.features.extractor import DescriptorParams
from peac.features.gist import GistParams, prefilter_size
from peac.features.hog import HogParams
from peac.features.ldb import LdbParams


def reference_depth_image(depth: np.ndarray, unit_m: float, params: DepthParams) -> np.ndarray:
    """Per pixel: linear map of the metric range to 254..1; holes take the farthest reading within the radius, else 0."""
    metres = depth.astype(np.float64) * unit_m
    t = (params.far_m - np.clip(metres, params.near_m, params.far_m)) / (params.far_m - params.near_m)
    value = np.floor(1 + 253 * t + 0.5)
    valid = depth > 0
    out = np.where(valid, value, 0.0)
    if params.fill_radius > 0:
        marked = np.where(valid, value, 1000.0)  # holes never win a minimum
        farthest = scipy.ndimage.minimum_filter(marked, size=2 * params.fill_radius + 1, mode="constant", cval=1000.0)
        out = np.where(~valid & (farthest < 1000.0), farthest, out)
    return out.astype(np.uint8)


def reference_hog(patch: np.ndarray, params: HogParams) -> np.ndarray:
    """OpenCV's HOG of one window-sized patch."""
    hog = cv2.HOGDescriptor(params.window, params.block, params.block_stride, params.cell, params.bins)
    return hog.compute(patch).ravel().astype(np.float64)


def reference_ldb(patch: np.ndarray, params: LdbParams) -> np.ndarray:
    """LDB bits of one ``patch x patch`` grey patch, cell by cell."""
    p = params.patch
    img = patch.astype(np.int64)
    bits = []
    for n in params.grids:
        edges = [int(math.floor(t * p / n + 0.5)) for t in range(n + 1)]
        cells = []
        for r in range(n):
            for c in range(n):
                y0, y1, x0, x1 = edges[r], edges[r + 1], edges[c], edges[c + 1]
                ym, xm = (y0 + y1) // 2, (x0 + x1) // 2

                def mean(a, b, c_, d):
                    return int(img[a:b, c_:d].sum()) / ((b - a) * (d - c_))

                intensity = mean(y0, y1, x0, x1)
                dx = mean(y0, y1, xm, x1) - mean(y0, y1, x0, xm)
                dy = mean(ym, y1, x0, x1) - mean(y0, ym, x0, x1)
                cells.append((intensity, dx, dy))
        for i, j in combinations(range(n * n), 2):
            for t in range(3):
                bits.append(1.0 if cells[i][t] > cells[j][t] else 0.0)
    return np.array(bits)


def reference_gist(patch: np.ndarray, params: GistParams) -> np.ndarray:
    """GIST of one grey patch, following the Oliva-Torralba reference code step by step."""
    img = patch.astype(np.float64)
    if img.max() == img.min():
        return np.zeros(params.width)
    h, w = img.shape
    # prefilter
    n, pad = prefilter_size(params.patch), 5
    x = np.pad(np.log(img + 1.0), [(pad, n - h - pad), (pad, n - w - pad)], mode="symmetric")
    f = np.arange(-n // 2, n // 2)
    fx, fy = np.meshgrid(f, f)
    s1 = params.prefilter_fc / math.sqrt(math.log(2))
    gf = np.fft.fftshift(np.exp(-(fx**2 + fy**2) / s1**2))
    x = x - np.real(np.fft.ifft2(np.fft.fft2(x) * gf))
    local = np.sqrt(np.abs(np.fft.ifft2(np.fft.fft2(x**2) * gf)))
    x = (x / (0.2 + local))[pad : pad + h, pad : pad + w]
    # Gabor energy
    b = params.boundary
    x = np.pad(x, b, mode="symmetric")
    ny, nx = x.shape
    spectrum = np.fft.fft2(x)
    gx, gy = np.meshgrid(np.arange(-(nx // 2), nx - nx // 2) / nx, np.arange(-(ny // 2), ny - ny // 2) / ny)
    radius = np.fft.ifftshift(np.sqrt(gx**2 + gy**2))
    angle = np.fft.ifftshift(np.angle(gx + 1j * gy))
    rows = np.floor(np.linspace(0, h, params.grid + 1) + 1e-9).astype(int)
    cols = np.floor(np.linspace(0, w, params.grid + 1) + 1e-9).astype(int)
    out = []
    for s in range(params.scales):
        for o in range(params.orientations):
            tr = angle + math.pi * o / params.orientations
            tr = tr + 2 * math.pi * (tr < -math.pi) - 2 * math.pi * (tr > math.pi)
            sharp = 16 * params.orientations**2 / 32**2
            g = np.exp(-10 * 0.35 * (radius / (0.3 / 1.85**s) - 1) ** 2 - 2 * sharp * math.pi * tr**2)
            energy = np.abs(np.fft.ifft2(spectrum * g))[b : b + h, b : b + w]
            for r in range(params.grid):
                for c in range(params.grid):
                    out.append(energy[rows[r] : rows[r + 1], cols[c] : cols[c + 1]].mean())
    return np.array(out)


def reference_normalize(v: np.ndarray) -> np.ndarray:
    norm = math.sqrt(float(np.dot(v, v)))
    return v / norm if norm > 1e-12 else np.zeros_like(v)


def reference_features(color, depth, boxes, camera, config: dict | None = None) -> dict[str, np.ndarray]:
    """The six modalities, one crop and one descriptor at a time."""
    prm = DescriptorParams.from_config(config or {})
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    depth8 = reference_depth_image(depth, camera.depth_unit_m, prm.depth)
    images = {"color": Pyramid(color), "grey": Pyramid(grey), "depth": Pyramid(depth8)}
    out: dict[str, list] = {m: [] for m in ("HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D")}
    for box in np.asarray(boxes, np.float64).reshape(-1, 4):
        for suffix, colour_source, grey_source in (("", "color", "grey"), ("-D", "depth", "depth")):
            hog = reference_hog(sample_patch(images[colour_source], box, prm.hog.window), prm.hog)
            ldb = reference_ldb(sample_patch(images[grey_source], box, (prm.ldb.patch,) * 2), prm.ldb)
            gist = reference_gist(sample_patch(images[grey_source], box, prm.gist.patch), prm.gist)
            out["HOG" + suffix].append(reference_normalize(hog))
            out["LBP" + suffix].append(reference_normalize(ldb))
            out["GIST" + suffix].append(reference_normalize(gist))
    return {name: np.array(rows).reshape(len(rows), -1) for name, rows in out.items()}
