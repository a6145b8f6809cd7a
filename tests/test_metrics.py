"""Every metric of docs/metrics.md pinned on cases small enough to compute by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from peac.report import metrics


def rows_of(frames: list[dict]) -> pd.DataFrame:
    """Proposal rows from a compact description: per frame, has_person and [(score, iou), ...]."""
    recs = []
    for f, fr in enumerate(frames):
        for p, (score, iou) in enumerate(fr["proposals"]):
            recs.append({
                "scenario": fr.get("scenario", 1), "instance": fr.get("instance", 1), "frame": f, "proposal": p,
                "timestamp_s": fr.get("t", f / 30), "lux_norm": fr.get("lux", 0.5), "has_person": fr["person"],
                "iou": iou, "label": int(iou >= 0.5), "score": score,
            })
    return pd.DataFrame(recs)


# frame -> (right?) by the rule: best proposal; person when score > 0; IoU >= 0.5 on labelled frames
@pytest.mark.parametrize(
    "person, proposals, correct, hit",
    [
        (True, [(0.5, 0.7), (0.9, 0.2)], False, False),    # the best-scoring proposal misses the person
        (True, [(0.9, 0.7), (0.5, 0.2)], True, True),      # the best-scoring proposal is on the person
        (True, [(-0.1, 0.9), (-0.3, 0.0)], False, False),  # nothing claimed although a person is there
        (True, [(0.3, 0.5)], True, True),                  # IoU exactly at the threshold counts
        (True, [(0.0, 0.9)], False, False),                # score 0 is not "person" (strictly > 0)
        (False, [(-0.2, 0.0), (-0.5, 0.0)], True, False),  # no person, none claimed: right
        (False, [(0.1, 0.0), (-0.5, 0.0)], False, False),  # no person, one claimed: wrong
        (True, [(0.4, 0.1), (0.4, 0.8)], False, False),    # a tie goes to the lower proposal number
    ],
)
def test_frame_decision(person, proposals, correct, hit):
    frames = metrics.frame_decisions(rows_of([{"person": person, "proposals": proposals}]))
    assert len(frames) == 1
    assert bool(frames["correct"].iloc[0]) is correct
    assert bool(frames["hit"].iloc[0]) is hit


def test_frame_accuracy_of_an_instance():
    rows = rows_of([
        {"person": True, "proposals": [(0.9, 0.7), (0.1, 0.0)]},   # right
        {"person": True, "proposals": [(0.9, 0.1), (0.1, 0.8)]},   # wrong
        {"person": False, "proposals": [(-1.0, 0.0), (-2.0, 0.0)]},  # right
        {"person": False, "proposals": [(0.5, 0.0), (-2.0, 0.0)]},  # wrong
        {"person": True, "proposals": [(2.0, 0.55), (1.0, 0.9)]},  # right
    ])
    frames = metrics.frame_decisions(rows)
    inst = metrics.instance_metrics(rows, frames)
    assert inst["frame_accuracy"].iloc[0] == pytest.approx(3 / 5)
    assert inst["n_frames"].iloc[0] == 5 and inst["n_person_frames"].iloc[0] == 3 and inst["n_proposals"].iloc[0] == 10


@pytest.mark.parametrize(
    "scores, labels, accuracy, balanced",
    [
        # 3 positives (2 found), 5 negatives (4 rejected): acc 6/8, balanced (2/3 + 4/5) / 2
        ([1, 1, -1, -1, -1, -1, -1, 1], [1, 1, 1, 0, 0, 0, 0, 0], 6 / 8, (2 / 3 + 4 / 5) / 2),
        ([-1, -1, -1, -1], [0, 0, 0, 1], 3 / 4, (0 + 1) / 2),  # "never person" is only half right balanced
        ([-1, 1], [0, 0], 1 / 2, 1 / 2),                        # one class only: its recall
    ],
)
def test_proposal_accuracy(scores, labels, accuracy, balanced):
    rows = pd.DataFrame({"score": scores, "label": labels})
    acc, bal = metrics.proposal_scores(rows)
    assert acc == pytest.approx(accuracy)
    assert bal == pytest.approx(balanced)


def following_frames(pattern: str, step: float = 0.25) -> pd.DataFrame:
    """'H' = hit, 'M' = labelled person missed, '.' = no person labelled; one frame every `step` s."""
    return pd.DataFrame({
        "timestamp_s": np.arange(len(pattern)) * step,
        "has_person": [c != "." for c in pattern],
        "hit": [c == "H" for c in pattern],
    })


@pytest.mark.parametrize(
    "pattern, max_gap, losses, longest",
    [
        ("HMMMMMHMMH", 1.0, 1, 1.25),   # gaps of 5 and 2 frames: 1.25 s and 0.5 s
        ("HMMMMMHMMH", 0.4, 2, 1.25),
        ("HMMMMMHMMH", 2.0, 0, 1.25),
        ("HMMMMHMMH", 1.0, 0, 1.0),     # exactly 1 s is not *more* than 1 s
        ("HMM....MMMH", 1.0, 1, 1.25),  # unlabelled frames neither end a gap nor add to it
        ("HHHH", 1.0, 0, 0.0),
        ("MMMMMMMMMM", 1.0, 1, 2.5),    # never found: one loss as long as the run (last frame: median step)
        ("....", 1.0, 0, 0.0),
    ],
)
def test_following(pattern, max_gap, losses, longest):
    got_losses, got_longest = metrics.following(following_frames(pattern), max_gap)
    assert got_losses == losses
    assert got_longest == pytest.approx(longest)


def test_following_uses_timestamps_not_frame_counts():
    # 4 missed frames, but a 2 s hole between the 2nd and 3rd: 0.1 + 2.0 + 0.1 + 0.1 (median step) s
    frames = pd.DataFrame({"timestamp_s": [0.0, 0.1, 0.2, 2.2, 2.3, 2.4], "has_person": [True] * 6,
                           "hit": [True, False, False, False, False, True]})
    losses, longest = metrics.following(frames, 1.0)
    assert losses == 1
    assert longest == pytest.approx(0.1 + 2.0 + 0.1 + 0.1)


def test_a_gap_of_exactly_max_gap_s_is_no_loss_whatever_the_rounding_of_its_durations():
    # frames 6-10 of a 5 Hz instance are missed: 1 s exactly, but the five steps of the
    # timestamps k / 5 sum to 1.0000000000000002
    frames = pd.DataFrame({"timestamp_s": np.arange(16) / 5, "has_person": True, "hit": [k not in range(6, 11) for k in range(16)]})
    assert metrics.frame_durations(frames["timestamp_s"].to_numpy())[6:11].sum() > 1.0
    assert metrics.following(frames, 1.0) == (0, pytest.approx(1.0))
    frames.loc[11, "hit"] = False  # one frame more is a loss
    assert metrics.following(frames, 1.0)[0] == 1


def test_loss_events_mark_where_a_gap_first_exceeds_the_setting_and_the_hit_that_ends_it():
    hit = np.array([c == "H" for c in "HMMMMMMHHMMH"])
    lost, back, gaps = metrics.loss_events(np.arange(12) * 0.25, hit, 1.0)
    assert np.flatnonzero(lost).tolist() == [5] and np.flatnonzero(back).tolist() == [7]  # 1.25 s at frame 5
    np.testing.assert_allclose(gaps, [1.5, 0.5])
    counted = np.array([c != "." for c in "HMM..MMMH"])  # uncounted frames neither end a gap nor add to it
    lost, back, gaps = metrics.loss_events(np.arange(9) * 0.25, np.array([c == "H" for c in "HMM..MMMH"]), 1.0, counted)
    assert np.flatnonzero(lost).tolist() == [7] and np.flatnonzero(back).tolist() == [8] and gaps.tolist() == [1.25]


def test_bootstrap_interval_by_hand():
    rng = np.random.default_rng(0)
    # two instances, 0 and 1: resampled means are 0, 0.5, 1 with probability 1/4, 1/2, 1/4,
    # so the 2.5% and 97.5% quantiles are 0 and 1
    lo, hi = metrics.bootstrap_interval(np.array([0.0, 1.0]), 4000, 0.95, rng)
    assert (lo, hi) == (0.0, 1.0)
    # a 50% interval of the same: quantiles 0.25 and 0.75 fall on 0.5
    lo, hi = metrics.bootstrap_interval(np.array([0.0, 1.0]), 4000, 0.5, rng)
    assert (lo, hi) == (0.5, 0.5)
    assert metrics.bootstrap_interval(np.array([0.7]), 1000, 0.95, rng) == (0.7, 0.7)
    assert metrics.bootstrap_interval(np.array([0.3, 0.3, 0.3]), 1000, 0.95, rng) == pytest.approx((0.3, 0.3))


def test_summarize_mean_spread_and_seeded_interval():
    per_instance = pd.DataFrame({
        "frame_accuracy": [0.5, 1.0], "proposal_accuracy": [0.8, 0.9], "balanced_accuracy": [0.6, 0.7],
        "losses": [2, 0], "longest_gap_s": [3.5, 0.25],
    })
    s = metrics.summarize(per_instance, samples=500, confidence=0.95, seed=3)
    assert s["n_instances"] == 2
    assert s["frame_accuracy"]["mean"] == pytest.approx(0.75)
    assert s["frame_accuracy"]["std"] == pytest.approx(math.sqrt(0.125))  # sample std of 0.5, 1.0
    assert s["losses"]["total"] == 2 and s["losses"]["mean"] == pytest.approx(1.0)
    assert s["longest_gap_s"]["max"] == pytest.approx(3.5)
    assert 0.5 <= s["frame_accuracy"]["ci_low"] <= 0.75 <= s["frame_accuracy"]["ci_high"] <= 1.0
    assert metrics.summarize(per_instance, 500, 0.95, seed=3) == s  # seeded: the same interval again


def test_accuracy_by_light_bins():
    frames = pd.DataFrame({
        "lux_norm": [0.05, 0.15, 0.19, 1.0, 0.95, np.nan],
        "correct": [True, True, False, True, False, True],
    })
    t = metrics.accuracy_by_light(frames, bins=10)
    assert t["n_frames"].tolist() == [1, 2, 0, 0, 0, 0, 0, 0, 0, 2]  # 1.0 falls in the last bin, NaN in none
    assert t["frame_accuracy"].iloc[0] == 1.0
    assert t["frame_accuracy"].iloc[1] == pytest.approx(0.5)
    assert np.isnan(t["frame_accuracy"].iloc[2])
    assert t["frame_accuracy"].iloc[9] == pytest.approx(0.5)
    assert t["lux_low"].iloc[1] == pytest.approx(0.1) and t["lux_high"].iloc[1] == pytest.approx(0.2)


def test_metrics_per_instance_are_kept_apart():
    rows = pd.concat([
        rows_of([{"person": True, "proposals": [(1.0, 0.9)], "instance": 1}]),
        rows_of([{"person": True, "proposals": [(-1.0, 0.9)], "instance": 2}]),
    ], ignore_index=True)
    inst = metrics.instance_metrics(rows, metrics.frame_decisions(rows))
    assert inst["instance"].tolist() == [1, 2]
    assert inst["frame_accuracy"].tolist() == [1.0, 0.0]
