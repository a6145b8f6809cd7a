"""The sensor parts of a score (a hand example, and the fitted methods), the fast frame
decisions against ``frame_decisions``, and the headroom oracles on a tiny hand-made case."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from peac.baselines import registry
from peac.baselines.base import Method, MethodData, SensorParts
from peac.baselines.registry import get_method
from peac.cache import FeatureSet
from peac.decisions import frame_decisions
from peac.experiment.evaluation import evaluate
from peac.experiment.protocol import load_experiment_config
from peac.experiment.train import train
from peac.report.headroom import (METHOD_AT, WEIGHTS, Frames, auc, choose_weights, part_rows, summarize_headroom,
                                  within_frame_spread)
from ropa import ROPA
from tests.fakedata import write_fake_dataset
from tests.test_experiment import write_cache
from tests.methodfakes import method_data

SIX = [("HOG", "color", 1), ("LBP", "color", 1), ("GIST", "color", 1),
       ("HOG-D", "depth", 1), ("LBP-D", "depth", 1), ("GIST-D", "depth", 1)]


def one_row(x, lux: float) -> MethodData:
    keys = pd.DataFrame({"scenario": [1], "instance": [0], "frame": [0], "proposal": [0], "label": [1],
                         "lux_norm": [lux], "depth_valid": [0.5]})
    fs = FeatureSet(X=np.asarray([x], dtype=np.float64), y=np.array([1]), E=np.array([[lux]]), keys=keys,
                    modalities=list(SIX), config_hash="hand")
    return MethodData(fs)


def test_rule5_split_on_a_hand_example():
    """w_person = (1, 2, 4, 0.5, 3, -1) = -w_other, b = (0.6, 0.4), V = (0.5, 0, 0, 1, 0, 0), e = 0.4:
    c = 1 + V e = (1.2, 1, 1, 1.4, 1, 1), dw = 2 w_person = (2, 4, 8, 1, 6, -2), x = (1, 2, 0.5, 3, 1, 2):
    C = 1 * 1.2 * 2 + 2 * 4 + 0.5 * 8 = 14.4, D = 3 * 1.4 * 1 + 1 * 6 + 2 * -2 = 6.2, b = 0.4 - 0.6 = -0.2."""
    data = one_row([1, 2, 0.5, 3, 1, 2], 0.4)
    rng = np.random.default_rng(0)
    method = get_method("ROPA")()
    method.modalities = tuple(name for name, _, _ in SIX)  # the hand example's six blocks, whatever the table holds
    method.model_ = ROPA().fit(rng.normal(size=(40, 6)), np.arange(40) % 2, rng.uniform(size=(40, 1)), modalities=SIX)
    w = np.array([1, 2, 4, 0.5, 3, -1.0])
    method.model_.W_ = np.column_stack([-w, w])
    method.model_.b_ = np.array([0.6, 0.4])
    method.model_.V_ = np.array([[0.5, 0, 0, 1, 0, 0]])
    method.model_._prepare_scoring()
    method.fitted_, method.config_hash_, method.modalities_ = True, "hand", list(SIX)
    sp = method.sensor_parts(data)
    assert sp.sensors == ["color", "depth"]
    np.testing.assert_allclose(sp.parts, [[14.4, 6.2]])
    np.testing.assert_allclose(sp.rest, [-0.2])
    assert method.score(data)[0] == pytest.approx(20.4)
    p = part_rows(method, data, 1)
    assert list(p.columns) == ["color_part", "depth_part", "rest", "depth_valid"] and p["depth_valid"][0] == 0.5


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    root = write_fake_dataset(tmp_path_factory.mktemp("parts") / "peac", instances={1: 3, 2: 1}, n_frames=8)
    return method_data(root, seed=0, scenarios=[1]), method_data(root, seed=1, scenarios=[2])


@pytest.mark.parametrize("name, params", [("Fusion", {}), ("ROPA", {"feature_scale": 0.01}),
                                          ("ROPA+", {"gammas": [1.0], "alphas": [0.1]})])
def test_the_parts_of_every_split_method_sum_to_its_score(split, name, params):
    train, test = split
    method = get_method(name)(**params).fit(train)
    sp = method.sensor_parts(test)
    assert sp.sensors == ["color", "depth"] and sp.parts.shape == (len(test.features.y), 2)
    score = method.score(test)
    np.testing.assert_allclose(sp.parts.sum(axis=1) + sp.rest, score, rtol=1e-5, atol=1e-5)  # float32 scoring
    assert np.ptp(sp.parts[:, 0]) > 0 and np.ptp(sp.parts[:, 1]) > 0


def test_single_modality_rows_do_not_split(split):
    train, test = split
    assert get_method("HOG")().fit(train).sensor_parts(test) is None
    assert get_method("SRAL")().fit(train).sensor_parts(test) is None


def test_fast_frame_decisions_equal_frame_decisions():
    rng = np.random.default_rng(3)
    n_frames, per = 60, 5
    rows = pd.DataFrame({"scenario": np.repeat([1, 2, 3], n_frames * per // 3), "instance": 0,
                         "frame": np.repeat(np.arange(n_frames), per), "proposal": np.tile(np.arange(per), n_frames),
                         "timestamp_s": 0.0, "lux_norm": 0.5,
                         "has_person": np.repeat(rng.uniform(size=n_frames) < 0.7, per),
                         "iou": rng.uniform(size=n_frames * per), "label": 0})
    rows["score"] = np.round(rng.normal(size=len(rows)), 1)      # rounded: many ties, to the lowest proposal
    rows = rows.sample(frac=1.0, random_state=0).reset_index(drop=True)  # any row order
    want = frame_decisions(rows, 0.5).sort_values(["scenario", "instance", "frame"])["correct"].to_numpy()
    fast = Frames(rows, 0.5)
    np.testing.assert_array_equal(fast.correct(rows["score"].to_numpy()), want)


def hand_case():
    """Four frames of two proposals (0 = the person, IoU 0.9; 1 = background), b = 0:
    A (inst 1, dark): p0 C -1, D 2; p1 C 0.5, D 0   fused right, color wrong, depth right
    B (inst 1, bright): p0 C 2, D -1.5; p1 C 0, D 1  fused wrong, color right, depth wrong
    C (inst 2, dark): p0 C -1, D 2; p1 C 0, D 0.8    fused right, color wrong (best 0 is not > 0), depth right
    D (inst 2, bright): p0 C 1, D -2; p1 C 0.2, D -0.5  fused wrong (-0.3), color right, depth wrong
    Bright frames need w > 5/9 (B) and w > 2/3 (D): the lux-bin oracle picks 0.7 there, 0.5 in the dark."""
    frames = [("A", 1, 0.2, (-1, 2), (0.5, 0)), ("B", 1, 0.8, (2, -1.5), (0, 1)),
              ("C", 2, 0.2, (-1, 2), (0, 0.8)), ("D", 2, 0.8, (1, -2), (0.2, -0.5))]
    recs = []
    for f, (_, inst, lux, p0, p1) in enumerate(frames):
        for p, (c, d) in enumerate((p0, p1)):
            recs.append({"scenario": 2, "instance": inst, "frame": f, "proposal": p, "timestamp_s": float(f),
                         "lux": 1.0, "lux_norm": lux, "has_person": True, "iou": 0.9 if p == 0 else 0.0,
                         "label": 1 - p, "color_part": float(c), "depth_part": float(d)})
    t = pd.DataFrame(recs)
    parts = t[["color_part", "depth_part"]].assign(rest=0.0, depth_valid=np.where(t["proposal"] == 0, 0.0, 1.0))
    return t, (t["color_part"] + t["depth_part"]).to_numpy(), parts


def test_headroom_oracles_on_a_hand_made_case():
    rows, score, parts = hand_case()
    # training: one bright frame of the B kind (needs w > 5/9: the rule takes 0.6), none in the dark
    t_rows = rows[rows["frame"] == 1].assign(scenario=1, instance=7).reset_index(drop=True)
    t_parts = parts[rows["frame"] == 1].reset_index(drop=True)
    h = summarize_headroom(rows, {"M": score}, {"M": parts}, {"M": (t_rows, score[rows["frame"] == 1], t_parts)},
                           0.5, 2, 100, 0.95, 0)
    acc = h.table.set_index("variant")["frame_accuracy_pct"].to_dict()
    assert acc == pytest.approx({"as_is": 50.0, "color_only": 50.0, "depth_only": 50.0, "rule_training": 75.0,
                                 "oracle_lux_bins": 100.0, "oracle_per_frame": 100.0})
    gains = h.table.set_index("variant")["gain_points"]
    assert gains["oracle_lux_bins"] == pytest.approx(50.0) and gains["as_is"] == 0.0
    assert h.table.set_index("variant")["oracle"].to_dict() == {
        "as_is": False, "color_only": False, "depth_only": False, "rule_training": False,
        "oracle_lux_bins": True, "oracle_per_frame": True}
    w = h.weights.set_index(["chosen_on", "lux_low"])["color_weight"]
    assert w[("test frames (oracle)", 0.0)] == 0.5 and w[("test frames (oracle)", 0.5)] == pytest.approx(0.7)
    assert w[("Scenario I training frames", 0.0)] == 0.5 and w[("Scenario I training frames", 0.5)] == pytest.approx(0.6)
    s = h.sensors[h.sensors["scope"] == "all"].set_index("lux_low")
    assert s.loc[0.0, "color_frame_accuracy"] == 0.0 and s.loc[0.0, "depth_frame_accuracy"] == 1.0
    assert s.loc[0.5, "color_frame_accuracy"] == 1.0 and s.loc[0.5, "fused_frame_accuracy"] == 0.0
    # dark bin: person C = -1, -1 against background 0.5, 0: color AUC 0; depth 2, 2 against 0, 0.8: 1
    assert s.loc[0.0, "color_auc"] == 0.0 and s.loc[0.0, "depth_auc"] == 1.0
    assert s.loc[0.0, "blank_depth_share"] == 0.5                      # the person proposals' depth is blank
    assert s.loc[0.0, "color_spread"] == pytest.approx((0.75 + 0.5) / 2)   # |C0 - C1| / 2 per frame


def test_choice_ties_go_to_the_method_and_helpers():
    correct = np.ones((3, len(WEIGHTS)), dtype=bool)
    assert choose_weights(correct, np.ones(3), np.array([0, 0, 1]), 3).tolist() == [METHOD_AT] * 3
    assert auc(np.array([1.0, 1.0, 0.0]), np.array([1, 0, 0])) == pytest.approx(0.75)
    assert np.isnan(auc(np.array([1.0, 2.0]), np.array([1, 1])))
    np.testing.assert_allclose(within_frame_spread(np.array([1.0, 3.0, 5.0]), np.array([0, 0, 1]), 2), [1.0, 0.0])


# --- through `peac eval`: a plug-in that splits its score gets the section -----------------------
class SplitToy(Method):
    """score = x_HOG[0] + x_HOG-D[0] - 0.3: its color part, its depth part and a rest."""

    name = "SplitToy"
    consumes = "features"
    modalities = ("HOG", "HOG-D")

    def _fit(self, data):
        pass

    def _score(self, data):
        parts = self.sensor_parts(data)
        return parts.parts.sum(axis=1) + parts.rest

    def sensor_parts(self, data):
        X, layout = data.features.select_modalities(self.modalities)
        depth = layout[0][2]
        X = np.asarray(X, dtype=np.float64)
        return SensorParts(["color", "depth"], np.column_stack([X[:, 0], X[:, depth]]), np.full(len(X), -0.3))


@pytest.mark.slow
def test_eval_writes_the_headroom_and_claims_of_a_split_plugin(tmp_path, monkeypatch):
    registry.load_methods()
    monkeypatch.setitem(registry.METHODS, "SplitToy", SplitToy)
    cache_dir = write_cache(tmp_path / "cache")
    cfg = load_experiment_config(None, ["protocol.train_frames=30", "metrics.bootstrap_samples=200"])
    train(cache_dir, tmp_path / "run", cfg, methods=["SplitToy"], progress=False)
    for out in ("a", "b"):
        evaluate(tmp_path / "run", cache_dir, tmp_path / out, progress=False)
    rep = tmp_path / "a"
    for name in ("claims.csv", "headroom.csv", "headroom_weights.csv", "sensors_by_light.csv", "report.md",
                 "figures/headroom.png", "figures/sensors_by_light.png"):
        assert (rep / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name   # deterministic
    table = pd.read_csv(rep / "headroom.csv")
    assert set(table["method"]) == {"SplitToy"} and set(table["scenario"]) == {1, 2, 3}
    acc = table.set_index(["scenario", "variant"])["frame_accuracy_pct"]
    for s in (1, 2, 3):
        assert acc[(s, "oracle_lux_bins")] >= acc[(s, "as_is")] and acc[(s, "oracle_per_frame")] >= acc[(s, "as_is")]
    table1 = pd.read_csv(rep / "table1.csv").set_index("method")
    assert acc[(2, "as_is")] == pytest.approx(table1.loc["SplitToy", "scenario2_mean_pct"], abs=1e-6)
    rule = pd.read_csv(rep / "headroom_weights.csv")
    assert (rule[rule["chosen_on"] == "Scenario I training frames"]["n_frames"].sum()) == 30   # the training frames
    claims = pd.read_csv(rep / "claims.csv")
    assert set(claims["claim"]) == set("abcde") and (claims["claim_verdict"] == "undecided").all()   # no row ran
    report = (rep / "report.md").read_text()
    assert "## Does this run reproduce the paper?" in report and "## How much could adaptation gain here?" in report
    assert "ORACLE: best w per lux bin (test frames)" in report and "figures/headroom.png" in report
    res = json.loads((rep / "results.json").read_text())
    assert res["headroom"]["oracles"] == ["oracle_lux_bins", "oracle_per_frame"] and len(res["claims"]) == 5
