"""A descriptor that peac does not ship, written as docs/adding-a-descriptor.md says, for the test
that adds it to the table (``tests/test_adding_a_descriptor.py``).

Cell contrast: the patch cut into ``cells[0] x cells[1]`` equal cells, each cell's mean
intensity minus the mean of the whole patch. A coarse layout of light and dark (the
quantity a Haar-like feature compares), independent of a global brightness offset, zero
on a flat patch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CellParams:
    patch: tuple[int, int] = (16, 32)  # width, height
    cells: tuple[int, int] = (2, 4)  # across, down

    @property
    def width(self) -> int:
        return self.cells[0] * self.cells[1]

    def problems(self) -> list[str]:
        if len(self.patch) != 2 or len(self.cells) != 2 or min(self.cells) < 1:
            return ["cells.patch and cells.cells must be two positive integers each"]
        if self.patch[0] % self.cells[0] or self.patch[1] % self.cells[1]:
            return ["cells.patch must be a multiple of cells.cells"]
        return []


def cell_area(params: CellParams) -> np.ndarray:
    """The built table: the area of one cell, which turns cell sums into means."""
    (w, h), (cx, cy) = params.patch, params.cells
    return np.float64((w // cx) * (h // cy))


def cell_contrast(area: np.ndarray, patches: np.ndarray, params: CellParams) -> np.ndarray:
    """``(n, h, w)`` uint8 patches -> ``(n, cx * cy)`` float32, cells row by row."""
    n, h, w = patches.shape
    cx, cy = params.cells
    sums = patches.reshape(n, cy, h // cy, cx, w // cx).sum(axis=(2, 4), dtype=np.int64)
    means = sums / area
    return (means - means.mean(axis=(1, 2), keepdims=True)).reshape(n, cx * cy).astype(np.float32)
