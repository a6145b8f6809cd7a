"""Compiled scoring kernel: several dot products per row of X in one pass over memory.

Scoring a large batch by rule (5) is bound by memory bandwidth: every row of X is read
to be multiplied by a few weight vectors (w, and V_p * w per context variable). BLAS
offers one matrix-vector pass per vector, and its matrix-matrix path for two to six
columns is slower still, so rule (5) through BLAS costs two or more passes over X. The
kernel here reads each row once and forms all its dot products in registers, four rows
at a time (each weight value is loaded once for four rows), rows spread over the cores.
One kernel serves ROPA (two weight vectors per pass) and ROPA+ (one vector, and one per
modality block).

numba is optional (``pip install "peac[numba]"``); it compiles the kernel on first use
(cached on disk). Without it the same products are numpy's (``X @ M``): the same values
up to rounding in the last bits of the float32 sums (the kernel adds in another order
and, under ``fastmath``, reassociates; docs/ropa.md). The numba pool is not safe to
enter from two Python threads at once under every threading layer, so calls are serialized.
"""

from __future__ import annotations

import threading

import numpy as np

_lock = threading.Lock()
_kernel = None  # the compiled kernel; False once numba turned out to be missing


def _compile():
    """The compiled kernel, or None when numba is not installed."""
    try:
        from numba import njit, prange
    except ImportError:
        return None

    def blocked_dots(X, a, u, starts, out_a, out_u):  # pragma: no cover - compiled
        """out_a = X @ a; out_u[:, j] = X[:, block j] @ u[block j]; X read once, four rows at a time."""
        n, d = X.shape
        m = starts.shape[0]
        blocks = (n + 3) // 4
        for q in prange(blocks):
            # the last block repeats row n - 1 rather than taking a shorter path, so every
            # row is summed by the same instructions wherever it falls in the batch
            i0 = 4 * q
            i1 = min(i0 + 1, n - 1)
            i2 = min(i0 + 2, n - 1)
            i3 = min(i0 + 3, n - 1)
            a0 = a1 = a2 = a3 = X.dtype.type(0)
            for j in range(m):
                lo = starts[j]
                hi = starts[j + 1] if j + 1 < m else d
                b0 = b1 = b2 = b3 = X.dtype.type(0)
                for c in range(lo, hi):
                    w = a[c]
                    v = u[c]
                    x0 = X[i0, c]
                    x1 = X[i1, c]
                    x2 = X[i2, c]
                    x3 = X[i3, c]
                    a0 += x0 * w
                    a1 += x1 * w
                    a2 += x2 * w
                    a3 += x3 * w
                    b0 += x0 * v
                    b1 += x1 * v
                    b2 += x2 * v
                    b3 += x3 * v
                out_u[i0, j] = b0
                out_u[i1, j] = b1
                out_u[i2, j] = b2
                out_u[i3, j] = b3
            out_a[i0] = a0
            out_a[i1] = a1
            out_a[i2] = a2
            out_a[i3] = a3

    options = dict(parallel=True, fastmath=True, boundscheck=False, nogil=True)
    try:
        return njit(cache=True, **options)(blocked_dots)
    except RuntimeError:  # nowhere writable for numba's disk cache: compile in memory only
        return njit(**options)(blocked_dots)


def compiled_kernel():
    """The kernel, compiled on first use; None without numba."""
    global _kernel
    with _lock:
        if _kernel is None:
            _kernel = _compile() or False
    return _kernel or None


_WHOLE = np.zeros(1, dtype=np.int64)  # one block: all columns


def row_dots(X: np.ndarray, M: np.ndarray, compiled: bool = True) -> np.ndarray:
    """``X @ M`` for a C-contiguous ``(n, d)`` X and a few columns ``M`` (d, q), in X's dtype.

    Columns are taken two per pass over X (an odd last one is paired with itself);
    ``compiled=False`` (or numba missing) takes numpy's product.
    """
    X = np.ascontiguousarray(X)
    n, q = X.shape[0], M.shape[1]
    kernel = compiled_kernel() if compiled else None
    if kernel is None:
        return X @ M.astype(X.dtype, copy=False)
    M = np.ascontiguousarray(M.T, dtype=X.dtype)          # (q, d): each weight vector contiguous
    out = np.empty((q, n), dtype=X.dtype)
    if n == 0 or q == 0:
        return out.T
    with _lock:
        for j in range(0, q, 2):
            k = min(j + 1, q - 1)
            kernel(X, M[j], M[k], _WHOLE, out[j], out[k].reshape(n, 1))
    return out.T


def block_dots(X: np.ndarray, a: np.ndarray, u: np.ndarray, starts: np.ndarray, m: int,
               compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(X @ a, [X_j @ u_j]_j)`` for a C-contiguous X (n, d) and blocks starting at ``starts`` (m,), in X's dtype;
    ``compiled=False`` (or numba missing) takes numpy's products."""
    X = np.ascontiguousarray(X)
    a = np.ascontiguousarray(a, dtype=X.dtype)
    u = np.ascontiguousarray(u, dtype=X.dtype)
    starts = np.ascontiguousarray(starts, dtype=np.int64)
    kernel = compiled_kernel() if compiled else None
    if kernel is None:
        Ublk = np.zeros((X.shape[1], m), dtype=X.dtype)
        for j, (lo, hi) in enumerate(zip(starts, list(starts[1:]) + [X.shape[1]])):
            Ublk[lo:hi, j] = u[lo:hi]
        P = X @ np.column_stack([a, Ublk])
        return P[:, 0].copy(), np.ascontiguousarray(P[:, 1:])
    out_a = np.empty(X.shape[0], dtype=X.dtype)
    out_u = np.empty((X.shape[0], m), dtype=X.dtype)
    if X.shape[0] == 0:
        return out_a, out_u
    with _lock:
        kernel(X, a, u, starts, out_a, out_u)
    return out_a, out_u
