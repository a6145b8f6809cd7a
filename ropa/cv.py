"""ROPA's cross-validation path: rule (5) margins of held-out folds over an alpha x beta x
feature_scale grid, with the data work shared (beside the estimator, as a path solver sits
beside its model).

Objective (4) splits into a W part that depends on alpha only and a V part that depends
on beta and the feature scale k only, and both are solved from statistics of the data
(X^T X or the per-modality Gram matrices, X^T (Y - 1 b^T), E^T E, E^T G). The scale k
enters only through G = pinv(k x): E^T G scales as 1 / k and ||G||^2 as 1 / k^2, so every
k comes from the statistics at k = 1 (``solver.scale_context``). So per fold W is solved
once per alpha and V once per (beta, k) (s x s systems), and every grid point is scored
from those: |alphas| + |betas| |scales| solves instead of |alphas| |betas| |scales| fits.
In the primal form (training rows >= d) the statistics are sums over rows: each fold's
block is formed once, and a fold's training statistics are the sum of the other folds' blocks,
so X^T X costs one pass over the data for the whole sweep (``ropa.statistics.row_block``,
``pooled``). The margins are those ``ROPA(alpha, beta).fit`` gives (a parity test
pins it).
"""

from __future__ import annotations

import numpy as np

from ropa import solver
from ropa.groups import GroupLayout
from ropa.model import ROPA
from ropa.statistics import pooled, row_block


def cv_margins(X, y, E, fold_of_row, modalities, alphas, betas, tol: float, max_iter: int, progress=None,
               scales=None):
    """fold -> {(alpha, beta): rule (5) margins (score_person - score_other) of that fold's rows},
    each equal to what ``ROPA(alpha=alpha, beta=beta).fit`` on the other folds gives; with
    ``scales``, the keys are (alpha, beta, feature_scale). ``progress(fold)`` is called as each
    fold starts."""
    eps = float(ROPA().eps)
    X = np.asarray(X)
    y = np.asarray(y, dtype=np.int64)
    E = np.asarray(E, dtype=np.float64)
    d = X.shape[1]
    layout = GroupLayout.from_modalities(modalities, d)
    folds = sorted(int(f) for f in np.unique(fold_of_row))
    rows = {f: np.flatnonzero(fold_of_row == f) for f in folds}
    primal = all(len(y) - len(rows[f]) >= d for f in folds)  # the form ROPA(solver="auto") picks
    blocks = [row_block(X[rows[f]], y[rows[f]], layout, E[rows[f]]) for f in folds] if primal else None

    out = {}
    for k, f in enumerate(folds):
        if progress is not None:
            progress(f)
        if primal:
            ws, vs, b = pooled([block for j, block in enumerate(blocks) if j != k])
        else:
            train = np.flatnonzero(fold_of_row != f)
            Y, b = solver.label_residuals(y[train], 2)
            ws, vs = solver.data_statistics(X[train], Y - b, E[train], layout, "dual", True)
        Xv = np.asarray(X[rows[f]], dtype=np.float64)
        Ev = E[rows[f]]
        ks = [1.0] if scales is None else list(scales)
        vkeys = [(beta, k) for beta in betas for k in ks]
        Vs = {(beta, k): solver.solve_v(solver.scale_context(vs, float(k)), float(beta), tol, max_iter, eps).value
              for beta, k in vkeys}
        # step 2 of Algorithm 1 does not depend on alpha: one start serves the whole path
        Ws = solver.solve_w_path(ws, layout, [float(a) for a in alphas], tol, max_iter, eps)
        s = E.shape[1]
        grid = {}
        for alpha in alphas:
            W = Ws[float(alpha)].value
            w = W[:, 1] - W[:, 0]                               # the margin's weights
            # one product of the held-out rows with [w, V_p * w for every (beta, k) and p]
            M = np.column_stack([w] + [Vs[key][p] * w for key in vkeys for p in range(s)])
            P = Xv @ M
            base = P[:, 0] + (b[1] - b[0])
            for j, (beta, k) in enumerate(vkeys):
                cols = P[:, 1 + j * s:1 + (j + 1) * s]
                margin = base + np.einsum("np,np->n", Ev, cols)  # x^T ((1 + V^T e) * w) + b_1 - b_0
                grid[(alpha, beta) if scales is None else (alpha, beta, k)] = margin
        out[f] = grid
    return out
