"""ropa.statistics: X^T X shared between fits (in memory and across processes through a
folder), and the additive row-block statistics the cross-validation paths pool."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from ropa import ROPA, GroupLayout, ROPAPlus, solver
from ropa.statistics import GramCache, pooled, row_block

MODS = [("HOG", "color", 6), ("LBP", "color", 5), ("HOG-D", "depth", 5), ("LBP-D", "depth", 4)]
NAMES = ["lux", "depth_valid"]


def rows(n=9000, seed=3):
    """More rows than two chunks of the data pass (solver.CHUNK_ROWS), so the chunk order matters."""
    rng = np.random.default_rng(seed)
    E = rng.random((n, 2))
    y = (rng.random(n) < 0.3).astype(np.int64)
    X = rng.normal(size=(n, 20)) * (1 + 3 * E[:, :1])
    X += y[:, None] * 0.8
    return X.astype(np.float32), y, E


def test_ropa_plus_given_the_shared_gram_is_bitwise_its_fit_alone(tmp_path):
    """ROPA+'s refit reads the X^T X that ROPA's fit left in the cache: one pass for both, and
    the saved ROPA+ model is the bytes of the fit that made its own pass."""
    X, y, E = rows()
    assert len(X) > 2 * solver.CHUNK_ROWS
    alone = ROPAPlus(gamma=10.0).fit(X, y, E, MODS, NAMES).save(tmp_path / "alone").read_bytes()
    cache = GramCache()
    ROPA(beta=0.1).fit(X, y, E[:, :1], MODS, statistics=cache)
    shared = ROPAPlus(gamma=10.0).fit(X, y, E, MODS, NAMES, statistics=cache)
    assert cache.computed == 1
    assert shared.save(tmp_path / "shared").read_bytes() == alone

    class Stale(GramCache):  # X^T X of other rows handed out: refused, not used
        def gram(self, X, progress=None):
            return super().gram(X[::-1] * np.float32(1.5))

    with pytest.raises(ValueError, match="diagonal is not the squared column norms"):
        ROPAPlus().fit(X, y, E, MODS, NAMES, statistics=Stale())


def test_a_folder_shares_the_gram_between_caches_and_one_computes_it(tmp_path):
    """Two caches on one folder, as two `peac train --jobs 2` workers have: asked at the same
    time, one computes X^T X and the other waits and reads its file, the same bits."""
    X, _, _ = rows(n=5000)
    caches = [GramCache(tmp_path), GramCache(tmp_path)]
    out = [None, None]
    threads = [threading.Thread(target=lambda k=k: out.__setitem__(k, caches[k].gram(X))) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted((c.computed, c.read) for c in caches) == [(0, 1), (1, 0)]
    assert out[0].tobytes() == out[1].tobytes() == solver.gram(X).tobytes()
    assert not out[0].flags.writeable and not out[1].flags.writeable
    assert [p.name for p in tmp_path.glob("gram-*.npy")] and not list(tmp_path.glob(".gram-*"))  # no partial file left
    other = GramCache(tmp_path)
    other.gram(X[:4000])  # other rows: their own pass, their own file
    assert (other.computed, len(list(tmp_path.glob("gram-*.npy")))) == (1, 2)


def test_pooled_blocks_are_the_statistics_of_their_rows_together():
    """The blocks of uneven row ranges, pooled, give the W and V statistics and the label means
    of their rows as one pass does (to rounding: the row chunks are cut elsewhere)."""
    X, y, E = rows(n=7000)
    layout = GroupLayout.from_modalities(MODS, X.shape[1])
    cuts = [0, 1500, 4100, 4200, 7000]
    blocks = [row_block(X[a:b], y[a:b], layout, E[a:b, :1]) for a, b in zip(cuts, cuts[1:])]
    keep = [0, 2, 3]
    idx = np.concatenate([np.arange(cuts[k], cuts[k + 1]) for k in keep])
    ws, vs, b = pooled([blocks[k] for k in keep])
    Y, b_ref = solver.label_residuals(y[idx], 2)
    ws_ref, vs_ref = solver.data_statistics(X[idx], Y - b_ref, E[idx, :1], layout, "primal", True)
    np.testing.assert_allclose(b, b_ref, rtol=1e-15)
    np.testing.assert_allclose(ws.A, ws_ref.A, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(ws.XtR, ws_ref.XtR, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(ws.rtr, ws_ref.rtr, rtol=1e-10)
    np.testing.assert_allclose(vs.EtE, vs_ref.EtE, rtol=1e-10)
    np.testing.assert_allclose(vs.EtG, vs_ref.EtG, rtol=1e-10)
    assert vs.gsq == pytest.approx(vs_ref.gsq, rel=1e-10)
    # without a context, no V statistics
    assert pooled([row_block(X[:100], y[:100], layout)])[1] is None
