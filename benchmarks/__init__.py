"""Speed benchmarks (`make bench`): each ``bench_*.py`` module has a ``run()`` that prints its figures."""

import contextlib
import os


@contextlib.contextmanager
def cpus_restored():
    """This process's CPUs and OpenCV threads as they were after the block, whatever it pinned
    (``python -m benchmarks`` runs the next benchmark in the same process)."""
    import cv2

    from peac.workers import pin_threads

    saved = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    threads = cv2.getNumThreads()
    try:
        yield saved
    finally:
        cv2.setNumThreads(threads)
        if saved is not None:
            pin_threads(saved)
