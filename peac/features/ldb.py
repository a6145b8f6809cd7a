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

The batched path blurs all crops of a frame in one call (stacked, with the few reflected
rows that make every row a cell reads blurred as if its crop were alone) and takes every
sum from one integral image of all crops; the sums are exact integers, so the bits are
exactly ``Ldb.cpp``'s.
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
    """Index arrays that turn a batch of blurred crops' integral image into all cell tests at once.

    The crops are blurred stacked top to bottom, each extended by ``top`` and ``bottom``
    reflected rows: just enough that every row a cell reads is blurred from the rows a
    reflect-101 blur of that crop alone reads (none above and one below by default, as
    the cells start 3 rows from the top and end 2 rows from the bottom of a 64-pixel
    crop). Left and right, each stacked row is an image row, so OpenCV's own border is it.
    """

    params: LdbParams
    top: int  # reflected rows above each crop in the stack
    bottom: int  # and below
    corners: np.ndarray = field(repr=False)  # (4, R) flat indices into one tile's integral image: y1x1, y0x1, y1x0, y0x0
    first: np.ndarray = field(repr=False)  # (P,) cell index i of each pair
    second: np.ndarray = field(repr=False)  # (P,) cell index j of each pair
    kept: np.ndarray | None = field(repr=False)  # flat bit indices kept, or None for all
    # Scratch arrays (the stacked tiles, their blur and integral image), grown to the
    # largest batch seen and reused: fresh arrays every frame cost page faults that rival
    # the arithmetic. One layout serves one thread (``describe`` keeps one per thread).
    _scratch: dict = field(default_factory=dict, repr=False, compare=False)

    def scratch(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views for ``k`` crops: tiles and blurred ``(k * tile_rows, patch)`` uint8, integral ``(k * tile_rows + 1, patch + 1)``."""
        p, rows = self.params.patch, self.tile_rows
        if self._scratch.get("k", 0) < k:
            depth = np.int32 if _int32_sums(k, rows, p) else np.float64
            self._scratch.update(
                k=k,
                tiles=np.empty((k, rows, p), np.uint8),
                blurred=np.empty((k * rows, p), np.uint8),
                integral=np.empty(((k * rows + 1) * (p + 1),), depth),
            )
        w = self._scratch
        integral = w["integral"][: (k * rows + 1) * (p + 1)].reshape(k * rows + 1, p + 1)
        return w["tiles"][:k], w["blurred"][: k * rows], integral

    @property
    def tile_rows(self) -> int:
        return self.top + self.params.patch + self.bottom

    @classmethod
    def build(cls, params: LdbParams) -> "LdbLayout":
        p = params.patch
        origin = p // 2 - params.window // 2  # the window's first patch row and column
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
        top = max(0, _BLUR_BORDER - int(y0.min()))
        bottom = max(0, _BLUR_BORDER - (p - int(y1.max())))
        side = p + 1
        y0, y1 = y0 + top, y1 + top
        corners = np.stack([y1 * side + x1, y0 * side + x1, y1 * side + x0, y0 * side + x0])
        return cls(params, top, bottom, corners, np.array(first), np.array(second), params.kept_bits())


def _int32_sums(k: int, rows: int, p: int) -> bool:
    """Whether the integral image of ``k`` stacked tiles fits in int32 (else float64, exact to 2**53)."""
    return 255 * k * rows * p < 2**31


def blur_stack(patches: np.ndarray, top: int, bottom: int, tiles: np.ndarray | None = None,
               out: np.ndarray | None = None) -> np.ndarray:
    """``Ldb.cpp``'s Gaussian blur (step 1) of ``(k, p, p)`` crops in one OpenCV call.

    Each crop is extended by ``top`` and ``bottom`` reflect-101 rows and the tiles are
    stacked: ``(k * (top + p + bottom), p)``. A blurred row equals that row of the crop
    blurred alone when it lies at least ``BLUR_KERNEL // 2`` rows inside its tile (or
    its tile is at the stack's end on that side). ``tiles`` (``(k, top + p + bottom, p)``
    uint8) and ``out`` are optional scratch arrays.
    """
    k, p = patches.shape[:2]
    if tiles is None:
        tiles = np.empty((k, top + p + bottom, p), np.uint8)
    tiles[:, top : top + p] = patches
    if top:
        tiles[:, :top] = patches[:, top:0:-1]  # rows top .. 1: reflect-101 of rows -top .. -1
    if bottom:
        tiles[:, top + p :] = patches[:, p - 2 : p - 2 - bottom : -1]  # rows p-2 .. p-1-bottom
    flat = tiles.reshape(-1, p)
    if out is None:
        return cv2.sepFilter2D(flat, cv2.CV_8U, _BLUR_TAPS, _BLUR_TAPS, borderType=cv2.BORDER_REFLECT_101)
    return cv2.sepFilter2D(flat, cv2.CV_8U, _BLUR_TAPS, _BLUR_TAPS, dst=out, borderType=cv2.BORDER_REFLECT_101)


def blur_batch(patches: np.ndarray) -> np.ndarray:
    """Every pixel of each ``(k, p, p)`` crop blurred as ``Ldb.cpp`` blurs it."""
    k, p = patches.shape[:2]
    b = _BLUR_BORDER
    return blur_stack(patches, b, b).reshape(k, p + 2 * b, p)[:, b : b + p]


def ldb_batch(layout: LdbLayout, patches: np.ndarray) -> np.ndarray:
    """``(k, patch, patch)`` uint8 grey patches -> ``(k, bits)`` float32 of 0/1."""
    k = len(patches)
    if k == 0:
        return np.zeros((0, layout.params.width), np.float32)
    p, rows = layout.params.patch, layout.tile_rows
    tiles, blurred, integral = layout.scratch(k)
    blurred = blur_stack(np.asarray(patches), layout.top, layout.bottom, tiles, blurred)
    # One integral image of all blurred tiles: a rectangle's sum needs only its four
    # corners, so tile i's rectangles read it i * rows rows down. The sums are exact
    # integers: in int32 while the whole stack's sum fits, else in float64.
    depth = cv2.CV_32S if integral.dtype == np.int32 else cv2.CV_64F
    flat = cv2.integral(blurred, sum=integral, sdepth=depth).reshape(-1)  # written into the scratch array
    base = (np.arange(k) * (rows * (p + 1)))[:, None]  # where tile i's corner (0, 0) lies
    c = layout.corners
    corner = [np.take(flat, base + c[i]) for i in range(4)]
    sums = (corner[0] - corner[1] - corner[2] + corner[3]).reshape(k, -1, 3)
    whole_cell = sums[..., 0]
    # per cell: intensity, right - left (S - 2 L), bottom - top (S - 2 T)
    cell = np.stack([whole_cell, whole_cell - 2 * sums[..., 1], whole_cell - 2 * sums[..., 2]], axis=-1)
    # np.take: several times faster than fancy indexing for these gathers
    bits = (np.take(cell, layout.first, axis=1) > np.take(cell, layout.second, axis=1)).reshape(k, -1)  # (k, pairs * 3)
    if layout.kept is not None:
        bits = np.take(bits, layout.kept, axis=1)
    return bits.astype(np.float32)
