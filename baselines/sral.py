"""SRAL (Han et al. 2017): shared representative appearance learning, a baseline.

Objective, with T = Y - 1 b^T the one-hot targets centred by the label means b (the
bias is fixed to b as in ROPA, so no intercept column is learned):

    L(W) = 0.5 ||X W - T||_F^2 + lambda_M sum_m ||W^m||_F + lambda_21 ||W||_{2,1}

W^m is modality m's block of rows (all classes), ||W||_{2,1} the sum of the row norms.
The solver is the reweighting the paper uses (a majorize-minimize scheme): with
D = lambda_M D_M + lambda_21 D_21, D_M = 1/||W^m||_F on block m's rows and
D_21 = 1/||w^j|| on row j, each step solves (X^T X + D) W = X^T T. L never rises.
X^T X is formed once (in row chunks, float64); with n < d the dual form
W = D^-1 X^T (X D^-1 X^T + I)^-1 T is used instead. Each step is a direct solve, except
primal steps of wide problems (d > DIRECT_MAX_D), which run warm-started conjugate
gradients on the same system. The method stops after 50 iterations (the paper's cap)
or when L changes by less than ``tol`` relative. The score is the margin
(x^T W + b)_person - (x^T W + b)_other; the modality weights are ||W^m||_F, normalized.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from baselines.base import Method, MethodData, select_modalities
from baselines.registry import register

EPS = 1e-10       # norm floor, so a group driven to zero does not divide by zero
CHUNK = 8192      # rows per float64 chunk when forming X^T X
DIRECT_MAX_D = 1500  # above this width, each step is solved by warm-started CG instead of directly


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


def solve_sral(X, y, blocks, lam_m=0.1, lam_21=0.1, max_iter=50, tol=1e-8, n_classes=None):
    """Minimize L(W); returns W (d, c), b (c,), the objective per iteration (from the start)."""
    c = int(n_classes or (int(np.max(y)) + 1))
    T, b = one_hot_centred(np.asarray(y, dtype=np.int64), c)
    n, d = X.shape
    tt = float(np.sum(T * T))
    primal = n >= d
    if primal:
        G, XT = gram(X, T)
        ridge = 1e-8 * max(float(np.trace(G)) / d, 1e-300)   # a well-posed start when G is singular
        A = G.copy()
        A[np.diag_indices(d)] += ridge
        W = scipy.linalg.solve(A, XT, assume_a="pos")

        def loss(W):  # 0.5 ||XW - T||^2 from the Gram matrix: X is never re-read
            return 0.5 * max(float(np.sum(W * (G @ W)) - 2 * np.sum(W * XT) + tt), 0.0)
    else:
        Xd = np.asarray(X, dtype=np.float64)
        K = Xd @ Xd.T
        ridge = 1e-8 * max(float(np.trace(K)) / n, 1e-300)
        K[np.diag_indices(n)] += ridge
        W = Xd.T @ scipy.linalg.solve(K, T, assume_a="pos")

        def loss(W):
            R = Xd @ W - T
            return 0.5 * float(np.sum(R * R))

    objective = [loss(W) + penalty(W, blocks, lam_m, lam_21)]
    for _ in range(max_iter):
        dg = reweight_diagonal(W, blocks, lam_m, lam_21)
        if primal:
            W = primal_step(G, XT, dg, W)
        else:
            W = dual_step(Xd, T, dg)
        objective.append(loss(W) + penalty(W, blocks, lam_m, lam_21))
        if abs(objective[-2] - objective[-1]) <= tol * max(abs(objective[-2]), 1e-300):
            break
    return W, b, objective


def pcg(matvec, diag: np.ndarray, B: np.ndarray, W0: np.ndarray, rtol: float = 1e-10, max_iter: int = 300) -> np.ndarray | None:
    """Solve A W = B (A symmetric positive definite, given by ``matvec``) by conjugate
    gradients preconditioned with A's diagonal, one column per class at once, warm-started
    at ``W0``. Returns None when a column does not reach ``rtol`` (the caller then solves
    directly)."""
    M = 1.0 / diag
    W = W0.copy()
    R = B - matvec(W)
    Z = M[:, None] * R
    P = Z.copy()
    rz = np.sum(R * Z, axis=0)
    target = rtol * np.linalg.norm(B, axis=0)
    for _ in range(max_iter):
        if np.all(np.linalg.norm(R, axis=0) <= target):
            return W
        AP = matvec(P)
        step = rz / np.maximum(np.sum(P * AP, axis=0), 1e-300)
        W += step * P
        R -= step * AP
        Z = M[:, None] * R
        rz_new = np.sum(R * Z, axis=0)
        P = Z + (rz_new / np.maximum(rz, 1e-300)) * P
        rz = rz_new
    return W if np.all(np.linalg.norm(R, axis=0) <= target) else None


def primal_step(G, XT, dg, W):
    """(X^T X + D) W = X^T T: CG on wide problems (one d x d x c product a step instead of
    a d^3 factorization), else Cholesky."""
    d = len(dg)
    if d > DIRECT_MAX_D:
        W = pcg(lambda V: G @ V + dg[:, None] * V, np.diag(G) + dg, XT, W)
        if W is not None:
            return W
    A = G.copy()
    A[np.diag_indices(d)] += dg
    return scipy.linalg.solve(A, XT, assume_a="pos", overwrite_a=True)


def dual_step(Xd, T, dg):
    """W = D^-1 X^T (X D^-1 X^T + I)^-1 T, the n < d form: one n x n solve a step.

    X D^-1 X^T = Y Y^T with Y = X D^-1/2 is formed by a symmetric rank-k update (half the
    work of a general product)."""
    inv = 1.0 / dg
    Y = Xd * np.sqrt(inv)
    K = scipy.linalg.blas.dsyrk(1.0, Y)  # upper triangle of Y Y^T
    K[np.diag_indices(len(K))] += 1.0
    a = scipy.linalg.solve(K, T, assume_a="pos", lower=False, overwrite_a=True)
    return inv[:, None] * (Xd.T @ a)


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
    consumes = "features"
    modalities = ("HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D")
    defaults = {"lambda_m": 0.1, "lambda_21": 0.1, "max_iter": 50, "tol": 1e-8}
    summary = "modality (Frobenius) and row (l2,1) sparsity, reweighted least squares"

    def _fit(self, data: MethodData) -> None:
        X, layout = select_modalities(data.features, self.modalities)
        starts = np.cumsum([0] + [int(m[2]) for m in layout])
        blocks = [slice(int(a), int(z)) for a, z in zip(starts[:-1], starts[1:])]
        p = self.params
        self.W_, self.b_, obj = solve_sral(X, data.features.y, blocks, float(p["lambda_m"]),
                                           float(p["lambda_21"]), int(p["max_iter"]), float(p["tol"]))
        self.blocks_ = blocks
        self.log_["objective"] = obj
        self.log_["n_iter"] = len(obj) - 1
        self.log_["modality_weights"] = self.modality_weights()

    def _score(self, data: MethodData) -> np.ndarray:
        X, _ = select_modalities(data.features, self.modalities)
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
        self.W_, self.b_ = arrays["W"], arrays["b"]
        starts = np.cumsum([0] + [int(m[2]) for m in self.modalities_])
        self.blocks_ = [slice(int(a), int(z)) for a, z in zip(starts[:-1], starts[1:])]
