"""Dataset sizes: ``mini`` for CI, ``small`` for ``make reproduce``, ``paper`` for the real counts."""

from __future__ import annotations

from dataclasses import dataclass

from peac.errors import PeacError


@dataclass(frozen=True)
class Preset:
    name: str
    width: int
    height: int
    fps: float  # lower than the Xtion's 30 Hz so a run covers a whole walk through a portal (and, in mini, a turn-off)
    instances: dict[int, int]  # scenario -> number of instances
    frames: tuple[int, int]  # frames per instance, drawn per instance in [lo, hi]


PRESETS = {
    "mini": Preset("mini", 160, 120, 2.0, {1: 4, 2: 2, 3: 2}, (28, 32)),
    "small": Preset("small", 320, 240, 5.0, {1: 10, 2: 5, 3: 5}, (180, 220)),
    "paper": Preset("paper", 640, 480, 15.0, {1: 20, 2: 20, 3: 20}, (700, 1000)),
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise PeacError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None
