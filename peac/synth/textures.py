"""Procedural surface texture: value noise on world coordinates, so texture sticks to surfaces.

The lattice values come from an integer hash of the cell coordinates (no random state),
so a point always gets the same texture whatever else is in the frame.
"""

from __future__ import annotations

import numpy as np

_M1, _M2, _M3 = np.uint32(0x8DA6B343), np.uint32(0xD8163841), np.uint32(0xCB1AB31F)


CHUNK = 8192


def value_noise(p: np.ndarray, scale: float, salt: int = 0, channels: int = 1) -> np.ndarray:
    """Smooth noise in [0, 1] at points ``p`` (N, 3) or (N, 2), with features about ``scale`` metres wide.

    With ``channels`` > 1, that many independent noises (N, channels) from one lattice
    hash: each takes its own 10 bits of it."""
    if len(p) > CHUNK:  # in blocks that stay in the cache
        return np.concatenate([value_noise(p[a : a + CHUNK], scale, salt, channels) for a in range(0, len(p), CHUNK)])
    q = np.asarray(p, np.float32) * np.float32(1.0 / scale)
    i = np.floor(q)
    f = q - i
    f = f * f * (3 - 2 * f)
    i = i.astype(np.int32)
    dims = q.shape[1]
    # per axis, once: the two lattice weights and the two hashed lattice coordinates
    weights = [(1 - f[:, k], f[:, k]) for k in range(dims)]
    mult = (_M1, _M2, _M3)
    hashed = [(i[:, k].astype(np.uint32) * mult[k], (i[:, k] + 1).astype(np.uint32) * mult[k]) for k in range(dims)]
    salt_bits = np.uint32(salt * 0x9E3779B1 & 0xFFFFFFFF)
    out = np.zeros((len(q), channels) if channels > 1 else len(q), np.float32)
    for corner in range(1 << dims):
        wgt = np.ones(len(q), np.float32)
        h = None
        for k in range(dims):
            bit = (corner >> k) & 1
            wgt *= weights[k][bit]
            h = hashed[k][bit] if h is None else h ^ hashed[k][bit]
        # a missing axis is lattice coordinate 0, whose hashed value is 0
        h = h ^ salt_bits
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x2C1B3C6D)
        h ^= h >> np.uint32(12)
        if channels == 1:
            out += wgt * ((h & np.uint32(0xFFFF)).astype(np.float32) / np.float32(65535.0))
        else:
            for c in range(channels):
                v = ((h >> np.uint32(10 * c)) & np.uint32(0x3FF)).astype(np.float32) / np.float32(1023.0)
                out[:, c] += wgt * v
    return out


def fbm(p: np.ndarray, scale: float, octaves: int = 3, salt: int = 0) -> np.ndarray:
    """Fractal noise in [0, 1]: octaves of value noise, each half the size and weight."""
    total = np.zeros(len(p), np.float32)
    weight, norm = 1.0, 0.0
    for k in range(octaves):
        total += weight * value_noise(p, scale / 2**k, salt + 17 * k)
        norm += weight
        weight *= 0.5
    return total / norm


# name -> (feature size m, octaves, albedo contrast, normal perturbation)
TEXTURES = {
    "rock": (0.6, 2, 0.9, 0.45),
    "gravel": (0.08, 2, 0.7, 0.0),
    "grass": (0.15, 2, 0.6, 0.0),
    "asphalt": (0.3, 2, 0.25, 0.0),
    "concrete": (0.5, 2, 0.2, 0.0),
    "plaster": (0.8, 2, 0.08, 0.0),
    "tile": (0.3, 1, 0.15, 0.0),
    "bark": (0.12, 2, 0.6, 0.2),
    "foliage": (0.25, 3, 0.8, 0.5),
    "cloth": (0.12, 2, 0.15, 0.1),
    "wood": (0.2, 2, 0.35, 0.0),
}


TEXTURE_IDS = {name: k for k, name in enumerate(TEXTURES)}
GROUND = {"gravel", "grass", "asphalt", "concrete", "tile"}


def apply(texture: str, p: np.ndarray, albedo: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Modulate albedo (N, 3) and perturb normals (N, 3) of points on a textured surface."""
    scale, octaves, contrast, bump = TEXTURES[texture]
    # ground textures vary over the ground plane only: 2-D noise costs half as much
    coords = p[:, [0, 2]] if texture in GROUND else p
    v = fbm(coords, scale, octaves, salt=31 * list(TEXTURES).index(texture))
    albedo = albedo * (np.float32(1.0 - 0.5 * contrast) + np.float32(contrast) * v[:, None])
    if texture == "tile":  # grout lines on floors, 0.6 m tiles
        g = (np.abs(((p[:, 0] / 0.6) % 1) - 0.5) > 0.47) | (np.abs(((p[:, 2] / 0.6) % 1) - 0.5) > 0.47)
        albedo = np.where(g[:, None], albedo * 0.6, albedo)
    if bump > 0:
        jitter = value_noise(p, scale * 0.7, salt=101, channels=3) - np.float32(0.5)
        n = n + np.float32(2 * bump) * jitter
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.clip(albedo, 0.005, 0.95), n
