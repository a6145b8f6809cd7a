"""SRAL (Han et al. 2017): shared representative appearance learning, a baseline.

Objective, with T = Y - 1 b^T the one-hot targets centred by the label means b (the
bias is fixed to b as in ROPA, so no intercept column is learned):

    L(W) = 0.5 ||X W - T||_F^2 + lambda_M sum_m ||W^m||_F + lambda_21 ||W||_{2,1}

W^m is modality m's block of rows (all classes), ||W||_{2,1} the sum of the row norms.
The solver is the reweighting the paper uses (a majorize-minimize scheme): with
D = lambda_M D_M + lambda_21 D_21, D_M = 1/||W^m||_F on block m's rows and
D_21 = 1/||w^j|| on row j, each step solves (X^T X + D) W = X^T T. L never rises.
With n >= d the step is that d x d system, X^T X formed once (float64, in row chunks
of the float32 X); with n < d it is the dual n x n system of
W = D^-1 X^T (X D^-1 X^T + I)^-1 T. Small systems are factorized every step; large ones
run conjugate gradients preconditioned by the Cholesky factor of an earlier step's
system (``ReweightedSystem``). With two classes one right-hand side serves both columns.
The method stops after 50 iterations (the paper's cap) or when L changes by less than
``tol`` relative. The score is the margin (x^T W + b)_person - (x^T W + b)_other; the
modality weights are ||W^m||_F, normalized.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from peac.baselines.base import ARRAYS_FILE, Method, MethodData, check_arrays
from peac.baselines.registry import register
from peac.progress import track
from peac.features import MODALITY_NAMES

EPS = 1e-10       # norm floor, so a group driven to zero does not divide by zero
CHUNK = 8192      # rows per float64 chunk when forming X^T X
DIRECT_MAX_SIZE = 1500  # systems up to this size are factorized every step
REFRESH_AFTER = 40     # CG iterations on one factor past which the next step factorizes afresh
CG_RTOL = 1e-10        # relative residual of a CG step
CG_MAX_ITER = 200      # an exact CG step that has not converged by then is solved directly
PARTIAL_CG_ITER = 10   # CG iterations of a primal step (partial steps still descend, see below)


def one_hot_centred(y: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    Y = np.zeros((len(y), n_classes))
    Y[np.arange(len(y)), y] = 1.0
    b = Y.mean(axis=0)
    return Y - b, b


def gram(X: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """X^T X and X^T T in float64, a chunk of rows at a time (X may be float32 and large)."""
    d = X.shape[1]
    G = np.zeros((d, d))
    XT = np.zeros((d, T.shape[1]))
    for s in range(0, X.shape[0], CHUNK):
        xc = np.asarray(X[s : s + CHUNK], dtype=np.float64)
        G += xc.T @ xc
        XT += xc.T @ T[s : s + CHUNK]
    return G, XT


def sral_objective(X, T, W, blocks, lam_m, lam_21) -> float:
    """L(W) evaluated directly (for tests and small problems)."""
    R = np.asarray(X, dtype=np.float64) @ W - T
    return float(0.5 * np.sum(R * R) + penalty(W, blocks, lam_m, lam_21))


def penalty(W, blocks, lam_m, lam_21) -> float:
    group = sum(np.linalg.norm(W[sl]) for sl in blocks)
    return float(lam_m * group + lam_21 * np.linalg.norm(W, axis=1).sum())


def reweight_diagonal(W, blocks, lam_m, lam_21) -> np.ndarray:
    """The diagonal of D = lambda_M D_M + lambda_21 D_21 at the current W."""
    dg = lam_21 / np.maximum(np.linalg.norm(W, axis=1), EPS)
    for sl in blocks:
        dg[sl] += lam_m / max(np.linalg.norm(W[sl]), EPS)
    return dg


def solve_sral(X, y, blocks, lam_m=0.1, lam_21=0.1, max_iter=50, tol=1e-8, n_classes=None, stats=None):
    """Minimize L(W); returns W (d, c), b (c,), the objective per iteration (from the start).

    ``stats``, when a dict, receives how the steps were solved (form, factorizations,
    conjugate-gradient iterations)."""
    c = int(n_classes or (int(np.max(y)) + 1))
    T, b = one_hot_centred(np.asarray(y, dtype=np.int64), c)
    n, d = X.shape
    tt = float(np.sum(T * T))
    system = PrimalSystem(X, T) if n >= d else DualSystem(X)
    # two classes: the centred targets are [t, -t], and so is every iterate, since the row
    # and block norms of [w, -w] are sqrt(2) times those of w and the reweighting reads
    # them from the full W: one right-hand side serves both columns
    rhs = system.rhs(T)[:, :1] if c == 2 else system.rhs(T)

    def full(U, dg):
        Wc = system.weights(U, dg)
        return np.hstack([Wc, -Wc]) if c == 2 else Wc

    # a tiny ridge makes the start well posed when X^T X (or X X^T) is singular
    dg = np.full(d, 1e-8 * max(system.mean_diag, 1e-300))
    U = system.solve_direct(dg, rhs)
    system.since_factor = REFRESH_AFTER + 1  # the ridge's factor preconditions the reweighted steps poorly
    W = full(U, dg)
    objective = [system.loss(W, T, tt) + penalty(W, blocks, lam_m, lam_21)]
    for _ in track(range(max_iter), "SRAL reweighting", enabled=system.size > DIRECT_MAX_SIZE, unit="steps"):
        dg = reweight_diagonal(W, blocks, lam_m, lam_21)
        U = system.step(dg, rhs, U)
        W = full(U, dg)
        objective.append(system.loss(W, T, tt) + penalty(W, blocks, lam_m, lam_21))
        if abs(objective[-2] - objective[-1]) <= tol * max(abs(objective[-2]), 1e-300):
            break
    if stats is not None:
        stats.update(form=system.form, factorizations=system.factorizations, cg_iterations=system.cg_iterations,
                     cg_per_step=system.per_step[1:])  # -1: a factorized step
    return W, b, objective


def pcg(matvec, precondition, B, U0, rtol: float = CG_RTOL, max_iter: int = CG_MAX_ITER, partial: bool = False):
    """Solve A U = B (A symmetric positive definite, given by ``matvec``) by preconditioned
    conjugate gradients, all columns at once, warm-started at ``U0``. Returns (U, iterations),
    U None when a column does not reach ``rtol`` relative residual (unless ``partial``: then
    the last iterate, which lowers the quadratic of A U = B below its value at ``U0``)."""
    U = U0.copy()
    R = B - matvec(U)
    Z = precondition(R)
    P = Z.copy()
    rz = np.sum(R * Z, axis=0)
    target = rtol * np.linalg.norm(B, axis=0)
    for it in range(max_iter):
        if np.all(np.linalg.norm(R, axis=0) <= target):
            return U, it
        AP = matvec(P)
        step = rz / np.maximum(np.sum(P * AP, axis=0), 1e-300)
        U += step * P
        R -= step * AP
        Z = precondition(R)
        rz_new = np.sum(R * Z, axis=0)
        P = Z + (rz_new / np.maximum(rz, 1e-300)) * P
        rz = rz_new
    return (U if partial or np.all(np.linalg.norm(R, axis=0) <= target) else None), max_iter


class ReweightedSystem:
    """The linear system of one reweighting step, A(D) U = B, and how it is solved.

    A step is solved exactly by a Cholesky factorization of A(D), or, on large systems, by
    conjugate gradients warm-started at the previous step's solution and preconditioned by
    the factor of an earlier step's A(D_ref). Once D settles, (A(D_ref))^-1 A(D) is well
    conditioned and CG needs few iterations, each a matrix-vector product and two
    triangular solves instead of a new factorization. Once
    the CG iterations run on one factor pass ``REFRESH_AFTER`` (about the cost of a
    factorization), the next step factorizes afresh: never much worse than factorizing
    every step, and far cheaper while D settles.

    In the primal form a step may stop CG early (``partial``, after ``PARTIAL_CG_ITER``
    iterations): warm-started at the previous W, CG lowers the step's quadratic
    Q(W | W_old) (the majorizer) at every iteration, so L(W) <= Q(W | W_old) <=
    Q(W_old | W_old) = L(W_old) still holds and L never rises. The dual form has no such
    guarantee (its unknowns are not W), so its steps are solved to ``CG_RTOL``."""

    form = ""
    size = 0
    partial = False

    def __init__(self):
        self.factor = None
        self.since_factor = 0
        self.factorizations = 0
        self.cg_iterations = 0
        self.per_step: list[int] = []

    def assemble(self, dg: np.ndarray) -> np.ndarray:
        """A(D), upper triangle at least (overwritten by the factorization)."""
        raise NotImplementedError

    def matvec(self, U: np.ndarray, dg: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def solve_direct(self, dg, B):
        self.factor = scipy.linalg.cho_factor(self.assemble(dg), lower=False, overwrite_a=True, check_finite=False)
        self.factorizations += 1
        self.since_factor = 0
        self.per_step.append(-1)
        return scipy.linalg.cho_solve(self.factor, B, check_finite=False)

    def step(self, dg, B, U0):
        if self.size <= DIRECT_MAX_SIZE or self.factor is None or self.since_factor > REFRESH_AFTER:
            return self.solve_direct(dg, B)
        factor = self.factor
        U, its = pcg(lambda V: self.matvec(V, dg), lambda R: scipy.linalg.cho_solve(factor, R, check_finite=False), B, U0,
                     max_iter=PARTIAL_CG_ITER if self.partial else CG_MAX_ITER, partial=self.partial)
        self.cg_iterations += its
        if U is None:  # the old factor no longer preconditions well enough: an exact step
            return self.solve_direct(dg, B)
        self.since_factor += its
        self.per_step.append(its)
        return U


class PrimalSystem(ReweightedSystem):
    """n >= d: (X^T X + D) W = X^T T, d x d; X^T X is formed once."""

    form = "primal"
    partial = True

    def __init__(self, X, T):
        super().__init__()
        self.G, self.XT = gram(X, T)
        self.size = self.G.shape[0]
        self.mean_diag = float(np.trace(self.G)) / self.size

    def rhs(self, T):
        return self.XT

    def weights(self, U, dg):
        return U

    def assemble(self, dg):
        A = self.G.copy()
        A[np.diag_indices(self.size)] += dg
        return A

    def matvec(self, U, dg):
        return self.G @ U + dg[:, None] * U

    def loss(self, W, T, tt):
        """0.5 ||XW - T||^2 from the Gram matrix: X is never re-read."""
        return 0.5 * max(float(np.sum(W * (self.G @ W)) - 2 * np.sum(W * self.XT) + tt), 0.0)


class DualSystem(ReweightedSystem):
    """n < d: W = D^-1 X^T A, (X D^-1 X^T + I) A = T, n x n (Woodbury)."""

    form = "dual"

    def __init__(self, X):
        super().__init__()
        self.Xd = np.asarray(X, dtype=np.float64)
        self.size = self.Xd.shape[0]
        self.mean_diag = float(np.sum(self.Xd * self.Xd)) / self.size

    def rhs(self, T):
        return T

    def weights(self, U, dg):
        return (self.Xd.T @ U) / dg[:, None]

    def assemble(self, dg):
        # X D^-1 X^T = Y Y^T with Y = X D^-1/2 (a general product: OpenBLAS runs it faster
        # than the symmetric rank-k update, which does half the arithmetic)
        Y = self.Xd * np.sqrt(1.0 / dg)
        K = Y @ Y.T
        K[np.diag_indices(self.size)] += 1.0
        return K

    def matvec(self, U, dg):
        return self.Xd @ ((self.Xd.T @ U) / dg[:, None]) + U

    def loss(self, W, T, tt):
        R = self.Xd @ W - T
        return 0.5 * float(np.sum(R * R))


def linear_scores(X, W, b) -> np.ndarray:
    """X W + b, a chunk of rows at a time in float64."""
    out = np.empty((X.shape[0], W.shape[1]))
    for s in range(0, X.shape[0], CHUNK):
        out[s : s + CHUNK] = np.asarray(X[s : s + CHUNK], dtype=np.float64) @ W + b
    return out


@register
class SRALMethod(Method):
    """Both groupings over all six modality blocks; lambda = 0.1 for each, at most 50 iterations."""

    name = "SRAL"
    train_cost = 3.0  # about 55-60 s on small on one core, a linear fit about 18 s
    consumes = "features"
    modalities = MODALITY_NAMES
    defaults = {"lambda_m": 0.1, "lambda_21": 0.1, "max_iter": 50, "tol": 1e-8}
    summary = "modality (Frobenius) and row (l2,1) sparsity, reweighted least squares"

    def _fit(self, data: MethodData) -> None:
        X, layout = data.features.select_modalities(self.modalities)
        starts = np.cumsum([0] + [int(m[2]) for m in layout])
        blocks = [slice(int(a), int(z)) for a, z in zip(starts[:-1], starts[1:])]
        p = self.params
        stats: dict = {}
        self.W_, self.b_, obj = solve_sral(X, data.features.y, blocks, float(p["lambda_m"]),
                                           float(p["lambda_21"]), int(p["max_iter"]), float(p["tol"]), stats=stats)
        self.log_["solver"] = stats
        self.blocks_ = blocks
        self.log_["objective"] = obj
        self.log_["n_iter"] = len(obj) - 1
        self.log_["modality_weights"] = self.modality_weights()

    def _score(self, data: MethodData) -> np.ndarray:
        X, _ = data.features.select_modalities(self.modalities)
        S = linear_scores(X, self.W_, self.b_)
        return S[:, 1] - np.delete(S, 1, axis=1).max(axis=1)

    def modality_weights(self) -> dict[str, float] | None:
        if not hasattr(self, "W_"):
            return None
        norms = np.array([np.linalg.norm(self.W_[sl]) for sl in self.blocks_])
        total = norms.sum()
        return {m: float(v / total if total > 0 else 0.0) for m, v in zip(self.modalities, norms)}

    def _state(self):
        return {"W": self.W_, "b": self.b_}, {}

    def _set_state(self, arrays, state, folder) -> None:
        d = sum(int(m[2]) for m in self.modalities_)
        check_arrays(arrays, {"W": (d, "classes"), "b": ("classes",)}, folder / ARRAYS_FILE)
        self.W_, self.b_ = arrays["W"], arrays["b"]
        starts = np.cumsum([0] + [int(m[2]) for m in self.modalities_])
        self.blocks_ = [slice(int(a), int(z)) for a, z in zip(starts[:-1], starts[1:])]
