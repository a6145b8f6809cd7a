"""The ROPA estimator: objective (4) fitted by Algorithm 1, decided by rule (5)."""

from __future__ import annotations

import time

import numpy as np

from ropa import solver
from ropa.checks import check_E, check_gram, check_label, require_fitted, training_data
from ropa.groups import row_shares
from ropa.io import load_model, save_model
from ropa.kernels import row_dots
from ropa.params import COUNT, NONNEGATIVE, POSITIVE, ParamsMixin
from ropa.threads import single_thread_if

SCORE_CHUNK_ROWS = 256     # rows per block when scoring: the block stays in L2 for every column
SMALL_FIT_D = 1024         # below this many features the solver's products run on one BLAS thread
SMALL_SCORE = 1 << 20      # below this many entries of X, scoring runs on one BLAS thread
FUSED_ROWS = 4096          # from this many rows, scoring reads X once in the compiled kernel


class ROPA(ParamsMixin):
    """Robot perceptual adaptation (Siva & Zhang): multisensory fusion with lux calibration.

    Parameters
    ----------
    alpha : weight of the modality and sensor norms R_M + R_S on W.
    beta : weight of the context norm R_C on V.
    tol : stop each part when its objective changes by less than ``tol`` relative.
    max_iter : iteration cap for each part.
    calibrate : learn V and use rule (5) with the calibration term; ``False`` gives the
        same model without it (objective (2), V = 0), as the paper's baselines decide.
    feature_scale : k in G = pinv(k x) = x / (k ||x||^2), the representativeness the V
        problem regresses on the context. The paper does not state its feature scale;
        1.0 is the paper as written on the features as given. W, its problem and its
        objective do not depend on it; V scales as 1 / k (exactly so at beta = 0), so a
        smaller k makes the calibration (1 + V^T e) stronger.
    eps : group norms are floored at ``eps`` times the largest initial group norm.
    solver : "auto" (dual when n < d, else primal), "primal" or "dual".
    verbose : a progress wrapper ``verbose(items, label, total)`` the data pass and the
        iterations go through (``ropa.solver.Progress``; peac's is ``peac.progress.track``);
        False shows nothing.
    """

    def __init__(self, alpha: float = 0.1, beta: float = 0.1, tol: float = 1e-8, max_iter: int = 500,
                 calibrate: bool = True, eps: float = 1e-12, solver: str = "auto", verbose: bool = False,
                 feature_scale: float = 1.0):
        self.alpha = alpha
        self.beta = beta
        self.tol = tol
        self.max_iter = max_iter
        self.calibrate = calibrate
        self.eps = eps
        self.solver = solver
        self.verbose = verbose
        self.feature_scale = feature_scale

    param_rules = {"alpha": NONNEGATIVE, "beta": NONNEGATIVE, "tol": NONNEGATIVE, "eps": NONNEGATIVE,
                   "feature_scale": POSITIVE, "max_iter": COUNT, "solver": ("auto", "primal", "dual")}

    # --- fit ------------------------------------------------------------------------------
    def fit(self, X, y, E=None, modalities=None, statistics=None) -> "ROPA":
        """Learn W, b and (with ``calibrate``) V from X (n, d), labels y (n,) and context E (n, s).

        ``statistics``: a ``ropa.statistics.GramCache`` shared between fits on the same rows;
        the primal form takes X^T X from it (computed there once), the dual form needs none.
        The model is bitwise the one fitted without it.
        """
        self.check_params()
        X, y, c, E, layout = training_data(X, y, E, modalities, context_required=self.calibrate)
        if self.calibrate:
            flat = [p for p in range(E.shape[1]) if np.ptp(E[:, p]) == 0]
            if flat:
                raise ValueError(f"E: context column(s) {flat} are constant; calibration needs a varying context")
        return self._fit(X, y, c, E, layout, statistics)

    def _fit(self, X, y, c, E, layout, statistics=None) -> "ROPA":
        n, d = X.shape
        start = time.perf_counter()
        Y, b = solver.label_residuals(y, c)
        form = self.solver if self.solver != "auto" else ("dual" if n < d else "primal")
        gram = None
        if statistics is not None and form == "primal":
            gram = statistics.gram(X, progress=self.verbose)
            check_gram(gram, X)
        ws, vs = solver.data_statistics(X, Y - b, E, layout, form, self.calibrate, progress=self.verbose, A=gram)
        if vs is not None:
            vs = solver.scale_context(vs, float(self.feature_scale))
        t_stats = time.perf_counter() - start
        # the data pass is large products on every core; the iterations work on d x d (or
        # n x n) matrices, which for small d are faster on one BLAS thread
        with single_thread_if(d < SMALL_FIT_D):
            wres = solver.solve_w(ws, layout, float(self.alpha), float(self.tol), int(self.max_iter),
                                  float(self.eps), progress=self.verbose)
        t_w = time.perf_counter() - start - t_stats
        s = 0 if E is None else E.shape[1]
        if self.calibrate:
            with single_thread_if(d < SMALL_FIT_D):
                vres = solver.solve_v(vs, float(self.beta), float(self.tol), int(self.max_iter), float(self.eps),
                                      progress=self.verbose)
            V, obj_v, n_iter_v = vres.value, np.asarray(vres.objective), vres.n_iter
        else:
            V, obj_v, n_iter_v = np.zeros((s, d)), np.zeros(0), 0

        self.modalities_ = layout.as_list()
        self.sensors_ = list(layout.sensors)
        self.layout_ = layout
        self.n_classes_ = c
        self.n_features_in_ = d
        self.n_context_ = s
        self.W_ = wres.value
        self.b_ = b
        self.V_ = V
        self.objective_W_ = np.asarray(wres.objective)
        self.objective_V_ = obj_v
        self.n_iter_W_ = wres.n_iter
        self.n_iter_V_ = n_iter_v
        self.n_iter_ = max(wres.n_iter, n_iter_v)
        self.objective_ = _total_objective(self.objective_W_, self.objective_V_, self.n_iter_)
        self.solver_info_ = dict(wres.info, n_iter_W=wres.n_iter, n_iter_V=n_iter_v)
        self.fit_time_ = {"statistics_s": t_stats, "W_s": t_w, "total_s": time.perf_counter() - start}
        self.meta_ = {}
        self._prepare_scoring()
        return self

    # --- rule (5) -----------------------------------------------------------------------
    def decision_function(self, X, E=None) -> np.ndarray:
        """(n, c) scores by rule (5): x^T ((1 + V^T e) * w_i) + b_i.

        Computed in X's precision (float32 features give float32 scores). Inputs are
        checked for shape only; NaN features give NaN scores.
        """
        self._require_fitted()
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != self.n_features_in_:
            raise ValueError(f"X: expected shape (n, {self.n_features_in_}), got {X.shape}")
        if X.dtype not in (np.float32, np.float64):
            X = X.astype(np.float64)
        calibrated = self.calibrate and self.n_context_ > 0
        if calibrated:
            E = check_E(E, X.shape[0], required=True, name="E", finite=False)
            if E.shape[1] != self.n_context_:
                raise ValueError(f"E: expected {self.n_context_} context column(s), got {E.shape[1]}")
        with single_thread_if(X.size < SMALL_SCORE):
            return self._scores(X, E, calibrated)

    def _scores(self, X, E, calibrated: bool) -> np.ndarray:
        W, b, VW, antisym = self._plans[X.dtype]
        n = X.shape[0]
        Wm = W.reshape(len(W), -1)                                   # (d, k)
        k = Wm.shape[1]
        if calibrated:
            E = E.astype(X.dtype, copy=False)
            if n and (E == E[0]).all():
                # one context, e.g. one frame: fold the calibration into the weights once
                scale = 1 + E[0] @ self._Vt[X.dtype]
                W, calibrated = W * (scale if W.ndim == 1 else scale[:, None]), False
        if not calibrated:
            if n >= FUSED_ROWS and W.ndim == 2:
                return _finish(row_dots(X, W), b, antisym)
            return _finish(X @ W, b, antisym)
        # (5) per row: x^T w_i + sum_p e_p x^T (V_p * w_i), i.e. X against [W, V_1 * W, ...]
        M = np.concatenate([Wm, VW], axis=1)                         # (d, k (1 + s))
        if n >= FUSED_ROWS:
            out = _combine(row_dots(X, M), E, k)
        else:
            out = np.empty((n, k), dtype=X.dtype)
            for a0 in range(0, n, SCORE_CHUNK_ROWS):
                rows = slice(a0, a0 + SCORE_CHUNK_ROWS)
                out[rows] = _combine(X[rows] @ M, E[rows], k)         # the block stays in cache for every column
        return _finish(out[:, 0] if W.ndim == 1 else out, b, antisym)

    def predict(self, X, E=None) -> np.ndarray:
        """The class of largest score by rule (5)."""
        return np.argmax(self.decision_function(X, E), axis=1)

    def _prepare_scoring(self) -> None:
        # With w_0 = -w_1 (two one-hot classes) only the class-1 column is scored.
        antisym = self.n_classes_ == 2 and np.array_equal(self.W_[:, 0], -self.W_[:, 1])
        self._plans, self._Vt = {}, {}
        for dt in (np.dtype(np.float32), np.dtype(np.float64)):
            W = (self.W_[:, 1] if antisym else self.W_).astype(dt)
            Wm = W.reshape(len(W), -1)
            VW = np.concatenate([self.V_[p][:, None] * Wm for p in range(self.V_.shape[0])], axis=1) \
                if self.V_.shape[0] else np.zeros((len(W), 0), dt)
            self._plans[dt] = (np.ascontiguousarray(W), self.b_.astype(dt), np.ascontiguousarray(VW.astype(dt)), antisym)
            self._Vt[dt] = self.V_.astype(dt)

    # --- what the figures show ---------------------------------------------------------
    def sensor_importance(self, E, label: int = 1) -> np.ndarray:
        """(n, l) per-sensor weight along a run (Fig. 3-5), columns aligned with ``sensors_``.

        For context e: u = (1 + V^T e) * w_label, then ||u[sensor k]||_2, normalized so each
        row sums to one. Computed in closed form per sensor (s x s quadratics), without
        forming u for every row.
        """
        self._require_fitted()
        E = check_E(E, None, required=True, name="E")
        s = self.V_.shape[0]
        if E.shape[1] != s and not (s == 0 or not self.calibrate):
            raise ValueError(f"E: expected {s} context column(s), got {E.shape[1]}")
        w2 = self.W_[:, self._label(label)] ** 2
        out = np.empty((E.shape[0], self.layout_.n_sensors))
        for k in range(self.layout_.n_sensors):
            cols = self.layout_.sensor_columns(k)
            sq = np.full(E.shape[0], w2[cols].sum())
            if self.calibrate and s:
                Vk = self.V_[:, cols]
                lin = Vk @ w2[cols]                      # (s,)
                quad = (Vk * w2[cols]) @ Vk.T            # (s, s)
                sq = sq + 2 * E @ lin + np.einsum("np,pq,nq->n", E, quad, E)
            out[:, k] = np.sqrt(np.maximum(sq, 0.0))
        return row_shares(out)

    def calibration_factors(self, E) -> np.ndarray:
        """(n, d) the factor (1 + V^T e) by which rule (5) multiplies each feature weight, per context row.

        All ones without calibration.
        """
        self._require_fitted()
        E = check_E(E, None, required=True, name="E")
        if not self.calibrate or self.V_.shape[0] == 0:
            return np.ones((E.shape[0], self.n_features_in_))
        if E.shape[1] != self.V_.shape[0]:
            raise ValueError(f"E: expected {self.V_.shape[0]} context column(s), got {E.shape[1]}")
        return 1.0 + E @ self.V_

    def modality_importance(self, label: int = 1) -> np.ndarray:
        """(m,) ||w_label^j||_2 per modality, summing to one, aligned with ``modalities_`` (Fig. 6)."""
        self._require_fitted()
        return row_shares(np.sqrt(self.layout_.modality_sq_norms(self.W_[:, self._label(label)]))[None])[0]

    def modality_calibration(self) -> np.ndarray:
        """(m,) ||V[:, cols_j]||_F per modality, summing to one, aligned with ``modalities_`` (Fig. 6).

        All zeros when there is no calibration (``calibrate=False`` or V driven to zero).
        """
        self._require_fitted()
        if self.V_.shape[0] == 0:
            return np.zeros(self.layout_.n_modalities)
        sq = self.layout_.modality_sq_norms(self.V_.T).sum(axis=1)
        return row_shares(np.sqrt(sq)[None])[0]

    def _label(self, label: int) -> int:
        return check_label(label, self.n_classes_)

    # --- persistence --------------------------------------------------------------------
    def save(self, path, extra_meta: dict | None = None):
        """Write the model as one .npz (numpy arrays and JSON metadata, no pickle) to a path
        (``.npz`` added when missing; returns it) or an open binary file (returns None)."""
        self._require_fitted()
        return save_model(self, path, extra_meta)

    @classmethod
    def load(cls, path) -> "ROPA":
        """Read a model written by ``save``; its ``extra_meta`` comes back as ``meta_``. A bad file
        is a ValueError (a missing one FileNotFoundError) whose message starts with its path."""
        return load_model(cls, path)

    def _require_fitted(self) -> None:
        require_fitted(self, "W_")


# --- scoring ------------------------------------------------------------------------------
def _combine(P: np.ndarray, E: np.ndarray, k: int) -> np.ndarray:
    """Scores from the products P = X [W, V_1 * W, ...]: P_0 + sum_p e_p P_p, (n, k)."""
    S = P[:, :k].copy()
    for p in range(E.shape[1]):
        S += E[:, p:p + 1] * P[:, k * (p + 1):k * (p + 2)]
    return S


def _total_objective(obj_w: np.ndarray, obj_v: np.ndarray, n_iter: int) -> np.ndarray:
    """(4) = F + J at every iteration; a part that stopped earlier keeps its last value."""
    def padded(a):
        if a.size == 0:
            return np.zeros(n_iter + 1)
        return np.concatenate([a, np.full(n_iter + 1 - a.size, a[-1])])
    return padded(obj_w) + padded(obj_v)


def _finish(S: np.ndarray, b: np.ndarray, antisym: bool) -> np.ndarray:
    if antisym:
        # class 1 from its column; class 0 from w_0 = -w_1
        out = np.empty((S.shape[0], 2), dtype=S.dtype)
        np.subtract(b[0], S, out=out[:, 0])
        np.add(S, b[1], out=out[:, 1])
        return out
    return S + b
