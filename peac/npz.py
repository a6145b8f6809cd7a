"""Reading saved model arrays (``.npz``): without pickle, and checked, since a model file may
come from anywhere. One reader and one checker for every model format (ROPA's, the baselines')."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from peac.errors import PeacError

Shape = tuple  # of int (a fixed size), str (a size every array naming it shares) or None (any size)


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path``; an empty, damaged or non-npz file is a one-line PeacError."""
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise PeacError("is empty, not a saved array file", path=path)
        with np.load(path, allow_pickle=False) as npz:
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise PeacError("holds a single array, not a saved array file (.npz)", path=path)
            return {k: np.asarray(npz[k]) for k in npz.files}
    except FileNotFoundError:
        raise PeacError("saved array file missing", path=path) from None
    except PeacError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, NotImplementedError) as exc:
        raise PeacError(f"not a readable array file ({type(exc).__name__}: {exc})", path=path) from None


def check_arrays(arrays: dict[str, np.ndarray], spec: dict[str, Shape | None], path: str | Path,
                 finite: bool = True) -> dict[str, np.ndarray]:
    """Each array of ``spec`` present, of real numbers, of its shape, and (``finite``) free of NaN and inf.

    A str in a shape is a size shared by every array that names it (the first one fixes it).
    """
    sizes: dict[str, int] = {}
    for name, shape in spec.items():
        if name not in arrays:
            raise PeacError(f"missing array {name}", path=path)
        a = arrays[name]
        if a.dtype.kind not in "fiu":
            raise PeacError(f"array {name} holds {a.dtype}, not real numbers", path=path)
        if shape is not None:
            expected = tuple(
                a.shape[k] if dim is None or k >= a.ndim else sizes.setdefault(dim, a.shape[k]) if isinstance(dim, str) else dim
                for k, dim in enumerate(shape)
            )
            if a.shape != expected:
                raise PeacError(f"array {name} has shape {a.shape}, expected {expected}", path=path)
        if finite and a.dtype.kind == "f" and not np.isfinite(a).all():
            raise PeacError(f"array {name} holds NaN or infinite values", path=path)
    return arrays
