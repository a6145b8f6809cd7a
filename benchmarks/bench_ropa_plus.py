"""ROPA+ speed: training against ROPA on the same rows, and scoring.

Figures (each printed with the ratio it is held to):
- training on a Scenario-I-sized problem (4,000 frames x 32 proposals = 128,000 rows,
  d = 5,308, five context variables per proposal): one ROPA+ fit at fixed alpha, gamma
  <= 3x one ROPA fit (alpha = beta = 0.1) on the same rows; the two alternate, twice, and
  the medians are compared (timings drift on a shared machine);
- the same ROPA+ fit given the X^T X that ROPA's fit left in a shared
  ``ropa.statistics.GramCache`` (as ``peac train`` hands it to ROPA+'s refit): the same
  model to the last bit, faster by its X^T X pass;
- one frame's 32 proposals on one core, and batched scoring >= 1e6 proposals/s next to
  the memory floor (one matrix-vector pass over the same float32 rows).
PEAC_BENCH_ROPA_ROWS reduces the training rows for a quick look.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from benchmarks.ropa_common import PROPOSALS, WIDTHS, bench_scoring, features, line
from ropa import ROPA, ROPAPlus
from ropa.statistics import GramCache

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
    line("ROPA fit (median)", f"{r:.1f} s", "reference", True)
    line("ROPA+ fit (median)", f"{p:.1f} s = {p / r:.2f}x", "<= 3x ROPA", p <= 3 * r)
    bench_shared_gram(X, y, E, C)
    return {"model": plus, "X": X, "E": C}


def bench_shared_gram(X, y, E, C) -> None:
    """ROPA+ after ROPA on one GramCache: the refit reads ROPA's X^T X instead of its own pass.
    CPU times (a shared machine's wall clock includes waiting for a core)."""
    cache = GramCache()
    ROPA(alpha=0.1, beta=0.1).fit(X, y, E, modalities=WIDTHS, statistics=cache)
    cpu, fits = {}, {}
    for key, stats in (("alone", None), ("shared", cache)):
        c = time.process_time()
        fits[key] = ROPAPlus(alpha=0.1, gamma=0.1).fit(X, y, C, WIDTHS, CONTEXT, statistics=stats)
        cpu[key] = time.process_time() - c
    same = all(np.array_equal(getattr(fits["shared"], a), getattr(fits["alone"], a))
               for a in ("W0_", "U_", "gains_", "b_", "centers_", "objective_"))
    print(f"  ROPA+ data pass: {fits['alone'].fit_time_['statistics_s']:.1f} s alone, "
          f"{fits['shared'].fit_time_['statistics_s']:.1f} s on ROPA's X^T X (passes over X: {cache.computed}); "
          f"fit CPU time {cpu['alone']:.1f} s alone, {cpu['shared']:.1f} s shared", flush=True)
    line("ROPA+ fit on ROPA's X^T X, CPU", f"{cpu['shared']:.1f} s, {cpu['alone'] - cpu['shared']:.1f} s less",
         "same model, less CPU", same and cpu["shared"] < cpu["alone"])


def bench_inference(model, X, E, repeats: int = 9) -> None:
    bench_scoring(model, X, E, model.W0_[:, 1], repeats)


def run() -> None:
    n_rows = int(os.environ.get("PEAC_BENCH_ROPA_ROWS", 4000 * PROPOSALS))
    print("ROPA+ (timings on a shared machine are noisy; ratios are measured in the same run)", flush=True)
    trained = bench_training(n_rows)
    bench_inference(trained["model"], trained["X"], trained["E"])


if __name__ == "__main__":
    run()
