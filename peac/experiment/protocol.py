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


from peac.config import default_config_path, from_table, load_config, merge
from peac.errors import PeacError
from peac.report.tables import SCENARIOS
from peac.experiment.config_check import check_claims, check_layer, check_methods, check_report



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
