"""``configs/import.toml``: which topics of a bag are the color, depth, camera-info and lux streams."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from peac.config import load_config
from peac.errors import PeacError

ROLES = ("color", "depth", "camera_info", "lux")


@dataclass(frozen=True)
class ImportConfig:
    """Candidate topics per role (first one present wins) and the pairing times."""

    color: tuple[str, ...]
    depth: tuple[str, ...]
    camera_info: tuple[str, ...]
    lux: tuple[str, ...]
    tolerance_s: float = 1 / 60
    window_s: float = 1.0
    lux_hold_s: float = 1.0
    source: str = "configs/import.toml"

    @classmethod
    def load(cls, path: str | Path | None = None) -> "ImportConfig":
        cfg = load_config("import", path)
        source = str(path) if path is not None else "configs/import.toml"
        topics, timing = cfg.get("topics", {}), cfg.get("timing", {})
        if not isinstance(topics, dict) or not isinstance(timing, dict):
            raise PeacError("[topics] and [timing] must be tables", path=source)
        unknown = sorted(set(topics) - set(ROLES))
        if unknown:
            raise PeacError(f"unknown role(s) {', '.join(unknown)} in [topics] (known: {', '.join(ROLES)})", path=source)
        lists = {}
        for role in ROLES:
            value = topics.get(role, [])
            if isinstance(value, str):
                value = [value]
            if not isinstance(value, list) or not all(isinstance(t, str) and t for t in value):
                raise PeacError(f"topics.{role} must be a list of topic names", path=source)
            lists[role] = tuple(value)
        try:
            times = {k: float(timing.get(k, getattr(cls, k))) for k in ("tolerance_s", "window_s", "lux_hold_s")}
        except (TypeError, ValueError) as exc:
            raise PeacError(f"bad value in [timing] ({exc})", path=source) from None
        out = cls(**lists, **times, source=source)
        out.validate()
        return out

    def validate(self) -> None:
        if not self.tolerance_s > 0:
            raise PeacError(f"the pairing tolerance must be positive, not {self.tolerance_s}", path=self.source)
        if not self.window_s > 0 or self.lux_hold_s < 0:
            raise PeacError("timing.window_s must be positive and timing.lux_hold_s not negative", path=self.source)

    def override(self, *, color: str | None = None, depth: str | None = None, lux: str | None = None,
                 tolerance_s: float | None = None) -> "ImportConfig":
        """The same config with one import's ``--color-topic`` etc. put in front."""
        changes: dict = {}
        for role, topic in (("color", color), ("depth", depth), ("lux", lux)):
            if topic:
                changes[role] = (topic,)
        if tolerance_s is not None:
            changes["tolerance_s"] = float(tolerance_s)
        out = replace(self, **changes)
        out.validate()
        return out
