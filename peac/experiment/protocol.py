"""The experiment protocol: the config, the train/test split, and the training frames.

The paper trains on about 4,000 frames of Scenario I and tests on five held-out
Scenario I instances and on every instance of Scenarios II and III. ``make_split``
applies that rule to whatever instances a cache holds; ``select_training_frames``
picks at most ``train_frames`` frames spread evenly over the training instances and
evenly in time within each.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from peac.config import default_config_path, from_table, load_config, merge
from peac.errors import PeacError
from peac.report.tables import SCENARIOS
from peac.experiment.config_check import check_claims, check_layer, check_methods, check_report

Instance = tuple[int, int]  # (scenario, instance)


# --- the config -------------------------------------------------------------------------
def parse_override(item: str) -> dict[str, Any]:
    """``"a.b=VALUE"`` -> ``{"a": {"b": VALUE}}``; VALUE is read as TOML, else kept as a string."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise PeacError(f"--set {item!r}: expected TABLE.KEY=VALUE")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    out: dict[str, Any] = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def load_experiment_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> dict[str, Any]:
    """The shipped ``configs/experiment.toml`` merged with the user's file and ``--set`` items.

    A user's file only needs the values it changes; everything else keeps its default.
    The file and each ``--set`` item are checked as they are merged in (unknown tables and
    keys, types, ranges), so an error names the one that caused it.
    """
    shipped = load_config("experiment")
    layers = [(load_config("experiment", path), str(path))] if path is not None else []
    layers += [(parse_override(item), f"--set {item}") for item in overrides]
    cfg = shipped
    for layer, source in layers:
        check_layer(layer, shipped, source)
        cfg = merge(cfg, layer)
        Protocol.from_config(cfg, source=source)
        check_report(cfg, source)
        check_claims(cfg, source)
        check_methods(layer, cfg, source)
    if not layers:
        Protocol.from_config(cfg, source=str(default_config_path("experiment")))
    return cfg


def _at(key: str) -> dict[str, str]:
    return {"key": key}


@dataclass(frozen=True)
class Protocol:
    """The ``[protocol]`` and ``[metrics]`` tables of the experiment config."""

    train_scenario: int = field(default=1, metadata=_at("protocol.train_scenario"))
    train_frames: int = field(default=4000, metadata=_at("protocol.train_frames"))
    held_out: int = field(default=5, metadata=_at("protocol.held_out"))
    test_scenarios: tuple[int, ...] = field(default=(2, 3), metadata=_at("protocol.test_scenarios"))
    iou_threshold: float = field(default=0.5, metadata=_at("metrics.iou_threshold"))
    bootstrap_samples: int = field(default=1000, metadata=_at("metrics.bootstrap_samples"))
    confidence: float = field(default=0.95, metadata=_at("metrics.confidence"))
    seed: int = field(default=0, metadata=_at("metrics.seed"))
    max_gap_s: float = field(default=1.0, metadata=_at("metrics.max_gap_s"))
    light_bins: int = field(default=10, metadata=_at("metrics.light_bins"))

    @classmethod
    def from_config(cls, cfg: dict[str, Any], source: str = "experiment config") -> "Protocol":
        """From a whole experiment config (its other tables are checked by ``config_check``)."""
        return from_table(cls, {t: cfg.get(t, {}) for t in ("protocol", "metrics")}, source)

    def problems(self) -> list[str]:
        known = ", ".join(map(str, SCENARIOS))
        unknown = [s for s in self.test_scenarios if s not in SCENARIOS]
        checks = [
            # a scenario Table 1 has no column for would be scored and then silently dropped
            (self.train_scenario in SCENARIOS, f"protocol.train_scenario must be one of {known}, not {self.train_scenario}"),
            (not unknown, f"protocol.test_scenarios must hold only {known}, not {', '.join(map(str, unknown))}"),
            (len(set(self.test_scenarios)) == len(self.test_scenarios), "protocol.test_scenarios names a scenario twice"),
            (self.train_frames >= 1, "protocol.train_frames must be at least 1"),
            (self.held_out >= 1, "protocol.held_out must be at least 1"),
            (0 < self.iou_threshold <= 1, "metrics.iou_threshold must be in (0, 1]"),
            (0 < self.confidence < 1, "metrics.confidence must be in (0, 1)"),
            # no resample, no interval: every mean's 95% interval would be empty
            (self.bootstrap_samples >= 1, "metrics.bootstrap_samples must be at least 1"),
            (self.max_gap_s >= 0, "metrics.max_gap_s must be >= 0"),
            (self.light_bins >= 1, "metrics.light_bins must be at least 1"),
            (self.train_scenario not in self.test_scenarios, "protocol.test_scenarios must not hold the training scenario"),
        ]
        return [message for ok, message in checks if not ok]


def method_params(cfg: dict[str, Any], name: str) -> dict[str, Any]:
    """The ``[methods.NAME]`` table (empty when the config sets nothing for it)."""
    return dict(cfg.get("methods", {}).get(name, {}))


# --- the split --------------------------------------------------------------------------
@dataclass(frozen=True)
class Split:
    train: tuple[Instance, ...]
    test: tuple[Instance, ...]
    rule: str  # how the held-out instances were chosen, for the report

    def as_dict(self) -> dict[str, Any]:
        return {"train": [list(i) for i in self.train], "test": [list(i) for i in self.test], "rule": self.rule}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Split":
        return cls(tuple(tuple(map(int, i)) for i in d["train"]), tuple(tuple(map(int, i)) for i in d["test"]), str(d["rule"]))

    def test_scenarios(self) -> list[int]:
        return sorted({s for s, _ in self.test})


def make_split(instances: Iterable[Instance], protocol: Protocol, where: object = None) -> Split:
    """Hold out the last ``held_out`` training-scenario instances (the last half when fewer
    than ``2 * held_out`` exist); every instance of the test scenarios is a test instance."""
    instances = sorted({(int(s), int(i)) for s, i in instances})
    own = [x for x in instances if x[0] == protocol.train_scenario]
    if len(own) < 2:
        raise PeacError(
            f"scenario {protocol.train_scenario} has {len(own)} instance(s) here; training and a held-out test need at least 2",
            path=where,
        )
    if len(own) >= 2 * protocol.held_out:
        k = protocol.held_out
        rule = f"the last {k} of {len(own)} scenario {protocol.train_scenario} instances held out"
    else:
        k = max(1, len(own) // 2)
        rule = (f"only {len(own)} scenario {protocol.train_scenario} instances (fewer than {2 * protocol.held_out}): "
                f"the last half ({k}) held out")
    others = [x for x in instances if x[0] in protocol.test_scenarios]
    return Split(train=tuple(own[:-k]), test=tuple(own[-k:] + others), rule=rule)


# --- the training frames ----------------------------------------------------------------
def frame_quotas(counts: list[int], total: int) -> list[int]:
    """Frames to take per instance: equal shares of ``total``, an instance with fewer frames
    than its share gives the rest to the others (so the sum is min(total, sum(counts)))."""
    quotas = [0] * len(counts)
    left = int(total)
    order = sorted(range(len(counts)), key=lambda i: (counts[i], i))
    for pos, i in enumerate(order):
        share = left // (len(order) - pos)
        quotas[i] = min(counts[i], share)
        left -= quotas[i]
    # integer division can leave a remainder; hand it out in instance order
    for i in range(len(counts)):
        extra = min(left, counts[i] - quotas[i])
        quotas[i] += extra
        left -= extra
    return quotas


def evenly_spaced(n: int, k: int) -> np.ndarray:
    """``k`` distinct indices of ``range(n)``, one at the centre of each of ``k`` equal stretches."""
    if k >= n:
        return np.arange(n)
    return np.floor((np.arange(k) + 0.5) * n / k).astype(np.int64)


def select_training_frames(keys: pd.DataFrame, max_frames: int) -> np.ndarray:
    """A boolean mask over ``keys`` rows: every proposal of the chosen training frames."""
    frames = keys[["scenario", "instance", "frame"]].drop_duplicates().sort_values(["scenario", "instance", "frame"])
    groups = [g["frame"].to_numpy() for _, g in frames.groupby(["scenario", "instance"], sort=True)]
    names = [k for k, _ in frames.groupby(["scenario", "instance"], sort=True)]
    quotas = frame_quotas([len(g) for g in groups], max_frames)
    chosen = pd.DataFrame(
        [(s, i, int(f)) for (s, i), g, q in zip(names, groups, quotas) for f in g[evenly_spaced(len(g), q)]],
        columns=["scenario", "instance", "frame"],
    )
    chosen["_take"] = True
    merged = keys[["scenario", "instance", "frame"]].merge(chosen, how="left", on=["scenario", "instance", "frame"])
    return merged["_take"].notna().to_numpy()
