"""Cross-validation of ROPA+ (``ropa.ROPAPlus``) over alpha x gamma, the data work shared: the
method chooses its own hyper-parameters when trained (``peac.baselines.ropa_plus``).

Folds are whole training instances, as in ``peac sweep`` (``assign_folds``). X^T X, X^T Y
and the row sums are formed once per instance (contiguous rows are read in place); a
fold's training statistics are the total minus its own instances. Per fold, one
context-free path over the alphas (step 2 shared), per (fold, alpha) one pass for the
context terms, and per (fold, alpha, gamma) one solve of the expanded problem; each grid
point is scored by frame accuracy on the held-out instances, averaged per instance and
then over instances (the metric of Fig. 7).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from peac.decisions import assign_folds, frame_decisions
from ropa import GroupLayout, ROPAPlus, solver
from ropa.plus import context_problem


def _rows_of(instances) -> dict:
    """(scenario, instance) -> its rows, a slice when they are contiguous."""
    inst = np.asarray([f"{int(s)}/{int(i)}" for s, i in instances])
    out = {}
    for key in dict.fromkeys(inst.tolist()):
        rows = np.flatnonzero(inst == key)
        s, i = (int(v) for v in key.split("/"))
        out[(s, i)] = slice(int(rows[0]), int(rows[-1]) + 1) if rows[-1] - rows[0] == len(rows) - 1 else rows
    return out


def _block(X, Y, rows, layout):
    Xb = X[rows]
    ws, _ = solver.data_statistics(Xb, Y[rows], None, layout, "primal", False)
    return {"A": ws.A, "XtY": ws.XtR, "Xt1": np.asarray(Xb, dtype=np.float64).sum(axis=0),
            "ysum": Y[rows].sum(axis=0), "n": len(Y[rows])}


def frame_accuracy(keys: pd.DataFrame, margin: np.ndarray) -> pd.Series:
    """Per instance, the share of frames decided right from proposal margins, the labels being
    the truth (a frame is right when its best proposal is labelled a person and scores > 0,
    or, without a person, when no proposal scores > 0)."""
    rows = keys[["scenario", "instance", "frame", "proposal", "timestamp_s", "lux_norm", "has_person"]].copy()
    rows["iou"] = keys["label"].to_numpy(np.float64)
    rows["score"] = margin
    frames = frame_decisions(rows, 0.5)
    return frames.groupby(["scenario", "instance"], sort=True)["correct"].mean()


def cross_validate_plus(X, y, E, modalities, context_names, keys, instances, alphas, gammas, folds: int,
                        tol: float, max_iter: int) -> list[dict]:
    """One record per (alpha, gamma): mean, std and count of the per-instance frame accuracies."""
    y = np.asarray(y, dtype=np.int64)
    E = np.asarray(E, dtype=np.float64)
    layout = GroupLayout.from_modalities(modalities, X.shape[1])
    eps = float(ROPAPlus().eps)
    Y, _ = solver.label_residuals(y, 2)
    rows_of = _rows_of(instances)
    parts = assign_folds(list(rows_of), folds)
    blocks = {inst: _block(X, Y, rows, layout) for inst, rows in rows_of.items()}
    n = len(y)
    index = np.arange(n)
    scores: dict[tuple[float, float], list[float]] = {(a, g): [] for a in alphas for g in gammas}
    for held in parts:
        keep = [inst for inst in rows_of if inst not in held]
        tot = {k: sum(blocks[i][k] for i in keep) for k in blocks[keep[0]]}
        b = tot["ysum"] / tot["n"]
        ws = solver.WStatistics("primal", tot["XtY"] - np.outer(tot["Xt1"], b),
                                tot["ysum"] * (1 - 2 * b) + tot["n"] * b ** 2, A=tot["A"])
        train = np.concatenate([index[rows_of[i]] for i in keep])
        R = Y - b
        first = solver.solve_w_path(ws, layout, [float(a) for a in alphas], tol, max_iter, eps)
        for alpha in alphas:
            problem = context_problem(X, E, R, ws, layout, context_names, first[float(alpha)].value, rows=train)
            for gamma in gammas:
                model = ROPAPlus(alpha=alpha, gamma=gamma, tol=tol, max_iter=max_iter)._solve(problem, b)
                for inst in held:
                    rows = rows_of[inst]
                    S = model.decision_function(X[rows], E[rows])
                    acc = frame_accuracy(keys.iloc[index[rows]].reset_index(drop=True), S[:, 1] - S[:, 0])
                    scores[(alpha, gamma)] += acc.tolist()
    out = []
    for (alpha, gamma), accs in scores.items():
        out.append({"alpha": float(alpha), "gamma": float(gamma), "frame_accuracy": float(np.mean(accs)),
                    "std": float(np.std(accs, ddof=1)) if len(accs) > 1 else 0.0, "n_instances": len(accs)})
    return out


def fit_plus(X, y, E, modalities, context_names, alpha: float, gamma: float, tol: float, max_iter: int):
    return ROPAPlus(alpha=alpha, gamma=gamma, tol=tol, max_iter=max_iter).fit(X, y, E, modalities, context_names)
