"""Light in the world: the sun and sky by date and time, lamps, and enclosures (drifts, buildings).

Everything is in lux (photometric illuminance). Colors are linear RGB triples scaled
to unit luminance, so ``E_lux * color`` is an RGB irradiance whose luminance is the lux
value. Near-infrared (the depth sensor's band) is carried per source as a ratio of IR
to visible: the sun is the reference (1), incandescent bulbs emit mostly IR, fluorescent
tubes and LEDs almost none.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from peac.synth.geometry import Prim, hit_distance

LUMA = np.array([0.2126, 0.7152, 0.0722])


def illuminant(rgb) -> np.ndarray:
    c = np.asarray(rgb, float)
    return c / float(c @ LUMA)


# Golden, Colorado (where PEAC was recorded), degrees.
LATITUDE = 39.75


def sun_position(day_of_year: float, solar_hour: float, latitude: float = LATITUDE) -> tuple[float, float]:
    """Solar elevation and azimuth (radians; azimuth from north, clockwise) by the declination formula."""
    lat = np.radians(latitude)
    decl = np.radians(23.44) * np.sin(2 * np.pi * (284 + day_of_year) / 365.0)
    ha = np.radians(15.0 * (solar_hour - 12.0))
    sin_el = np.sin(lat) * np.sin(decl) + np.cos(lat) * np.cos(decl) * np.cos(ha)
    el = float(np.arcsin(np.clip(sin_el, -1, 1)))
    cos_az = (np.sin(decl) - np.sin(el) * np.sin(lat)) / max(np.cos(el) * np.cos(lat), 1e-9)
    az = float(np.arccos(np.clip(cos_az, -1, 1)))
    if ha > 0:
        az = 2 * np.pi - az
    return el, az


def daylight(elevation: float, cloud: float) -> tuple[float, float]:
    """Direct-normal sun and diffuse horizontal sky illuminance (lux) for a solar elevation.

    Direct: the extraterrestrial 127.5 klx attenuated along the Kasten-Young air mass,
    then by cloud. Sky: a clear-sky diffuse term growing with elevation, brightened by
    cloud scattering the blocked sunlight; below the horizon it falls by about a decade
    per 2.5 degrees (civil twilight ends near 3 lux), down to the night-sky glow.
    """
    el_deg = np.degrees(elevation)
    if el_deg > 0:
        m = 1.0 / (np.sin(elevation) + 0.50572 * (el_deg + 6.07995) ** -1.6364)
        clear_direct = 127500.0 * np.exp(-0.21 * m)
        direct = clear_direct * (1.0 - 0.9 * cloud)
        sky = 700.0 + 16000.0 * np.sin(elevation) ** 0.8 + 0.35 * cloud * clear_direct * np.sin(elevation)
    else:
        direct = 0.0
        sky = 700.0 * 10 ** (0.4 * el_deg) + 0.02
    return float(direct), float(sky)


@dataclass
class Light:
    """A lamp: luminous intensity (cd) toward the nadir (``pattern="down"``) or in all directions."""

    pos: np.ndarray
    intensity: float
    color: np.ndarray
    ir_ratio: float
    pattern: str = "iso"  # "iso" (bulb) | "down" (ceiling fixture, street lamp: I0 cos(theta))
    inside: bool = True  # lights the enclosure's interior (True) or the outdoors (False)


@dataclass
class Enclosure:
    """An axis-aligned interior (mine drift, building hall) along z, open to the outdoors at its ends.

    ``openings`` holds, per open end, (z of the end plane, half width, height) of the
    portal or door; light from outside enters only through those.
    """

    lo: np.ndarray
    hi: np.ndarray
    openings: list[tuple[float, float, float]] = field(default_factory=list)

    def contains(self, p: np.ndarray) -> np.ndarray:
        return np.all((p > self.lo) & (p < self.hi), axis=-1)

    def daylight_factor(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Share of the outdoor daylight reaching interior points through the openings.

        An opening of area A seen from distance d acts as a coaxial disk of radius
        R = sqrt(A / pi), whose view factor is R^2 / (R^2 + d^2); a surface receives it by
        the cosine between its normal and the direction to the opening, plus a small share
        scattered by the walls near the portal.
        """
        out = np.zeros(p.shape[:-1])
        for z, hw, h in self.openings:
            r2 = 2 * hw * h / np.pi
            v = np.stack([-p[..., 0], h / 2 - p[..., 1], z - p[..., 2]], axis=-1)
            d2 = np.sum(v * v, axis=-1)
            cos = np.clip(np.sum(v * n, axis=-1) / np.sqrt(np.maximum(d2, 1e-6)), 0, None)
            out += r2 / (r2 + d2) * (0.15 + 0.85 * cos)
        return np.minimum(out, 1.0)

    def sun_reaches(self, p: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Whether the ray from interior points toward the sun leaves through an opening."""
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / s
            far = np.maximum((self.lo - p) * inv, (self.hi - p) * inv)
            t_exit = np.fmin(np.fmin(far[..., 0], far[..., 1]), far[..., 2])
        q = p + t_exit[..., None] * s
        ok = np.zeros(p.shape[:-1], bool)
        for z, hw, h in self.openings:
            ok |= (np.abs(q[..., 2] - z) < 1e-3) & (np.abs(q[..., 0]) < hw) & (q[..., 1] < h)
        return ok


@dataclass
class Sky:
    """Daylight of one instance: sun direction (world, toward the sun), direct and diffuse lux."""

    sun_dir: np.ndarray
    direct: float
    diffuse: float
    sun_color: np.ndarray
    sky_color: np.ndarray
    ground_albedo: float = 0.2
    ir_sun: float = 1.0
    ir_sky: float = 0.35  # the blue sky is poor in near infrared

    @property
    def horizontal(self) -> float:
        """Outdoor horizontal illuminance (what a lux meter in the open reads)."""
        return self.diffuse + self.direct * max(self.sun_dir[1], 0.0)


def sun_color(elevation: float) -> np.ndarray:
    """Low sun is redder (a longer path through the atmosphere)."""
    w = float(np.exp(-max(np.degrees(elevation), 0.0) / 12.0))
    return illuminant((1.0, 1.0 - 0.3 * w, 1.0 - 0.6 * w))


def sky_color(elevation: float) -> np.ndarray:
    w = float(np.clip(-np.degrees(elevation) / 6.0, 0, 1))  # deeper blue in twilight
    return illuminant((0.78 - 0.25 * w, 0.9 - 0.1 * w, 1.2 + 0.3 * w))


def irradiance(
    p: np.ndarray,
    n: np.ndarray,
    sky: Sky,
    lights: list[Light],
    enclosures: list[Enclosure],
    shadow_casters: list[Prim],
) -> tuple[np.ndarray, np.ndarray]:
    """RGB irradiance (N, 3) and near-infrared irradiance (N,) at points ``p`` with normals ``n``."""
    p = np.asarray(p, float)
    n = np.asarray(n, float)
    probe = p + 1e-3 * n  # classify each surface by the side it faces
    inside = np.zeros(len(p), bool)
    sky_view = 0.5 * (1.0 + n[:, 1])
    # light reflected by the sunlit ground reaches surfaces that face down or sideways
    ground = 0.5 * (1.0 - n[:, 1]) * sky.ground_albedo * sky.horizontal
    sun_ok = np.ones(len(p), bool)
    for enc in enclosures:
        inn = enc.contains(probe)
        if inn.any():
            inside |= inn
            # the opening shows the outdoors: half sky, half sunlit ground
            f = enc.daylight_factor(probe[inn], n[inn])
            sky_view[inn] = 0.5 * f
            ground[inn] = 0.5 * f * sky.ground_albedo * sky.horizontal
            sun_ok[inn] = enc.sun_reaches(probe[inn], sky.sun_dir)
    cos_sun = np.clip(n @ sky.sun_dir, 0.0, None)
    lit = (cos_sun > 0) & sun_ok & (sky.direct > 0)
    if lit.any() and shadow_casters:
        idx = np.flatnonzero(lit & ~inside)
        if len(idx):
            blocked = np.zeros(len(idx), bool)
            for prim in shadow_casters:
                blocked |= np.isfinite(hit_distance(prim, probe[idx], sky.sun_dir))
            lit[idx[blocked]] = False
    e_sun = np.where(lit, sky.direct * cos_sun, 0.0)
    e_sky = sky.diffuse * sky_view + ground
    rgb = e_sun[:, None] * sky.sun_color + e_sky[:, None] * sky.sky_color
    ir = e_sun * sky.ir_sun + e_sky * sky.ir_sky
    if lights:
        add_rgb, add_ir = lamp_light(p, n, inside, lights)
        rgb, ir = rgb + add_rgb, ir + add_ir
    return rgb, ir


def _lamps(p, n, inside, lights: list[Light], batch: int = 16):
    """Lamp light at the points, all lamps at once (in batches to bound memory)."""
    rgb = np.zeros((len(p), 3))
    ir = np.zeros(len(p))
    for b in range(0, len(lights), batch):
        group = lights[b : b + batch]
        pos = np.stack([l.pos for l in group])  # (L, 3)
        v = (pos[None, :, :] - p[:, None, :]).astype(np.float32)  # (N, L, 3)
        r2 = np.maximum(np.einsum("nlk,nlk->nl", v, v), 1e-4)
        r = np.sqrt(r2)
        lam = np.clip(np.einsum("nlk,nk->nl", v, n.astype(np.float32)) / r, 0.0, None)
        intensity = np.array([l.intensity for l in group], np.float32)[None, :]
        down = np.array([l.pattern == "down" for l in group])
        intensity = np.where(down[None, :], intensity * np.clip(-v[..., 1] / r, 0.0, None), intensity)
        # plus a share of the lamp's light that reaches the surface after bouncing off
        # nearby walls and ground (more indoors, where the walls are close)
        in_zone = np.array([l.inside for l in group])
        bounce = np.where(in_zone, 0.25, 0.05).astype(np.float32)[None, :]
        zone = np.where(in_zone[None, :], inside[:, None], ~inside[:, None])
        e = np.where(zone, intensity * (lam + bounce) / r2, 0.0)  # (N, L)
        rgb += e @ np.stack([l.color for l in group])
        ir += e @ np.array([l.ir_ratio for l in group])
    return rgb, ir


LAMP_FLOOR_LUX = 2.0  # a lamp is left out where it would add less than this
BIN_M = 5.0


def lamp_reach(light: Light) -> float:
    """Distance beyond which a lamp adds less than ``LAMP_FLOOR_LUX`` (direct plus bounce):
    inverse square for a bulb; a downlight at height h also loses the cosine h / r."""
    i = light.intensity * 1.25
    if light.pattern == "down":
        return float((i * max(light.pos[1], 0.5) / LAMP_FLOOR_LUX) ** (1 / 3))
    return float(np.sqrt(i / LAMP_FLOOR_LUX))


def lamp_light(p, n, inside, lights: list[Light]):
    """Lamp light at the points. Points are binned along the path (z) and each bin gets the
    lamps that can add at least ``LAMP_FLOOR_LUX`` there (``lamp_reach``), so a long hall of
    fixtures costs what its nearby fixtures cost."""
    rgb = np.zeros((len(p), 3))
    ir = np.zeros(len(p))
    if not len(p):
        return rgb, ir
    lz = np.array([l.pos[2] for l in lights])
    reach = np.array([lamp_reach(l) for l in lights])
    bins = np.floor(p[:, 2] / BIN_M).astype(np.int64)
    order = np.argsort(bins, kind="stable")
    sorted_bins = bins[order]
    cuts = np.flatnonzero(np.diff(sorted_bins)) + 1
    for lo, hi in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(order)]])):
        b = sorted_bins[lo]
        z0, z1 = b * BIN_M, (b + 1) * BIN_M
        gap = np.maximum(np.maximum(z0 - lz, lz - z1), 0.0)
        chosen = [lights[i] for i in np.flatnonzero(gap < reach)]
        if chosen:
            sel = order[lo:hi]
            add_rgb, add_ir = _lamps(p[sel], n[sel], inside[sel], chosen)
            rgb[sel] += add_rgb
            ir[sel] += add_ir
    return rgb, ir
