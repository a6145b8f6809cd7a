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
    portal or door; light from outside enters only through those. ``wall_albedo`` is the
    mean reflectance of its walls, floor and roof (what inter-reflection carries inward).
    """

    lo: np.ndarray
    hi: np.ndarray
    openings: list[tuple[float, float, float]] = field(default_factory=list)
    wall_albedo: float = 0.25
    _indirect: dict = field(default_factory=dict, repr=False, compare=False)

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Whether points (N, 3) lie inside: along the path first, the other axes only there."""
        p = np.asarray(p)
        q = p.reshape(-1, 3)
        lo, hi = self.lo.astype(q.dtype), self.hi.astype(q.dtype)
        out = (q[:, 2] > lo[2]) & (q[:, 2] < hi[2])
        idx = np.flatnonzero(out)
        if len(idx):
            r = q[idx]
            out[idx] = (r[:, 0] > lo[0]) & (r[:, 0] < hi[0]) & (r[:, 1] > lo[1]) & (r[:, 1] < hi[1])
        return out.reshape(p.shape[:-1])

    def portal_factor(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Configuration factor from interior points (normals ``n``) to the openings.

        The illuminance an opening of uniform luminance L gives a point is pi L F; F is
        the exact factor of a polygon seen from a differential area (Lambert's contour
        integral: F = 1/(2 pi) sum over edges of the angle each edge subtends times the
        cosine between the normal and that edge's plane), with each edge clipped to the
        half space the surface faces (the closing edge along the surface's own plane adds
        nothing). So the light falls with the cube of the distance deep inside (a small
        opening seen at grazing incidence), as photometry has it.
        """
        p = np.asarray(p, np.float32)
        n = np.asarray(n, np.float32)
        out = np.zeros(len(p), np.float32)
        if not self.openings:
            return out
        px, py, pz = (np.ascontiguousarray(p[:, i]) for i in range(3))
        nx, ny, nz = (np.ascontiguousarray(n[:, i]) for i in range(3))
        for z, hw, h in self.openings:
            x0, x1, y0, y1, d = -np.float32(hw) - px, np.float32(hw) - px, -py, np.float32(h) - py, np.float32(z) - pz
            side = [nx * x + ny * y + nz * d for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            lo, hi = np.minimum.reduce(side), np.maximum.reduce(side)
            # an axis-aligned rectangle's edges in closed form: a horizontal edge at height y
            # from xa to xb subtends arctan2(|xb - xa| r, xa xb + r^2) with r^2 = y^2 + d^2, its
            # plane's normal is (0, d, -y) / r (and likewise for the vertical edges)
            total = (_flat_edge(x0, x1, y0, d, ny, nz) + _flat_edge(y0, y1, x1, d, -nx, -nz)
                     + _flat_edge(x1, x0, y1, d, ny, nz) + _flat_edge(y1, y0, x0, d, -nx, -nz))
            f = np.where(hi > 0, np.abs(total), np.float32(0.0)) / np.float32(2 * np.pi)
            cut = np.flatnonzero((lo < 0) & (hi > 0))  # the surface's plane cuts the opening
            if len(cut):
                corners = np.array([[-hw, 0.0, z], [hw, 0.0, z], [hw, h, z], [-hw, h, z]], np.float32)
                f[cut] = polygon_factor(corners, p[cut], n[cut])
            out += f
        return np.minimum(out, 1.0)

    def indirect(self, sky: "Sky") -> tuple[np.ndarray, np.ndarray]:
        """Inter-reflected daylight inside: (z of cell centres, illuminance in lux) along the interior.

        The walls, floor and roof are rings of cells 0.5 m long; each ring gets the direct
        light of the openings (their luminance, ``opening_luminance``, times the exact
        factor at points round the ring) and the sun where it reaches, and passes on what
        its walls reflect (``wall_albedo``) by the ring-to-ring exchange of a duct of the
        same hydraulic radius (the ring-to-disk factor of a cylinder, Siegel & Howell);
        light passing out through an opening is lost, a closed end reflects it back. The
        one-dimensional radiosity system is solved once per instance.
        """
        key = (sky.diffuse, sky.direct, tuple(np.round(sky.sun_dir, 9)))
        if key in self._indirect:
            return self._indirect[key]
        if not self.openings:
            out = (np.array([self.lo[2], self.hi[2]]), np.zeros(2))
            self._indirect[key] = out
            return out
        z0, z1 = float(self.lo[2]), float(self.hi[2])
        cells = max(2, int(np.ceil((z1 - z0) / INDIRECT_CELL_M)))
        dz = (z1 - z0) / cells
        zc = z0 + dz * (np.arange(cells) + 0.5)
        # sample points round each ring (floor, roof, both walls), with their share of the perimeter
        (x0, y0), (x1, y1) = self.lo[:2], self.hi[:2]
        w, h = x1 - x0, y1 - y0
        u = (np.arange(RING_SAMPLES) + 0.5) / RING_SAMPLES
        ring = [((x0 + u * w, np.full_like(u, y0 + 1e-3)), (0, 1, 0), w),
                ((x0 + u * w, np.full_like(u, y1 - 1e-3)), (0, -1, 0), w),
                ((np.full_like(u, x0 + 1e-3), y0 + u * h), (1, 0, 0), h),
                ((np.full_like(u, x1 - 1e-3), y0 + u * h), (-1, 0, 0), h)]
        pts, nrm, wts = [], [], []
        for (xs, ys), normal, length in ring:
            for zi in zc:
                pts.append(np.column_stack([xs, ys, np.full_like(xs, zi)]))
                nrm.append(np.tile(np.asarray(normal, np.float32), (len(xs), 1)))
                wts.append(np.full(len(xs), length / RING_SAMPLES))
        pts = np.concatenate(pts).astype(np.float32)
        nrm = np.concatenate(nrm)
        wts = np.concatenate(wts) / (2 * (w + h))
        cell = np.tile(np.repeat(np.arange(cells), RING_SAMPLES), 4)
        e = self.portal_factor(pts, nrm) * np.float32(opening_luminance(sky))
        cos_sun = np.clip(nrm @ sky.sun_dir.astype(np.float32), 0.0, None)
        facing = np.flatnonzero(cos_sun > 0)
        if sky.direct > 0 and len(facing):
            sunlit = np.zeros(len(pts), bool)
            sunlit[facing] = self.sun_reaches(pts[facing], sky.sun_dir)
            e = e + np.where(sunlit, sky.direct * cos_sun, 0.0)
        direct = np.bincount(cell, weights=wts * e, minlength=cells)
        # ring-to-ring exchange: the share of a ring's light reaching the rings m cells away
        radius = w * h / (w + h)
        gap = np.abs(np.arange(cells)[:, None] - np.arange(cells)[None, :]).astype(float)
        exchange = np.where(gap > 0, _ring_to_disk((gap - 0.5) * dz / radius) - _ring_to_disk((gap + 0.5) * dz / radius),
                            1.0 - 2.0 * _ring_to_disk(0.5 * dz / radius))
        open_lo = any(abs(zo - z0) < 1e-6 for zo, _, _ in self.openings)
        open_hi = any(abs(zo - z1) < 1e-6 for zo, _, _ in self.openings)
        if not open_lo:  # a closed end sends back what passes beyond it
            exchange[:, 0] += _ring_to_disk((np.arange(cells) + 0.5) * dz / radius)
        if not open_hi:
            exchange[:, -1] += _ring_to_disk((cells - np.arange(cells) - 0.5) * dz / radius)
        rho = float(self.wall_albedo)
        exitance = np.linalg.solve(np.eye(cells) - rho * exchange, rho * direct)
        out = (zc, exchange @ exitance)
        self._indirect[key] = out
        return out

    def sun_reaches(self, p: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Whether the ray from interior points toward the sun leaves through an opening."""
        p = np.asarray(p, float)  # the exit point is matched to the opening's plane to a mm
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / s
            far = np.maximum((self.lo - p) * inv, (self.hi - p) * inv)
            t_exit = np.fmin(np.fmin(far[..., 0], far[..., 1]), far[..., 2])
        q = p + t_exit[..., None] * s
        ok = np.zeros(p.shape[:-1], bool)
        for z, hw, h in self.openings:
            ok |= (np.abs(q[..., 2] - z) < 1e-3) & (np.abs(q[..., 0]) < hw) & (q[..., 1] < h)
        return ok


INDIRECT_CELL_M = 0.5  # length of a ring of wall in the inter-reflection solve
RING_SAMPLES = 6  # points per side of a ring where its direct light is taken


def _flat_edge(a, b, c, d, n_c, n_d) -> np.ndarray:
    """Contour term of an edge of an axis-aligned rectangle facing z, from a to b along one
    axis at offset c on the other, the rectangle's plane d ahead (all relative to the points);
    n_c, n_d: the normal's components along the other axis (signed) and along z."""
    r2 = c * c + d * d
    r = np.sqrt(r2)
    length = b - a
    angle = np.arctan2(np.abs(length) * r, a * b + r2)
    with np.errstate(divide="ignore", invalid="ignore"):
        term = np.sign(length) * angle * (n_c * d - n_d * c) / r
    return np.where(r > 1e-9, term, np.float32(0.0))


def _contour_term(a, b, n) -> np.ndarray:
    """Angle between a and b times the cosine between n and the plane through them (unit(a x b));
    vectors as (x, y, z) component arrays."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    sin = np.sqrt(cx * cx + cy * cy + cz * cz)
    angle = np.arctan2(sin, a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        term = angle * (n[0] * cx + n[1] * cy + n[2] * cz) / sin
    return np.where(sin > 1e-12, term, np.float32(0.0))


def polygon_factor(corners: np.ndarray, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Configuration factor from points ``p`` (normals ``n``) to a convex polygon (its corners in order).

    Lambert's contour integral, F = 1/(2 pi) |sum over edges of angle x (n . unit(a x b))|,
    over the polygon clipped to the half space each surface faces: edges are cut where they
    cross the surface's plane and a closing edge runs in that plane from where the outline
    leaves the half space to where it comes back."""
    p = np.asarray(p, np.float32)
    n = np.asarray(n, np.float32)
    pc = [np.ascontiguousarray(p[:, i]) for i in range(3)]
    nc = [np.ascontiguousarray(n[:, i]) for i in range(3)]
    rel = [[np.float32(c[i]) - pc[i] for i in range(3)] for c in np.asarray(corners, np.float32)]
    side = [r[0] * nc[0] + r[1] * nc[1] + r[2] * nc[2] for r in rel]
    total = np.zeros(len(p), np.float32)
    zero = np.zeros(len(p), np.float32)
    leave, back = [zero] * 3, [zero] * 3  # where the outline leaves the half space and comes back
    crossed = np.zeros(len(p), bool)
    for k in range(len(rel)):
        a, b = rel[k], rel[(k + 1) % len(rel)]
        sa, sb = side[k], side[(k + 1) % len(rel)]
        in_out, out_in = (sa > 0) & (sb < 0), (sa < 0) & (sb > 0)
        if in_out.any() or out_in.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(in_out | out_in, sa / (sa - sb), np.float32(0.0))
            cut = [a[i] + (b[i] - a[i]) * t for i in range(3)]
            a = [np.where(out_in, cut[i], a[i]) for i in range(3)]
            b = [np.where(in_out, cut[i], b[i]) for i in range(3)]
            leave = [np.where(in_out, cut[i], leave[i]) for i in range(3)]
            back = [np.where(out_in, cut[i], back[i]) for i in range(3)]
            crossed |= in_out
        term = _contour_term(a, b, nc)
        total += np.where((sa > 0) | (sb > 0), term, np.float32(0.0))
    if crossed.any():
        total += np.where(crossed, _contour_term(leave, back, nc), np.float32(0.0))
    return np.abs(total) / np.float32(2 * np.pi)


def _ring_to_disk(x: np.ndarray) -> np.ndarray:
    """Share of a ring of a cylinder's wall reaching beyond the cross-section x radii away."""
    x = np.asarray(x, float)
    return ((x * x + 2.0) / np.sqrt(x * x + 4.0) - x) / 2.0


def opening_luminance(sky: "Sky") -> float:
    """pi x the luminance of an opening seen from inside (white-equivalent lux): the outdoors
    through it is half sky, half sunlit ground."""
    return 0.5 * sky.diffuse + 0.5 * sky.ground_albedo * sky.horizontal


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
    lights: "list[Light] | LampSet",
    enclosures: list[Enclosure],
    shadow_casters: list[Prim],
    lamp_floor_lux: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """RGB irradiance (N, 3) and near-infrared irradiance (N,) at points ``p`` with normals ``n``.

    Lamps adding less than ``lamp_floor_lux`` at a point are left out (default
    ``LAMP_FLOOR_LUX``; 0 keeps every lamp)."""
    p = np.asarray(p, np.float32)
    n = np.asarray(n, np.float32)
    probe = p + np.float32(1e-3) * n  # classify each surface by the side it faces
    inside = np.zeros(len(p), bool)
    sky_view = np.float32(0.5) * (1.0 + n[:, 1])
    # light reflected by the sunlit ground reaches surfaces that face down or sideways
    ground = np.float32(0.5 * sky.ground_albedo * sky.horizontal) * (1.0 - n[:, 1])
    sun_ok = np.ones(len(p), bool)
    cos_sun = np.clip(n @ sky.sun_dir.astype(np.float32), 0.0, None)
    for enc in enclosures:
        inn = enc.contains(probe)
        if inn.any():
            inside |= inn
            # the openings show the outdoors (direct), the walls pass on what they reflect
            q = probe[inn]
            zc, e_ind = enc.indirect(sky)
            sky_view[inn] = 0.0
            ground[inn] = enc.portal_factor(q, n[inn]) * np.float32(opening_luminance(sky)) + np.interp(q[:, 2], zc, e_ind).astype(np.float32)
            facing = np.flatnonzero(inn & (cos_sun > 0))  # only surfaces facing the sun can get it
            sun_ok[inn] = False
            sun_ok[facing] = enc.sun_reaches(probe[facing], sky.sun_dir)
    lit = (cos_sun > 0) & sun_ok & (sky.direct > 0)
    if lit.any() and shadow_casters:
        idx = np.flatnonzero(lit & ~inside)
        if len(idx):
            lit[idx[sun_blocked(probe[idx], sky.sun_dir, shadow_casters)]] = False
    e_sun = np.where(lit, np.float32(sky.direct) * cos_sun, np.float32(0.0))
    e_sky = np.float32(sky.diffuse) * sky_view + ground
    rgb = e_sun[:, None] * sky.sun_color.astype(np.float32) + e_sky[:, None] * sky.sky_color.astype(np.float32)
    ir = e_sun * np.float32(sky.ir_sun) + e_sky * np.float32(sky.ir_sky)
    lamps = lights if isinstance(lights, LampSet) else LampSet(lights)
    if len(lamps):
        floor = LAMP_FLOOR_LUX if lamp_floor_lux is None else lamp_floor_lux
        add_rgb, add_ir = lamps.light(p, n, inside, floor)
        rgb, ir = rgb + add_rgb, ir + add_ir
    return rgb, ir


def sun_blocked(q: np.ndarray, s: np.ndarray, casters: list[Prim]) -> np.ndarray:
    """Whether the ray from each point toward the sun hits a caster. A caster with a bounding
    sphere can only block points whose sun ray passes within its radius: the points are
    sorted along one axis across the sun direction, each caster takes the slice within its
    radius there and the exact ray test runs only on those that also pass the other axis."""
    s = np.asarray(s, float)
    e1 = np.cross(s, [0.0, 0.0, 1.0] if abs(s[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(s, e1)
    basis = np.stack([e1, e2, s], axis=1).astype(np.float32)
    uvs = q @ basis
    order = np.argsort(uvs[:, 0], kind="stable")
    u_sorted = uvs[order, 0]
    blocked = np.zeros(len(q), bool)
    for prim in casters:
        sphere = prim.bounding_sphere()
        if sphere is None:
            blocked |= np.isfinite(hit_distance(prim, q, s))
            continue
        c, r = sphere
        cu, cv, cs = np.asarray(c, float) @ basis.astype(float)
        lo, hi = np.searchsorted(u_sorted, [cu - r, cu + r])
        if lo == hi:
            continue
        cand = order[lo:hi]
        keep = (np.abs(uvs[cand, 1] - cv) < r) & (uvs[cand, 2] < cs + r)
        cand = cand[keep & ~blocked[cand]]
        if len(cand):
            blocked[cand[np.isfinite(hit_distance(prim, q[cand], s))]] = True
    return blocked


LAMP_FLOOR_LUX = 2.0  # a lamp is left out of the image where it would add less than this
BIN_M = 4.0
CHUNK = 4096


def lamp_reach(light: Light, floor: float = LAMP_FLOOR_LUX) -> float:
    """Distance beyond which a lamp adds less than ``floor`` lux (direct plus bounce):
    inverse square for a bulb; a downlight at height h also loses the cosine h / r."""
    if floor <= 0:
        return float("inf")
    i = light.intensity * 1.25
    if light.pattern == "down":
        return float((i * max(light.pos[1], 0.5) / floor) ** (1 / 3))
    return float(np.sqrt(i / floor))


class LampSet:
    """A scene's lamps as arrays, built once per instance, split by the zone they light."""

    def __init__(self, lights: list[Light]):
        self.lights = list(lights)
        self._reach: dict[float, np.ndarray] = {}
        if not self.lights:
            return
        self.pos = np.stack([l.pos for l in self.lights]).astype(np.float32)
        self.intensity = np.array([l.intensity for l in self.lights], np.float32)
        self.down = np.array([l.pattern == "down" for l in self.lights])
        self.inside = np.array([l.inside for l in self.lights])
        self.color = np.stack([l.color for l in self.lights]).astype(np.float32)
        self.ir = np.array([l.ir_ratio for l in self.lights], np.float32)
        # a share of the lamp's light reaches surfaces after bouncing off nearby walls and
        # ground (more indoors, where the walls are close)
        self.bounce = np.where(self.inside, 0.25, 0.05).astype(np.float32)

    def __len__(self) -> int:
        return len(self.lights)

    def reach(self, floor: float) -> np.ndarray:
        if floor not in self._reach:
            self._reach[floor] = np.array([lamp_reach(l, floor) for l in self.lights])
        return self._reach[floor]

    def light(self, p, n, inside, floor: float = LAMP_FLOOR_LUX):
        """Lamp light at the points. A lamp lights only its own zone (the interior or the
        outdoors). Points are binned along the path (z) and each bin gets the lamps of its
        zone that can add at least ``floor`` lux there (``lamp_reach``), so a long hall of
        fixtures costs what its nearby fixtures cost."""
        rgb = np.zeros((len(p), 3), np.float32)
        ir = np.zeros(len(p), np.float32)
        if not len(p) or not len(self):
            return rgb, ir
        reach = self.reach(floor)
        bins = np.floor(p[:, 2] / BIN_M).astype(np.int64) * 2 + inside
        order = np.argsort(bins, kind="stable")
        sorted_bins = bins[order]
        cuts = np.flatnonzero(np.diff(sorted_bins)) + 1
        for lo, hi in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(order)]])):
            b = int(sorted_bins[lo])
            zone_inside = bool(b & 1)
            z0 = (b >> 1) * BIN_M
            gap = np.maximum(np.maximum(z0 - self.pos[:, 2], self.pos[:, 2] - (z0 + BIN_M)), 0.0)
            chosen = np.flatnonzero((gap < reach) & (self.inside == zone_inside))
            if not len(chosen):
                continue
            # in blocks of points whose (points x lamps) arrays stay in the cache
            for c in range(lo, hi, CHUNK):
                sel = order[c : min(c + CHUNK, hi)]
                e = self._illuminance(p[sel], n[sel], chosen)
                rgb[sel] = e @ self.color[chosen]
                ir[sel] = e @ self.ir[chosen]
        return rgb, ir

    def _illuminance(self, p, n, chosen) -> np.ndarray:
        """(N, L) illuminance from each chosen lamp: I(theta) (cos(incidence) + bounce) / r^2."""
        pos = self.pos[chosen]
        vx = pos[None, :, 0] - p[:, 0:1]
        vy = pos[None, :, 1] - p[:, 1:2]
        vz = pos[None, :, 2] - p[:, 2:3]
        r2 = np.maximum(vx * vx + vy * vy + vz * vz, np.float32(1e-4))
        inv_r = 1.0 / np.sqrt(r2)
        lam = (vx * n[:, 0:1] + vy * n[:, 1:2] + vz * n[:, 2:3]) * inv_r
        np.maximum(lam, 0.0, out=lam)
        lam += self.bounce[chosen][None, :]
        intensity = np.broadcast_to(self.intensity[chosen][None, :], r2.shape)
        down = self.down[chosen]
        if down.all():  # a hall of ceiling fixtures, a row of street lamps
            intensity = intensity * np.maximum(vy * inv_r, 0.0)
        elif down.any():
            cos_down = np.maximum(vy * inv_r, 0.0)
            intensity = np.where(down[None, :], intensity * cos_down, intensity)
        return intensity * lam / r2
