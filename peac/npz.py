"""Saved model arrays (``.npz``) for every model format (ROPA's, the baselines'): written
deterministically and atomically, read without pickle and checked, since a model file may
come from anywhere. The format itself lives in ``ropa.io`` (the bottom layer, numpy only);
this module adds the atomic write and turns its errors into the one-line PeacError."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from peac.atomic import atomic_open
from peac.errors import PeacError
from ropa import io as ropa_io
from ropa.io import Shape


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """``arrays`` as an ``.npz`` at ``path``, members in the order given, equal arrays giving equal bytes."""
    with atomic_open(path, "wb") as fh:
        ropa_io.write_npz(fh, arrays)


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path``; an empty, damaged or non-npz file is a one-line PeacError."""
    try:
        return ropa_io.read_npz(path)
    except (ValueError, OSError) as exc:
        raise PeacError(str(exc)) from None


def check_arrays(arrays: dict[str, np.ndarray], spec: dict[str, Shape | None], path: str | Path,
                 finite: bool = True) -> dict[str, np.ndarray]:
    """Each array of ``spec`` present, of real numbers, of its shape, and (``finite``) free of NaN and inf.

    A str in a shape is a size shared by every array that names it (the first one fixes it).
    """
    try:
        return ropa_io.check_arrays(arrays, spec, path, finite)
    except ValueError as exc:
        raise PeacError(str(exc)) from None
