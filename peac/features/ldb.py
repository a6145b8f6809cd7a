"""LDB, local difference binary (Arroyo et al. 2015): the descriptor Table 1 calls "LBP".

The crop is resampled to a square ``patch x patch`` grey image and split into grids of
2x2, 3x3, 4x4 and 5x5 cells (``grids``). Each cell gives three numbers: its mean
intensity, its horizontal gradient (mean of its right half minus mean of its left half)
and its vertical gradient (bottom half minus top half). For every pair of cells (i, j),
i < j, of one grid, three bits follow: ``I_i > I_j``, ``dx_i > dx_j``, ``dy_i > dy_j``.
With the default grids that is 3 x (6 + 36 + 120 + 300) = 1,386 bits, returned as 0/1.

Cell edges are ``round(t * patch / n)``, halves split at the integer middle of a cell;
means (sums over areas) keep cells of unequal size comparable. The batched path takes
every sum from one integral image of all crops; all sums are exact integers, so the bits
are exactly those of the per-cell computation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import cv2
import numpy as np


def cell_edges(patch: int, n: int) -> list[int]:
    """Edges of an ``n``-cell split of ``patch`` pixels: ``round(t * patch / n)``, halves rounded up."""
    return [(2 * t * patch + n) // (2 * n) for t in range(n + 1)]


def grid_cells(patch: int, n: int) -> list[tuple[int, int, int, int]]:
    """The cells ``(y0, y1, x0, x1)`` of an ``n x n`` grid in row-major order."""
    e = cell_edges(patch, n)
    return [(e[r], e[r + 1], e[c], e[c + 1]) for r in range(n) for c in range(n)]


def ldb_width(grids: tuple[int, ...]) -> int:
    return 3 * sum(n * n * (n * n - 1) // 2 for n in grids)


@dataclass(frozen=True)
class LdbParams:
    patch: int = 64
    grids: tuple[int, ...] = (2, 3, 4, 5)

    @property
    def width(self) -> int:
        return ldb_width(self.grids)

    def problems(self) -> list[str]:
        out = []
        if not self.grids or min(self.grids) < 2:
            out.append("ldb.grids must be integers of at least 2")
        elif self.patch < 2 * max(self.grids):
            out.append("ldb.patch must be at least twice the finest grid")
        if self.patch > 1024:
            out.append("ldb.patch must be at most 1024")
        return out


@dataclass(frozen=True)
class LdbLayout:
    """Index arrays that turn a batch of integral images into all cell tests at once."""

    params: LdbParams
    corners: np.ndarray = field(repr=False)  # (4, R) flat integral-image indices: y1x1, y0x1, y1x0, y0x0
    areas: np.ndarray = field(repr=False)  # (R,) rectangle areas
    first: np.ndarray = field(repr=False)  # (P,) cell index i of each pair
    second: np.ndarray = field(repr=False)  # (P,) cell index j of each pair

    @classmethod
    def build(cls, params: LdbParams) -> "LdbLayout":
        side = params.patch + 1
        rects, first, second = [], [], []
        for n in params.grids:
            base = len(rects) // 5
            for y0, y1, x0, x1 in grid_cells(params.patch, n):
                ym, xm = (y0 + y1) // 2, (x0 + x1) // 2
                # full cell, left, right, top, bottom halves
                rects += [(y0, y1, x0, x1), (y0, y1, x0, xm), (y0, y1, xm, x1), (y0, ym, x0, x1), (ym, y1, x0, x1)]
            for i, j in combinations(range(n * n), 2):
                first.append(base + i)
                second.append(base + j)
        r = np.array(rects, np.int64)
        y0, y1, x0, x1 = r.T
        corners = np.stack([y1 * side + x1, y0 * side + x1, y1 * side + x0, y0 * side + x0])
        return cls(params, corners, ((y1 - y0) * (x1 - x0)).astype(np.float64), np.array(first), np.array(second))


def ldb_batch(layout: LdbLayout, patches: np.ndarray) -> np.ndarray:
    """``(k, patch, patch)`` uint8 grey patches -> ``(k, bits)`` float32 of 0/1."""
    k = len(patches)
    if k == 0:
        return np.zeros((0, layout.params.width), np.float32)
    # One integral image of all crops stacked top to bottom: a rectangle's sum needs only
    # the four corners, so crop i's rectangles read it i * patch rows down. Float64 holds
    # every sum exactly (at most 255 * 1024 * 1024 * k, far below 2**53).
    p = layout.params.patch
    whole = cv2.integral(np.ascontiguousarray(patches).reshape(k * p, p), sdepth=cv2.CV_64F)
    flat = whole.reshape(-1)
    base = (np.arange(k) * (p * (p + 1)))[:, None]  # where crop i's corner (0, 0) lies
    c = layout.corners
    sums = flat[base + c[0]] - flat[base + c[1]] - flat[base + c[2]] + flat[base + c[3]]
    means = (sums / layout.areas).reshape(k, -1, 5)
    # per cell: intensity, right - left, bottom - top
    cell = np.stack([means[..., 0], means[..., 2] - means[..., 1], means[..., 4] - means[..., 3]], axis=-1)
    bits = cell[:, layout.first] > cell[:, layout.second]  # (k, pairs, 3)
    return bits.reshape(k, -1).astype(np.float32)
