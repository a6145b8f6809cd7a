"""Cross-validation of ROPA+ (``ropa.ROPAPlus``) over alpha x gamma, the data work shared: the
method chooses its own hyper-parameters when trained (``peac.baselines.ropa_plus``).

Folds are whole training instances, dealt so that they reveal extrapolation
(``extrapolation_folds``): the instances are ranked by their median lux and taken from both
ends inwards, so fold 0 holds out the darkest and the brightest, the next fold the next
two, and so on. Fold 0's model
is then scored on conditions beyond both ends of its own training range, as the test
scenarios are beyond Scenario I's; the other folds score interpolation. Each record says
how far each fold's held-out rows lie outside that fold's training range. X^T X, X^T Y
and the row sums are formed once per instance (``ropa.statistics.row_block``; contiguous
rows are read in place); a fold's training statistics pool the other instances' blocks
(``ropa.statistics.pooled``). Per fold, one
context-free path over the alphas (step 2 shared), per (fold, alpha) one pass for the
context terms, and per (fold, alpha, gamma) one solve of the expanded problem; each grid
point is scored by frame accuracy on the held-out instances, averaged per instance and
then over instances (the metric of Fig. 7).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from peac.decisions import frame_decisions
from ropa import GroupLayout, ROPAPlus, solver
from ropa.plus import context_problem, outside_range
from ropa.statistics import pooled, row_block

ORDER_VARIABLE = "lux_norm"     # the condition the folds rank instances by (column 0 when absent)


def _rows_of(instances) -> dict:
    """(scenario, instance) -> its rows, a slice when they are contiguous."""
    inst = np.asarray([f"{int(s)}/{int(i)}" for s, i in instances])
    out = {}
    for key in dict.fromkeys(inst.tolist()):
        rows = np.flatnonzero(inst == key)
        s, i = (int(v) for v in key.split("/"))
        out[(s, i)] = slice(int(rows[0]), int(rows[-1]) + 1) if rows[-1] - rows[0] == len(rows) - 1 else rows
    return out


def extrapolation_folds(level: dict, folds: int) -> list[list[tuple[int, int]]]:
    """Instances ranked by ``level`` (instance -> a number, e.g. its median lux), taken from both
    ends inwards (lowest, highest, second lowest, second highest, ...) and cut in that order
    into ``folds`` folds of near-equal size, the larger first: fold 0 holds the ends (the lowest
    and the highest when it has two). Ties are broken by the instance key; at most
    ``len(level)`` folds, none empty."""
    order = sorted(level, key=lambda inst: (float(level[inst]), inst))
    ends = [order[i // 2] if i % 2 == 0 else order[-1 - i // 2] for i in range(len(order))]
    k = min(int(folds), len(order))
    sizes = [len(order) // k + (1 if f < len(order) % k else 0) for f in range(k)]
    cuts = np.cumsum([0] + sizes)
    return [sorted(ends[cuts[f]:cuts[f + 1]]) for f in range(k)]


def _json_range(out: dict, names) -> dict:
    return {name: {k: float(v[i]) for k, v in out.items()} for i, name in enumerate(names)}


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
                        tol: float, max_iter: int, fold_log: list | None = None) -> list[dict]:
    """One record per (alpha, gamma): mean, std and count of the per-instance frame accuracies,
    and the mean per fold. ``fold_log``, when given, receives one record per fold: its held-out
    instances, their median ``ORDER_VARIABLE`` and how far their context lies outside the
    fold's training range (``outside_range``)."""
    y = np.asarray(y, dtype=np.int64)
    E = np.asarray(E, dtype=np.float64)
    layout = GroupLayout.from_modalities(modalities, X.shape[1])
    eps = float(ROPAPlus().eps)
    Y, _ = solver.label_residuals(y, 2)
    rows_of = _rows_of(instances)
    order = context_names.index(ORDER_VARIABLE) if ORDER_VARIABLE in context_names else 0
    level = {inst: float(np.median(E[rows, order])) for inst, rows in rows_of.items()}
    parts = extrapolation_folds(level, folds)
    blocks = {inst: row_block(X[rows], y[rows], layout) for inst, rows in rows_of.items()}
    n = len(y)
    index = np.arange(n)
    scores: dict[tuple[float, float], list[float]] = {(a, g): [] for a in alphas for g in gammas}
    per_fold: dict[tuple[float, float], list[float]] = {(a, g): [] for a in alphas for g in gammas}
    for held in parts:
        keep = [inst for inst in rows_of if inst not in held]
        ws, _, b = pooled([blocks[i] for i in keep])
        train = np.concatenate([index[rows_of[i]] for i in keep])
        R = Y - b
        if fold_log is not None:
            Et = E[train]
            ranges = np.column_stack([Et.min(axis=0), Et.max(axis=0)])
            Eh = np.concatenate([E[index[rows_of[i]]] for i in held])
            fold_log.append({"held_out": [list(i) for i in held],
                             f"median_{ORDER_VARIABLE}": [level[i] for i in held],
                             "outside_training_range": _json_range(outside_range(Eh, ranges), context_names)})
        first = solver.solve_w_path(ws, layout, [float(a) for a in alphas], tol, max_iter, eps)
        for alpha in alphas:
            problem = context_problem(X, E, R, ws, layout, context_names, first[float(alpha)].value, rows=train)
            for gamma in gammas:
                model = ROPAPlus(alpha=alpha, gamma=gamma, tol=tol, max_iter=max_iter).fit_problem(problem, b)
                accs = []
                for inst in held:
                    rows = rows_of[inst]
                    S = model.decision_function(X[rows], E[rows])
                    accs += frame_accuracy(keys.iloc[index[rows]].reset_index(drop=True), S[:, 1] - S[:, 0]).tolist()
                scores[(alpha, gamma)] += accs
                per_fold[(alpha, gamma)].append(float(np.mean(accs)))
    out = []
    for (alpha, gamma), accs in scores.items():
        out.append({"alpha": float(alpha), "gamma": float(gamma), "frame_accuracy": float(np.mean(accs)),
                    "std": float(np.std(accs, ddof=1)) if len(accs) > 1 else 0.0, "n_instances": len(accs),
                    "fold_accuracy": per_fold[(alpha, gamma)]})
    return out
