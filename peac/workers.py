"""Worker processes on this machine, one core each.

A stage that runs ``--jobs`` processes on as many cores gains nothing from threads inside
them (OpenCV's, BLAS's, numba's, PyTorch's): they only oversubscribe the cores, and spinning
pools slow their siblings badly (training two methods at once with their own threads was
measured slower than one after the other). Each worker therefore runs on one thread, pinned
to its own core when there are no more workers than cores.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterable

import cv2
from threadpoolctl import threadpool_limits

from peac.lifeline import die_with_parent


def core_slots(ctx, workers: int):
    """A shared counter handing each worker its core, or None when pinning does not apply
    (no CPU affinity here, or more workers than cores)."""
    pin = hasattr(os, "sched_setaffinity") and workers <= len(os.sched_getaffinity(0))
    return ctx.Value("i", 0) if pin else None


def one_core_worker(slots=None, parent_pid: int | None = None) -> None:
    """First thing in a worker: die with the parent, one thread everywhere, its own core."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
    os.environ["NUMBA_NUM_THREADS"] = "1"  # read when numba is first imported, later in the worker
    one_thread()
    if slots is not None:
        pin_to_own_cpu(slots)


def one_thread(cpu: int | None = None) -> None:
    """One OpenCV and one BLAS thread in this process (BLAS limited so no thread spins on a
    core the work does not pay for), every thread on ``cpu`` when given."""
    if cpu is not None:
        pin_threads(cpu)
    cv2.setNumThreads(1)
    threadpool_limits(1)


def pin_to_own_cpu(slots) -> None:
    """Worker k runs on the k-th CPU it may use (every thread of it).

    With no more workers than CPUs, a worker that stays on one core keeps its caches and
    never queues behind its sibling: about 6 % more frames/s with two workers on two cores.
    """
    cpus = sorted(os.sched_getaffinity(0))
    with slots.get_lock():
        k = slots.value
        slots.value += 1
    pin_threads(cpus[k % len(cpus)])


def pin_threads(cpu: int | Iterable[int]) -> None:
    """Every thread of this process onto ``cpu`` (or onto a set of CPUs, e.g. to undo a pin):
    ``sched_setaffinity(0)`` moves only the calling thread, and pools started at import
    (BLAS's) would stay free."""
    cpus = {cpu} if isinstance(cpu, int) else set(cpu)
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError):  # a thread may end meanwhile
            os.sched_setaffinity(int(tid), cpus)
