"""What the ROPA and ROPA+ benchmarks share: the Scenario-I-sized random features, timing,
the result line, and the scoring figures (one frame, and a batch next to the memory floor)."""

from __future__ import annotations

import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

WIDTHS = [("HOG", "color", 756), ("LBP", "color", 1386), ("GIST", "color", 512),
          ("HOG-D", "depth", 756), ("LBP-D", "depth", 1386), ("GIST-D", "depth", 512)]
PROPOSALS = 32


def features(n_rows: int, modalities=WIDTHS, seed: int = 0):
    """Nonnegative, per-modality L2-normalized random blocks with some label signal.

    About 1 in 8 proposals is a person; the person class shifts a random subset of each
    block's columns; lux (one value per frame of 32 proposals) scales the color blocks,
    as darkness does. Built in float32 in place, in row chunks.
    """
    rng = np.random.default_rng(seed)
    d = sum(w for _, _, w in modalities)
    X = rng.random((n_rows, d), dtype=np.float32)
    y = (rng.random(n_rows) < 0.125).astype(np.int64)
    y[:2] = [0, 1]
    lux = rng.random((n_rows + PROPOSALS - 1) // PROPOSALS)
    E = np.repeat(lux, PROPOSALS)[:n_rows, None]
    start = 0
    for name, sensor, w in modalities:
        block = X[:, start:start + w]
        signal = (rng.random(w) < 0.2).astype(np.float32) * 0.6
        for a in range(0, n_rows, 16384):
            sub = block[a:a + 16384]
            sub += y[a:a + 16384, None].astype(np.float32) * signal
            if sensor == "color":
                sub *= (0.3 + 0.7 * E[a:a + 16384]).astype(np.float32)
            sub /= np.linalg.norm(sub, axis=1, keepdims=True)
        start += w
    return X, y, E


def median_time(fn, repeats: int) -> float:
    return median_times(fn, repeats)[0]


def median_times(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and median CPU seconds of ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def line(label: str, value: str, held: str, ok: bool) -> None:
    print(f"  {label:<44} {value:>22}   {held:<26} {'ok' if ok else 'MISSED'}", flush=True)


def bench_scoring(model, X, E, w, repeats: int = 9, floor_ratio: float | None = None) -> None:
    """One frame's proposals on one core (<= 0.2 ms), and a batch of up to 65,536 rows (>= 1e6
    rows/s) beside the memory floor, one pass ``X @ w`` over the same rows (held to
    ``floor_ratio`` when given)."""
    frame, frame_e = np.ascontiguousarray(X[:PROPOSALS]), E[:PROPOSALS]
    model.decision_function(frame, frame_e)

    def one_frame_batch(k=200):
        for _ in range(k):
            model.decision_function(frame, frame_e)

    with threadpool_limits(1):
        per_frame, per_frame_cpu = (t / 200 for t in median_times(one_frame_batch, repeats))
    line("one frame, 32 proposals (1 thread)", f"{per_frame * 1e3:.3f} ms (CPU {per_frame_cpu * 1e3:.3f})",
         "<= 0.2 ms", per_frame <= 2e-4)
    n = min(len(X), 65536)
    batch, batch_e = X[:n], E[:n]
    w = np.asarray(w, dtype=batch.dtype)
    out = np.empty(n, dtype=batch.dtype)
    model.decision_function(batch, batch_e)
    t, t_cpu = median_times(lambda: model.decision_function(batch, batch_e), repeats)
    floor, _ = median_times(lambda: np.matmul(batch, w, out=out), repeats)
    print(f"  batched: {n:,} proposals of {X.shape[1]:,} {batch.dtype} features ({batch.nbytes / 1e9:.2f} GB), "
          f"median of {repeats}: {t * 1e3:.0f} ms (CPU {t_cpu * 1e3:.0f} ms); "
          f"one pass X @ w alone: {n / floor / 1e6:.2f} M rows/s ({batch.nbytes / floor / 1e9:.1f} GB/s)", flush=True)
    line("batched scoring", f"{n / t / 1e6:.2f} M proposals/s", ">= 1 M/s", n / t >= 1e6)
    if floor_ratio is None:
        line("batched scoring / one pass X @ w alone", f"{t / floor:.2f}x", "(memory floor)", True)
    else:
        line("batched scoring / one pass X @ w alone", f"{t / floor:.2f}x", f"<= {floor_ratio:g}x (memory floor)",
             t <= floor_ratio * floor)
