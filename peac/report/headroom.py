"""How much could adaptation gain on this data? The headroom section of the report.

For every method whose score splits into a color part C, a depth part D and a rest b
(``Method.sensor_parts``, score = C + D + b; docs/metrics.md "Sensor parts"), the mix

    m(w) = 2 w C + 2 (1 - w) D + b = score + (2 w - 1) (C - D)

re-weights the two sensors: w = 0.5 is the method itself (computed as its own score, so
exactly), w = 1 color only, w = 0 depth only. Per test scenario, frame accuracy (the mean
over instances, as Table 1) of:

- ``as_is``: the method (w = 0.5);
- ``color_only``, ``depth_only``: w = 1 and w = 0 on every frame;
- ``oracle_lux_bins``: an **oracle**: one weight per lux bin, chosen on the scenario's test
  frames themselves (the ceiling of any lux-driven re-weighting);
- ``oracle_per_frame``: an **oracle**: per frame the best of color only, depth only and fused
  (the ceiling of any sensor selection);
- ``rule_training``: one weight per lux bin chosen on the Scenario I training frames the
  methods were fitted on (no test frame), w = 0.5 in a bin without training frames.

Weights are taken from ``WEIGHTS`` (0, 0.05, ..., 1); a bin's weight maximizes the bin's share
of the instance-mean frame accuracy (each frame counts 1 / its instance's frames), ties going to
the weight nearest 0.5, then the smaller. Every variant gets a bootstrap interval over instances
(the report's draws). ``sensors_by_light`` gives, per lux bin, what each sensor achieves alone:
frame accuracy, the proposal AUC of its part, the within-frame spread of its part and the share
of proposals whose depth is blank.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import rankdata

from peac.keys import FRAME_KEYS
from peac.report.metrics import bootstrap_interval
from peac.report.names import HEADROOM_CSV, HEADROOM_WEIGHTS_CSV, SENSORS_BY_LIGHT_CSV
from peac.report.tables import write_csv

WEIGHTS = np.arange(21) / 20.0           # the color weights w tried; 0.5 (the method) is WEIGHTS[10]
METHOD_AT = 10
BLANK_DEPTH_VALID = 0.1                  # a proposal's depth is blank below this fraction of valid depth pixels
PART_COLUMNS = ["color_part", "depth_part", "rest"]
VARIANTS = {
    "as_is": "the method as it is (w = 0.5)",
    "color_only": "color part only (w = 1)",
    "depth_only": "depth part only (w = 0)",
    "rule_training": "lux-bin weights chosen on Scenario I training frames",
    "oracle_lux_bins": "oracle: one weight per lux bin, chosen on the test frames",
    "oracle_per_frame": "oracle: best of color-only, depth-only, fused per frame",
}
ORACLES = ("oracle_lux_bins", "oracle_per_frame")


def part_rows(method, data, n_rows: int) -> pd.DataFrame | None:
    """``color_part``, ``depth_part``, ``rest`` and the proposals' ``depth_valid`` for every row of
    ``data``, or None for a method without a color and a depth part."""
    sp = method.sensor_parts(data)
    if sp is None or not {"color", "depth"} <= set(sp.sensors):
        return None
    parts = np.asarray(sp.parts, dtype=np.float64)
    keys = data.features.keys
    valid = keys["depth_valid"].to_numpy(dtype=np.float64) if "depth_valid" in keys.columns else np.full(n_rows, np.nan)
    return pd.DataFrame({"color_part": parts[:, sp.sensors.index("color")],
                         "depth_part": parts[:, sp.sensors.index("depth")],
                         "rest": np.asarray(sp.rest, dtype=np.float64).reshape(-1), "depth_valid": valid})


# --- frame decisions of many mixes at once ------------------------------------------------------------
class Frames:
    """Proposal rows grouped by frame once, so that the frame decision (``peac.decisions``: the
    best-scoring proposal, ties to the lowest proposal number; a person when its score is > 0)
    of many scores can be taken in linear time each."""

    def __init__(self, rows: pd.DataFrame, iou_threshold: float):
        order = np.lexsort([rows["proposal"].to_numpy()] + [rows[k].to_numpy() for k in reversed(FRAME_KEYS)])
        self.order = order
        r = rows.iloc[order]
        keys = r[FRAME_KEYS].to_numpy()
        new = np.ones(len(r), dtype=bool)
        new[1:] = np.any(keys[1:] != keys[:-1], axis=1)
        self.starts = np.flatnonzero(new)
        self.code = np.cumsum(new) - 1
        self.n = len(self.starts)
        first = r.iloc[self.starts]
        self.keys = first[FRAME_KEYS + ["lux_norm"]].reset_index(drop=True)
        self.has_person = first["has_person"].to_numpy(dtype=bool)
        self.iou_ok = r["iou"].to_numpy(dtype=np.float64) >= iou_threshold
        inst = self.keys.groupby(["scenario", "instance"], sort=True).ngroup().to_numpy()
        self.instance = inst
        # each frame's share of its scenario's instance-mean accuracy (times the instance count)
        self.weight = 1.0 / np.bincount(inst)[inst]

    def correct(self, score: np.ndarray) -> np.ndarray:
        """(frames,) whether each frame is right when its proposals score ``score`` (rows in the
        order they were given)."""
        m = np.asarray(score, dtype=np.float64)[self.order]
        best = np.maximum.reduceat(m, self.starts)
        at = np.flatnonzero(m == best[self.code])
        first = at[np.unique(self.code[at], return_index=True)[1]]     # lowest proposal among the best
        if len(first) != self.n:
            raise ValueError("a frame has no finite best score (NaN scores)")
        decided = best > 0
        return np.where(self.has_person, decided & self.iou_ok[first], ~decided)


def mix_correct(frames: Frames, score: np.ndarray, parts: pd.DataFrame) -> np.ndarray:
    """(frames, len(WEIGHTS)) frame correctness of m(w) for every w of ``WEIGHTS``."""
    diff = parts["color_part"].to_numpy(dtype=np.float64) - parts["depth_part"].to_numpy(dtype=np.float64)
    score = np.asarray(score, dtype=np.float64)
    out = np.empty((frames.n, len(WEIGHTS)), dtype=bool)
    for k, w in enumerate(WEIGHTS):
        out[:, k] = frames.correct(score if k == METHOD_AT else score + (2.0 * w - 1.0) * diff)
    return out


def lux_bins(lux_norm: np.ndarray, bins: int) -> np.ndarray:
    """The equal-width bin of normalized lux of each frame (as ``metrics.accuracy_by_light``); -1 without lux."""
    lux = np.asarray(lux_norm, dtype=np.float64)
    out = np.full(len(lux), -1, dtype=np.int64)
    ok = ~np.isnan(lux)
    out[ok] = np.clip(np.floor(lux[ok] * bins).astype(np.int64), 0, bins - 1)
    return out


def choose_weights(correct: np.ndarray, weight: np.ndarray, which_bin: np.ndarray, bins: int) -> np.ndarray:
    """(bins,) per lux bin the index into ``WEIGHTS`` of largest weighted frame accuracy; ties go to
    the weight nearest 0.5, then the smaller; a bin without frames keeps the method (0.5)."""
    choice = np.full(bins, METHOD_AT, dtype=np.int64)
    preference = np.lexsort((np.arange(len(WEIGHTS)), np.abs(np.arange(len(WEIGHTS)) - METHOD_AT)))
    for b in range(bins):
        at = which_bin == b
        if not at.any():
            continue
        value = (correct[at] * weight[at, None]).sum(axis=0)
        best = value.max()
        choice[b] = next(k for k in preference if value[k] >= best - 1e-12 * max(1.0, abs(best)))
    return choice


@dataclass
class Headroom:
    """The headroom section as data: ``headroom.csv``, ``headroom_weights.csv``,
    ``sensors_by_light.csv`` and what results.json records."""

    table: pd.DataFrame
    weights: pd.DataFrame
    sensors: pd.DataFrame
    info: dict


def instance_accuracy(frames: Frames, correct: np.ndarray) -> pd.DataFrame:
    t = frames.keys[["scenario", "instance"]].assign(correct=correct.astype(np.float64))
    return t.groupby(["scenario", "instance"], sort=True)["correct"].mean().reset_index()


def summarize_headroom(rows: pd.DataFrame, scores: dict[str, np.ndarray], parts: dict[str, pd.DataFrame],
                       train: dict[str, tuple[pd.DataFrame, np.ndarray, pd.DataFrame]], iou_threshold: float,
                       bins: int, samples: int, confidence: float, seed: int) -> Headroom | None:
    """``rows``: the test proposal rows; ``scores``/``parts``: per method with sensor parts, its
    score and ``part_rows`` aligned with ``rows``; ``train``: per method, the Scenario I training
    rows, their scores and parts (for ``rule_training``; a method missing there keeps w = 0.5)."""
    if not parts:
        return None
    frames = Frames(rows, iou_threshold)
    which = lux_bins(frames.keys["lux_norm"].to_numpy(), bins)
    scen = frames.keys["scenario"].to_numpy()
    edges = np.linspace(0.0, 1.0, bins + 1)
    records, weight_records, info = [], [], {}
    for name, p in parts.items():
        correct = mix_correct(frames, scores[name], p)
        variants = {
            "as_is": correct[:, METHOD_AT],
            "color_only": correct[:, -1],
            "depth_only": correct[:, 0],
            "oracle_per_frame": correct[:, [0, METHOD_AT, -1]].any(axis=1),
        }
        # lux-bin weights on the training frames
        rule = np.full(bins, METHOD_AT, dtype=np.int64)
        train_counts = np.zeros(bins, dtype=np.int64)
        if name in train:
            t_rows, t_score, t_parts = train[name]
            t_frames = Frames(t_rows, iou_threshold)
            t_which = lux_bins(t_frames.keys["lux_norm"].to_numpy(), bins)
            rule = choose_weights(mix_correct(t_frames, t_score, t_parts), t_frames.weight, t_which, bins)
            train_counts = np.bincount(t_which[t_which >= 0], minlength=bins)
        for b in range(bins):
            weight_records.append({"method": name, "chosen_on": "Scenario I training frames", "scenario": 1,
                                   "lux_low": edges[b], "lux_high": edges[b + 1], "n_frames": int(train_counts[b]),
                                   "color_weight": WEIGHTS[rule[b]]})
        pick = np.where(which >= 0, rule[np.maximum(which, 0)], METHOD_AT)
        variants["rule_training"] = correct[np.arange(frames.n), pick]
        # the oracle: per scenario and lux bin, on the test frames
        oracle = variants["as_is"].copy()
        for s in sorted(set(scen.tolist())):
            at = scen == s
            choice = choose_weights(correct[at], frames.weight[at], which[at], bins)
            sel = np.where(which[at] >= 0, choice[np.maximum(which[at], 0)], METHOD_AT)
            oracle[at] = correct[at][np.arange(int(at.sum())), sel]
            counts = np.bincount(which[at][which[at] >= 0], minlength=bins)
            for b in range(bins):
                weight_records.append({"method": name, "chosen_on": "test frames (oracle)", "scenario": int(s),
                                       "lux_low": edges[b], "lux_high": edges[b + 1], "n_frames": int(counts[b]),
                                       "color_weight": WEIGHTS[choice[b]] if counts[b] else np.nan})
        variants["oracle_lux_bins"] = oracle
        info[name] = {"training_rows": name in train}
        for s in sorted(set(scen.tolist())):
            base = None
            for variant in VARIANTS:
                per = instance_accuracy(frames, variants[variant])
                v = per[per["scenario"] == s]["correct"].to_numpy(dtype=np.float64)
                lo, hi = bootstrap_interval(v, samples, confidence, np.random.default_rng([seed, len(v)]))
                mean = float(v.mean()) if len(v) else np.nan
                base = mean if variant == "as_is" else base
                records.append({"method": name, "scenario": int(s), "variant": variant, "oracle": variant in ORACLES,
                                "description": VARIANTS[variant], "frame_accuracy_pct": 100 * mean,
                                "ci_low_pct": 100 * lo, "ci_high_pct": 100 * hi,
                                "gain_points": 100 * (mean - base), "n_instances": int(len(v))})
    table = pd.DataFrame.from_records(records)
    weights = pd.DataFrame.from_records(weight_records)
    sensors = sensors_by_light(rows, scores, parts, frames, bins)
    info = {"weights": [float(w) for w in WEIGHTS], "blank_depth_valid": BLANK_DEPTH_VALID, "methods": info,
            "variants": VARIANTS, "oracles": list(ORACLES),
            "gains": {name: {str(s): {v: float(g["gain_points"].iloc[0]) for v, g in t.groupby("variant", sort=False)}
                             for s, t in table[table["method"] == name].groupby("scenario", sort=True)}
                      for name in parts}}
    return Headroom(table, weights, sensors, info)


# --- what each sensor achieves alone, per lux bin -------------------------------------------------
def auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve of ``score`` for ``label`` = 1 (ties count half); NaN with one class."""
    pos = label == 1
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def within_frame_spread(values: np.ndarray, code: np.ndarray, n: int) -> np.ndarray:
    """(frames,) the standard deviation (over its proposals) of ``values`` in each frame."""
    count = np.bincount(code, minlength=n)
    mean = np.bincount(code, weights=values, minlength=n) / np.maximum(count, 1)
    return np.sqrt(np.bincount(code, weights=(values - mean[code]) ** 2, minlength=n) / np.maximum(count, 1))


def sensors_by_light(rows: pd.DataFrame, scores: dict[str, np.ndarray], parts: dict[str, pd.DataFrame],
                     frames: Frames, bins: int) -> pd.DataFrame:
    """sensors_by_light.csv: per method, scope (``all``, then ``scenarioS``) and lux bin."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    row_bin = lux_bins(rows["lux_norm"].to_numpy(), bins)
    row_scen = rows["scenario"].to_numpy()
    label = rows["label"].to_numpy()
    frame_bin = lux_bins(frames.keys["lux_norm"].to_numpy(), bins)
    frame_scen = frames.keys["scenario"].to_numpy()
    code = np.empty(len(rows), dtype=np.int64)
    code[frames.order] = frames.code                                    # each row's frame
    records = []
    for name, p in parts.items():
        score = np.asarray(scores[name], dtype=np.float64)
        C, D = p["color_part"].to_numpy(dtype=np.float64), p["depth_part"].to_numpy(dtype=np.float64)
        ok = {"color": frames.correct(score + (C - D)), "depth": frames.correct(score - (C - D)),
              "fused": frames.correct(score)}
        spread = {"color": within_frame_spread(C, code, frames.n), "depth": within_frame_spread(D, code, frames.n)}
        blank = p["depth_valid"].to_numpy(dtype=np.float64) < BLANK_DEPTH_VALID
        has_valid = ~np.isnan(p["depth_valid"].to_numpy(dtype=np.float64))
        scopes = [("all", None)] + [(f"scenario{int(s)}", int(s)) for s in sorted(set(frame_scen.tolist()))]
        for scope, s in scopes:
            for b in range(bins):
                fa = (frame_bin == b) & (True if s is None else frame_scen == s)
                ra = (row_bin == b) & (True if s is None else row_scen == s)
                rec = {"method": name, "scope": scope, "lux_low": edges[b], "lux_high": edges[b + 1],
                       "n_frames": int(fa.sum()), "n_proposals": int(ra.sum())}
                for k in ("color", "depth", "fused"):
                    rec[f"{k}_frame_accuracy"] = float(ok[k][fa].mean()) if fa.any() else np.nan
                rec["color_auc"] = auc(C[ra], label[ra]) if ra.any() else np.nan
                rec["depth_auc"] = auc(D[ra], label[ra]) if ra.any() else np.nan
                rec["fused_auc"] = auc(score[ra], label[ra]) if ra.any() else np.nan
                for k in ("color", "depth"):
                    rec[f"{k}_spread"] = float(spread[k][fa].mean()) if fa.any() else np.nan
                rec["blank_depth_share"] = float(blank[ra & has_valid].mean()) if (ra & has_valid).any() else np.nan
                records.append(rec)
    return pd.DataFrame.from_records(records)


def write_headroom(out, headroom: Headroom | None) -> None:
    """headroom.csv, headroom_weights.csv and sensors_by_light.csv into the report folder (removed
    when no method splits its score)."""
    out = Path(out)
    files = {HEADROOM_CSV: None, HEADROOM_WEIGHTS_CSV: None, SENSORS_BY_LIGHT_CSV: None}
    if headroom is not None:
        files = {HEADROOM_CSV: headroom.table, HEADROOM_WEIGHTS_CSV: headroom.weights,
                 SENSORS_BY_LIGHT_CSV: headroom.sensors}
    for fname, table in files.items():
        if table is None:
            (out / fname).unlink(missing_ok=True)
        else:
            write_csv(out / fname, table)
