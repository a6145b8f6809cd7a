"""Algorithm 1 of the paper: iteratively reweighted least squares for objective (4).

Objective (4) is the sum of two independent convex problems,

    F(W) = ||Y - (X W + 1 b^T)||_F^2 + alpha (R_M(W) + R_S(W))      (the W part)
    J(V) = ||G - E V||_F^2 + beta R_C(V)                              (the V part)

so each is solved on its own by the majorize-minimize steps of Algorithm 1 (steps
numbered as in the paper). Shapes follow the code convention: X (n, d), Y (n, c),
E (n, s), W (d, c), V (s, d), G (n, d).

How it stays fast (n = 128,000, d = 5,308 in Scenario I):
- one pass over X (in float64 chunks, so float32 input is never copied whole) forms
  X^T X, X^T (Y - 1 b^T) and, for step 1, E^T G and ||G||_F^2; G itself is never stored;
- D^i + D_hat^i is diagonal and constant on each modality block: m scalars per class;
- with two one-hot classes, y_0 - b_0 = -(y_1 - b_1), so w_0 = -w_1 at every step and
  one solve serves both classes;
- primal form (n >= d): each step-7 solve is conjugate gradients warm-started at the
  previous w_i and preconditioned by a Cholesky factor of X^T X + diag(d_ref). The factor
  is renewed only when D has drifted from d_ref by more than a bounded ratio (which bounds
  the preconditioned condition number, so CG needs few steps) or CG still slows down.
  CG stops once its surrogate gap r^T P^-1 r is a small fraction of tol |F|: solving
  step 7 more exactly than the outer stop can see is wasted work. Warm-started CG can only
  lower the quadratic surrogate, so the objective still never rises (Theorem 1) even
  though the solve is iterative;
- dual form (n < d): Woodbury, w_i = D^-1 X^T (I + X D^-1 X^T)^-1 (y_i - b_i), where
  X D^-1 X^T = sum_j X_j X_j^T / lambda_j is one weighted sum of the m per-modality Gram
  matrices formed once (stacked (m, n, n)), then one n x n Cholesky in place;
- the iterations run on one BLAS thread: their factorizations and matrix-vector products
  are too small to gain from a second thread and lose badly to one on a busy machine;
- the step-2 solution does not depend on alpha, so `solve_w_path` fits a grid of alphas
  from one set of statistics and one step-2 factorization;
- the V part needs only s x s solves on E^T E and E^T G (s x d).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
import scipy.linalg as sla

from ropa.groups import GroupLayout
from ropa.threads import single_thread_if

CHUNK_ROWS = 4096          # rows per float64 chunk of the data pass (about 170 MB at d = 5,308)
CG_RTOL = 1e-11            # step-7 CG stops at ||residual|| <= CG_RTOL ||rhs|| ...
CG_GAP = 1e-3              # ... or at surrogate gap r^T P^-1 r <= CG_GAP * tol * |F|
CG_MAXITER = 200
REFACTOR_CG_ITERS = 30     # refactor the preconditioner when CG needs more steps than this
REFACTOR_SPREAD = 16.0     # refactor up front when D / d_ref spans more than this ratio (CG ~ sqrt of it)

# The caller's progress display: progress(items, label, total) yields the same items (peac
# passes peac.progress.track). ropa draws nothing itself, so it needs no display library.
Progress = Callable[[Iterable, str, int], Iterable]


def with_progress(items: range, progress: Progress | None, label: str) -> Iterable:
    """``items`` through the ``progress`` wrapper when one is given (anything not callable: none)."""
    return progress(items, label, len(items)) if callable(progress) else items


# --------------------------------------------------------------------------------------
# data statistics (one pass over X)
# --------------------------------------------------------------------------------------
def representativeness(X: np.ndarray, feature_scale: float = 1.0) -> np.ndarray:
    """Step 1: G, row i = pinv(k x_i) = x_i / (k ||x_i||^2), k = ``feature_scale``; a zero row stays zero.

    The paper's x_i^T (x_i x_i^T)^-1 is singular as written; the Moore-Penrose inverse of
    the vector x_i is what satisfies g^i x_i = 1 (at k = 1).
    """
    X = np.asarray(X, dtype=np.float64)
    sq = np.einsum("ij,ij->i", X, X)
    inv = np.divide(1.0, sq, out=np.zeros_like(sq), where=sq > 0)
    return X * (inv / float(feature_scale))[:, None]


def label_residuals(y: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """One-hot Y (n, c) and b = Y^T 1_n / n, the label means (fixed, as in (1))."""
    Y = np.zeros((len(y), n_classes))
    Y[np.arange(len(y)), y] = 1.0
    b = Y.mean(axis=0)
    return Y, b


@dataclass
class WStatistics:
    """What the W part needs of the data; formed once."""

    form: str                      # "primal" (X^T X) or "dual" (per-modality X_j X_j^T)
    XtR: np.ndarray                # (d, c) X^T (Y - 1 b^T)
    rtr: np.ndarray                # (c,) ||y_i - b_i||^2
    A: np.ndarray | None = None    # (d, d) X^T X, primal
    K: np.ndarray | None = None    # (m, n, n) X_j X_j^T stacked, dual
    X: np.ndarray | None = None    # (n, d) float64 X, dual (for X^T beta and residuals)
    R: np.ndarray | None = None    # (n, c) Y - 1 b^T, dual
    # primal: the columns from ``split`` on are a thin block whose group weights move by large
    # factors between iterations (ROPA+'s context terms); the preconditioner then factors the
    # columns before it alone and the thin block through its Schur complement (SchurPreconditioner)
    split: int | None = None


@dataclass
class VStatistics:
    """What the V part needs of the data; G is never stored."""

    EtE: np.ndarray                # (s, s)
    EtG: np.ndarray                # (s, d)
    gsq: float                     # ||G||_F^2 = sum over nonzero rows of 1 / ||x_i||^2


def gram(X: np.ndarray, chunk_rows: int = CHUNK_ROWS, progress: Progress | None = None) -> np.ndarray:
    """X^T X accumulated in float64 over row chunks: the floor any exact solver pays."""
    A = np.zeros((X.shape[1], X.shape[1]))
    for Xc in _chunks(X, chunk_rows, progress, "X^T X"):
        A += Xc.T @ Xc
    return A


def data_statistics(X, R, E, layout: GroupLayout, form: str, calibrate: bool,
                    chunk_rows: int = CHUNK_ROWS, progress: Progress | None = None,
                    A: np.ndarray | None = None) -> tuple[WStatistics, VStatistics | None]:
    """One pass over X for everything both parts need (step 1 included).

    ``A``: X^T X already computed by ``gram(X)`` (``ropa.statistics.GramCache``), used by the
    primal form as is: the pass then skips its largest product, and the statistics are the
    same bits (``gram`` sums the same chunks in the same order)."""
    n, d = X.shape
    c = R.shape[1]
    XtR = np.zeros((d, c))
    vs = None
    if calibrate:
        s = E.shape[1]
        vs = VStatistics(EtE=E.T @ E, EtG=np.zeros((s, d)), gsq=0.0)
    if form == "dual":
        X64 = np.asarray(X, dtype=np.float64)
        XtR = X64.T @ R
        K = np.empty((layout.n_modalities, n, n))
        for j, sl in enumerate(layout.slices()):
            Xj = np.ascontiguousarray(X64[:, sl])
            np.matmul(Xj, Xj.T, out=K[j])              # a symmetric rank-k product (syrk)
        if calibrate:
            vs.EtG, vs.gsq = _context_statistics(X64, E)
        ws = WStatistics("dual", XtR, np.einsum("ij,ij->j", R, R), K=K, X=X64, R=R)
        return ws, vs
    given = A is not None
    if given and (A.shape != (d, d) or A.dtype != np.float64):
        raise ValueError(f"A: expected X^T X of shape ({d}, {d}) in float64 from gram(X), got {A.shape} {A.dtype}")
    A = A if given else np.zeros((d, d))
    for i, Xc in enumerate(_chunks(X, chunk_rows, progress, "X^T R" if given else "X^T X")):
        rows = slice(i * chunk_rows, i * chunk_rows + len(Xc))
        if not given:
            A += Xc.T @ Xc
        XtR += Xc.T @ R[rows]
        if calibrate:
            EtG, gsq = _context_statistics(Xc, E[rows])
            vs.EtG += EtG
            vs.gsq += gsq
    return WStatistics("primal", XtR, np.einsum("ij,ij->j", R, R), A=A), vs


def scale_context(vs: VStatistics, feature_scale: float) -> VStatistics:
    """The V statistics of G computed from ``feature_scale * X``: E^T G scales as 1 / k and
    ||G||_F^2 as 1 / k^2, so any scale is had from the statistics at k = 1 without a pass over X."""
    k = float(feature_scale)
    if k == 1.0:
        return vs
    return VStatistics(EtE=vs.EtE, EtG=vs.EtG / k, gsq=vs.gsq / (k * k))


def _context_statistics(X: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, float]:
    """E^T G and ||G||_F^2 without forming G (step 1): g_i = x_i / ||x_i||^2, so
    E^T G = (E / ||x||^2)^T X and ||g_i||^2 = 1 / ||x_i||^2 (zero rows contribute nothing)."""
    sq = np.einsum("ij,ij->i", X, X)
    inv = np.divide(1.0, sq, out=np.zeros_like(sq), where=sq > 0)
    # one BLAS thread: with a few context columns this product is a matrix-vector one, which
    # OpenBLAS splits along the rows it sums over when threaded, so its bits (and V's) would
    # depend on the thread count (peac train --jobs 1 fits in a threaded parent, --jobs 2 in
    # one-thread workers); on one thread it is memory-bound anyway
    with single_thread_if(True):
        return (E * inv[:, None]).T @ X, float(inv.sum())


def _chunks(X, chunk_rows, progress, label):
    for a in with_progress(range(0, X.shape[0], chunk_rows), progress, label):
        yield np.asarray(X[a:a + chunk_rows], dtype=np.float64)


# --------------------------------------------------------------------------------------
# objective (4), its two parts
# --------------------------------------------------------------------------------------
def group_penalty(W: np.ndarray, layout: GroupLayout) -> float:
    """R_M(W) + R_S(W): per class, the L2 norms of the modality blocks plus those of the sensors."""
    msq = layout.modality_sq_norms(W)
    return float(np.sqrt(msq).sum() + np.sqrt(layout.sensor_sq_norms(msq)).sum())


def context_penalty(V: np.ndarray) -> float:
    """R_C(V): the L2 norms of the rows of V (one per context variable)."""
    return float(np.sqrt(np.einsum("pj,pj->p", V, V)).sum())


def objective_w(W: np.ndarray, st: WStatistics, layout: GroupLayout, alpha: float) -> float:
    """F(W), the W part of (4): ||Y - X W - 1 b^T||_F^2 + alpha (R_M + R_S)."""
    if st.form == "dual":
        resid = st.R - st.X @ W
        fit = float(np.einsum("ij,ij->", resid, resid))
    else:
        # sum_i ||r_i||^2 - 2 w_i^T X^T r_i + w_i^T X^T X w_i, from the statistics alone
        fit = float(st.rtr.sum() - 2.0 * np.einsum("dc,dc->", W, st.XtR) + np.einsum("dc,dc->", W, st.A @ W))
    return fit + alpha * group_penalty(W, layout)


def objective_v(V: np.ndarray, st: VStatistics, beta: float) -> float:
    """J(V), the V part of (4): ||G - E V||_F^2 + beta R_C(V)."""
    fit = st.gsq - 2.0 * np.einsum("pd,pd->", V, st.EtG) + np.einsum("pd,pd->", V, st.EtE @ V)
    return float(fit) + beta * context_penalty(V)


# --------------------------------------------------------------------------------------
# Algorithm 1, step by step
# --------------------------------------------------------------------------------------
def initialize_w(st: WStatistics, classes: list[int], state: "WSolveState | None" = None) -> np.ndarray:
    """Step 2 (W): the unregularized least squares solution of (1), min ||Y - X W - 1 b^T||.

    Where X^T X (or X X^T in the dual form) is singular, the smallest ridge that lets
    Cholesky succeed gives the minimum-norm solution to working precision.
    """
    if st.form == "dual":
        factor = _cholesky_with_ridge(np.sum(st.K, axis=0))
        beta = sla.cho_solve(factor, st.R[:, classes], check_finite=False)
        cols = st.X.T @ beta
    else:
        factor = _cholesky_with_ridge(st.A)
        cols = sla.cho_solve(factor, st.XtR[:, classes], check_finite=False)
        if state is not None:
            # the first preconditioner of step 7, at d_ref = 0, for every class
            state.seed(factor, classes)
            state.n_factorizations += 1
    return _full_w(cols, classes, st.XtR.shape[1])


def initialize_v(st: VStatistics) -> np.ndarray:
    """Step 2 (V): the least squares solution of (3), min ||G - E V||_F (minimum norm)."""
    return np.linalg.lstsq(st.EtE, st.EtG, rcond=None)[0]


def modality_weights(W: np.ndarray, layout: GroupLayout, eps: float) -> np.ndarray:
    """Step 4: D^i, diagonal, 1 / (2 ||w_i^j||_2) on modality j's columns, eq. (6).

    Returned as one value per modality and class, (m, c): D^i is never formed densely.
    """
    return 0.5 / np.maximum(np.sqrt(layout.modality_sq_norms(W)), eps)


def sensor_weights(W: np.ndarray, layout: GroupLayout, eps: float) -> np.ndarray:
    """Step 5: D_hat^i, diagonal, 1 / (2 ||w_i^k||_2) on sensor k's columns, eq. (6).

    Returned per modality (the value of the sensor holding it), (m, c).
    """
    ssq = layout.sensor_sq_norms(layout.modality_sq_norms(W))
    return (0.5 / np.maximum(np.sqrt(ssq), eps))[layout.sensor_index]


def context_weights(V: np.ndarray, eps: float) -> np.ndarray:
    """Step 6: D_tilde, s x s diagonal, 1 / (2 ||v^p||_2) for context variable p, eq. (8).

    The same for every feature column j, so all d columns share one s x s system.
    """
    return 0.5 / np.maximum(np.sqrt(np.einsum("pj,pj->p", V, V)), eps)


@dataclass
class WSolveState:
    """The preconditioners of the step-7 CG: Cholesky factors of X^T X + diag(d_ref).

    Every class starts from the factor of step 2 (d_ref = 0). A class's factor is renewed
    at its current D when D / d_ref spans more than REFACTOR_SPREAD (the preconditioned
    matrix then has condition number above it) or when CG needs more than
    REFACTOR_CG_ITERS steps.
    """

    factors: dict = field(default_factory=dict)     # class -> (Cholesky factor, lam_ref (m,))
    n_factorizations: int = 0
    n_cg: int = 0

    def seed(self, factor, classes) -> None:
        for i in classes:
            self.factors[i] = (factor, None)

    def copy(self) -> "WSolveState":
        """The same preconditioners (shared, never modified in place), fresh counters."""
        return WSolveState(dict(self.factors))


def update_w(W: np.ndarray, lam: np.ndarray, st: WStatistics, layout: GroupLayout,
             classes: list[int], state: WSolveState, gap: float = 0.0) -> np.ndarray:
    """Step 7, eq. (7): w_i = (X^T X + alpha D^i + alpha D_hat^i)^-1 X^T (y_i - b_i).

    ``lam`` (m, c) holds alpha (D^i + D_hat^i) per modality block; ``gap`` is the
    surrogate gap at which the primal CG may stop (0: solve to CG_RTOL).
    """
    cols = []
    for i in classes:
        if st.form == "dual":
            cols.append(_update_w_dual(lam[:, i], st, layout, i))
            state.n_factorizations += 1
        else:
            cols.append(_update_w_primal(W[:, i], lam[:, i], st, layout, i, state, gap))
    return _full_w(np.stack(cols, axis=1), classes, W.shape[1])


def _spread(lam_i: np.ndarray, lam_ref) -> float:
    """Bound on the condition number of (A + D_ref)^-1 (A + D) for block-constant D."""
    if lam_ref is None:
        return np.inf
    ratio = lam_i / lam_ref
    return float(max(1.0, ratio.max()) / min(1.0, ratio.min()))


def _refactor(st: WStatistics, dg: np.ndarray):
    M = st.A.copy()
    M[np.diag_indices_from(M)] += dg
    # M is symmetric, so its transpose is the Fortran-ordered array LAPACK factors in place
    return sla.cho_factor(M.T, lower=True, overwrite_a=True, check_finite=False)


def _update_w_primal(w0, lam_i, st, layout, i, state: WSolveState, gap: float) -> np.ndarray:
    dg = layout.expand(lam_i)
    # the groups whose weights a factor holds at its reference: all of them, or, split, the wide block's
    held = slice(None) if st.split is None else np.asarray(layout.starts) < st.split
    pre, lam_ref = state.factors.get(i, (None, None))
    if not callable(pre) or _spread(lam_i[held], lam_ref) > REFACTOR_SPREAD:
        pre, lam_ref = _preconditioner(st, dg), lam_i[held].copy()
        state.n_factorizations += 1
    elif st.split is not None:
        pre = pre.with_tail(dg)                   # the thin block at this iteration's weights
    state.factors[i] = (pre, lam_ref)
    w, it, done = _pcg(st.A, dg, st.XtR[:, i], w0, pre, gap=gap, maxiter=REFACTOR_CG_ITERS)
    state.n_cg += it
    if not done:
        # CG is slow at this D after all: refactor here and go on from w
        pre = _preconditioner(st, dg)
        state.factors[i] = (pre, lam_i[held].copy())
        state.n_factorizations += 1
        w, it, _ = _pcg(st.A, dg, st.XtR[:, i], w, pre, gap=gap)
        state.n_cg += it
    return w


def _preconditioner(st: WStatistics, dg: np.ndarray):
    """P^-1 at the diagonal ``dg``: the Cholesky factor of A + diag(dg), or, when the
    statistics are split, its ``SchurPreconditioner``."""
    if st.split is not None:
        return SchurPreconditioner(st.A, dg, st.split)
    factor = _refactor(st, dg)
    return lambda r: sla.cho_solve(factor, r, check_finite=False)


class SchurPreconditioner:
    """(A + diag(dg))^-1 applied by blocks, A = [[A_11, A_12], [A_21, A_22]] split at ``split``.

    The wide first block is factored at a reference diagonal (its group weights move
    little, so the factor lasts, as in the unsplit solver); the thin second block's
    diagonal is taken as it is at every iteration through the Schur complement
    S = A_22 + diag(dg_2) - A_21 (A_11 + diag(dg_1,ref))^-1 A_12, whose (q, q) factor costs
    next to nothing. P differs from the matrix only on the first block's diagonal, so the
    bound of REFACTOR_SPREAD on the preconditioned condition number holds as before.
    """

    def __init__(self, A: np.ndarray, dg: np.ndarray, split: int, parts=None):
        k = int(split)
        if parts is None:
            M = A[:k, :k].copy()
            M[np.diag_indices_from(M)] += dg[:k]
            L1 = sla.cho_factor(M.T, lower=True, overwrite_a=True, check_finite=False)
            K = sla.cho_solve(L1, A[:k, k:], check_finite=False)     # (k, q) A_11^-1 A_12
            S0 = A[k:, k:] - A[:k, k:].T @ K
            parts = (L1, K, 0.5 * (S0 + S0.T))
        self.split, self.parts = k, parts
        S = parts[2].copy()
        S[np.diag_indices_from(S)] += dg[k:]
        self.LS = _cholesky_with_ridge(S)

    def with_tail(self, dg: np.ndarray) -> "SchurPreconditioner":
        """The same first-block factor, the second block at ``dg`` (a new object: factors are shared, never changed)."""
        return SchurPreconditioner(None, dg, self.split, self.parts)

    def __call__(self, r: np.ndarray) -> np.ndarray:
        L1, K, _ = self.parts
        k = self.split
        y1 = sla.cho_solve(L1, r[:k], check_finite=False)
        x2 = sla.cho_solve(self.LS, r[k:] - K.T @ r[:k], check_finite=False)
        return np.concatenate([y1 - K @ x2, x2])


def _update_w_dual(lam_i, st, layout, i) -> np.ndarray:
    # Woodbury: (X^T X + D)^-1 X^T r = D^-1 X^T (I + X D^-1 X^T)^-1 r, D = diag(expand(lam_i)),
    # X D^-1 X^T = sum_j K_j / lambda_j: one pass over the stacked Grams, one Cholesky in place
    M = np.tensordot(1.0 / lam_i, st.K, axes=1)
    M[np.diag_indices_from(M)] += 1.0
    factor = sla.cho_factor(M.T, lower=True, overwrite_a=True, check_finite=False)
    beta = sla.cho_solve(factor, st.R[:, i], check_finite=False)
    return (st.X.T @ beta) / layout.expand(lam_i)


def update_v(d_tilde: np.ndarray, st: VStatistics, beta: float) -> np.ndarray:
    """Step 8, eq. (9): v_j = (E^T E + beta D_tilde)^-1 E^T g_j, all columns j at once."""
    M = st.EtE + np.diag(beta * d_tilde)
    return sla.cho_solve(sla.cho_factor(M, check_finite=False), st.EtG, check_finite=False)


# --------------------------------------------------------------------------------------
# the two loops
# --------------------------------------------------------------------------------------
@dataclass
class PartResult:
    value: np.ndarray              # W (d, c) or V (s, d)
    objective: list[float]         # at the initialisation, then after every iteration
    n_iter: int
    info: dict = field(default_factory=dict)


def solve_w(st: WStatistics, layout: GroupLayout, alpha: float, tol: float, max_iter: int,
            eps: float, progress: Progress | None = None) -> PartResult:
    """Algorithm 1 on the W part: steps 2, 4, 5, 7 until the relative change of F < tol."""
    with single_thread_if(True):
        return _iterate_w(st, layout, alpha, tol, max_iter, eps, _start_w(st), progress)


def solve_w_path(st: WStatistics, layout: GroupLayout, alphas, tol: float, max_iter: int,
                 eps: float, progress: Progress | None = None) -> dict:
    """``solve_w`` for each alpha of a grid from one set of statistics: alpha -> PartResult.

    Step 2 does not depend on alpha, so its solution and factorization are computed once;
    each alpha then iterates exactly as ``solve_w`` would (same start, same first
    preconditioner), so the results equal separate ``solve_w`` calls.
    """
    with single_thread_if(True):
        start = _start_w(st)
        return {a: _iterate_w(st, layout, float(a), tol, max_iter, eps, start, progress) for a in alphas}


def _start_w(st: WStatistics):
    classes = _independent_classes(st)
    state = WSolveState()
    W = initialize_w(st, classes, state)
    return classes, W, state


def _iterate_w(st, layout, alpha, tol, max_iter, eps, start, progress) -> PartResult:
    classes, W, state = start
    state = state.copy()
    n_fact0 = 1                                        # the step-2 factorization
    c = st.XtR.shape[1]
    floor = _floor(eps, np.sqrt(layout.modality_sq_norms(W)))
    obj = [objective_w(W, st, layout, alpha)]
    steps = _steps(max_iter if alpha > 0 else 0, progress, "W (Algorithm 1)")
    for _ in steps:
        lam = alpha * (modality_weights(W, layout, floor) + sensor_weights(W, layout, floor))
        W = update_w(W, lam, st, layout, classes, state, gap=CG_GAP * tol * abs(obj[-1]))
        obj.append(objective_w(W, st, layout, alpha))
        if _converged(obj, tol):
            break
    n_iter = len(obj) - 1
    info = {"form": st.form, "classes_solved": len(classes), "n_classes": c,
            "n_factorizations": n_fact0 + state.n_factorizations, "n_cg_iterations": state.n_cg}
    return PartResult(W, obj, n_iter, info)


def solve_v(st: VStatistics, beta: float, tol: float, max_iter: int, eps: float,
            progress: Progress | None = None) -> PartResult:
    """Algorithm 1 on the V part: steps 1 (in the statistics), 2, 6, 8 until the relative change of J < tol."""
    with single_thread_if(True):
        V = initialize_v(st)
        floor = _floor(eps, np.sqrt(np.einsum("pj,pj->p", V, V)))
        obj = [objective_v(V, st, beta)]
        for _ in _steps(max_iter if beta > 0 else 0, progress, "V (Algorithm 1)"):
            V = update_v(context_weights(V, floor), st, beta)
            obj.append(objective_v(V, st, beta))
            if _converged(obj, tol):
                break
    return PartResult(V, obj, len(obj) - 1)


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _independent_classes(st: WStatistics) -> list[int]:
    """Classes needing their own solve: with c = 2, y_0 - b_0 = -(y_1 - b_1) gives w_0 = -w_1."""
    return [1] if st.XtR.shape[1] == 2 else list(range(st.XtR.shape[1]))


def _full_w(cols: np.ndarray, classes: list[int], c: int) -> np.ndarray:
    if c == 2 and classes == [1]:
        return np.column_stack([-cols[:, 0], cols[:, 0]])
    return np.ascontiguousarray(cols)


def _pcg(A, dg, rhs, x0, precondition, rtol=CG_RTOL, gap=0.0, maxiter=CG_MAXITER) -> tuple[np.ndarray, int, bool]:
    """Preconditioned conjugate gradients on (A + diag(dg)) x = rhs, warm-started at x0;
    ``precondition(r)`` applies P^-1.

    Stops at ||r|| <= rtol ||rhs|| or at r^T P^-1 r <= gap: r^T M^-1 r is how far the
    surrogate of step 7 (in units of F) is above its minimum, and P approximates M.
    Every CG iterate from x0 lowers the quadratic 0.5 x^T M x - rhs^T x, so the
    majorization argument of Theorem 1 holds however early CG stops.
    """
    x = x0.copy()
    r = rhs - (A @ x + dg * x)
    stop = rtol * np.linalg.norm(rhs)
    z = precondition(r)
    rz = r @ z
    if np.linalg.norm(r) <= stop or rz <= gap:
        return x, 0, True
    p = z.copy()
    for k in range(1, maxiter + 1):
        q = A @ p + dg * p
        a = rz / (p @ q)
        x += a * p
        r -= a * q
        z = precondition(r)
        rz_new = r @ z
        if np.linalg.norm(r) <= stop or rz_new <= gap:
            return x, k, True
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, maxiter, False


def _cholesky_with_ridge(M: np.ndarray):
    scale = float(np.mean(np.diag(M))) or 1.0
    for ridge in (0.0, 1e-13, 1e-11, 1e-9, 1e-7):
        try:
            B = np.array(M, order="F")         # the layout LAPACK factors in place
            B[np.diag_indices_from(B)] += ridge * scale
            return sla.cho_factor(B, overwrite_a=True, check_finite=False)
        except np.linalg.LinAlgError:
            continue
    raise ValueError("X: the Gram matrix is numerically singular even with a ridge; check the features")


def _floor(eps: float, norms: np.ndarray) -> float:
    """The norm floor: eps relative to the largest initial group norm (never zero)."""
    top = float(np.max(norms)) if norms.size else 0.0
    return eps * top if top > 0 else eps


def _converged(obj: list[float], tol: float) -> bool:
    prev, cur = obj[-2], obj[-1]
    return abs(prev - cur) <= tol * max(abs(prev), np.finfo(float).tiny)


def _steps(max_iter, progress, label):
    return with_progress(range(max_iter), progress, label)
