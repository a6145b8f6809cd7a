"""BLAS thread control for small products.

For small matrices (a 300 x 300 Cholesky, one frame's 32 proposals) starting and
synchronizing BLAS threads costs more than the work, and on a busy machine a waiting
thread can stall a call for much longer; such calls run on one thread. The BLAS
libraries are looked up once, so entering the limit costs a few C calls. threadpoolctl is
optional for ropa (peac installs it): without it the limit is a no-op.
"""

from __future__ import annotations

import contextlib

try:
    from threadpoolctl import ThreadpoolController
except ImportError:  # optional: without it small products keep BLAS's own threads
    ThreadpoolController = None

_libs = None


def _blas_libs():
    global _libs
    if _libs is None:
        controllers = ThreadpoolController().lib_controllers if ThreadpoolController is not None else []
        _libs = [lc for lc in controllers if lc.user_api == "blas"]
    return _libs


@contextlib.contextmanager
def _one_thread():
    libs = _blas_libs()
    saved = [lc.get_num_threads() for lc in libs]
    try:
        for lc in libs:
            lc.set_num_threads(1)
        yield
    finally:
        for lc, n in zip(libs, saved):
            lc.set_num_threads(n)


def single_thread_if(small: bool):
    """A context limiting BLAS to one thread when ``small``; a no-op otherwise."""
    return _one_thread() if small else contextlib.nullcontext()
