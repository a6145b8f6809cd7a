"""The split of a cache's instances into training and test, and the training frames.

Pure functions of instance lists and key columns, below the cache and the methods, so the
route from ``--cache`` to a run's rows (``peac.experiment.data.TrainingSet``) descends
through them without climbing back. The protocol's settings (``Protocol``: training
scenario, held-out count, test scenarios, frame budget) come from ``protocol.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np
import pandas as pd

from peac.errors import PeacError

Instance = tuple[int, int]  # (scenario, instance)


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


def make_split(instances: Iterable[Instance], protocol, where: object = None) -> Split:
    """``protocol``: its ``train_scenario``, ``held_out`` and ``test_scenarios`` (a
    ``peac.experiment.protocol.Protocol``, which sits above this module).

    Hold out the last ``held_out`` training-scenario instances (the last half when fewer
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
