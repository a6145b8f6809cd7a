"""Worker processes die with their parent, however the parent dies (``kill -9`` included).

A pool's workers otherwise outlive a killed parent: orphaned, they go on computing and
writing, then block on a result queue nobody reads. On Linux the kernel sends the worker
SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread
notices that the worker was re-parented and exits.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading

PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Call first thing in a worker started by ``parent_pid``."""
    if not (sys.platform.startswith("linux") and _set_pdeathsig(signal.SIGKILL)):
        threading.Thread(target=_watch, args=(parent_pid, poll_s), name="peac-lifeline", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)


def _set_pdeathsig(sig: int) -> bool:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent_pid: int, poll_s: float) -> None:
    import time

    while os.getppid() == parent_pid:
        time.sleep(poll_s)
    os._exit(1)
