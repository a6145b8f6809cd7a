"""Raw lux -> normalized lux in [0, 1] (the context variable e of the paper)."""

from __future__ import annotations

import numpy as np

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
