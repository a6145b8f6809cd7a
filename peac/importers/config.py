"""``configs/import.toml``: which topics of a bag are the color, depth, camera-info and lux streams."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from peac.config import from_table, load_config
from peac.errors import PeacError



def _topics(value) -> tuple[str, ...]:
    """A role's candidate topics: one name or a list of names."""
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, list) or not all(isinstance(t, str) and t for t in names):
        raise ValueError("must be a list of topic names")
    return tuple(names)


@dataclass(frozen=True)
class ImportConfig:
    """Candidate topics per role (first one present wins) and the pairing times."""

    color: tuple[str, ...] = field(default=(), metadata={"key": "topics.color", "read": _topics})
    depth: tuple[str, ...] = field(default=(), metadata={"key": "topics.depth", "read": _topics})
    camera_info: tuple[str, ...] = field(default=(), metadata={"key": "topics.camera_info", "read": _topics})
    lux: tuple[str, ...] = field(default=(), metadata={"key": "topics.lux", "read": _topics})
    tolerance_s: float = field(default=1 / 60, metadata={"key": "timing.tolerance_s"})
    window_s: float = field(default=1.0, metadata={"key": "timing.window_s"})
    lux_hold_s: float = field(default=1.0, metadata={"key": "timing.lux_hold_s"})
    source: str = field(default="configs/import.toml", metadata={"key": None})
    given: frozenset = field(default=frozenset(), metadata={"key": None})  # roles named by --color-topic etc.
    lux_constant: float | None = field(default=None, metadata={"key": None})  # --lux-constant: no lux sensor

    @classmethod
    def load(cls, path: str | Path | None = None) -> "ImportConfig":
        source = str(path) if path is not None else "configs/import.toml"
        return from_table(cls, load_config("import", path), source, source=source)

    def problems(self) -> list[str]:
        out = []
        if not self.tolerance_s > 0:
            out.append(f"the pairing tolerance timing.tolerance_s must be positive, not {self.tolerance_s}")
        if not self.window_s > 0 or self.lux_hold_s < 0:
            out.append("timing.window_s must be positive and timing.lux_hold_s not negative")
        return out

    def validate(self) -> None:
        problems = self.problems()
        if problems:
            raise PeacError("; ".join(problems), path=self.source)

    def source_of(self, role: str) -> str:
        """``"option"`` when the role's first topic was given on the command line."""
        return "option" if role in self.given else "config"

    def override(self, *, color: str | None = None, depth: str | None = None, lux: str | None = None,
                 tolerance_s: float | None = None, lux_constant: float | None = None) -> "ImportConfig":
        """The same config with one import's ``--color-topic`` etc. put in front.

        A bad option is blamed on the option, not on the config file."""
        changes: dict = {}
        given = set(self.given)
        for role, topic in (("color", color), ("depth", depth), ("lux", lux)):
            if topic:
                changes[role] = (topic,)
                given.add(role)
        if tolerance_s is not None:
            if not math.isfinite(tolerance_s) or tolerance_s <= 0:
                raise PeacError(f"the pairing tolerance must be a positive number of seconds, not {tolerance_s:g}", path="--tolerance")
            changes["tolerance_s"] = float(tolerance_s)
        if lux_constant is not None:
            if lux is not None:
                raise PeacError("give either --lux-topic or --lux-constant, not both", path="--lux-constant")
            if not math.isfinite(lux_constant) or lux_constant < 0:
                raise PeacError(f"lux is a light level in lux, 0 or more, not {lux_constant:g}", path="--lux-constant")
            changes["lux_constant"] = float(lux_constant)
        out = replace(self, given=frozenset(given), **changes)
        out.validate()
        return out
