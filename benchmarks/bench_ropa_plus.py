"""ROPA+ speed: training against ROPA on the same rows, and scoring.

Figures (each printed with the ratio it is held to):
- training on a Scenario-I-sized problem (4,000 frames x 32 proposals = 128,000 rows,
  d = 5,308, five context variables per proposal): one ROPA+ fit at fixed alpha, gamma
  <= 3x one ROPA fit (alpha = beta = 0.1) on the same rows; the two alternate, twice, and
  the medians are compared (timings drift on a shared machine);
- one frame's 32 proposals on one core, and batched scoring >= 1e6 proposals/s next to
  the memory floor (one matrix-vector pass over the same float32 rows).
PEAC_BENCH_ROPA_ROWS reduces the training rows for a quick look.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from benchmarks.bench_ropa import PROPOSALS, WIDTHS, _line, _median_times, features
from ropa import ROPA, ROPAPlus

CONTEXT = ["lux_norm", "depth_valid", "grey_mean", "grey_std", "saturated"]


def context(E: np.ndarray, seed: int = 0) -> np.ndarray:
    """Five context columns: the benchmark's lux, then four more that vary per proposal."""
    rng = np.random.default_rng(seed)
    return np.column_stack([E[:, 0], rng.random((len(E), 4))])


def bench_training(n_rows: int, repeats: int = 2) -> dict:
    X, y, E = features(n_rows)
    C = context(E)
    ropa_s, plus_s, parts = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        ropa = ROPA(alpha=0.1, beta=0.1).fit(X, y, E, modalities=WIDTHS)
        ropa_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        plus = ROPAPlus(alpha=0.1, gamma=0.1).fit(X, y, C, WIDTHS, CONTEXT)
        plus_s.append(time.perf_counter() - t)
        parts.append((ropa.fit_time_, plus.fit_time_))
    r, p = statistics.median(ropa_s), statistics.median(plus_s)
    for a, b in parts:
        print(f"  ROPA: X^T X pass {a['statistics_s']:.1f} s of {a['total_s']:.1f} s; "
              f"ROPA+: X^T X pass {b['statistics_s']:.1f} s, context-free fit {b['first_fit_s']:.1f} s, "
              f"context pass {b['context_pass_s']:.1f} s, expanded solve {b['expanded_solve_s']:.1f} s", flush=True)
    print(f"  training problem: n = {n_rows:,}, d = {X.shape[1]:,}, float32 X, {len(CONTEXT)} context variables, "
          f"{plus.basis_.size} basis functions; ROPA+ {plus.n_iter_} iterations, "
          f"{plus.solver_info_.get('n_factorizations')} Cholesky; ROPA {', '.join(f'{v:.1f}' for v in ropa_s)} s, "
          f"ROPA+ {', '.join(f'{v:.1f}' for v in plus_s)} s (alternating)", flush=True)
    _line("ROPA fit (median)", f"{r:.1f} s", "reference", True)
    _line("ROPA+ fit (median)", f"{p:.1f} s = {p / r:.2f}x", "<= 3x ROPA", p <= 3 * r)
    return {"model": plus, "X": X, "E": C}


def bench_inference(model, X, E, repeats: int = 9) -> None:
    from threadpoolctl import threadpool_limits

    frame, frame_e = np.ascontiguousarray(X[:PROPOSALS]), E[:PROPOSALS]
    model.decision_function(frame, frame_e)

    def one_frame_batch(k=200):
        for _ in range(k):
            model.decision_function(frame, frame_e)

    with threadpool_limits(1):
        per_frame, per_frame_cpu = (t / 200 for t in _median_times(one_frame_batch, repeats))
    _line("one frame, 32 proposals (1 thread)", f"{per_frame * 1e3:.3f} ms (CPU {per_frame_cpu * 1e3:.3f})",
          "<= 0.2 ms", per_frame <= 2e-4)
    n = min(len(X), 65536)
    batch, batch_e = X[:n], E[:n]
    w = model.W0_[:, 1].astype(batch.dtype)
    out = np.empty(n, dtype=batch.dtype)
    model.decision_function(batch, batch_e)
    t, t_cpu = _median_times(lambda: model.decision_function(batch, batch_e), repeats)
    floor, _ = _median_times(lambda: np.matmul(batch, w, out=out), repeats)
    print(f"  batched: {n:,} proposals of {X.shape[1]:,} {batch.dtype} features ({batch.nbytes / 1e9:.2f} GB); "
          f"median of {repeats}: {t * 1e3:.0f} ms (CPU {t_cpu * 1e3:.0f} ms); one pass X @ w alone: "
          f"{n / floor / 1e6:.2f} M rows/s", flush=True)
    _line("batched scoring", f"{n / t / 1e6:.2f} M proposals/s", ">= 1 M/s", n / t >= 1e6)
    _line("batched scoring / one pass X @ w alone", f"{t / floor:.2f}x", "(memory floor)", True)


def run() -> None:
    n_rows = int(os.environ.get("PEAC_BENCH_ROPA_ROWS", 4000 * PROPOSALS))
    print("ROPA+ (timings on a shared machine are noisy; ratios are measured in the same run)", flush=True)
    trained = bench_training(n_rows)
    bench_inference(trained["model"], trained["X"], trained["E"])


if __name__ == "__main__":
    run()
