"""The ROPA estimator: rule (5), the figures' weights, input checks, parameters, save/load."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import ropa.model as model_module
import ropa.plus as plus_module
from ropa import NotFittedError, ROPA, ROPAPlus, kernels
from ropa.kernels import block_dots, row_dots

try:
    import numba  # noqa: F401  (optional: the `numba` extra)
    HAVE_NUMBA = True
except ImportError:
    HAVE_NUMBA = False
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba (the `numba` extra) is not installed")

MODS = [("HOG", "color", 8), ("LBP", "color", 6), ("HOG-D", "depth", 5), ("GIST-D", "depth", 7)]
D = 26


def data(n=160, c=2, s=1, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.random((n, D))
    y = rng.integers(0, c, size=n)
    y[:c] = np.arange(c)
    X[:, :3] += 0.8 * y[:, None]
    E = rng.random((n, s))
    X[:, 8:14] *= (1 + E[:, :1])                   # a context-dependent block
    return X, y, E


@pytest.fixture(scope="module")
def fitted():
    X, y, E = data()
    return ROPA(alpha=0.1, beta=0.1).fit(X, y, E, MODS), X, y, E


def rule5(model, X, E):
    """Rule (5) written out: x^T (diag(e^T V) w_i + w_i) + b_i, one sample at a time."""
    out = np.empty((len(X), model.W_.shape[1]))
    for r in range(len(X)):
        for i in range(model.W_.shape[1]):
            w = model.W_[:, i]
            out[r, i] = X[r] @ (np.diag(E[r] @ model.V_) @ w + w) + model.b_[i]
    return out


def test_learned_attributes(fitted):
    m, X, y, E = fitted
    assert m.W_.shape == (D, 2) and m.b_.shape == (2,) and m.V_.shape == (1, D)
    np.testing.assert_allclose(m.b_, np.bincount(y) / len(y))
    assert len(m.objective_) == m.n_iter_ + 1
    np.testing.assert_allclose(m.objective_[-1], m.objective_W_[-1] + m.objective_V_[-1])
    assert m.modalities_ == MODS and m.sensors_ == ["color", "depth"]
    assert (m.predict(X, E) == y).mean() > 0.9


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_decision_function_is_rule_5(fitted, dtype):
    m, X, y, E = fitted
    ref = rule5(m, X, E)
    rtol = 1e-10 if dtype == np.float64 else 1e-4
    got = m.decision_function(X.astype(dtype), E)
    assert got.dtype == dtype
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=rtol)
    # one frame: every proposal shares the context (the folded fast path)
    frame = np.repeat(E[:1], 32, axis=0)
    np.testing.assert_allclose(m.decision_function(X[:32].astype(dtype), frame), rule5(m, X[:32], frame),
                               rtol=rtol, atol=rtol)
    np.testing.assert_array_equal(m.predict(X, E), ref.argmax(axis=1))
    # frames of 8 proposals sharing a context (the per-run path), with runs of uneven length
    frames = np.repeat(E[:20], 8, axis=0)
    frames[5] = 0.123
    np.testing.assert_allclose(m.decision_function(X.astype(dtype), frames), rule5(m, X, frames),
                               rtol=rtol, atol=rtol)


def test_three_classes_three_contexts_rule_5():
    X, y, E = data(n=150, c=3, s=3, seed=4)
    m = ROPA().fit(X, y, E, MODS)
    assert m.W_.shape == (D, 3) and m.V_.shape == (3, D)
    np.testing.assert_allclose(m.decision_function(X, E), rule5(m, X, E), rtol=1e-10, atol=1e-10)
    frames = np.repeat(E[:15], 10, axis=0)
    np.testing.assert_allclose(m.decision_function(X, frames), rule5(m, X, frames), rtol=1e-10, atol=1e-10)


def test_calibrate_false_is_rule_5_without_the_term(fitted):
    _, X, y, E = fitted
    m = ROPA(calibrate=False).fit(X, y, E, MODS)
    assert np.all(m.V_ == 0) and m.objective_V_.size == 0
    np.testing.assert_allclose(m.decision_function(X, E), X @ m.W_ + m.b_, rtol=1e-12)
    np.testing.assert_allclose(m.decision_function(X), X @ m.W_ + m.b_, rtol=1e-12)
    np.testing.assert_allclose(m.objective_, m.objective_W_)
    assert np.all(m.modality_calibration() == 0)
    # the W part does not depend on the calibration switch
    full = ROPA(calibrate=True).fit(X, y, E, MODS)
    np.testing.assert_allclose(full.W_, m.W_)
    # no context needed at all without calibration
    np.testing.assert_allclose(ROPA(calibrate=False).fit(X, y, None, MODS).W_, m.W_)


def test_figure_weights(fitted):
    m, X, y, E = fitted
    Eq = np.array([[0.0], [0.5], [1.0]])
    got = m.sensor_importance(Eq)
    for r, e in enumerate(Eq):
        u = (1 + e @ m.V_) * m.W_[:, 1]
        ref = np.array([np.linalg.norm(u[:14]), np.linalg.norm(u[14:])])
        np.testing.assert_allclose(got[r], ref / ref.sum(), rtol=1e-10)
    imp = m.modality_importance()
    ref = np.array([np.linalg.norm(m.W_[a:b, 1]) for a, b in [(0, 8), (8, 14), (14, 19), (19, 26)]])
    np.testing.assert_allclose(imp, ref / ref.sum())
    cal = m.modality_calibration()
    ref = np.array([np.linalg.norm(m.V_[:, a:b]) for a, b in [(0, 8), (8, 14), (14, 19), (19, 26)]])
    np.testing.assert_allclose(cal, ref / ref.sum())
    assert imp.shape == cal.shape == (len(m.modalities_),)


def test_zero_rows_and_int_labels_are_handled():
    X, y, E = data(seed=2)
    X[[3, 10]] = 0.0                                # a blank crop: G's row is zero
    m = ROPA().fit(X, y.astype(np.int32), E, MODS)
    assert np.all(np.isfinite(m.W_)) and np.all(np.isfinite(m.V_))


@pytest.mark.parametrize("change,message", [
    (lambda X, y, E, M: (X, y, np.full_like(E, 0.4), M), "constant"),
    (lambda X, y, E, M: (X, y, E, [("HOG", "color", 0)] + M[1:] + [("x", "depth", 8)]), "width 0"),
    (lambda X, y, E, M: (np.where(np.arange(D) == 2, np.nan, X), y, E, M), "X: NaN or inf in row 0"),
    (lambda X, y, E, M: (np.where(np.arange(D) == 2, np.inf, X), y, E, M), "X: NaN or inf"),
    (lambda X, y, E, M: (X, y, np.where(np.arange(len(E))[:, None] == 5, np.nan, E), M), "E: NaN or inf in row 5"),
    (lambda X, y, E, M: (X, y[:-1], E, M), "y: expected shape"),
    (lambda X, y, E, M: (X, y, E[:-1], M), "E: expected shape"),
    (lambda X, y, E, M: (X[:, :-1], y, E, M), "widths sum to 26 but X has 25"),
    (lambda X, y, E, M: (X, np.zeros_like(y), E, M), "single class"),
    (lambda X, y, E, M: (X, y + 1, E, M), "classes must be 0..c-1"),
    (lambda X, y, E, M: (X, y, None, M), "context (n, s) is required"),
    (lambda X, y, E, M: (np.zeros_like(X), y, E, M), "every row is zero"),
    (lambda X, y, E, M: (X, y, E, M[:2] + [("HOG", "depth", 12)]), "duplicate names HOG"),
    (lambda X, y, E, M: (X[0], y, E, M), "2-D array"),
])
def test_degenerate_input_is_refused(change, message):
    X, y, E = data()
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        ROPA().fit(*change(X, y, E, MODS))


def test_before_fit_and_bad_inputs_at_predict(fitted):
    m, X, _, E = fitted
    fresh = ROPA()
    for call in (lambda: fresh.decision_function(X, E), lambda: fresh.predict(X, E), fresh.modality_importance,
                 lambda: fresh.sensor_importance(E), lambda: fresh.save("x")):
        with pytest.raises(NotFittedError, match="not fitted"):
            call()
    with pytest.raises(ValueError, match=r"expected shape \(n, 26\)"):
        m.decision_function(X[:, :5], E)
    with pytest.raises(ValueError, match="context"):
        m.decision_function(X, None)


def test_params():
    m = ROPA(alpha=0.3)
    p = m.get_params()
    assert p["alpha"] == 0.3 and p["beta"] == 0.1 and p["tol"] == 1e-8 and p["max_iter"] == 500 and p["calibrate"] is True
    assert m.set_params(beta=2.0, calibrate=False) is m and m.beta == 2.0 and m.calibrate is False
    assert ROPA(**m.get_params()).get_params() == m.get_params()
    with pytest.raises(ValueError, match="no parameter 'gamma'"):
        m.set_params(gamma=1)
    with pytest.raises(ValueError, match="alpha must be"):
        ROPA(alpha=-1).fit(*data(), MODS)


@pytest.mark.parametrize("params, message", [
    (dict(alpha=-1), "alpha must be a finite number >= 0, got -1"),
    (dict(tol=float("nan")), "tol must be a finite number >= 0, got nan"),
    (dict(max_iter=-2), "max_iter must be >= 0, got -2"),
    (dict(eps=float("inf")), "eps must be a finite number >= 0, got inf"),
])
def test_both_estimators_refuse_a_bad_shared_parameter_in_the_same_words(params, message):
    """ROPA and ROPA+ check the parameters they share by one rule each (ropa.params.param_rules),
    before any work, so a caller validating a configuration gets the same message from either."""
    X, y, E = data()
    for model, fit in ((ROPA(**params), lambda m: m.fit(X, y, E, MODS)),
                       (ROPAPlus(**params), lambda m: m.fit(X, y, E, MODS, ["lux"]))):
        with pytest.raises(ValueError, match=f"^{message}$"):
            model.check_params()
        with pytest.raises(ValueError, match=f"^{message}$"):
            fit(model)
    with pytest.raises(ValueError, match=r"^feature_scale must be a finite number > 0, got True$"):
        ROPA(feature_scale=True).check_params()
    with pytest.raises(ValueError, match=r"^gamma must be a finite number > 0, got 0$"):
        ROPAPlus(gamma=0).check_params()
    with pytest.raises(ValueError, match=r"^solver must be 'auto', 'primal' or 'dual', got 'qr'$"):
        ROPA(solver="qr").check_params()


def test_save_load_roundtrip(fitted, tmp_path):
    m, X, y, E = fitted
    path = m.save(tmp_path / "model", extra_meta={"feature_config_hash": "abc123"})
    assert path.name == "model.npz"
    back = ROPA.load(tmp_path / "model")
    assert back.meta_ == {"feature_config_hash": "abc123"}
    assert back.get_params() == m.get_params() and back.modalities_ == m.modalities_
    for name in ("W_", "b_", "V_", "objective_", "objective_W_", "objective_V_"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
    assert back.n_iter_ == m.n_iter_
    np.testing.assert_array_equal(back.decision_function(X, E), m.decision_function(X, E))
    np.testing.assert_array_equal(back.sensor_importance(E), m.sensor_importance(E))
    # plain numpy reads it without pickle; the same model gives the same bytes
    with np.load(path, allow_pickle=False) as z:
        assert {"W", "V", "meta"} <= set(z.files)
    again = m.save(tmp_path / "again.npz", extra_meta={"feature_config_hash": "abc123"})
    assert again.read_bytes() == path.read_bytes()


def test_load_refuses_bad_files(tmp_path):
    # ropa stands alone: its errors are ValueError / FileNotFoundError whose message starts with the file
    with pytest.raises(FileNotFoundError, match="missing.npz: no saved ROPA model"):
        ROPA.load(tmp_path / "missing")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz: not a readable array file"):
        ROPA.load(bad)
    np.savez(tmp_path / "other.npz", W=np.zeros(3))
    with pytest.raises(ValueError, match=r"other.npz: not a ROPA model \(missing"):
        ROPA.load(tmp_path / "other.npz")


@pytest.mark.parametrize("c,s", [(2, 1), (3, 1), (2, 3), (3, 3)])
@pytest.mark.slow
def test_batched_scoring_in_the_compiled_kernel_is_rule_5(monkeypatch, c, s):
    X, y, E = data(n=123, c=c, s=s, seed=4)               # 123 rows: the last block of four is short
    m = ROPA(alpha=0.1, beta=0.1).fit(X, y, E, MODS)
    frames = np.repeat(E[:41], 3, axis=0)                  # runs of 3 rows with one context each
    small = m.decision_function(X, frames)                 # the BLAS path
    monkeypatch.setattr(model_module, "FUSED_ROWS", 1)
    for context in (E, frames):
        np.testing.assert_allclose(m.decision_function(X, context), rule5(m, X, context), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(m.decision_function(X, frames), small, rtol=1e-10, atol=1e-10)
    plain = ROPA(alpha=0.1, calibrate=False).fit(X, y, E, MODS)
    np.testing.assert_allclose(plain.decision_function(X), X @ plain.W_ + plain.b_, rtol=1e-10, atol=1e-10)


@needs_numba
@pytest.mark.slow
def test_kernel_scores_a_row_the_same_wherever_it_falls():
    rng = np.random.default_rng(0)
    X = rng.random((37, 301), dtype=np.float32)
    M = rng.standard_normal((301, 3)).astype(np.float32)
    full = row_dots(X, M)
    assert full.dtype == np.float32 and full.shape == (37, 3)
    np.testing.assert_allclose(full, X.astype(np.float64) @ M, rtol=1e-5, atol=1e-5)
    for a, b in [(0, 1), (5, 14), (30, 37)]:
        assert np.array_equal(row_dots(X[a:b], M), full[a:b])
    assert row_dots(X[:0], M).shape == (0, 3)


@pytest.fixture
def without_numba(monkeypatch):
    """numba as if not installed: importing it fails, and the kernel is looked for again."""
    monkeypatch.setitem(sys.modules, "numba", None)
    monkeypatch.setattr(kernels, "_kernel", None)


def test_without_numba_batched_scoring_is_numpys_product(without_numba, monkeypatch):
    assert kernels.compiled_kernel() is None
    rng = np.random.default_rng(3)
    X = rng.random((37, 29), dtype=np.float32)
    M = rng.standard_normal((29, 3))
    assert np.array_equal(row_dots(X, M), X @ M.astype(np.float32))
    a, u = rng.standard_normal(29), rng.standard_normal(29)
    t, S = block_dots(X, a, u, np.array([0, 10, 21]), 3)
    np.testing.assert_allclose(t, X.astype(np.float64) @ a, rtol=1e-5, atol=1e-5)
    for j, (lo, hi) in enumerate([(0, 10), (10, 21), (21, 29)]):
        np.testing.assert_allclose(S[:, j], X[:, lo:hi].astype(np.float64) @ u[lo:hi], rtol=1e-5, atol=1e-5)
    # the models take the fallback at the batch size that would use the kernel, and still score rule (5)
    X, y, E = data(n=123, c=2, s=2, seed=4)
    m = ROPA(alpha=0.1, beta=0.1).fit(X, y, E, MODS)
    monkeypatch.setattr(model_module, "FUSED_ROWS", 1)
    np.testing.assert_allclose(m.decision_function(X, E), rule5(m, X, E), rtol=1e-10, atol=1e-10)
    names = ["lux", "other"]
    plus = ROPAPlus(gamma=0.2).fit(X, y, E, MODS, names)
    small = plus.decision_function(X, E)
    monkeypatch.setattr(plus_module, "FUSED_ROWS", 1)
    np.testing.assert_allclose(plus.decision_function(X, E), small, rtol=1e-10, atol=1e-10)


@needs_numba
def test_kernel_and_numpy_paths_agree_to_rounding():
    rng = np.random.default_rng(5)
    X = rng.random((4100, 300), dtype=np.float32)
    M = rng.standard_normal((300, 4))
    np.testing.assert_allclose(row_dots(X, M), row_dots(X, M, compiled=False), rtol=1e-5, atol=1e-4)
    starts = np.array([0, 100, 250])
    for got, numpy_path in zip(block_dots(X, M[:, 0], M[:, 1], starts, 3), block_dots(X, M[:, 0], M[:, 1], starts, 3, compiled=False)):
        np.testing.assert_allclose(got, numpy_path, rtol=1e-5, atol=1e-4)


def test_frames_sharing_a_context_are_rule_5_with_three_classes():
    X, y, E = data(n=120, c=3, s=3, seed=4)
    m = ROPA(alpha=0.1, beta=0.1).fit(X, y, E, MODS)
    frames = np.repeat(E[:30], 4, axis=0)                 # runs of 4 rows with one context each
    got = m.decision_function(X, frames)
    np.testing.assert_allclose(got, rule5(m, X, frames), rtol=1e-10, atol=1e-10)
    X32 = X.astype(np.float32)
    got32 = m.decision_function(X32, frames)
    assert got32.dtype == np.float32                      # float32 rows are scored in float32
    np.testing.assert_allclose(got32, got, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("k", [0.1, 0.01, 7.0])
def test_feature_scale_divides_v_and_leaves_w(k):
    """G = pinv(k x): V at scale k is V at scale 1 divided by k, W is untouched.

    J_k(V) = ||G / k - E V||^2 + beta R_C(V) = (||G - E (k V)||^2 + k beta R_C(k V)) / k^2, so
    V_k(beta) = V_1(k beta) / k exactly, and V_k = V_1 / k at beta = 0.
    """
    X, y, E = data(s=2)
    one = ROPA(alpha=0.1, beta=0.0).fit(X, y, E, MODS)
    scaled = ROPA(alpha=0.1, beta=0.0, feature_scale=k).fit(X, y, E, MODS)
    np.testing.assert_array_equal(scaled.W_, one.W_)
    np.testing.assert_array_equal(scaled.objective_W_, one.objective_W_)
    np.testing.assert_allclose(scaled.V_, one.V_ / k, rtol=1e-9, atol=1e-12 * np.abs(one.V_).max() / k)
    # with the context norm: the scale moves beta by k
    reg = ROPA(alpha=0.1, beta=0.1, feature_scale=k).fit(X, y, E, MODS)
    ref = ROPA(alpha=0.1, beta=0.1 * k).fit(X, y, E, MODS)
    np.testing.assert_array_equal(reg.W_, one.W_)
    np.testing.assert_allclose(reg.V_, ref.V_ / k, rtol=1e-5, atol=1e-7 * np.abs(ref.V_).max() / k)
    # rule (5) uses that V: the calibration term is k times weaker at scale 1
    np.testing.assert_allclose(scaled.decision_function(X, E), rule5(scaled, X, E), rtol=1e-10, atol=1e-10)


def test_feature_scale_is_checked_and_saved(tmp_path):
    X, y, E = data()
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="feature_scale must be"):
            ROPA(feature_scale=bad).fit(X, y, E, MODS)
    m = ROPA(feature_scale=0.01).fit(X, y, E, MODS)
    back = ROPA.load(m.save(tmp_path / "scaled"))
    assert back.feature_scale == 0.01 and back.get_params() == m.get_params()
    np.testing.assert_array_equal(back.V_, m.V_)
    np.testing.assert_array_equal(back.decision_function(X, E), m.decision_function(X, E))


def test_a_shared_gram_gives_bitwise_the_same_models(tmp_path):
    """ROPA, ROPA (CV) and Fusion share one X^T X pass (ropa.statistics.GramCache): each model
    is the same bytes as its fit without it, over several row chunks of the data pass."""
    from ropa.statistics import GramCache

    X, y, E = data(n=9000, seed=2)
    X = X.astype(np.float32)
    cache = GramCache()
    for k, params in enumerate([dict(alpha=0.1, beta=0.1), dict(alpha=0.3, beta=1.0, feature_scale=0.1),
                                dict(alpha=0.1, calibrate=False)]):
        alone = ROPA(**params).fit(X, y, E, MODS)
        shared = ROPA(**params).fit(X, y, E, MODS, statistics=cache)
        assert alone.save(tmp_path / f"a{k}").read_bytes() == shared.save(tmp_path / f"s{k}").read_bytes()
    assert cache.computed == 1
    ROPA().fit(X[:8000], y[:8000], E[:8000], MODS, statistics=cache)
    assert cache.computed == 2  # other rows: their own pass
    ROPA(solver="dual").fit(X[:20], y[:20], E[:20], MODS, statistics=cache)
    assert cache.computed == 2  # the dual form needs no X^T X

    class Stale(GramCache):  # X^T X of other rows handed out: refused, not used
        def gram(self, X, progress=None):
            return super().gram(X[::-1] * np.float32(1.5))

    with pytest.raises(ValueError, match="diagonal is not the squared column norms"):
        ROPA().fit(X, y, E, MODS, statistics=Stale())


def test_the_model_does_not_depend_on_the_blas_thread_count():
    """peac train --jobs 1 fits in a parent with every BLAS thread, --jobs 2 in one-thread
    workers: the same model either way, also above SMALL_FIT_D (where the solver is threaded)."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(7)
    d = model_module.SMALL_FIT_D + 76
    X = rng.random((3000, d), dtype=np.float32)
    y = (X[:, :5].sum(axis=1) > 2.5).astype(int)
    E = rng.random((3000, 1))
    mods = [("HOG", "color", d // 2), ("HOG-D", "depth", d - d // 2)]
    fits = []
    for threads in (1, 2):
        with threadpool_limits(threads, user_api="blas"):
            fits.append(ROPA(max_iter=3).fit(X, y, E, mods))
    for name in ("W_", "V_", "b_"):
        assert getattr(fits[0], name).tobytes() == getattr(fits[1], name).tobytes(), name
