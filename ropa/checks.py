"""The input checks of the ROPA estimators (``ROPA``, ``ROPAPlus``): one rule for each input,
each failure a ValueError whose message starts with the input's name.

``training_data`` is what every ``fit`` checks first; the others are its parts, also used
when scoring (shapes only there: NaN features give NaN scores).
"""

from __future__ import annotations

import numpy as np

from ropa import solver
from ropa.groups import GroupLayout


def training_data(X, y, E, modalities, context_required: bool):
    """(X, y, c, E, layout) of a fit, each checked: X (n, d) finite numbers (float32 and
    float64 kept, others as float64) with some row not zero, y the labels 0..c-1 with each
    present, E (n, s) finite (None when not required and not given), the modality layout
    covering X's columns."""
    X = check_X(X)
    n, d = X.shape
    layout = GroupLayout.from_modalities(modalities, d)
    y, c = check_y(y, n)
    E = check_E(E, n, required=context_required, name="E")
    if not np.any(row_sq_norms(X) > 0):
        raise ValueError("X: every row is zero")
    return X, y, c, E, layout


def check_X(X) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"X: expected a 2-D array (n, d), got shape {X.shape}")
    if X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"X: empty array of shape {X.shape}")
    if X.dtype not in (np.float32, np.float64):
        if not (np.issubdtype(X.dtype, np.number) or X.dtype == bool):
            raise ValueError(f"X: expected numbers, got dtype {X.dtype}")
        X = X.astype(np.float64)
    for a in range(0, X.shape[0], solver.CHUNK_ROWS):
        block = X[a:a + solver.CHUNK_ROWS]
        if not np.isfinite(block).all():
            row = a + int(np.nonzero(~np.isfinite(block).all(axis=1))[0][0])
            raise ValueError(f"X: NaN or inf in row {row}")
    return X


def check_y(y, n: int) -> tuple[np.ndarray, int]:
    """Integer labels 0..c-1 (each present, at least two) and c."""
    y = np.asarray(y)
    if y.ndim != 1 or y.shape[0] != n:
        raise ValueError(f"y: expected shape ({n},) to match X, got {y.shape}")
    if y.dtype == bool:
        y = y.astype(np.int64)
    if not np.issubdtype(y.dtype, np.number) or not np.all(np.isfinite(y)) or np.any(y != np.round(y)):
        raise ValueError("y: expected integer class labels 0..c-1")
    y = y.astype(np.int64)
    classes = np.unique(y)
    if len(classes) < 2:
        raise ValueError(f"y: a single class ({classes[0]}); need at least two")
    if classes[0] != 0 or classes[-1] != len(classes) - 1:
        raise ValueError(f"y: classes must be 0..c-1 with each present, got {classes.tolist()}")
    return y, len(classes)


def check_E(E, n: int | None, required: bool, name: str, finite: bool = True):
    """The context (n, s) as float64 (a 1-D array is one column); None when absent and not required."""
    if E is None:
        if required:
            raise ValueError(f"{name}: the context (n, s) is required when calibrate=True")
        return None
    E = np.asarray(E)
    if E.ndim == 1:
        E = E[:, None]
    if E.ndim != 2 or (n is not None and E.shape[0] != n):
        raise ValueError(f"{name}: expected shape ({n if n is not None else 'n'}, s), got {E.shape}")
    if not np.issubdtype(E.dtype, np.number):
        raise ValueError(f"{name}: expected numbers, got dtype {E.dtype}")
    E = E.astype(np.float64, copy=False)
    if finite and not np.isfinite(E).all():
        row = int(np.nonzero(~np.isfinite(E).all(axis=1))[0][0])
        raise ValueError(f"{name}: NaN or inf in row {row}")
    return E


def check_gram(A, X) -> None:
    """A precomputed X^T X must be (d, d) float64 with X's squared column norms on its diagonal."""
    d = X.shape[1]
    A = np.asarray(A)
    if A.shape != (d, d) or A.dtype != np.float64:
        raise ValueError(f"gram: expected X^T X of shape ({d}, {d}) in float64, got {A.shape} {A.dtype}")
    cols = np.zeros(d)
    for a in range(0, X.shape[0], solver.CHUNK_ROWS):
        Xc = np.asarray(X[a:a + solver.CHUNK_ROWS], dtype=np.float64)
        cols += np.einsum("ij,ij->j", Xc, Xc)
    if not np.allclose(np.diag(A), cols, rtol=1e-9, atol=1e-9 * max(1.0, float(cols.max(initial=0.0)))):
        raise ValueError("gram: its diagonal is not the squared column norms of X (X^T X of other rows?)")


def row_sq_norms(X) -> np.ndarray:
    """(n,) ||x_i||^2 in float64, X read in row chunks."""
    out = np.empty(X.shape[0])
    for a in range(0, X.shape[0], solver.CHUNK_ROWS):
        block = np.asarray(X[a:a + solver.CHUNK_ROWS], dtype=np.float64)
        out[a:a + len(block)] = np.einsum("ij,ij->i", block, block)
    return out


class NotFittedError(ValueError, AttributeError):
    """The model is used before ``fit`` (or ``load``)."""


def require_fitted(model, attribute: str) -> None:
    """NotFittedError unless ``model`` has the fitted ``attribute``."""
    if not hasattr(model, attribute):
        name = type(model).__name__
        raise NotFittedError(f"this {name} model is not fitted yet; call fit(X, y, E, modalities) or {name}.load(path)")


def check_label(label, n_classes: int) -> int:
    """A class number of a model with ``n_classes`` classes."""
    if not 0 <= int(label) < n_classes:
        raise ValueError(f"label {label} is not a class of this model (0..{n_classes - 1})")
    return int(label)
