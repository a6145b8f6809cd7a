"""ROPA speed: training against forming X^T X, against CVXPY, and inference.

Figures (each printed with the ratio it is held to):
- training on a Scenario-I-sized problem (4,000 frames x 32 proposals = 128,000 rows,
  d = 5,308 with the default widths): fit to tol <= 3x forming X^T X once in float64;
- the toolkit's everyday sizes, each against forming X^T X of the same X: the mini
  preset's training split (1,952 rows, all six modalities; n < d, the dual form) with and
  without calibration, and single-modality fits (1,952 x 1,386 and x 756, primal);
- against CVXPY (n = 2,000, d = 300): >= 100x faster, same objective;
- one frame's 32 proposals <= 0.2 ms on one core; batched scoring >= 1e6 proposals/s,
  printed next to the memory floor (one matrix-vector pass over the same float32 rows);
- rule (5)'s batched product in the compiled kernel (numba, the ``fast`` extra) against
  numpy's X @ M (the path without numba), rows/s each.
Times are medians of repeats, wall clock with the CPU time beside it (on a shared machine
the wall clock includes waiting for a core). Sizes can be reduced with
PEAC_BENCH_ROPA_ROWS (rows of the training problem) for a quick look; the held ratios
refer to the full size.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from benchmarks.ropa_common import PROPOSALS, WIDTHS, bench_scoring, features, line, median_time, median_times
from ropa import ROPA, solver
from ropa.kernels import compiled_kernel, row_dots
from ropa.solver import gram


def bench_training(n_rows: int) -> dict:
    X, y, E = features(n_rows)
    t_gram = [median_time(lambda: gram(X), 1)]
    start, start_cpu = time.perf_counter(), time.process_time()
    model = ROPA(alpha=0.1, beta=0.1, tol=1e-8, max_iter=500).fit(X, y, E, modalities=WIDTHS)
    t_fit, t_fit_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    t_gram.append(median_time(lambda: gram(X), 1))
    g = statistics.median(t_gram)
    info = model.solver_info_
    print(f"  training problem: n = {n_rows:,}, d = {X.shape[1]:,}, float32 X; {info['form']} form, "
          f"W {model.n_iter_W_} iterations ({info['n_factorizations']} Cholesky, {info['n_cg_iterations']} CG steps), "
          f"V {model.n_iter_V_} iterations; data pass {model.fit_time_['statistics_s']:.1f} s, "
          f"W iterations {model.fit_time_['W_s']:.1f} s; fit CPU time {t_fit_cpu:.1f} s", flush=True)
    line("X^T X once, float64 (median of 2)", f"{g:.1f} s", "reference", True)
    line("fit to tol=1e-8", f"{t_fit:.1f} s = {t_fit / g:.2f}x", "<= 3x X^T X", t_fit <= 3 * g)
    return {"model": model, "X": X, "E": E}


def bench_everyday_fits(repeats: int = 7) -> None:
    """The mini preset's Scenario-I training split (1,952 rows) and single-modality blocks."""
    X, y, E = features(1952)
    X = np.ascontiguousarray(X)
    cases = [("mini, 6 modalities, ROPA()", WIDTHS, X, {}),
             ("mini, 6 modalities, calibrate=False", WIDTHS, X, {"calibrate": False})]
    start = 0
    for name, sensor, w in WIDTHS[:2]:
        cases.append((f"mini, {name} only ({w}), calibrate=False", [(name, sensor, w)],
                      np.ascontiguousarray(X[:, start:start + w]), {"calibrate": False}))
        start += w
    print(f"  everyday fits (n = {len(X):,}, float32 X, tol=1e-8); median of {repeats}, CPU time beside", flush=True)
    for label, mods, Xm, kw in cases:
        model = ROPA(**kw)
        g_wall, g_cpu = median_times(lambda: gram(Xm), repeats)
        f_wall, f_cpu = median_times(lambda: model.fit(Xm, y, E, modalities=mods), repeats)
        info = model.solver_info_
        print(f"    {label}: d = {Xm.shape[1]:,}, {info['form']} form, W {model.n_iter_W_} iterations "
              f"({info['n_factorizations']} Cholesky, {info['n_cg_iterations']} CG steps); fit {f_wall:.2f} s "
              f"(CPU {f_cpu:.2f} s), X^T X {g_wall:.2f} s (CPU {g_cpu:.2f} s)", flush=True)
        line(f"{label}", f"{f_wall:.2f} s = {f_wall / g_wall:.2f}x", "<= 3x X^T X", f_wall <= 3 * g_wall)


def bench_cvxpy(repeats: int = 3) -> None:
    import cvxpy as cp

    mods = [("HOG", "color", 60), ("LBP", "color", 80), ("GIST", "color", 40),
            ("HOG-D", "depth", 50), ("LBP-D", "depth", 40), ("GIST-D", "depth", 30)]
    X, y, E = features(2000, mods, seed=1)
    X = X.astype(np.float64)
    alpha = beta = 0.1
    model = ROPA(alpha=alpha, beta=beta)
    t_ropa = median_time(lambda: model.fit(X, y, E, modalities=mods), repeats)

    layout = model.layout_
    Y, b = solver.label_residuals(y, 2)
    G = solver.representativeness(X)

    def with_cvxpy():
        W = cp.Variable((X.shape[1], 2))
        V = cp.Variable((1, X.shape[1]))
        pen = 0
        for i in range(2):
            pen += sum(cp.norm(W[sl, i], 2) for sl in layout.slices())
            pen += sum(cp.norm(W[layout.sensor_columns(k), i], 2) for k in range(layout.n_sensors))
        obj = cp.sum_squares(Y - X @ W - np.ones((len(y), 1)) @ b[None]) + alpha * pen \
            + cp.sum_squares(G - E @ V) + beta * cp.norm(V[0, :], 2)
        prob = cp.Problem(cp.Minimize(obj))
        prob.solve()
        return prob.value

    t = time.perf_counter()
    ref = with_cvxpy()
    t_cvx = time.perf_counter() - t
    rel = abs(model.objective_[-1] - ref) / abs(ref)
    print(f"  n = 2,000, d = 300: ROPA {t_ropa * 1e3:.1f} ms (median of {repeats}), CVXPY (default solver) "
          f"{t_cvx:.1f} s; objective {model.objective_[-1]:.9g} vs {ref:.9g}", flush=True)
    line("speed-up over CVXPY", f"{t_cvx / t_ropa:.0f}x", ">= 100x", t_cvx / t_ropa >= 100)
    line("objective, relative difference", f"{rel:.1e}", "<= 1e-6", rel <= 1e-6)


def bench_inference(model, X, E, repeats: int = 9) -> None:
    bench_scoring(model, X, E, model.W_[:, 1], repeats, floor_ratio=1.5)


def bench_kernel(model, X, repeats: int = 9) -> None:
    """Rule (5)'s product over a batch (X against [w, V_1 * w], the columns ROPA scores with):
    the compiled kernel (numba, the ``fast`` extra) against numpy's X @ M, the path without it."""
    n = min(len(X), 65536)
    batch = np.ascontiguousarray(X[:n])
    w = model.W_[:, 1] - model.W_[:, 0]
    M = np.column_stack([w] + [model.V_[p] * w for p in range(model.V_.shape[0])])
    t_numpy, _ = median_times(lambda: row_dots(batch, M, compiled=False), repeats)
    if compiled_kernel() is None:
        print(f"  rule (5) product, {n:,} x {M.shape[0]:,} against {M.shape[1]} columns: numpy X @ M "
              f"{n / t_numpy / 1e6:.2f} M rows/s; numba is not installed (the `fast` extra), so no kernel", flush=True)
        return
    row_dots(batch, M)  # compiled before it is timed
    t_kernel, _ = median_times(lambda: row_dots(batch, M), repeats)
    gap = float(np.max(np.abs(row_dots(batch, M) - row_dots(batch, M, compiled=False))))
    print(f"  rule (5) product, {n:,} x {M.shape[0]:,} against {M.shape[1]} columns, median of {repeats}: "
          f"compiled kernel {n / t_kernel / 1e6:.2f} M rows/s, numpy X @ M {n / t_numpy / 1e6:.2f} M rows/s; "
          f"largest difference {gap:.1e} (float32 rounding)", flush=True)
    line("compiled kernel / numpy X @ M (rows/s)", f"{t_numpy / t_kernel:.2f}x", ">= 1x", t_kernel <= t_numpy)


def run() -> None:
    n_rows = int(os.environ.get("PEAC_BENCH_ROPA_ROWS", 4000 * PROPOSALS))
    print("ROPA (timings on a shared machine are noisy; ratios are measured in the same run)", flush=True)
    trained = bench_training(n_rows)
    bench_everyday_fits()
    bench_cvxpy()
    bench_inference(trained["model"], trained["X"], trained["E"])
    bench_kernel(trained["model"], trained["X"])


if __name__ == "__main__":
    run()
