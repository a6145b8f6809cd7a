"""ROPA+: fusion weights that move with the sensors' conditions, learned from the labels.

ROPA's calibration V regresses the representativeness G on lux and never sees a label.
ROPA+ lets the weights depend on a context e (lux and what the sensors say about their own
conditions, ``peac.context``) and fits that dependence by the labels, with the same
group-sparse least squares as the W part of objective (4):

    w(e) = w_0 + sum_p phi_p(e) w_p,      w_p^j = g_pj u_j  (modality block j)

- phi is a small basis of the context (``ContextBasis``): per variable, the variable and a
  hinge max(0, e_v - median_v) at its training median, each centred on its training mean,
  so w_0 is the weight at the average condition. Every variable is first clipped to its
  training range: outside it the weights are those at the nearest end of the range, so the
  model never extrapolates a condition it was not trained on;
- u_j is the unit direction of modality j in a first fit without context (Fusion, the W
  part of (4) at the same alpha): w_p moves modality j along its own fused direction, so
  g_pj is how much condition p turns modality j up or down;
- the intercept does not move with the context: the context alone never makes a proposal
  a person, it only re-weighs what the sensors' features say;
- a modality's weight along u_j never changes sign: its gain g_j(e) = sum_p phi_p(e) g_pj
  is floored at -w_0^j . u_j when scoring (``no_flip``), so a condition can switch a
  modality off, never turn its evidence against the label.

The score x^T w(e) + b is linear in (w_0, g): it is least squares on the design
[X, phi_p(e) (x_j^T u_j) for every (p, j)], penalized by alpha (R_M + R_S) on w_0
(modality and sensor groups, as in (4)) and by gamma on the context terms with groups per
(modality, basis function) and per (sensor, basis function), so the solver learns which
modalities are recalibrated by which conditions. A sum of a convex quadratic and norms:
convex, solved by Algorithm 1 (``ropa.solver.solve_w``), whose monotone descent holds.
The expanded Gram matrix is formed blockwise, [[X^T X, X^T Z], [Z^T X, Z^T Z]], X^T X by
the one pass ROPA makes and the thin Z (m P columns) in a second pass, never
materializing phi * X. The score splits by modality, x^T w(e) + b = sum_j x_j^T w(e)_j + b
(``modality_scores``), so by sensor too.

gamma is applied by scaling each context column (after standardizing it to unit RMS on
the training rows) by alpha / gamma: a group penalty alpha ||w|| on columns scaled by t is
a penalty (alpha / t) ||w|| on the unscaled coefficients, so one solver call serves both.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ropa import solver
from ropa.groups import GroupLayout
from ropa.io import BadFile, load_arrays, save_arrays
from ropa.kernels import block_dots
from ropa.checks import check_E, check_gram, check_label, require_fitted, training_data
from ropa.groups import row_shares
from ropa.params import COUNT, NONNEGATIVE, POSITIVE, ParamsMixin
from ropa.threads import single_thread_if

FUSED_ROWS = 4096          # from this many rows, scoring reads X once in the compiled kernel
SMALL_FIT_D = 1024
MAX_HINGE_CORR = 0.95      # a hinge more correlated than this with its variable is left out


class ContextBasis:
    """phi(e): per context variable v, clip(e_v) and max(0, clip(e_v) - median_v), each minus
    its training mean, where clip(e_v) is e_v clipped to its training range [lo_v, hi_v].

    The clip is what keeps the model on the conditions it was trained on: beyond the range
    every basis function is constant, so the weights there are those at the range's end.
    A variable constant on the training rows gets no basis function. A hinge is left out
    when its knot is at the variable's minimum or maximum on the training rows, or when it
    is nearly the linear term again (correlation above ``MAX_HINGE_CORR``, e.g. a variable
    that is zero on half the rows): two nearly collinear columns let the fit trade large
    opposite coefficients.
    """

    def __init__(self, names, knots, means, variables, spread=None, ranges=None):
        self.names = list(names)                  # one per basis function
        self.knots = np.asarray(knots, float)     # per basis function: nan for linear, else the knot
        self.means = np.asarray(means, float)     # training mean of each basis function
        self.variables = [int(v) for v in variables]   # the variable index of each basis function
        # training standard deviation of each basis function (to compare their effects)
        self.spread = np.ones(len(self.names)) if spread is None else np.asarray(spread, float)
        # (s, 2) training [min, max] of every context variable; None: no clipping (tests of the raw basis)
        self.ranges = None if ranges is None else np.asarray(ranges, float).reshape(-1, 2)

    @classmethod
    def fit(cls, E: np.ndarray, context_names) -> "ContextBasis":
        names, knots, variables = [], [], []
        for v in range(E.shape[1]):
            col = E[:, v]
            if np.ptp(col) == 0:       # constant on the training rows: nothing to learn from it
                continue
            names.append(str(context_names[v]))
            knots.append(np.nan)
            variables.append(v)
            knot = float(np.median(col))
            hinge = np.maximum(col - knot, 0.0)
            if col.min() < knot < col.max() and abs(np.corrcoef(col, hinge)[0, 1]) < MAX_HINGE_CORR:
                names.append(f"{context_names[v]}>{knot:.3g}")
                knots.append(knot)
                variables.append(v)
        ranges = np.column_stack([E.min(axis=0), E.max(axis=0)]) if len(E) else np.zeros((E.shape[1], 2))
        basis = cls(names, knots, np.zeros(len(names)), variables, ranges=ranges)
        raw = basis.raw(E)
        basis.means = raw.mean(axis=0)
        basis.spread = raw.std(axis=0)
        return basis

    def raw(self, E: np.ndarray) -> np.ndarray:
        # a new C-ordered array (the layout decides which BLAS kernel, so the last bits, of Phi @ ...)
        out = np.ascontiguousarray(E[:, self.variables]) if self.variables else np.zeros((len(E), 0))
        if self.ranges is not None and self.variables:
            lo, hi = self.ranges[self.variables, 0], self.ranges[self.variables, 1]
            np.clip(out, lo, hi, out=out)
        hinge = np.flatnonzero(~np.isnan(self.knots))
        if hinge.size:
            out[:, hinge] = np.maximum(out[:, hinge] - self.knots[hinge], 0.0)
        return out

    def __call__(self, E: np.ndarray) -> np.ndarray:
        """(n, P) basis values of the context rows E (n, s)."""
        out = self.raw(np.asarray(E, dtype=np.float64))
        out -= self.means
        return out

    @property
    def size(self) -> int:
        return len(self.names)


def outside_range(E: np.ndarray, ranges: np.ndarray) -> dict[str, np.ndarray]:
    """How far the context rows E (n, s) lie outside the ranges (s, 2) [lo, hi]: per variable
    the fraction of rows below lo and above hi, and the largest distance beyond the range in
    units of its width (0 when every row is inside; a constant range counts distances as they are)."""
    E = np.asarray(E, dtype=np.float64)
    lo, hi = ranges[:, 0], ranges[:, 1]
    width = np.where(hi > lo, hi - lo, 1.0)
    beyond = np.maximum(np.maximum(lo - E, E - hi), 0.0) / width
    n = max(len(E), 1)
    return {"below": (E < lo).sum(axis=0) / n, "above": (E > hi).sum(axis=0) / n,
            "max_beyond": beyond.max(axis=0) if len(E) else np.zeros(len(lo))}


class ROPAPlus(ParamsMixin):
    """Context-dependent fusion weights learned from labels (see the module docstring).

    Parameters
    ----------
    alpha : weight of the modality and sensor norms on w_0 (and of the first, context-free fit).
    gamma : weight of the (modality, basis) and (sensor, basis) norms of the context terms.
    tol, max_iter, eps, verbose : as ``ROPA`` (the solver and its progress are ROPA's).
    """

    param_rules = {"alpha": NONNEGATIVE, "gamma": POSITIVE, "tol": NONNEGATIVE, "eps": NONNEGATIVE,
                   "max_iter": COUNT}

    def __init__(self, alpha: float = 0.1, gamma: float = 0.1, tol: float = 1e-8, max_iter: int = 500,
                 eps: float = 1e-12, verbose: bool = False):
        self.alpha = alpha
        self.gamma = gamma
        self.tol = tol
        self.max_iter = max_iter
        self.eps = eps
        self.verbose = verbose

    # --- fit --------------------------------------------------------------------------------
    def fit(self, X, y, E, modalities, context_names=None, statistics=None) -> "ROPAPlus":
        """Learn w_0 and the context gains from X (n, d), y (n,), E (n, s).

        ``statistics``: a ``ropa.statistics.GramCache`` shared between fits on the same rows
        (ROPA's among them); X^T X is taken from it (computed there once). The model is
        bitwise the one fitted without it.
        """
        self.check_params()
        X, y, c, E, layout = training_data(X, y, E, modalities, context_required=True)
        d = X.shape[1]
        names = list(context_names) if context_names is not None else [f"e{p}" for p in range(E.shape[1])]
        if len(names) != E.shape[1]:
            raise ValueError(f"context_names: {len(names)} names for {E.shape[1]} context columns")
        start = time.perf_counter()
        Y, b = solver.label_residuals(y, c)
        R = Y - b
        gram = None
        if statistics is not None:
            gram = statistics.gram(X, progress=self.verbose)
            check_gram(gram, X)
        ws, _ = solver.data_statistics(X, R, None, layout, "primal", False, progress=self.verbose, A=gram)
        t_stats = time.perf_counter()
        with single_thread_if(d < SMALL_FIT_D):
            first = solver.solve_w(ws, layout, float(self.alpha), float(self.tol), int(self.max_iter), float(self.eps)).value
        t_first = time.perf_counter()
        problem = context_problem(X, E, R, ws, layout, names, first, progress=self.verbose)
        t_context = time.perf_counter()
        self.fit_problem(problem, b)
        end = time.perf_counter()
        # where the time goes: the X^T X pass (as ROPA's), the context-free fit, the pass for
        # the context terms, the solve of the expanded problem
        self.fit_time_ = {"statistics_s": t_stats - start, "first_fit_s": t_first - t_stats,
                          "context_pass_s": t_context - t_first, "expanded_solve_s": end - t_context,
                          "total_s": end - start}
        return self

    def fit_problem(self, problem: "ContextProblem", b: np.ndarray) -> "ROPAPlus":
        """Fit from the gamma-free part of a fit (``context_problem``) and the label means b of
        its rows: the penalized least squares on the expanded design at this model's alpha and
        gamma, the last step of ``fit``. A cross-validation solves every gamma of a fold from
        one problem this way."""
        self.check_params()
        pr = problem
        d = pr.ws.A.shape[0]
        # standardize every context column to unit RMS, then scale by alpha / gamma
        rms = np.sqrt(np.maximum(np.diag(pr.C) / pr.n, 0.0))
        t = np.divide(1.0, rms, out=np.zeros_like(rms), where=rms > 0) * (float(self.alpha) / float(self.gamma))
        A = np.empty((d + len(t), d + len(t)))
        A[:d, :d] = pr.ws.A
        A[:d, d:] = pr.B * t
        A[d:, :d] = A[:d, d:].T
        A[d:, d:] = pr.C * np.outer(t, t)
        dead = np.flatnonzero(t == 0) + d
        if dead.size:            # a context column that is zero on every row stays out of the solve
            A[dead, :] = 0.0
            A[:, dead] = 0.0
            A[dead, dead] = 1.0
        # split at d: the context groups' weights swing as gains shrink, X's barely move, so only
        # the thin context block is refactored at every iteration (solver.SchurPreconditioner)
        full = solver.WStatistics("primal", np.vstack([pr.ws.XtR, pr.ZtR * t[:, None]]), pr.ws.rtr, A=A, split=d)
        layout, basis = pr.layout, pr.basis
        with single_thread_if(d < SMALL_FIT_D):
            res = solver.solve_w(full, expanded_layout(layout, basis), float(self.alpha), float(self.tol),
                                 int(self.max_iter), float(self.eps), progress=self.verbose)
        coef = res.value[d:] * t[:, None]            # on the unscaled context columns
        m, P = layout.n_modalities, basis.size
        self.modalities_ = layout.as_list()
        self.sensors_ = list(layout.sensors)
        self.layout_ = layout
        self.n_classes_ = pr.ws.XtR.shape[1]
        self.n_features_in_ = d
        self.n_context_ = len(pr.names)
        self.context_names_ = list(pr.names)
        self.basis_ = basis
        self.W0_ = res.value[:d]
        self.U_ = pr.U
        self.centers_ = np.asarray(pr.centers, dtype=np.float64)
        self.gains_ = coef.reshape(P, m, -1)               # (P, m, c)
        self.b_ = np.asarray(b, dtype=np.float64)
        self.objective_ = np.asarray(res.objective)
        self.n_iter_ = res.n_iter
        self.solver_info_ = dict(res.info, n_iter=res.n_iter)
        self.meta_ = {}
        self._prepare_scoring()
        # rows of the training set whose gain the no-flip floor changes (0 when the fit never
        # turns a modality against its fused direction where it was trained)
        self.floored_share_ = self._floored_share(pr.basis_values)
        return self

    def _floored_share(self, Phi: np.ndarray) -> float:
        raw = Phi @ self._gain_plan
        return float(np.mean(np.any(self._floor_gains(raw) != raw, axis=1))) if len(Phi) else 0.0

    # --- scoring ------------------------------------------------------------------------------
    def _prepare_scoring(self) -> None:
        antisym = self.n_classes_ == 2 and np.array_equal(self.W0_[:, 0], -self.W0_[:, 1]) \
            and np.array_equal(self.gains_[..., 0], -self.gains_[..., 1])
        self._antisym = antisym
        cls = [1] if antisym else list(range(self.n_classes_))
        self._cls = cls
        m, P = self.layout_.n_modalities, self.basis_.size
        # [W_0 | u_j on block j]: the products of a small batch in one matrix product
        dense = np.zeros((self.n_features_in_, len(cls) + m))
        dense[:, : len(cls)] = self.W0_[:, cls]
        for j, sl in enumerate(self.layout_.slices()):
            dense[sl, len(cls) + j] = self.U_[sl]
        starts = self.layout_.starts.astype(np.int64)
        self._plans = {dt: (np.ascontiguousarray(self.W0_[:, cls[0]].astype(dt)), np.ascontiguousarray(self.U_.astype(dt)),
                            starts, np.ascontiguousarray(dense.astype(dt)))
                       for dt in (np.dtype(np.float32), np.dtype(np.float64))}
        self._gain_plan = self.gains_[:, :, cls].reshape(P, -1)       # (P, m k)
        # w_0^j . u_j per (modality, class): the gain that would zero modality j along u_j
        self._along = self.along_directions()[:, cls].reshape(-1)     # (m k,)
        self._centers = np.repeat(self.centers_, len(cls))            # (m k,) in the gains' order

    def along_directions(self) -> np.ndarray:
        """(m, c) w_0^j . u_j: each modality's context-free weight along its fused direction."""
        return np.add.reduceat(self.W0_ * self.U_[:, None], self.layout_.starts, axis=0)

    def _floor_gains(self, gain: np.ndarray) -> np.ndarray:
        """Gains (n, m k) floored so that w_0^j . u_j + g keeps the sign of w_0^j . u_j (no flip)."""
        a = self._along
        return np.where(a >= 0, np.maximum(gain, -a), np.minimum(gain, -a))

    def _projections(self, X) -> tuple[np.ndarray, np.ndarray]:
        """x^T w_0 per class (n, k) and x_j^T u_j per modality (n, m)."""
        w0, U, starts, dense = self._plans[X.dtype]
        k = len(self._cls)
        if X.shape[0] >= FUSED_ROWS and k == 1:
            t0, S = block_dots(X, w0, U, starts, self.layout_.n_modalities)
            return t0[:, None].astype(np.float64), S.astype(np.float64)
        with single_thread_if(X.size < (1 << 20)):
            P = X @ dense
        return P[:, :k].astype(np.float64), P[:, k:].astype(np.float64)

    def decision_function(self, X, E) -> np.ndarray:
        """(n, c) scores x^T w(e) + b(e)."""
        self._require_fitted()
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"X: expected shape (n, {self.n_features_in_}), got {X.shape}")
        if X.dtype not in (np.float32, np.float64):
            X = X.astype(np.float64)
        E = check_E(E, X.shape[0], required=True, name="E", finite=False)
        if E.shape[1] != self.n_context_:
            raise ValueError(f"E: expected {self.n_context_} context column(s), got {E.shape[1]}")
        Phi = self.basis_(E)                                            # (n, P)
        t0, S = self._projections(np.ascontiguousarray(X))
        k = len(self._cls)
        # these thin products on one BLAS thread: BLAS's own threads would still be spinning
        # when the next batch's kernel starts on the same cores, costing it about half again
        with single_thread_if(True):
            gain = self._floor_gains(Phi @ self._gain_plan)             # (n, m k)
            out = t0 + np.einsum("njk,nj->nk", gain.reshape(len(X), -1, k), S) \
                - (gain * self._centers).reshape(len(X), -1, k).sum(axis=1)
        if self._antisym:
            full = np.empty((len(X), 2), dtype=X.dtype)
            full[:, 1] = out[:, 0] + self.b_[1]
            full[:, 0] = self.b_[0] - out[:, 0]
            return full
        return (out + self.b_).astype(X.dtype)

    def predict(self, X, E) -> np.ndarray:
        return np.argmax(self.decision_function(X, E), axis=1)

    # --- what the figures show --------------------------------------------------------------
    def modality_gains(self, E, label: int = 1) -> np.ndarray:
        """(n, m) g_j(e): how far modality j's weights move along u_j at e, the scored gain
        (sum_p phi_p(e) g_pj, floored so that the modality's weight along u_j keeps its sign)."""
        self._require_fitted()
        E = check_E(E, None, required=True, name="E")
        lab = self._label(label)
        raw = self.basis_(E) @ self.gains_[:, :, lab]
        a = self.along_directions()[:, lab]
        return np.where(a >= 0, np.maximum(raw, -a), np.minimum(raw, -a))

    def weights_at(self, E, label: int = 1) -> np.ndarray:
        """(n, d) the effective weights w(e) of class ``label`` at each context row: w_0 + g_j(e) u_j
        on modality block j (``layout_.slices()`` gives the blocks). For a few contexts: n x d."""
        g = self.modality_gains(E, label)
        out = np.repeat(self.W0_[:, self._label(label)][None], len(g), axis=0)
        for j, sl in enumerate(self.layout_.slices()):
            out[:, sl] += g[:, j:j + 1] * self.U_[sl]
        return out

    def modality_scores(self, X, E, label: int = 1) -> np.ndarray:
        """(n, m) x_j^T w(e)_j, each modality block's part of the class-``label`` score: the row
        sums plus ``bias_at(E, label)`` are ``decision_function(X, E)[:, label]`` (to rounding)."""
        self._require_fitted()
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"X: expected shape (n, {self.n_features_in_}), got {X.shape}")
        g = self.modality_gains(check_E(E, X.shape[0], required=True, name="E", finite=False), label)
        w0 = self.W0_[:, self._label(label)]
        out = np.empty((len(X), self.layout_.n_modalities))
        for j, sl in enumerate(self.layout_.slices()):
            out[:, j] = X[:, sl] @ w0[sl] + g[:, j] * (X[:, sl] @ self.U_[sl])
        return out

    def bias_at(self, E, label: int = 1) -> np.ndarray:
        """(n,) b(e) = b - sum_j g_j(e) mu_j, the intercept of class ``label`` at each context row,
        so that the score is x^T w(e) + b(e): a gain scales modality j's evidence about its
        training mean mu_j = mean x_j^T u_j, never the mean score itself."""
        g = self.modality_gains(E, label)
        return self.b_[self._label(label)] - g @ self.centers_

    def extrapolation(self, E) -> dict[str, dict[str, float]]:
        """Per context variable, how far the rows E lie outside the training range: the share
        below and above it and the largest distance beyond it in units of its width
        (``outside_range``). The model clips there; this says how often it has to."""
        self._require_fitted()
        E = check_E(E, None, required=True, name="E", finite=False)
        out = outside_range(E, self.basis_.ranges)
        return {name: {k: float(v[i]) for k, v in out.items()} for i, name in enumerate(self.context_names_)}

    def sensor_importance(self, E, label: int = 1) -> np.ndarray:
        """(n, l) per-sensor weight at each context row, columns aligned with ``sensors_``.

        u = w(e)_label = w_0 + sum_j g_j(e) u_j on block j; ||u[sensor k]||_2 normalized so
        each row sums to one (the same reading as ``ROPA.sensor_importance``).
        """
        g = self.modality_gains(E, label)                           # (n, m)
        w0 = self.W0_[:, self._label(label)]
        w0sq = self.layout_.modality_sq_norms(w0)                   # (m,)
        cross = np.add.reduceat(w0 * self.U_, self.layout_.starts)  # (m,) w_0^j . u_j
        usq = self.layout_.modality_sq_norms(self.U_)               # (m,) 1 or 0
        sq = w0sq[None] + 2 * g * cross[None] + g ** 2 * usq[None]  # (n, m)
        per_sensor = np.maximum(sq, 0.0) @ self.layout_.membership.T
        return row_shares(np.sqrt(per_sensor))

    def modality_importance(self, label: int = 1) -> np.ndarray:
        """(m,) ||w_0^j||_2 per modality, summing to one (Fig. 6)."""
        self._require_fitted()
        w0 = self.W0_[:, self._label(label)]
        return row_shares(np.sqrt(self.layout_.modality_sq_norms(w0))[None])[0]

    def context_calibration(self, label: int = 1) -> np.ndarray:
        """(m, s) how strongly each context variable moves each modality: the norm over that
        variable's basis functions of g_pj times the basis function's spread on the training
        rows (so variables of different ranges compare), all entries summing to one."""
        self._require_fitted()
        g = self.gains_[:, :, self._label(label)]                  # (P, m)
        spread = self.basis_.spread
        out = np.zeros((self.layout_.n_modalities, self.n_context_))
        for p, v in enumerate(self.basis_.variables):
            out[:, v] += (g[p] * spread[p]) ** 2
        out = np.sqrt(out)
        tot = out.sum()
        return out / tot if tot > 0 else out

    def modality_calibration(self) -> np.ndarray:
        """(m,) the share of each modality in ``context_calibration`` (Fig. 6)."""
        return self.context_calibration().sum(axis=1)

    def _label(self, label: int) -> int:
        return check_label(label, self.n_classes_)

    def _require_fitted(self) -> None:
        require_fitted(self, "W0_")

    # --- persistence --------------------------------------------------------------------------
    def save(self, path, extra_meta: dict | None = None):
        """Write the model as one .npz (arrays and JSON metadata, no pickle); returns its path."""
        self._require_fitted()
        meta = {
            "format": PLUS_FORMAT,
            "params": self.get_params(),
            "modalities": [list(m) for m in self.modalities_],
            "n_classes": int(self.n_classes_),
            "n_features": int(self.n_features_in_),
            "context_names": list(self.context_names_),
            "basis_names": list(self.basis_.names),
            "basis_variables": [int(v) for v in self.basis_.variables],
            "n_iter": int(self.n_iter_),
            "solver": dict(self.solver_info_),
            "floored_share": float(self.floored_share_),
            "extra": dict(extra_meta or {}),
        }
        arrays = {"W0": self.W0_, "U": self.U_, "gains": self.gains_, "b": self.b_,
                  "objective": self.objective_, "basis_knots": self.basis_.knots, "basis_means": self.basis_.means,
                  "basis_spread": self.basis_.spread, "context_range": self.basis_.ranges, "centers": self.centers_}
        return save_arrays(path, arrays, meta)

    @classmethod
    def load(cls, path) -> "ROPAPlus":
        arrays, meta, target = load_arrays(path, PLUS_FORMAT, PLUS_ARRAYS)
        try:
            layout = GroupLayout.from_modalities([tuple(m) for m in meta["modalities"]], int(meta["n_features"]))
            model = cls(**meta["params"])
            names = [str(v) for v in meta["context_names"]]
            basis = ContextBasis(meta["basis_names"], arrays["basis_knots"], arrays["basis_means"],
                                 [int(v) for v in meta["basis_variables"]], arrays["basis_spread"], arrays["context_range"])
            c = int(meta["n_classes"])
        except (KeyError, TypeError, ValueError) as exc:
            raise BadFile(f"inconsistent model metadata ({exc})", path=target) from None
        d, m, P = layout.d, layout.n_modalities, basis.size
        expect = {"W0": (d, c), "U": (d,), "gains": (P, m, c), "b": (c,), "centers": (m,),
                  "basis_knots": (P,), "basis_means": (P,), "basis_spread": (P,), "context_range": (len(names), 2)}
        for name, shape in expect.items():
            if arrays[name].shape != shape:
                raise BadFile(f"array {name} has shape {arrays[name].shape}, the metadata says {shape}", path=target)
        if any(not 0 <= v < len(names) for v in basis.variables):
            raise BadFile("basis refers to a context variable the model does not have", path=target)
        model.modalities_, model.sensors_, model.layout_ = layout.as_list(), list(layout.sensors), layout
        model.n_classes_, model.n_features_in_, model.n_context_ = c, d, len(names)
        model.context_names_, model.basis_ = names, basis
        model.W0_, model.U_, model.gains_ = arrays["W0"], arrays["U"], arrays["gains"]
        model.b_, model.objective_, model.centers_ = arrays["b"], arrays["objective"], arrays["centers"]
        model.n_iter_ = int(meta["n_iter"])
        model.solver_info_ = dict(meta.get("solver", {}))
        model.meta_ = dict(meta.get("extra", {}))
        model.floored_share_ = float(meta.get("floored_share", 0.0))
        model._prepare_scoring()
        return model


# 2: the basis clips each variable to its training range (context_range), gains scale the centred
# evidence x_j^T u_j - mu_j (centers), no context intercepts
PLUS_FORMAT = "ropa-plus-model/2"
PLUS_ARRAYS = ("W0", "U", "gains", "b", "objective", "basis_knots", "basis_means", "basis_spread", "context_range",
               "centers")


# --- the pieces of the fit ----------------------------------------------------------------------
@dataclass
class ContextProblem:
    """What every gamma's solve needs: X's statistics, the directions, the basis, the context terms."""

    ws: solver.WStatistics          # X^T X, X^T R, ||r||^2 of the training rows
    layout: GroupLayout
    names: list
    U: np.ndarray                   # (d,) unit fused direction per modality block
    basis: "ContextBasis"
    B: np.ndarray                   # (d, K) X^T Z
    C: np.ndarray                   # (K, K) Z^T Z
    ZtR: np.ndarray                 # (K, c) Z^T R
    n: int                          # training rows
    basis_values: np.ndarray        # (n, P) phi of the training rows (P small: to check the no-flip floor)
    centers: np.ndarray             # (m,) training mean of x_j^T u_j


def context_problem(X, E, R, ws, layout, names, first, rows=None, progress: solver.Progress | None = None) -> ContextProblem:
    """The gamma-free part of a ROPA+ fit on ``rows`` of X (all by default): the directions u_j
    of the context-free fit ``first``, the basis fitted on those rows' context, the second pass."""
    U = fused_directions(first, layout)
    Et = E if rows is None else E[rows]
    basis = ContextBasis.fit(Et, names)
    B, C, ZtR, centers = context_statistics(X, E, R, U, layout, basis, rows=rows, progress=progress)
    return ContextProblem(ws, layout, list(names), U, basis, B, C, ZtR, len(Et), basis(Et), centers)


def fused_directions(W: np.ndarray, layout: GroupLayout) -> np.ndarray:
    """(d,) per modality block, the unit direction of W's columns there (its top left singular
    vector, signed to agree with the last class); zero where W's block is zero."""
    U = np.zeros(W.shape[0])
    for sl in layout.slices():
        block = W[sl]
        if not np.any(block):
            continue
        u = np.linalg.svd(block, full_matrices=False)[0][:, 0]
        if u @ block[:, -1] < 0:
            u = -u
        U[sl] = u / np.linalg.norm(u)
    return U


def expanded_layout(layout: GroupLayout, basis: ContextBasis) -> GroupLayout:
    """The groups of the expanded design: X's modalities, then one single-column group per
    (basis function, modality) in a sensor group per (basis function, sensor)."""
    mods = layout.as_list()
    for name in basis.names:
        mods += [(f"{mod}@{name}", f"{sensor}@{name}", 1) for mod, sensor, _ in layout.as_list()]
    return GroupLayout.from_modalities(mods)


def context_design(Xc: np.ndarray, Phi: np.ndarray, U: np.ndarray, layout: GroupLayout,
                   centers: np.ndarray | None = None) -> np.ndarray:
    """The context columns of some rows: phi_p(e) (x_j^T u_j - mu_j) for p, j (p-major), mu_j
    the training mean of x_j^T u_j (``centers``; none: uncentred)."""
    S = np.column_stack([Xc[:, sl] @ U[sl] for sl in layout.slices()])           # (k, m)
    if centers is not None:
        S = S - centers
    return (Phi[:, :, None] * S[:, None, :]).reshape(len(Xc), -1)                  # (k, P m)


def context_statistics(X, E, R, U, layout: GroupLayout, basis: ContextBasis, rows=None,
                       chunk_rows: int = solver.CHUNK_ROWS, progress: solver.Progress | None = None):
    """X^T Z (d, K), Z^T Z (K, K), Z^T R (K, c) of the centred context design Z and the centres
    mu (m,), one pass over X (over ``rows`` of it when given).

    The pass forms the statistics of the uncentred columns [phi_p S_j, phi_p] and the sums of
    S_j; centring is then the linear map Z = [phi_p S_j, phi_p] T with T's phi_p rows -mu_j."""
    d, m, P = X.shape[1], layout.n_modalities, basis.size
    K = P * (m + 1)
    B, C, ZtR = np.zeros((d, K)), np.zeros((K, K)), np.zeros((K, R.shape[1]))
    Ssum = np.zeros(m)
    index = np.arange(X.shape[0]) if rows is None else np.asarray(rows)
    for a in solver.with_progress(range(0, len(index), chunk_rows), progress, "context terms"):
        at = index[a:a + chunk_rows]
        contiguous = len(at) and at[-1] - at[0] == len(at) - 1
        Xc = np.asarray(X[at[0]:at[-1] + 1] if contiguous else X[at], dtype=np.float64)
        Phi = basis(E[at])
        S = np.column_stack([Xc[:, sl] @ U[sl] for sl in layout.slices()])
        Ssum += S.sum(axis=0)
        Z = np.concatenate([(Phi[:, :, None] * S[:, None, :]).reshape(len(Xc), -1), Phi], axis=1)
        B += Xc.T @ Z
        C += Z.T @ Z
        ZtR += Z.T @ R[at]
    centers = Ssum / max(len(index), 1)
    T = np.zeros((K, P * m))
    T[: P * m] = np.eye(P * m)
    for q in range(P):
        T[P * m + q, q * m:(q + 1) * m] = -centers
    return B @ T, T.T @ C @ T, T.T @ ZtR, centers
