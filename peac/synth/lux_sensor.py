"""The TSL2561 luminosity sensor on top of the robot, facing up.

An auto-ranging driver reads it at high gain (about 0.034 lux per count) below about
2,200 lux and at low gain (0.61 lux per count) above; counts are photon-limited
(Poisson), the 16-bit counter and the driver's 40,000 lux ceiling clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LuxSensor:
    high_gain_lux_per_count: float = 0.034
    low_gain_lux_per_count: float = 0.61
    max_count: int = 65535
    max_lux: float = 40000.0
    calibration: float = 1.0  # per-unit gain error, drawn per robot

    def read(self, lux: float, rng: np.random.Generator) -> float:
        true = max(lux, 0.0) * self.calibration
        lpc = self.high_gain_lux_per_count
        if true / lpc > 0.9 * self.max_count:
            lpc = self.low_gain_lux_per_count
        counts = min(float(rng.poisson(true / lpc)), float(self.max_count))
        return float(min(counts * lpc, self.max_lux))
