"""The metrics of the report (defined in docs/metrics.md).

Everything starts from one table of scored proposals (one row per proposal, with the
frame keys, ``iou``, ``label``, ``has_person``, ``timestamp_s``, ``lux_norm`` and the
method's ``score``). ``frame_decisions`` turns it into one decision per frame, the same
way for every method; the other functions compute per-instance figures from those
tables and summarize them over instances.

The per-instance figures are registered metrics (``register_metric``): per_instance.csv,
results.json, the report's table and (when asked) Table 1 show every registered one, in
registration order, so a new metric needs no edit elsewhere (docs/metrics.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

from peac.decisions import frame_decisions  # noqa: F401  (metrics.frame_decisions, the first step of every metric)
from peac.keys import FRAME_KEYS, INSTANCE_KEYS
HEADLINE = "frame_accuracy"  # Table 1's metric
# Counts of every instance, before its metrics in per_instance.csv.
INSTANCE_COUNTS = ["n_frames", "n_person_frames", "n_proposals"]


@dataclass(frozen=True)
class Settings:
    """The protocol's values a metric may depend on (``[metrics]`` of the experiment config)."""

    iou_threshold: float = 0.5
    max_gap_s: float = 1.0


@dataclass(frozen=True)
class Metric:
    """A per-instance figure of the report.

    ``compute(rows, frames, settings)`` gets one instance's scored proposal rows and its
    ``frame_decisions`` and returns one number. ``summarize`` gives every metric a mean,
    spread and bootstrap interval over instances, plus the named ``extra`` aggregates
    (a function of the per-instance column). Where it is shown:

    - ``per_instance.csv`` and ``results.json``: always, as column / key ``name``;
    - the report's "beside frame accuracy" table: column ``label``, the summary's ``shown``
      statistic times ``scale``, formatted with ``fmt``;
    - Table 1 (CSV and Markdown): when ``table1`` is true, a mean and interval per scenario.
    """

    name: str
    compute: Callable[[pd.DataFrame, pd.DataFrame, Settings], float]
    label: str
    fmt: str = ".2f"
    scale: float = 1.0
    shown: str = "mean"
    extra: dict[str, Callable[[pd.Series], Any]] = field(default_factory=dict)
    table1: bool = False

    def cell(self, summary: dict) -> str:
        """The report's text for this metric's summary (``-`` when there is no value)."""
        value = (summary.get(self.name) or {}).get(self.shown)
        if value is None:
            return "-"
        return format(value * self.scale if self.scale != 1 else value, self.fmt)


_REGISTRY: dict[str, Metric] = {}


def register_metric(name: str, label: str, **options) -> Callable:
    """Decorator: register ``compute(rows, frames, settings) -> float`` as metric ``name``
    (options: the other fields of ``Metric``). Metrics are reported in registration order."""

    def decorate(compute: Callable) -> Callable:
        if name in _REGISTRY or name in INSTANCE_KEYS or name in INSTANCE_COUNTS:
            raise ValueError(f"the name {name!r} is taken (by a registered metric or a per-instance column)")
        _REGISTRY[name] = Metric(name=name, compute=compute, label=label, **options)
        return compute

    return decorate


def unregister_metric(name: str) -> None:
    if name not in _REGISTRY:
        raise ValueError(f"no metric named {name!r}; registered: {', '.join(_REGISTRY)}")
    del _REGISTRY[name]


def registered_metrics() -> list[Metric]:
    """Every registered metric, in registration order (the order of their columns)."""
    return list(_REGISTRY.values())


def instance_columns() -> list[str]:
    """The columns of ``instance_metrics`` (and of per_instance.csv after ``method``)."""
    return [*INSTANCE_KEYS, *INSTANCE_COUNTS, *(m.name for m in registered_metrics())]


def proposal_scores(rows: pd.DataFrame) -> tuple[float, float]:
    """(accuracy, balanced accuracy) of the proposals' person / not-person classification.

    Balanced accuracy is the mean recall over the classes present (one class only: its recall).
    """
    pred = rows["score"].to_numpy(dtype=np.float64) > 0
    truth = rows["label"].to_numpy() == 1
    if len(truth) == 0:
        return float("nan"), float("nan")
    accuracy = float(np.mean(pred == truth))
    recalls = [float(np.mean(pred[truth == cls] == cls)) for cls in (True, False) if np.any(truth == cls)]
    return accuracy, float(np.mean(recalls))


def frame_durations(timestamps: np.ndarray) -> np.ndarray:
    """How long each frame is on screen: the time to the next frame; the last one gets the median step."""
    t = np.asarray(timestamps, dtype=np.float64)
    if len(t) < 2:
        return np.zeros(len(t))
    step = np.diff(t)
    return np.append(step, np.median(step))


LOSS_TOLERANCE_S = 1e-9  # a gap of exactly max_gap_s is no loss, whatever the rounding of its summed durations


def loss_events(timestamps: np.ndarray, hit: np.ndarray, max_gap_s: float,
                counted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The one definition of losing the person (docs/metrics.md, "Following"), for the open loop
    (``following``) and the closed loop (``peac.follow.metrics``).

    Over the ``counted`` frames (default: all) in the given (time) order, a *gap* is a maximal
    run of frames without a hit; its length is the summed duration of its frames
    (``frame_durations``: each lasts until the next frame, uncounted frames in between neither
    end the run nor add to it). A *loss* happens at the frame where a gap's length first
    exceeds ``max_gap_s``; a *re-acquisition* at the first hit after a loss. Returns the two
    as boolean arrays per frame, and the length of every gap in order."""
    t = np.asarray(timestamps, dtype=np.float64)
    hit = np.asarray(hit, dtype=bool)
    counted = np.ones(len(t), bool) if counted is None else np.asarray(counted, dtype=bool)
    dur = frame_durations(t)
    lost, back = np.zeros(len(t), bool), np.zeros(len(t), bool)
    gaps: list[float] = []
    length, in_gap, is_lost = 0.0, False, False
    for k in np.flatnonzero(counted):
        if hit[k]:
            if in_gap:
                gaps.append(length)
            back[k] = is_lost
            length, in_gap, is_lost = 0.0, False, False
            continue
        length += float(dur[k])
        in_gap = True
        if not is_lost and length > max_gap_s + LOSS_TOLERANCE_S:
            lost[k] = is_lost = True
    if in_gap:
        gaps.append(length)
    return lost, back, np.asarray(gaps, dtype=np.float64)


def following(frames: pd.DataFrame, max_gap_s: float = 1.0) -> tuple[int, float]:
    """(losses, longest gap in s) of one instance's frame decisions (``loss_events`` over its
    labelled frames in time order: frames without a person neither end a gap nor add to it)."""
    f = frames.sort_values("timestamp_s", kind="stable")
    lost, _, gaps = loss_events(f["timestamp_s"].to_numpy(), f["hit"].to_numpy(dtype=bool), max_gap_s,
                                counted=f["has_person"].to_numpy(dtype=bool))
    return int(lost.sum()), float(gaps.max()) if len(gaps) else 0.0


def instance_metrics(rows: pd.DataFrame, frames: pd.DataFrame, max_gap_s: float = 1.0,
                     iou_threshold: float = 0.5) -> pd.DataFrame:
    """One row per instance: its counts, then every registered metric (``instance_columns``)."""
    settings = Settings(iou_threshold=iou_threshold, max_gap_s=max_gap_s)
    chosen = registered_metrics()
    records = []
    row_groups = dict(iter(rows.groupby(INSTANCE_KEYS, sort=True)))
    for key, f in frames.groupby(INSTANCE_KEYS, sort=True):
        r = row_groups[key]
        record = {
            "scenario": int(key[0]),
            "instance": int(key[1]),
            "n_frames": int(len(f)),
            "n_person_frames": int(f["has_person"].sum()),
            "n_proposals": int(len(r)),
        }
        for metric in chosen:
            record[metric.name] = metric.compute(r, f, settings)
        records.append(record)
    return pd.DataFrame.from_records(records, columns=instance_columns())


# --- the built-in metrics (docs/metrics.md), in the order of their columns ---------------
@register_metric("frame_accuracy", "Frame acc. (%)", scale=100.0, table1=True)
def _frame_accuracy(rows: pd.DataFrame, frames: pd.DataFrame, settings: Settings) -> float:
    return float(frames["correct"].mean())


@register_metric("proposal_accuracy", "Proposal acc. (%)", scale=100.0)
def _proposal_accuracy(rows: pd.DataFrame, frames: pd.DataFrame, settings: Settings) -> float:
    return proposal_scores(rows)[0]


@register_metric("balanced_accuracy", "Balanced acc. (%)", scale=100.0)
def _balanced_accuracy(rows: pd.DataFrame, frames: pd.DataFrame, settings: Settings) -> float:
    return proposal_scores(rows)[1]


@register_metric("losses", "Losses per instance", extra={"total": lambda col: int(col.sum())})
def _losses(rows: pd.DataFrame, frames: pd.DataFrame, settings: Settings) -> int:
    return following(frames, settings.max_gap_s)[0]


@register_metric("longest_gap_s", "Longest gap (s)", fmt=".1f", shown="max",
                 extra={"max": lambda col: float(col.max()) if len(col) else float("nan")})
def _longest_gap(rows: pd.DataFrame, frames: pd.DataFrame, settings: Settings) -> float:
    return following(frames, settings.max_gap_s)[1]


def bootstrap_interval(values: np.ndarray, samples: int, confidence: float, rng: np.random.Generator) -> tuple[float, float]:
    """Percentile interval of the mean, resampling the values (instances) with replacement."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan")
    if len(v) == 1 or samples <= 0:
        return float(v.mean()), float(v.mean())
    means = v[rng.integers(0, len(v), size=(samples, len(v)))].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(means, [tail, 1.0 - tail])
    return float(lo), float(hi)


def summarize(per_instance: pd.DataFrame, samples: int = 1000, confidence: float = 0.95, seed: int = 0) -> dict:
    """Mean over instances, spread (sample std) and bootstrap interval of every registered metric
    (with its ``extra`` aggregates).

    The bootstrap draws depend only on ``seed`` and the number of instances, so methods
    scored on the same instances are resampled identically (a paired comparison).
    """
    out = {"n_instances": int(len(per_instance))}
    for metric in registered_metrics():
        if metric.name not in per_instance.columns:  # scores summarized before the metric was registered
            continue
        v = per_instance[metric.name].to_numpy(dtype=np.float64)
        v = v[~np.isnan(v)]
        rng = np.random.default_rng([seed, len(v)])
        lo, hi = bootstrap_interval(v, samples, confidence, rng)
        out[metric.name] = {
            "mean": float(v.mean()) if len(v) else float("nan"),
            "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
            "ci_low": lo,
            "ci_high": hi,
        }
        for key, aggregate in metric.extra.items():
            out[metric.name][key] = aggregate(per_instance[metric.name])
    return out


def accuracy_by_light(frames: pd.DataFrame, bins: int = 10) -> pd.DataFrame:
    """Frame accuracy of all the given frames pooled per equal-width bin of normalized lux."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    lux = frames["lux_norm"].to_numpy(dtype=np.float64)
    ok = ~np.isnan(lux)
    which = np.clip(np.floor(lux[ok] * bins).astype(np.int64), 0, bins - 1)
    correct = frames["correct"].to_numpy(dtype=np.float64)[ok]
    n = np.bincount(which, minlength=bins)
    k = np.bincount(which, weights=correct, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        acc = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    return pd.DataFrame({"lux_low": edges[:-1], "lux_high": edges[1:], "n_frames": n, "frame_accuracy": acc})
