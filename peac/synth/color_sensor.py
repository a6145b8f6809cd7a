"""The color camera: fixed exposure (the Xtion has no automatic gain), photon and read noise.

Scene radiance is expressed as the illuminance that would make a white Lambertian
surface equally bright (pi * L), so "a white surface saturates at ``saturation_lux``"
defines the exposure. Electrons follow the shot-noise law (Poisson, drawn as its normal
approximation) plus Gaussian read noise; the full well clips; a 2.2 gamma encodes 8 bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class ColorSensor:
    saturation_lux: float = 40000.0  # fixed exposure: a white surface under 40 klx fills the well
    full_well: float = 12000.0  # electrons
    read_noise: float = 6.0  # electrons rms
    blur_sigma: float = 0.6  # lens and pixel integration, pixels

    def expose(self, white_lux: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) linear RGB in white-equivalent lux -> (H, W, 3) uint8 BGR."""
        x = (white_lux / self.saturation_lux).astype(np.float32)
        x = cv2.GaussianBlur(x, (0, 0), self.blur_sigma)
        e = np.clip(x, 0, 4) * np.float32(self.full_well)
        noise = rng.standard_normal(e.shape, dtype=np.float32)
        e = e + noise * np.sqrt(e + np.float32(self.read_noise**2))
        lin = np.clip(e / np.float32(self.full_well), 0.0, 1.0)
        srgb = lin ** np.float32(1 / 2.2)
        out = np.floor(srgb * 255.0 + 0.5).astype(np.uint8)
        return np.ascontiguousarray(out[..., ::-1])
