"""ROPA speed: training against forming X^T X, against CVXPY, and inference.

Figures (each printed with the ratio it is held to):
- training on a Scenario-I-sized problem (4,000 frames x 32 proposals = 128,000 rows,
  d = 5,308 with the default widths): fit to tol <= 3x forming X^T X once in float64;
- the toolkit's everyday sizes, each against forming X^T X of the same X: the mini
  preset's training split (1,952 rows, all six modalities; n < d, the dual form) with and
  without calibration, and single-modality fits (1,952 x 1,386 and x 756, primal);
- against CVXPY (n = 2,000, d = 300): >= 100x faster, same objective;
- one frame's 32 proposals <= 0.2 ms on one core; batched scoring >= 1e6 proposals/s,
  printed next to the memory floor (one matrix-vector pass over the same float32 rows).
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

from ropa import ROPA
from ropa.solver import gram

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


def _median_time(fn, repeats: int) -> float:
    return _median_times(fn, repeats)[0]


def _median_times(fn, repeats: int) -> tuple[float, float]:
    """Median wall-clock and median CPU seconds of ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def _line(label: str, value: str, held: str, ok: bool) -> None:
    print(f"  {label:<44} {value:>22}   {held:<26} {'ok' if ok else 'MISSED'}", flush=True)


def bench_training(n_rows: int) -> dict:
    X, y, E = features(n_rows)
    t_gram = [_median_time(lambda: gram(X), 1)]
    start, start_cpu = time.perf_counter(), time.process_time()
    model = ROPA(alpha=0.1, beta=0.1, tol=1e-8, max_iter=500).fit(X, y, E, modalities=WIDTHS)
    t_fit, t_fit_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    t_gram.append(_median_time(lambda: gram(X), 1))
    g = statistics.median(t_gram)
    info = model.solver_info_
    print(f"  training problem: n = {n_rows:,}, d = {X.shape[1]:,}, float32 X; {info['form']} form, "
          f"W {model.n_iter_W_} iterations ({info['n_factorizations']} Cholesky, {info['n_cg_iterations']} CG steps), "
          f"V {model.n_iter_V_} iterations; data pass {model.fit_time_['statistics_s']:.1f} s, "
          f"W iterations {model.fit_time_['W_s']:.1f} s; fit CPU time {t_fit_cpu:.1f} s", flush=True)
    _line("X^T X once, float64 (median of 2)", f"{g:.1f} s", "reference", True)
    _line("fit to tol=1e-8", f"{t_fit:.1f} s = {t_fit / g:.2f}x", "<= 3x X^T X", t_fit <= 3 * g)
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
        g_wall, g_cpu = _median_times(lambda: gram(Xm), repeats)
        f_wall, f_cpu = _median_times(lambda: model.fit(Xm, y, E, modalities=mods), repeats)
        info = model.solver_info_
        print(f"    {label}: d = {Xm.shape[1]:,}, {info['form']} form, W {model.n_iter_W_} iterations "
              f"({info['n_factorizations']} Cholesky, {info['n_cg_iterations']} CG steps); fit {f_wall:.2f} s "
              f"(CPU {f_cpu:.2f} s), X^T X {g_wall:.2f} s (CPU {g_cpu:.2f} s)", flush=True)
        _line(f"{label}", f"{f_wall:.2f} s = {f_wall / g_wall:.2f}x", "<= 3x X^T X", f_wall <= 3 * g_wall)


def bench_cvxpy(repeats: int = 3) -> None:
    import cvxpy as cp

    from ropa import solver

    mods = [("HOG", "color", 60), ("LBP", "color", 80), ("GIST", "color", 40),
            ("HOG-D", "depth", 50), ("LBP-D", "depth", 40), ("GIST-D", "depth", 30)]
    X, y, E = features(2000, mods, seed=1)
    X = X.astype(np.float64)
    alpha = beta = 0.1
    model = ROPA(alpha=alpha, beta=beta)
    t_ropa = _median_time(lambda: model.fit(X, y, E, modalities=mods), repeats)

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
    _line("speed-up over CVXPY", f"{t_cvx / t_ropa:.0f}x", ">= 100x", t_cvx / t_ropa >= 100)
    _line("objective, relative difference", f"{rel:.1e}", "<= 1e-6", rel <= 1e-6)


def bench_inference(model, X, E, repeats: int = 9) -> None:
    from threadpoolctl import threadpool_limits

    frame = np.ascontiguousarray(X[:PROPOSALS])
    frame_e = E[:PROPOSALS]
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
    w = model.W_[:, 1].astype(batch.dtype)
    out = np.empty(n, dtype=batch.dtype)
    model.decision_function(batch, batch_e)
    t, t_cpu = _median_times(lambda: model.decision_function(batch, batch_e), repeats)
    # the memory floor: one matrix-vector pass over the same rows, nothing else
    floor, _ = _median_times(lambda: np.matmul(batch, w, out=out), repeats)
    rate = n / t
    print(f"  batched: {n:,} proposals of {X.shape[1]:,} {batch.dtype} features ({batch.nbytes / 1e9:.2f} GB), "
          f"context per frame of 32; median of {repeats}: {t * 1e3:.0f} ms (CPU {t_cpu * 1e3:.0f} ms); "
          f"one pass X @ w alone: {n / floor / 1e6:.2f} M rows/s ({batch.nbytes / floor / 1e9:.1f} GB/s)", flush=True)
    _line("batched scoring", f"{rate / 1e6:.2f} M proposals/s", ">= 1 M/s", rate >= 1e6)
    _line("batched scoring / one pass X @ w alone", f"{t / floor:.2f}x", "<= 1.5x (memory floor)", t <= 1.5 * floor)


def run() -> None:
    n_rows = int(os.environ.get("PEAC_BENCH_ROPA_ROWS", 4000 * PROPOSALS))
    print("ROPA (timings on a shared machine are noisy; ratios are measured in the same run)", flush=True)
    trained = bench_training(n_rows)
    bench_everyday_fits()
    bench_cvxpy()
    bench_inference(trained["model"], trained["X"], trained["E"])


if __name__ == "__main__":
    run()
