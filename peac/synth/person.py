"""A walking person built from ellipsoids with human proportions.

Segment lengths follow standard anthropometric ratios of body height (head 0.13 H,
shoulder height 0.82 H, hip height 0.53 H, thigh and shank 0.245 H each, upper arm
0.19 H, forearm 0.15 H). The gait is a sinusoidal walk: hips flex +-25 degrees, the knee
bends in the swing phase, arms swing opposite to the legs; the stride frequency grows
with the square root of the walking speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from peac.synth.geometry import Material, Prim, ellipsoid, segment_ellipsoid

PERSON = 1

# Clothing albedos (linear RGB): dark, mid and bright fabrics, denim, work wear.
TOPS = [
    (0.05, 0.05, 0.06), (0.45, 0.08, 0.07), (0.08, 0.15, 0.40), (0.55, 0.55, 0.52),
    (0.12, 0.30, 0.12), (0.70, 0.45, 0.08), (0.75, 0.74, 0.70), (0.30, 0.20, 0.35),
    (0.85, 0.55, 0.05),  # high-visibility orange
]
BOTTOMS = [(0.06, 0.08, 0.16), (0.04, 0.04, 0.04), (0.25, 0.20, 0.12), (0.35, 0.35, 0.35), (0.10, 0.12, 0.10)]
SKINS = [(0.55, 0.38, 0.30), (0.40, 0.26, 0.18), (0.22, 0.13, 0.09), (0.62, 0.47, 0.40)]
HAIRS = [(0.03, 0.02, 0.02), (0.12, 0.07, 0.04), (0.35, 0.25, 0.12), (0.30, 0.30, 0.30)]


@dataclass
class Person:
    height: float
    top: Material
    bottom: Material
    skin: Material
    hair: Material
    shoes: Material
    build: float  # width factor around 1
    helmet: Material | None = None

    @classmethod
    def random(cls, rng: np.random.Generator, helmet_probability: float = 0.0) -> "Person":
        def fabric(choices):
            c = np.asarray(choices[rng.integers(len(choices))]) * rng.uniform(0.8, 1.15)
            return Material(tuple(np.clip(c, 0.02, 0.9)), albedo_ir=float(rng.uniform(0.35, 0.8)), label=PERSON, texture="cloth")

        helmet = None
        if rng.random() < helmet_probability:
            helmet = Material((0.8, 0.7, 0.1), albedo_ir=0.7, label=PERSON)
        return cls(
            height=float(rng.uniform(1.58, 1.92)),
            top=fabric(TOPS),
            bottom=fabric(BOTTOMS),
            skin=Material(SKINS[rng.integers(len(SKINS))], albedo_ir=0.6, label=PERSON),
            hair=Material(HAIRS[rng.integers(len(HAIRS))], albedo_ir=0.4, label=PERSON),
            shoes=Material((0.05, 0.04, 0.04), albedo_ir=0.3, label=PERSON),
            build=float(rng.uniform(0.9, 1.15)),
            helmet=helmet,
        )

    def parts(self, x: float, z: float, heading: float, phase: float) -> list[Prim]:
        """The body at ground position (x, z), facing ``heading`` (radians from +z), gait ``phase``."""
        H, b = self.height, self.build
        c, s = np.cos(heading), np.sin(heading)
        # body frame: u = right, y = up, f = forward (walking direction)
        right = np.array([c, 0.0, -s])
        fwd = np.array([s, 0.0, c])
        base = np.array([x, 0.0, z])

        def at(lateral, up, forward=0.0):
            return base + lateral * right + up * np.array([0, 1.0, 0]) + forward * fwd

        swing = np.radians(25.0) * np.sin(phase)
        prims: list[Prim] = []
        R_body = np.stack([right, np.array([0, 1.0, 0]), fwd], axis=1)
        # head, with hair (or a hard hat) over the crown and back
        head_c = at(0, 0.935 * H)
        prims.append(ellipsoid(head_c, (0.078 * H / 1.75, 0.112 * H / 1.75, 0.092 * H / 1.75), self.skin, R_body))
        cap = self.helmet or self.hair
        prims.append(ellipsoid(at(0, 0.955 * H, -0.012), (0.084 * H / 1.75, 0.09 * H / 1.75, 0.098 * H / 1.75), cap, R_body))
        prims.append(segment_ellipsoid(at(0, 0.84 * H), at(0, 0.885 * H), (0.05, 0.05), self.skin))  # neck
        # torso: chest and shoulders, waist, pelvis
        prims.append(ellipsoid(at(0, 0.715 * H), (0.165 * b, 0.15 * H, 0.105 * b), self.top, R_body))
        prims.append(ellipsoid(at(0, 0.805 * H), (0.205 * b, 0.055 * H, 0.1 * b), self.top, R_body))
        prims.append(ellipsoid(at(0, 0.545 * H), (0.16 * b, 0.075 * H, 0.1 * b), self.bottom, R_body))
        for side in (-1, 1):
            # legs: hip -> knee -> ankle; the knee bends while the leg swings forward
            hip_angle = side * swing
            knee_bend = np.radians(35.0) * max(0.0, np.sin(phase * side + np.pi / 2)) ** 2 + np.radians(4)
            hip = at(side * 0.088 * b, 0.53 * H)
            thigh = 0.245 * H
            knee = hip + thigh * (np.sin(hip_angle) * fwd - np.cos(hip_angle) * np.array([0, 1.0, 0]))
            shank_angle = hip_angle - knee_bend
            ankle = knee + thigh * (np.sin(shank_angle) * fwd - np.cos(shank_angle) * np.array([0, 1.0, 0]))
            ankle[1] = max(ankle[1], 0.06)
            prims.append(segment_ellipsoid(hip, knee, (0.07 * b, 0.075 * b), self.bottom))
            prims.append(segment_ellipsoid(knee, ankle, (0.05 * b, 0.055 * b), self.bottom))
            foot_c = ankle + 0.06 * fwd - np.array([0, 0.03, 0])
            prims.append(ellipsoid(foot_c, (0.045, 0.04, 0.12), self.shoes, R_body))
            # arms: shoulder -> elbow -> wrist, swinging opposite to the leg on the same side
            arm_angle = -side * 0.8 * swing
            shoulder = at(side * 0.19 * b, 0.805 * H)
            upper = 0.19 * H
            out = np.radians(8.0)  # arms hang slightly away from the body
            down = -np.cos(arm_angle) * np.array([0, 1.0, 0]) + np.sin(arm_angle) * fwd
            elbow = shoulder + upper * (np.cos(out) * down + np.sin(out) * side * right)
            fore_angle = arm_angle + np.radians(20.0)
            down2 = -np.cos(fore_angle) * np.array([0, 1.0, 0]) + np.sin(fore_angle) * fwd
            wrist = elbow + 0.15 * H * down2
            prims.append(segment_ellipsoid(shoulder, elbow, (0.05 * b, 0.05 * b), self.top))
            prims.append(segment_ellipsoid(elbow, wrist, (0.04 * b, 0.04 * b), self.top))
            prims.append(ellipsoid(wrist + 0.04 * down2, (0.03, 0.05, 0.035), self.skin, R_body))
        return prims


def gait_frequency(speed):
    """Gait cycles (two steps) per second for a walking speed in m/s: about 0.9 Hz at 1.3 m/s."""
    return 0.9 * np.sqrt(np.maximum(speed, 0.2) / 1.3)
