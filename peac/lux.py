"""Raw lux -> normalized lux in [0, 1] (the context variable e of the paper), and instances without it.

An instance recorded without a lux sensor has NaN lux on every frame (``peac.index``): the
stages that need lux (ROPA's calibration context, the report sections split by light) name
such instances in one line (``context_missing``) and leave them out, instead of failing.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from peac.layout import Layout


def normalize_lux(lux, layout: Layout | None = None) -> np.ndarray:
    """Map raw lux to [0, 1] by the layout's documented mapping (log by default).

    0 means no light the sensor can see (at or below ``min_lux``), 1 means at or above
    ``max_lux``. NaN stays NaN, so a missing reading is never mistaken for darkness.
    """
    layout = layout or Layout()
    x = np.asarray(lux, dtype=np.float64)
    if layout.lux_mapping == "linear":
        out = x / layout.max_lux
    else:
        lo, hi = np.log10(layout.min_lux), np.log10(layout.max_lux)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = (np.log10(np.maximum(x, layout.min_lux)) - lo) / (hi - lo)
    out = np.clip(out, 0.0, 1.0)
    return np.where(np.isnan(x), np.nan, out)


def instances_without_lux(keys: pd.DataFrame) -> list[tuple[int, int]]:
    """(scenario, instance), sorted, of the instances of ``keys`` (rows with scenario, instance,
    lux_norm) whose every row has no lux: recorded without a lux sensor."""
    if not len(keys):
        return []
    dark = keys["lux_norm"].isna().groupby([keys["scenario"], keys["instance"]], sort=True).all()
    return [(int(s), int(i)) for (s, i), none in dark.items() if none]


def context_missing(instances: list[tuple[int, int]]) -> str:
    """The one line the stages that need lux give for instances recorded without it."""
    names = ", ".join(f"scenario {s} instance {i}" for s, i in instances)
    return f"context missing: no lux recorded for {names}"
