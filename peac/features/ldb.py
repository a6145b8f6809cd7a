"""LDB, local difference binary (Arroyo et al. 2015): the descriptor Table 1 calls "LBP".

As OpenABLE's ``lib/ldb/Ldb.cpp`` computes it for one keypoint at the centre of the patch,
angle 0 (its rotated-window branch), with its patch size ``window = 60``:

1. The ``patch x patch`` grey crop is blurred, ``GaussianBlur`` 7x7, sigma 2,
   ``BORDER_REFLECT_101`` (``BLUR_KERNEL``, ``BLUR_SIGMA``). ``Ldb.cpp`` blurs the crop as a
   region of a copy with a reflect-101 border, and for an image region OpenCV does not
   take its bit-exact 8-bit Gaussian path but its general separable filter: the float32
   kernel along rows, then columns, rounded to the nearest integer. ``cv2.sepFilter2D``
   with that kernel is that computation (``cv2.GaussianBlur`` of the crop alone differs
   by one grey level at some pixels).
2. A ``window x window`` window is read around the keypoint ``(patch // 2, patch // 2)``:
   rows and columns ``patch // 2 - window // 2`` onwards (2..61 of a 64-pixel patch).
3. Grid ``n`` has cells of ``step - 1`` pixels, ``step = window // n``, starting at
   window offsets ``window // 2 + i`` for ``i = -window // 2 + 1, ... (< window // 2 - 2)``
   in steps of ``step``: a 1-pixel gap between cells, and the first window row and column
   unused (for 5x5: cells of 11 pixels at offsets 1, 13, 25, 37, 49).
4. Each cell gives three integers from one integral image: its intensity ``S`` (the sum
   of its pixels), ``dx = S - 2 L`` and ``dy = S - 2 T``, with ``L`` the sum over its
   ``(step - 1) // 2`` left columns and ``T`` over as many top rows (right minus left,
   bottom minus top, over halves of unequal size as ``Ldb.cpp``).
5. For every pair of cells (i, j), i < j, of one grid, row by row, three bits follow:
   ``S_i > S_j``, ``dx_i > dx_j``, ``dy_i > dy_j``; grids in order ``grids``. With the
   default grids that is 3 x (6 + 36 + 120 + 300) = 1,386 bits, returned as 0/1.

All of them are kept by default (``selected_bits = 0``). OpenABLE ships ``Ldb.cpp`` with
``TRAINING`` defined, which keeps ``selected_bits = 1384`` of the 1,386 bits, a sorted
subset chosen anew by ``rand()`` seeded with the clock in every run; ``selected_bits =
1384`` here keeps that many, a sorted subset drawn from ``selection_seed``, the same in
every run.

The batched path blurs all crops of a frame in one call (each crop in a tile with its own
reflect-101 border, so it is blurred as if alone) and takes every sum from one integral
image of all crops; the sums are exact integers, so the bits are exactly ``Ldb.cpp``'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import cv2
import numpy as np

BLUR_KERNEL = 7  # Ldb.cpp: GaussianBlur(..., Size(7, 7), 2, 2, BORDER_REFLECT_101)
BLUR_SIGMA = 2.0
_BLUR_BORDER = BLUR_KERNEL // 2
_BLUR_TAPS = cv2.getGaussianKernel(BLUR_KERNEL, BLUR_SIGMA, ktype=cv2.CV_32F)


def cell_origins(window: int, n: int) -> list[int]:
    """``Ldb.cpp``'s ``computeCoordinates``: the window offsets where the cells of grid ``n`` start."""
    half = window // 2
    return [half + i for i in range(-half + 1, half - 2, window // n)]


def grid_cells(window: int, n: int) -> list[tuple[int, int, int]]:
    """The cells ``(y0, x0, side)`` of grid ``n`` in window coordinates, row by row."""
    side = window // n - 1
    starts = cell_origins(window, n)
    return [(y, x, side) for y in starts for x in starts]


def ldb_width(grids: tuple[int, ...]) -> int:
    return 3 * sum(n * n * (n * n - 1) // 2 for n in grids)


@dataclass(frozen=True)
class LdbParams:
    patch: int = 64  # side of the grey crop
    window: int = 60  # Ldb.cpp's patchSize: the window read around the centre
    grids: tuple[int, ...] = (2, 3, 4, 5)
    selected_bits: int = 0  # how many bits to keep, 0 = all; OpenABLE's shipped TRAINING build keeps 1384
    selection_seed: int = 0  # which ones, when not all

    @property
    def all_bits(self) -> int:
        return ldb_width(self.grids)

    @property
    def width(self) -> int:
        return self.selected_bits or self.all_bits

    def problems(self) -> list[str]:
        out = []
        if not self.grids or min(self.grids) < 2:
            out.append("ldb.grids must be integers of at least 2")
        elif not 2 * max(self.grids) <= self.window <= self.patch:
            out.append("ldb.window must be at least twice the finest grid and at most ldb.patch")
        else:
            wrong = [n for n in self.grids if len(cell_origins(self.window, n)) != n]
            if wrong:
                out.append(f"ldb.window {self.window} does not hold {wrong[0]} cells a side in Ldb.cpp's layout")
        if self.patch > 1024:
            out.append("ldb.patch must be at most 1024")
        if not 0 <= self.selected_bits <= self.all_bits:
            out.append(f"ldb.selected_bits must be 0 (all) or at most the {self.all_bits} tests")
        if self.selection_seed < 0:
            out.append("ldb.selection_seed must be non-negative")
        return out

    def kept_bits(self) -> np.ndarray | None:
        """Indices of the kept bits in ascending order, or None for all of them."""
        if not self.selected_bits or self.selected_bits == self.all_bits:
            return None
        rng = np.random.default_rng(self.selection_seed)
        return np.sort(rng.choice(self.all_bits, self.selected_bits, replace=False))


@dataclass(frozen=True)
class LdbLayout:
    """Index arrays that turn a batch of integral images into all cell tests at once."""

    params: LdbParams
    corners: np.ndarray = field(repr=False)  # (4, R) flat integral-image indices: y1x1, y0x1, y1x0, y0x0
    first: np.ndarray = field(repr=False)  # (P,) cell index i of each pair
    second: np.ndarray = field(repr=False)  # (P,) cell index j of each pair
    kept: np.ndarray | None = field(repr=False)  # flat bit indices kept, or None for all

    @classmethod
    def build(cls, params: LdbParams) -> "LdbLayout":
        side = params.patch + 1
        origin = params.patch // 2 - params.window // 2  # the window's first patch row and column
        rects, first, second = [], [], []
        for n in params.grids:
            base = len(rects) // 3
            for y, x, s in grid_cells(params.window, n):
                y0, x0 = origin + y, origin + x
                # the whole cell, its left and its top part (Ldb.cpp's win_size / 2 columns, rows)
                rects += [(y0, y0 + s, x0, x0 + s), (y0, y0 + s, x0, x0 + s // 2), (y0, y0 + s // 2, x0, x0 + s)]
            for i, j in combinations(range(n * n), 2):
                first.append(base + i)
                second.append(base + j)
        r = np.array(rects, np.int64)
        y0, y1, x0, x1 = r.T
        corners = np.stack([y1 * side + x1, y0 * side + x1, y1 * side + x0, y0 * side + x0])
        return cls(params, corners, np.array(first), np.array(second), params.kept_bits())


def blur_batch(patches: np.ndarray) -> np.ndarray:
    """``Ldb.cpp``'s Gaussian blur (step 1) of each ``(k, p, p)`` crop alone, in one OpenCV call.

    Each crop sits in a tile with a reflect-101 border as wide as the kernel's reach, so
    the blur of the stacked tiles reads, for every crop pixel, exactly what a reflect-101
    blur of that crop alone reads.
    """
    k, p = patches.shape[:2]
    b = _BLUR_BORDER
    tiles = np.pad(patches, [(0, 0), (b, b), (b, b)], mode="reflect").reshape(k * (p + 2 * b), p + 2 * b)
    blurred = cv2.sepFilter2D(tiles, cv2.CV_8U, _BLUR_TAPS, _BLUR_TAPS, borderType=cv2.BORDER_REFLECT_101)
    return blurred.reshape(k, p + 2 * b, p + 2 * b)[:, b : b + p, b : b + p]


def ldb_batch(layout: LdbLayout, patches: np.ndarray) -> np.ndarray:
    """``(k, patch, patch)`` uint8 grey patches -> ``(k, bits)`` float32 of 0/1."""
    k = len(patches)
    if k == 0:
        return np.zeros((0, layout.params.width), np.float32)
    # One integral image of all blurred crops stacked top to bottom: a rectangle's sum needs
    # only the four corners, so crop i's rectangles read it i * patch rows down. Float64
    # holds every sum exactly (at most 255 * 1024 * 1024 * k, far below 2**53).
    p = layout.params.patch
    blurred = np.ascontiguousarray(blur_batch(np.asarray(patches)))
    whole = cv2.integral(blurred.reshape(k * p, p), sdepth=cv2.CV_64F)
    flat = whole.reshape(-1)
    base = (np.arange(k) * (p * (p + 1)))[:, None]  # where crop i's corner (0, 0) lies
    c = layout.corners
    sums = (flat[base + c[0]] - flat[base + c[1]] - flat[base + c[2]] + flat[base + c[3]]).reshape(k, -1, 3)
    whole_cell = sums[..., 0]
    # per cell: intensity, right - left (S - 2 L), bottom - top (S - 2 T)
    cell = np.stack([whole_cell, whole_cell - 2 * sums[..., 1], whole_cell - 2 * sums[..., 2]], axis=-1)
    bits = (cell[:, layout.first] > cell[:, layout.second]).reshape(k, -1)  # (k, pairs * 3)
    if layout.kept is not None:
        bits = bits[:, layout.kept]
    return bits.astype(np.float32)
