"""Algorithm 1 against CVXPY on both sub-problems, and Theorem 1 (the objective never rises)."""

from __future__ import annotations

import numpy as np
import pytest

from ropa import ROPA
from ropa import solver
from ropa.groups import GroupLayout

cp = pytest.importorskip("cvxpy")

MODS = [("HOG", "color", 6), ("LBP", "color", 9), ("GIST", "color", 5), ("HOG-D", "depth", 7), ("GIST-D", "depth", 8)]
D = sum(w for _, _, w in MODS)


def problem(n, c, s, seed, mods=MODS):
    rng = np.random.default_rng(seed)
    d = sum(w for _, _, w in mods)
    X = np.abs(rng.normal(size=(n, d)))
    X[:, : mods[0][2]] += 0.5 * rng.normal(size=(n, 1))
    y = rng.integers(0, c, size=n)
    y[:c] = np.arange(c)
    X[np.arange(n), y] += 1.0                      # some label signal
    E = rng.random((n, s))
    return X, y, E


def cvxpy_w(X, y, c, mods, alpha):
    layout = GroupLayout.from_modalities(mods, X.shape[1])
    Y, b = solver.label_residuals(y, c)
    W = cp.Variable((X.shape[1], c))
    pen = 0
    for i in range(c):
        pen += sum(cp.norm(W[sl, i], 2) for sl in layout.slices())
        for k in range(layout.n_sensors):
            pen += cp.norm(W[layout.sensor_columns(k), i], 2)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Y - X @ W - np.ones((len(y), 1)) @ b[None]) + alpha * pen))
    prob.solve()
    return prob.value


def cvxpy_v(X, E, beta):
    G = solver.representativeness(X)
    V = cp.Variable((E.shape[1], X.shape[1]))
    pen = sum(cp.norm(V[p, :], 2) for p in range(E.shape[1]))
    prob = cp.Problem(cp.Minimize(cp.sum_squares(G - E @ V) + beta * pen))
    prob.solve()
    return prob.value


CASES = [
    # n, c, s, alpha, beta: n > d and n < d, c = 2 and 3, s = 1 and 3
    (120, 2, 1, 0.1, 0.1),
    (120, 3, 3, 1.0, 0.01),
    (25, 2, 3, 0.5, 0.1),
    (25, 3, 1, 0.1, 0.5),
]


@pytest.mark.parametrize("n,c,s,alpha,beta", CASES)
def test_both_parts_match_cvxpy(n, c, s, alpha, beta):
    X, y, E = problem(n, c, s, seed=n + c + s)
    m = ROPA(alpha=alpha, beta=beta, tol=1e-13, max_iter=5000).fit(X, y, E, MODS)
    assert m.solver_info_["form"] == ("dual" if n < D else "primal")
    ref_w, ref_v = cvxpy_w(X, y, c, MODS, alpha), cvxpy_v(X, E, beta)
    assert m.objective_W_[-1] == pytest.approx(ref_w, rel=1e-6)
    assert m.objective_V_[-1] == pytest.approx(ref_v, rel=1e-6)
    # both forms reach the same optimum
    other = ROPA(alpha=alpha, beta=beta, tol=1e-13, max_iter=5000,
                 solver="primal" if n < D else "dual").fit(X, y, E, MODS)
    assert other.objective_W_[-1] == pytest.approx(ref_w, rel=1e-6)


def test_large_alpha_drives_groups_to_zero_and_matches_cvxpy():
    X, y, E = problem(150, 2, 1, seed=7)
    # a weak, noisy modality block next to the informative ones
    X[:, 6:15] = np.random.default_rng(1).random((150, 9)) * 0.05
    alpha = 30.0
    m = ROPA(alpha=alpha, beta=200.0, tol=1e-14, max_iter=20000).fit(X, y, E, MODS)
    norms = np.sqrt(m.layout_.modality_sq_norms(m.W_[:, 1]))
    assert norms.min() < 1e-6 * norms.max()                      # some group is driven to zero
    assert m.solver_info_["n_factorizations"] > 1                # D moved far: the CG preconditioner was renewed
    assert np.linalg.norm(m.V_) < 1e-6                           # beta large: V vanishes
    assert m.objective_W_[-1] == pytest.approx(cvxpy_w(X, y, 2, MODS, alpha), rel=1e-6)
    assert m.objective_V_[-1] == pytest.approx(cvxpy_v(X, E, 200.0), rel=1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_objective_never_rises(seed):
    rng = np.random.default_rng(100 + seed)
    n = [40, 200, 15, 300, 80, 25][seed]
    c = 2 + seed % 2
    s = 1 + 2 * (seed % 3 == 0)
    X, y, E = problem(n, c, s, seed=seed)
    alpha, beta = 10 ** rng.uniform(-2, 1.5), 10 ** rng.uniform(-2, 1)
    m = ROPA(alpha=alpha, beta=beta, tol=0.0, max_iter=60).fit(X, y, E, MODS)
    for obj in (m.objective_W_, m.objective_V_, m.objective_):
        steps = np.diff(obj)
        # a rise larger than the rounding of the objective's evaluation is a bug
        assert np.all(steps <= 1e-12 * np.abs(obj[:-1])), (seed, steps.max())
    assert m.objective_W_[-1] < m.objective_W_[0]
    assert len(m.objective_) == m.n_iter_ + 1


def test_two_classes_share_one_solve():
    X, y, E = problem(100, 2, 1, seed=3)
    m = ROPA().fit(X, y, E, MODS)
    assert m.solver_info_["classes_solved"] == 1
    np.testing.assert_array_equal(m.W_[:, 0], -m.W_[:, 1])
    # and the shortcut is the solution of the full problem: both classes solved separately
    Y, b = solver.label_residuals(y, 2)
    st_w, _ = solver.data_statistics(X, Y - b, None, m.layout_, "primal", calibrate=False)
    w_full = solver.initialize_w(st_w, [0, 1])
    np.testing.assert_allclose(w_full[:, 0], -w_full[:, 1], rtol=1e-9, atol=1e-12)


def test_representativeness_is_the_pseudo_inverse():
    X = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    G = solver.representativeness(X)
    np.testing.assert_allclose(G[0], [3 / 25, 4 / 25, 0])
    np.testing.assert_array_equal(G[1], 0.0)                      # a zero row stays zero
    np.testing.assert_allclose(np.einsum("ij,ij->i", G, X), [1.0, 0.0, 1.0])
    np.testing.assert_allclose(G[2], np.linalg.pinv(X[2:3]).ravel())


def test_statistics_match_dense_formulas():
    X, y, E = problem(90, 3, 2, seed=11)
    layout = GroupLayout.from_modalities(MODS, D)
    Y, b = solver.label_residuals(y, 3)
    ws, vs = solver.data_statistics(X.astype(np.float32), Y - b, E, layout, "primal", True, chunk_rows=16)
    X32 = X.astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(ws.A, X32.T @ X32, rtol=1e-12)
    np.testing.assert_allclose(ws.XtR, X32.T @ (Y - b), rtol=1e-10, atol=1e-12)
    G = solver.representativeness(X32)
    np.testing.assert_allclose(vs.EtG, E.T @ G, rtol=1e-12)
    assert vs.gsq == pytest.approx(float((G * G).sum()), rel=1e-12)
    np.testing.assert_allclose(b, np.bincount(y) / len(y))
    np.testing.assert_allclose(solver.gram(X32, chunk_rows=7), X32.T @ X32, rtol=1e-12)


def test_alpha_path_equals_separate_solves():
    X, y, E = problem(120, 2, 1, seed=5)
    layout = GroupLayout.from_modalities(MODS, D)
    for form, n in (("primal", 120), ("dual", 25)):
        Y, b = solver.label_residuals(y[:n], 2)
        ws, _ = solver.data_statistics(X[:n], Y - b, None, layout, form, calibrate=False)
        alphas = [0.01, 0.3, 5.0]
        path = solver.solve_w_path(ws, layout, alphas, 1e-10, 500, 1e-12)
        assert list(path) == alphas
        for a in alphas:
            one = solver.solve_w(ws, layout, a, 1e-10, 500, 1e-12)
            np.testing.assert_array_equal(path[a].value, one.value)
            assert path[a].objective == one.objective
            assert path[a].info == one.info


def test_preconditioner_is_renewed_rarely_and_cg_stays_short():
    # n > d with several modalities: after the first renewal (step 2's factor has d_ref = 0),
    # D drifts within the allowed spread, so most iterations reuse the factor with few CG steps
    rng = np.random.default_rng(8)
    X, y, E = problem(400, 2, 1, seed=8)
    X += 0.3 * rng.random(X.shape)
    m = ROPA(alpha=5.0, tol=1e-10, max_iter=500, calibrate=False).fit(X, y, modalities=MODS)
    info = m.solver_info_
    assert info["form"] == "primal" and m.n_iter_W_ >= 10
    assert info["n_factorizations"] <= 3                    # step 2, its first renewal, at most one more
    assert info["n_cg_iterations"] <= 5 * m.n_iter_W_
    # the CG stop at a fraction of tol |F| does not move the optimum: an exact solve agrees
    exact = ROPA(alpha=5.0, tol=1e-14, max_iter=5000, calibrate=False).fit(X, y, modalities=MODS)
    assert m.objective_W_[-1] == pytest.approx(exact.objective_W_[-1], rel=1e-8)


def test_split_preconditioner_reaches_the_same_optimum_with_fewer_wide_factorizations():
    # ROPA+'s shape: a wide block of modality groups, then thin single-column groups whose
    # weights swing; the Schur-complement preconditioner refactors the wide block only rarely
    rng = np.random.default_rng(11)
    n, wide, thin = 600, D, 8
    X, y, _ = problem(n, 2, 1, seed=11)
    Z = rng.normal(size=(n, thin)) * (rng.random(thin) < 0.5)      # half the thin columns carry nothing
    Z[:, 0] += 0.5 * X[:, 0]
    full = np.hstack([X, Z])
    mods = MODS + [(f"z{k}", "context", 1) for k in range(thin)]
    layout = GroupLayout.from_modalities(mods, wide + thin)
    Y, b = solver.label_residuals(y, 2)
    ws, _ = solver.data_statistics(full, Y - b, None, layout, "primal", calibrate=False)
    split = solver.WStatistics("primal", ws.XtR, ws.rtr, A=ws.A, split=wide)
    plain = solver.solve_w(ws, layout, 3.0, 1e-12, 2000, 1e-12)
    blocks = solver.solve_w(split, layout, 3.0, 1e-12, 2000, 1e-12)
    np.testing.assert_allclose(blocks.value, plain.value, rtol=1e-5, atol=1e-7 * np.abs(plain.value).max())
    assert blocks.objective[-1] == pytest.approx(plain.objective[-1], rel=1e-9)
    assert np.all(np.diff(blocks.objective) <= 1e-9 * abs(blocks.objective[0]))   # Theorem 1: never rises
    assert blocks.info["n_factorizations"] <= plain.info["n_factorizations"]


def test_schur_preconditioner_inverts_the_matrix_at_its_reference():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(30, 30))
    A = M @ M.T + np.eye(30)
    dg = rng.random(30) * 5
    pre = solver.SchurPreconditioner(A, dg, 24)
    r = rng.normal(size=30)
    np.testing.assert_allclose(pre(r), np.linalg.solve(A + np.diag(dg), r), rtol=1e-10)
    moved = dg.copy()
    moved[24:] *= 100                       # the thin block moves; the wide factor is kept
    np.testing.assert_allclose(pre.with_tail(moved)(r), np.linalg.solve(A + np.diag(moved), r), rtol=1e-9)


def test_context_statistics_without_forming_g():
    X, _, E = problem(30, 2, 2, seed=2)
    X[4] = 0.0
    EtG, gsq = solver._context_statistics(X, E)
    G = solver.representativeness(X)
    np.testing.assert_allclose(EtG, E.T @ G, rtol=1e-12)
    assert gsq == pytest.approx(float((G * G).sum()), rel=1e-12)
