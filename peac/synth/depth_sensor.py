"""Structured-light depth (Asus Xtion / PrimeSense): an infrared dot pattern seen by an IR camera.

Depth comes from the disparity of the pattern between projector and camera (7.5 cm
baseline). What makes readings vanish, each for its physical reason:
- range: no reading nearer than ``min_m`` or beyond ``max_m``;
- signal: the pattern's return falls as albedo * cos(incidence) / z^2 and must stand out
  of the ambient infrared's shot noise, so sunlight (rich in near IR) erases it, while
  darkness does not matter at all;
- projector shadow: surfaces the projector cannot see beside a nearer object get no dots;
- matching window: a correlation window straddling a depth edge does not match.
Noise is in disparity (sub-pixel matching, quantized to 1/8 pixel), so depth noise grows
with the square of the distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

NATIVE_FX = 570.3  # the IR camera's focal length at 640x480, pixels


@dataclass(frozen=True)
class DepthSensor:
    min_m: float = 0.5
    max_m: float = 8.0
    baseline_m: float = 0.075
    pattern_electrons: float = 1500.0  # dot signal at 1 m from a white surface facing the sensor
    ambient_electrons_per_lux: float = 0.4  # through the 830 nm band-pass filter
    read_noise: float = 3.0
    snr_threshold: float = 3.0
    disparity_noise_px: float = 0.06
    subpixel: float = 8.0
    edge_jump: float = 0.08  # relative depth step inside a window that breaks matching
    window_native_px: int = 9

    def measure(self, z, ambient_ir, albedo_ir, cos_incidence, fx: float, rng: np.random.Generator) -> np.ndarray:
        """Optical-axis depth (m; inf = nothing) and per-pixel IR terms -> uint16 millimetres, 0 = no reading."""
        h, w = z.shape
        finite = np.isfinite(z)
        zf = np.where(finite, z, 1e3).astype(np.float32)
        signal = self.pattern_electrons * albedo_ir * np.clip(cos_incidence, 0.05, 1.0) / np.maximum(zf, 0.05) ** 2
        ambient = self.ambient_electrons_per_lux * ambient_ir * albedo_ir
        snr = signal / np.sqrt(signal + ambient + self.read_noise**2)
        p_valid = 1.0 / (1.0 + np.exp(-(snr - self.snr_threshold) / 0.4))
        valid = finite & (zf >= self.min_m) & (zf <= self.max_m) & (rng.random((h, w), dtype=np.float32) < p_valid)

        valid &= ~self._projector_shadow(zf, finite, fx)
        k = max(3, int(round(self.window_native_px * w / 640)) | 1)
        kernel = np.ones((k, k), np.uint8)
        near = cv2.erode(zf, kernel)
        far = cv2.dilate(zf, kernel)
        straddle = (far - near) > self.edge_jump * near
        valid &= ~(straddle & (rng.random((h, w), dtype=np.float32) < 0.75))

        disparity = NATIVE_FX * self.baseline_m / zf
        sigma = self.disparity_noise_px * (1.0 + 2.0 / np.maximum(snr, 0.5))
        disparity = disparity + sigma * rng.standard_normal((h, w), dtype=np.float32)
        disparity = np.round(disparity * self.subpixel) / self.subpixel
        depth_mm = NATIVE_FX * self.baseline_m / np.maximum(disparity, 1.0 / self.subpixel) * 1000.0
        out = np.where(valid, np.clip(depth_mm, 1, 65535), 0)
        return out.astype(np.uint16)

    def _projector_shadow(self, z: np.ndarray, finite: np.ndarray, fx: float) -> np.ndarray:
        """Pixels whose surface the projector (``baseline_m`` to the right) cannot see: a z-buffer
        splat of every pixel into the projector's columns, row by row."""
        h, w = z.shape
        cols = np.arange(w, dtype=np.float32)[None, :]
        up = np.round(cols - fx * self.baseline_m / z).astype(np.int64)
        inside = finite & (up >= 0) & (up < w)
        flat = (np.arange(h)[:, None] * w + np.clip(up, 0, w - 1)).ravel()
        zbuf = np.full(h * w, np.inf, np.float32)
        np.minimum.at(zbuf, flat[inside.ravel()], z.ravel()[inside.ravel()])
        nearest = zbuf[flat].reshape(h, w)
        return inside & (z > nearest * 1.03 + 0.02)
