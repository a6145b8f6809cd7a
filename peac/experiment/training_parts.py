"""The sensor parts of the split methods on the Scenario I training frames, for the report's
headroom section (``peac.report.headroom``: the lux-bin weights a simple rule learns there).

The frames are those the methods were fitted on (``TrainingSet``: the protocol's training
frames), read one training instance at a time, so memory holds one instance's features, not
the training set.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from peac.experiment.data import MethodInputs, TrainingSet
from peac.experiment.protocol import Protocol
from peac.split import Split
from peac.progress import progress_bar
from peac.report.headroom import part_rows


def training_parts(methods: dict[str, Any], names: list[str], cache_dir: Path, split: Split, protocol: Protocol,
                   inputs: MethodInputs, columns: list[str], progress: bool = True) -> dict[str, pd.DataFrame]:
    """Per method of ``names``: its training rows (``columns``), ``score`` and ``part_rows`` columns."""
    if not names or not split.train:
        return {}
    training = TrainingSet.of(cache_dir, split, protocol.train_frames)
    parts: dict[str, list[pd.DataFrame]] = {name: [] for name in names}
    with progress_bar(progress, "headroom: training frames", total=len(set(split.train))) as bar:
        for fs in training.by_instance():
            rows = fs.keys[columns].reset_index(drop=True)
            for name in names:
                method = methods[name]
                data = inputs(fs, method.consumes)
                p = part_rows(method, data, len(rows))
                if p is not None:
                    parts[name].append(pd.concat([rows, p], axis=1).assign(score=np.asarray(method.score(data))))
            bar.advance()
    return {name: pd.concat(t, ignore_index=True) for name, t in parts.items() if t}
