"""Training statistics shared between fits: X^T X of the same rows computed once, and the
additive statistics of blocks of rows that cross-validation pools into each fold's.

ROPA, ROPA (CV), Fusion and ROPA+'s final refit read the same six blocks of the same
training rows, and the X^T X pass is the largest part of each fit (n d^2 in float64: about
15 s on one core on the small preset). ``GramCache.gram(X)`` computes it once per distinct
X, exactly as ``ropa.solver.data_statistics`` does in its own pass (``solver.gram``: the same
row chunks, the same order of sums), so a fit given the cache (``ROPA.fit(...,
statistics=cache)``, ``ROPAPlus.fit(..., statistics=cache)``) is bitwise the fit without it;
a dual-form fit (n < d) never asks for it. X is identified by its shape, dtype and a digest
of its bytes, never by a name a caller could reuse for other rows. With a ``folder``, the
matrix is also kept there as a file, so fits in other processes on the same rows read it
instead of computing it (a lock beside the file makes one of them compute it, the others wait).

The cross-validation paths (``ropa.cv`` for ROPA, peac's ``ROPA+`` folds) form the
statistics of each block of rows once (``row_block``: a fold, a training instance) and pool
the blocks of a fold's training rows (``pooled``). Pooled blocks are not the one-pass X^T X
of the same rows to the last bit (the row chunks are cut at other places), so a fit that
must equal a fit alone takes its X^T X from ``GramCache``, never from pooled blocks.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ropa import solver
from ropa.groups import GroupLayout


def fingerprint(X: np.ndarray, chunk_rows: int = solver.CHUNK_ROWS) -> tuple:
    """(shape, dtype, blake2b of the bytes row chunk by row chunk): what says two X are the same rows."""
    h = hashlib.blake2b(digest_size=16)
    for a in range(0, X.shape[0], chunk_rows):
        h.update(np.ascontiguousarray(X[a:a + chunk_rows]).data)
    return tuple(X.shape), str(X.dtype), h.hexdigest()


class GramCache:
    """X^T X per distinct training matrix, each computed once (see the module docstring).

    Holds every matrix it computed or read until dropped: one (d, d) float64 per distinct X.
    ``folder``: where processes that fit on the same rows share the matrices as files
    (``gram-<digest>.npy``); the folder's owner removes it.
    """

    def __init__(self, folder: str | Path | None = None):
        self.folder = None if folder is None else Path(folder)
        self._grams: dict[tuple, np.ndarray] = {}
        self.computed = 0  # how many passes over X it made (what sharing saves is visible)
        self.read = 0      # how many it read from the folder, computed by another process

    def gram(self, X: np.ndarray, progress: solver.Progress | None = None) -> np.ndarray:
        """X^T X in float64 (read-only: every fit that reads it gets the same array)."""
        X = np.asarray(X)
        key = fingerprint(X)
        A = self._grams.get(key)
        if A is None:
            A = self._compute(X, progress) if self.folder is None else self._shared(X, key, progress)
            A.flags.writeable = False
            self._grams[key] = A
        return A

    def _compute(self, X, progress) -> np.ndarray:
        self.computed += 1
        return solver.gram(X, progress=progress)

    def _shared(self, X, key: tuple, progress) -> np.ndarray:
        import fcntl  # POSIX; only a cache with a folder needs it

        (n, d), dtype, digest = key
        path = self.folder / f"gram-{digest}-{n}x{d}-{dtype}.npy"
        with open(path.with_suffix(".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # held while one process computes it: the others wait, then read
            if path.is_file():
                self.read += 1
                return np.load(path, allow_pickle=False)
            A = self._compute(X, progress)
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=".gram-", suffix=".npy")
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, A, allow_pickle=False)
            os.replace(tmp, path)  # a file with the final name is always whole
            return A


@dataclass
class RowBlock:
    """Additive statistics of a block of rows: X^T X, X^T Y (Y one-hot), X^T 1, Y^T 1, n and,
    for ROPA's V part, E^T E, E^T G, ||G||^2 (None without a context)."""

    A: np.ndarray
    XtY: np.ndarray
    Xt1: np.ndarray
    ysum: np.ndarray
    n: int
    EtE: np.ndarray | None = None
    EtG: np.ndarray | None = None
    gsq: float | None = None


def row_block(X, y, layout: GroupLayout, E=None, n_classes: int = 2) -> RowBlock:
    """The statistics of the rows X (k, d), y (k,) and, when given, their context E (k, s)."""
    Y, _ = solver.label_residuals(y, n_classes)
    calibrate = E is not None
    ws, vs = solver.data_statistics(X, Y, E, layout, "primal", calibrate)  # Y uncentred: X^T Y, made exact in pooled
    block = RowBlock(A=ws.A, XtY=ws.XtR, Xt1=np.asarray(X, dtype=np.float64).sum(axis=0), ysum=Y.sum(axis=0), n=len(y))
    if calibrate:
        block.EtE, block.EtG, block.gsq = vs.EtE, vs.EtG, vs.gsq
    return block


def pooled(blocks: list[RowBlock]) -> tuple[solver.WStatistics, solver.VStatistics | None, np.ndarray]:
    """The W (and V) statistics of the rows of ``blocks`` together, summed in the order given,
    with the label means b of those rows: X^T (Y - 1 b^T) = X^T Y - X^T 1 b^T and
    ||y_i - b_i||^2 = Y^T 1 (1 - 2 b) + n b^2 for one-hot Y."""
    tot = {f.name: sum(getattr(b, f.name) for b in blocks) for f in fields(RowBlock)
           if getattr(blocks[0], f.name) is not None}
    b = tot["ysum"] / tot["n"]
    XtR = tot["XtY"] - np.outer(tot["Xt1"], b)
    rtr = tot["ysum"] * (1 - 2 * b) + tot["n"] * b ** 2
    ws = solver.WStatistics("primal", XtR, rtr, A=tot["A"])
    vs = solver.VStatistics(EtE=tot["EtE"], EtG=tot["EtG"], gsq=float(tot["gsq"])) if "EtE" in tot else None
    return ws, vs, b
