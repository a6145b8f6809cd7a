"""Training statistics shared between fits on the same rows: X^T X, computed once.

ROPA, ROPA (CV) and Fusion read the same six blocks of the same training rows, and the
X^T X pass is the largest part of each fit (n d^2 in float64: about 15 s on one core on
the small preset). ``GramCache.gram(X)`` computes it once per distinct X, exactly as
``ropa.solver.data_statistics`` does in its own pass (``solver.gram``: the same row chunks,
the same order of sums), so a fit given the cache (``ROPA.fit(..., statistics=cache)``) is bitwise the fit
without it; a dual-form fit (n < d) never asks for it. X is identified by its shape,
dtype and a digest of its bytes, never by a name a caller could reuse for other rows.
ROPA+'s final refit (``ROPAPlus.fit``) pays the same pass and can take the same matrix
through ``solver.data_statistics(..., A=cache.gram(X))``.
"""

from __future__ import annotations

import hashlib

import numpy as np

from ropa import solver


def fingerprint(X: np.ndarray, chunk_rows: int = solver.CHUNK_ROWS) -> tuple:
    """(shape, dtype, blake2b of the bytes row chunk by row chunk): what says two X are the same rows."""
    h = hashlib.blake2b(digest_size=16)
    for a in range(0, X.shape[0], chunk_rows):
        h.update(np.ascontiguousarray(X[a:a + chunk_rows]).data)
    return tuple(X.shape), str(X.dtype), h.hexdigest()


class GramCache:
    """X^T X per distinct training matrix, each computed once (see the module docstring).

    Holds every matrix it computed until dropped: one (d, d) float64 per distinct X.
    """

    def __init__(self):
        self._grams: dict[tuple, np.ndarray] = {}
        self.computed = 0  # how many passes over X it made (what sharing saves is visible)

    def gram(self, X: np.ndarray, progress: solver.Progress | None = None) -> np.ndarray:
        """X^T X in float64 (read-only: every fit that reads it gets the same array)."""
        X = np.asarray(X)
        key = fingerprint(X)
        A = self._grams.get(key)
        if A is None:
            A = solver.gram(X, progress=progress)
            A.flags.writeable = False
            self._grams[key] = A
            self.computed += 1
        return A
