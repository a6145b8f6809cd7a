"""The three PEAC scenarios as worlds: geometry, lamps, daylight, and the run through them.

- Scenario I: a mine drift (rock walls, timber sets, dark or lit by incandescent bulbs)
  entered from daylight, left into daylight, or passed through.
- Scenario II: a building hall under fluorescent fixtures and the plaza outside its door.
- Scenario III: a campus path by day, at dusk and at night, on different dates; street
  lights switch on by photocell when the daylight fades.

The path runs along +z; the portal or door is placed where the robot crosses it at a
chosen fraction of the run, so every run length shows the transition.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field

import numpy as np

from peac.synth import geometry as g
from peac.synth.geometry import Material, Prim
from peac.synth.illumination import (
    LATITUDE, LUMA, Enclosure, Light, Sky, daylight, illuminant, sky_color, sun_color, sun_position,
)
from peac.synth.lux_sensor import LuxSensor
from peac.synth.person import Person
from peac.synth.trajectory import Trajectory, follow

DISTRACTOR = 2
SCENARIO_NAMES = {1: "entering-exiting a mine", 2: "traveling indoor-outdoor", 3: "following all day"}

INCANDESCENT = illuminant((1.0, 0.72, 0.42))
FLUORESCENT = illuminant((0.95, 1.0, 0.92))
SODIUM = illuminant((1.0, 0.62, 0.25))
LED = illuminant((0.95, 0.97, 1.0))
# near-infrared per lux relative to sunlight
IR_INCANDESCENT, IR_FLUORESCENT, IR_SODIUM, IR_LED = 3.0, 0.05, 0.6, 0.02
PHOTOCELL_ON_LUX = 40.0  # street lights switch on when the daylight falls below this


def mat(rgb, texture="", ir=0.5, label=0, emission=0.0) -> Material:
    return Material(tuple(float(c) for c in rgb), albedo_ir=ir, texture=texture, label=label, emission=emission)


ROBOTS = {"husky": (0.72, 0.86), "jackal": (0.48, 0.58)}  # camera, lux sensor height (m)


@dataclass
class Scene:
    scenario: int
    variant: str
    prims: list[Prim]
    lights: list[Light]
    enclosures: list[Enclosure]
    sky: Sky
    traj: Trajectory
    person: Person
    robot: str
    camera_height: float
    sensor_height: float
    pitch: float
    lux_sensor: LuxSensor
    meta: dict = field(default_factory=dict)

    @property
    def shadow_casters(self) -> list[Prim]:
        return [p for p in self.prims if p.shadow]


def _daylight(day: int, hour: float, heading: float, cloud: float) -> tuple[Sky, float]:
    el, az = sun_position(day, hour)
    direct, diffuse = daylight(el, cloud)
    rel = az - heading
    s = np.array([np.cos(el) * np.sin(rel), np.sin(el), np.cos(el) * np.cos(rel)])
    return Sky(s, direct, diffuse, sun_color(el), sky_color(el)), el


def _clock(hour: float) -> str:
    minutes = int(round(hour * 60)) % (24 * 60)
    return f"{minutes // 60:02d}:{minutes % 60:02d}"


def _date(day: int, year: int = 2019) -> str:
    return (dt.date(year, 1, 1) + dt.timedelta(days=int(day) - 1)).isoformat()


def _rock(rng, x, z, size, label=DISTRACTOR) -> Prim:
    r = size * rng.uniform(0.7, 1.3, 3)
    r[1] *= 0.7
    return g.ellipsoid((x, r[1] * 0.6, z), r, mat(np.array([0.32, 0.29, 0.26]) * rng.uniform(0.7, 1.2), "rock", 0.5, label))


def _tree(rng, x, z) -> list[Prim]:
    trunk_h, r = rng.uniform(1.8, 3.2), rng.uniform(0.1, 0.22)
    crown = rng.uniform(1.2, 2.3)
    return [
        g.cylinder(x, z, r, 0, trunk_h + crown * 0.5, mat((0.22, 0.16, 0.11), "bark", 0.55, DISTRACTOR), shadow=True),
        g.ellipsoid((x, trunk_h + crown * 0.8, z), (crown, crown * rng.uniform(0.9, 1.3), crown),
                    mat(np.array([0.07, 0.16, 0.05]) * rng.uniform(0.8, 1.3), "foliage", 0.7), shadow=True),
    ]


def _post(rng, x, z, height=None, radius=None, color=(0.4, 0.4, 0.42), texture="") -> Prim:
    h = height or rng.uniform(1.2, 2.6)
    return g.cylinder(x, z, radius or rng.uniform(0.05, 0.15), 0, h, mat(color, texture, 0.5, DISTRACTOR))


def _street_lamp(rng, x, z, on: bool, kind: str) -> tuple[list[Prim], Light | None]:
    height = rng.uniform(4.0, 5.0)
    intensity = rng.uniform(3000, 7000)
    color, ir = (SODIUM, IR_SODIUM) if kind == "sodium" else (LED, IR_LED)
    head_r = np.array([0.25, 0.08, 0.25])
    emission = intensity / (np.pi * head_r[0] * head_r[2]) if on else 0.0
    prims = [
        g.cylinder(x, z, 0.06, 0, height, mat((0.3, 0.31, 0.32), "", 0.5, DISTRACTOR)),
        g.ellipsoid((x, height, z), head_r, Material(tuple(color * 0.3), 0.4, emission=emission)),
    ]
    light = Light(np.array([x, height - 0.1, z]), intensity, color, ir, "down", inside=False) if on else None
    return prims, light


def _cross(traj: Trajectory, frac: float) -> float:
    k = int(np.clip(frac * (len(traj.t) - 1), 0, len(traj.t) - 1))
    return float(traj.robot_z[k])


def _span(traj: Trajectory) -> tuple[float, float]:
    return float(traj.robot_z[0]) - 10.0, float(traj.person_z[-1]) + 45.0


PASSAGE_HALF_M = 0.7  # half width (along the path) of a side door or cross-cut
SHED_HEIGHT_M = (2.1, 2.6)  # taller than anyone, so a person behind one is hidden


def _wall(x: float, z0: float, z1: float, height: float, material: Material, holes: list[tuple[float, float, float]]) -> list[Prim]:
    """A wall at ``x`` from ``z0`` to ``z1`` with door-like holes (za, zb, top): one plane per hole."""
    holes = sorted(holes)
    cuts = [z0] + [(holes[i][1] + holes[i + 1][0]) / 2 for i in range(len(holes) - 1)] + [z1]
    if not holes:
        return [g.plane(0, x, (0, 0, z0), (0, height, z1), material)]
    return [
        g.plane(0, x, (0, 0, a), (0, height, b), material, hole_lo=(0, -1, za), hole_hi=(0, top, zb))
        for (a, b), (za, zb, top) in zip(zip(cuts[:-1], cuts[1:]), holes)
    ]


def _passage(side: int, wall_x: float, za: float, zb: float, depth: float, top: float, material: Material, floor: Material):
    """A side room or cross-cut beyond a wall: floor, roof, back and two side walls, and its
    interior as an enclosure without daylight (light reaches it from the lamps of the hall)."""
    x0, x1 = sorted((side * wall_x, side * (wall_x + depth)))
    prims = [
        g.plane(1, 0.0, (x0, 0, za), (x1, 0, zb), floor),
        g.plane(1, top, (x0, 0, za), (x1, 0, zb), material),
        g.plane(0, side * (wall_x + depth), (0, 0, za), (0, top, zb), material),
        g.plane(2, za, (x0, 0, 0), (x1, top, 0), material),
        g.plane(2, zb, (x0, 0, 0), (x1, top, 0), material),
    ]
    return prims, Enclosure(np.array([x0, 0.0, za]), np.array([x1, top, zb]))


def _shed(rng, side: int, near_x: float, far_x: float, za: float, zb: float, material: Material) -> Prim:
    """A shed, kiosk or utility cabinet beside the path that a person can step behind."""
    x0, x1 = sorted((side * near_x, side * far_x))
    return g.box((x0, 0.0, za), (x1, rng.uniform(*SHED_HEIGHT_M), zb), material, shadow=True)


def _turn_offs(rng, traj: Trajectory, limit: float, interior=None, shed_material=None):
    """What is where the person turns off the path (``Trajectory.turns``).

    Inside an enclosure (``interior``: (z0, z1, wall half width, height, wall and floor
    materials)) a side door or cross-cut opens in the wall and a room or drift lies
    behind it; in the open a shed stands beside the path just short of where the person
    turns, beyond their usual lateral range (``limit``), and the person steps behind it. A
    person turning just past a portal is hidden by the rock face or facade itself.
    Returns (prims, holes per wall side, enclosures)."""
    prims, holes, rooms = [], {-1: [], 1: []}, []
    for turn in traj.turns:
        z, side = turn.z, turn.side
        if interior is not None and interior[0] < z < interior[1]:
            z0, z1, half, height, wall, floor = interior
            za, zb = max(z - PASSAGE_HALF_M, z0 + 0.05), min(z + PASSAGE_HALF_M, z1 - 0.05)
            top = min(height, 2.4)
            holes[side].append((za, zb, top))
            p, room = _passage(side, half, za, zb, max(turn.aside - half + 1.0, 1.5), top, wall, floor)
            prims += p
            rooms.append(room)
            continue
        za, zb = z - 1.3, z - 0.5  # behind the person as the robot sees them
        if interior is not None and za < interior[1] < z:
            za = interior[1] + 0.05  # just outside an exit: the shed starts at the face
        if interior is not None and za < interior[0] < zb:
            zb = interior[0] - 0.05  # just before an entrance
        if zb - za > 0.3:
            prims.append(_shed(rng, side, limit + 0.25, turn.aside + 0.6, za, zb, shed_material))
    return prims, holes, rooms


def _outdoor_clutter(rng, z_ranges, kinds, density, x_range=(1.3, 9.0)) -> list[Prim]:
    """Distractors beside the path in the given z ranges: posts, trees, rocks, bollards."""
    prims: list[Prim] = []
    for z0, z1 in z_ranges:
        count = rng.poisson(max(z1 - z0, 0) * density)
        for _ in range(count):
            x = rng.choice([-1, 1]) * rng.uniform(*x_range)
            z = rng.uniform(z0, z1)
            kind = kinds[rng.integers(len(kinds))]
            if kind == "tree":
                prims += _tree(rng, x * 1.3, z)
            elif kind == "rock":
                prims.append(_rock(rng, x, z, rng.uniform(0.3, 0.9)))
            elif kind == "post":
                prims.append(_post(rng, x, z, color=(0.35, 0.25, 0.15), texture="wood"))
            elif kind == "bollard":
                prims.append(_post(rng, x, z, height=rng.uniform(0.8, 1.1), radius=0.1, color=(0.5, 0.5, 0.5)))
            elif kind == "bush":
                r = rng.uniform(0.4, 0.9)
                prims.append(g.ellipsoid((x, r * 0.7, z), (r, r * 0.8, r), mat((0.06, 0.14, 0.05), "foliage", 0.7)))
            elif kind == "bench":
                prims.append(g.box((x - 0.25, 0.0, z - 0.8), (x + 0.25, 0.48, z + 0.8), mat((0.3, 0.2, 0.12), "wood", 0.5, DISTRACTOR)))
            elif kind == "sign":
                prims.append(_post(rng, x, z, height=2.2, radius=0.04))
                prims.append(g.box((x - 0.4, 1.6, z - 0.02), (x + 0.4, 2.2, z + 0.02), mat((0.7, 0.6, 0.1), "", 0.5, DISTRACTOR)))
    return prims


# --- Scenario I ------------------------------------------------------------------------

DEEP_RUN_M = (40.0, 55.0)  # how far from the portal an unlit drift's run begins (walking in) or ends (walking out)


def mine(rng, instance: int, n_frames: int, fps: float) -> Scene:
    lit = (instance - 1) % 2 == 0
    # Lit drifts: walked in from daylight, out into it, or through. Unlit ones: the run lies
    # deep in the drift, beyond the reach of the portal's daylight (a straight drift's portal
    # still gives an upward-facing sensor about 1 lux 50-65 m in, ``Enclosure.portal_factor``;
    # a through drift short enough to cross in one run is lit from both ends and never dark):
    # walking further in, the portal behind, or out toward it, the portal ahead.
    if lit:
        variant = ("enter", "through", "exit")[((instance - 1) // 2) % 3]
    else:
        variant = ("deep exit", "deep enter")[((instance - 1) // 2) % 2]
    W, H = rng.uniform(3.8, 5.0), rng.uniform(3.2, 4.0)
    traj = follow(rng, n_frames, fps, half_width=W / 2)
    zmin, zmax = _span(traj)
    if variant == "deep enter":
        z0, z1, open_ends = float(traj.robot_z[0]) - rng.uniform(*DEEP_RUN_M), zmax + 20, (True, False)
    elif variant == "deep exit":
        z0, z1, open_ends = zmin - 30, float(traj.robot_z[-1]) + rng.uniform(*DEEP_RUN_M), (False, True)
    elif variant == "enter":
        z0, z1, open_ends = _cross(traj, rng.uniform(0.15, 0.3)), zmax + 20, (True, False)
    elif variant == "exit":
        z0, z1, open_ends = zmin - 30, _cross(traj, rng.uniform(0.6, 0.85)), (False, True)
    else:
        # a drift, not an underpass: at least 25 m between the portals (the far one may lie
        # beyond a short run)
        z0 = _cross(traj, rng.uniform(0.12, 0.25))
        z1, open_ends = max(_cross(traj, rng.uniform(0.7, 0.85)), z0 + 25.0), (True, True)
    day, hour = int(rng.integers(1, 366)), float(rng.uniform(9.0, 16.0))
    cloud = float(rng.uniform(0.0, 0.5))
    sky, el = _daylight(day, hour, rng.uniform(0, 2 * np.pi), cloud)
    sky.ground_albedo = 0.22
    rock_c = np.array([0.3, 0.27, 0.24]) * rng.uniform(0.7, 1.1)
    wall = mat(rock_c, "rock", 0.45)
    face = mat(rock_c * 1.15, "rock", 0.5)
    drift_floor = mat(rock_c * 0.8, "gravel", 0.4)
    # cross-cuts where the person turns off inside the drift, a timber hut where outside
    side_prims, holes, rooms = _turn_offs(
        rng, traj, W / 2 - 0.45, (z0, z1, W / 2, H, wall, drift_floor), mat((0.33, 0.24, 0.15), "wood", 0.5, DISTRACTOR)
    )
    prims = [
        g.plane(1, 0.0, (-80, 0, zmin - 40), (80, 0, z0), mat((0.3, 0.27, 0.22), "gravel", 0.5)),
        g.plane(1, 0.0, (-80, 0, z1), (80, 0, zmax + 60), mat((0.3, 0.27, 0.22), "gravel", 0.5)),
        g.plane(1, 0.0, (-W / 2, 0, z0), (W / 2, 0, z1), drift_floor),
        *_wall(-W / 2, z0, z1, H, wall, holes[-1]),
        *_wall(W / 2, z0, z1, H, wall, holes[1]),
        g.plane(1, H, (-W / 2, 0, z0), (W / 2, 0, z1), wall),
        *side_prims,
    ]
    openings = []
    for z_end, is_open in ((z0, open_ends[0]), (z1, open_ends[1])):
        if is_open:
            prims.append(g.plane(2, z_end, (-70, 0, 0), (70, 30, 0), face, hole_lo=(-W / 2, -1, 0), hole_hi=(W / 2, H, 0), shadow=True))
            openings.append((z_end, W / 2, H))
        else:
            prims.append(g.plane(2, z_end, (-W / 2, 0, 0), (W / 2, H, 0), wall))
    # the rock's reflectance round the drift's section (walls, roof: rock; floor: gravel)
    rock_albedo = float((2 * H + W) * (rock_c @ LUMA) + W * (rock_c * 0.8 @ LUMA)) / (2 * (W + H))
    enc = Enclosure(np.array([-W / 2, 0.0, z0]), np.array([W / 2, H, z1]), openings, wall_albedo=rock_albedo)
    lights: list[Light] = []
    # timber sets and rocks along the drift; bulbs hung from the back (the roof)
    z = z0 + rng.uniform(2, 5)
    timber = mat((0.33, 0.24, 0.15), "wood", 0.5, DISTRACTOR)
    while z < min(z1, zmax + 10) - 1:
        for side in (-1, 1):
            if any(za - 0.15 < z < zb + 0.15 for za, zb, _ in holes[side]):
                continue  # the cross-cut's mouth stays open
            x = side * (W / 2 - 0.12)
            prims.append(g.box((x - 0.1, 0, z - 0.1), (x + 0.1, H, z + 0.1), timber))
        prims.append(g.box((-W / 2, H - 0.22, z - 0.1), (W / 2, H, z + 0.1), timber))
        z += rng.uniform(4.0, 7.0)
    z = z0 + rng.uniform(1, 4)
    while z < min(z1, zmax + 10):
        if rng.random() < 0.6:
            side = rng.choice([-1, 1])
            x, size = side * (W / 2 - rng.uniform(0.3, 0.6)), rng.uniform(0.2, 0.5)
            if not any(za - 1.0 < z < zb + 1.0 for za, zb, _ in holes[int(side)]):
                prims.append(_rock(rng, x, z, size))
        z += rng.uniform(2.0, 5.0)
    if lit:
        z = z0 + rng.uniform(3, 8)
        while z < min(z1, zmax + 20):
            if rng.random() < 0.85:  # some bulbs have burned out
                pos = np.array([rng.uniform(-0.3, 0.3), H - 0.35, z])
                intensity = rng.uniform(60, 150)  # 60-100 W incandescent
                prims.append(g.ellipsoid(pos, (0.05, 0.06, 0.05), Material(tuple(INCANDESCENT * 0.3), 0.9, emission=intensity / (np.pi * 0.05 * 0.06))))
                prims.append(g.segment_ellipsoid(pos + [0, 0.05, 0], (pos[0], H, pos[2]), (0.008, 0.008), mat((0.05, 0.05, 0.05))))
                lights.append(Light(pos, intensity, INCANDESCENT, IR_INCANDESCENT, "iso", inside=True))
            z += rng.uniform(7.0, 11.0)
    outside = []
    if open_ends[0]:
        outside.append((zmin, z0 - 1.5))
    if open_ends[1]:
        outside.append((z1 + 1.5, zmax))
    prims += _outdoor_clutter(rng, outside, ["rock", "rock", "post", "tree", "sign"], 0.25, (1.5, 10))
    person = Person.random(rng, helmet_probability=0.7)
    robot = ("husky", "jackal")[int(rng.integers(2))]
    lighting = "drift lit by incandescent bulbs every 7-11 m" if lit else "unlit drift (no lamps; daylight from the portal only, 40-55 m from the run)"
    meta = {
        "scene": f"mine drift {W:.1f} m wide, {H:.1f} m high; {variant}",
        "lighting": f"{lighting}; outside: sun {np.degrees(el):.0f} deg above the horizon, cloud cover {cloud:.2f}",
        "date": _date(day), "time_of_day": _clock(hour),
        "drift_start_z_m": round(z0, 2), "drift_end_z_m": round(z1, 2), "bulbs": lit,
    }
    meta["turn_offs"] = len(traj.turns)
    return _scene(1, variant, prims, lights, [enc, *rooms], sky, traj, person, robot, rng, meta, el, cloud)


# --- Scenario II -----------------------------------------------------------------------


def building(rng, instance: int, n_frames: int, fps: float) -> Scene:
    variant = ("exit", "enter")[(instance - 1) % 2]
    W, H = rng.uniform(3.0, 7.0), rng.uniform(2.8, 3.4)
    door_w, door_h = rng.uniform(1.6, 2.4), 2.3
    walk = min(W / 2, door_w / 2 + 0.6)
    traj = follow(rng, n_frames, fps, half_width=walk, aside=(W / 2 + 0.8, W / 2 + 1.4))
    zmin, zmax = _span(traj)
    zd = _cross(traj, rng.uniform(0.35, 0.65))
    if variant == "exit":
        z0, z1, door_z = zmin - 20, zd, zd
    else:
        z0, z1, door_z = zd, zmax + 20, zd
    day, hour = int(rng.integers(1, 366)), float(rng.uniform(8.5, 16.5))
    cloud = float(rng.uniform(0.0, 0.7))
    sky, el = _daylight(day, hour, rng.uniform(0, 2 * np.pi), cloud)
    sky.ground_albedo = 0.28
    plaster = mat(np.array([0.7, 0.68, 0.62]) * rng.uniform(0.8, 1.1), "plaster", 0.6)
    facade = mat(np.array([0.55, 0.38, 0.3]) * rng.uniform(0.8, 1.2), "concrete", 0.5)
    out_z = (zmin - 40, z0) if variant == "enter" else (z1, zmax + 60)
    tile = mat((0.45, 0.42, 0.38), "tile", 0.5)
    # side doors into rooms where the person turns off inside, a kiosk where outside
    side_prims, holes, rooms = _turn_offs(
        rng, traj, walk - 0.45, (z0, z1, W / 2, H, plaster, tile), mat((0.5, 0.5, 0.48), "concrete", 0.5, DISTRACTOR)
    )
    prims = [
        g.plane(1, 0.0, (-80, 0, out_z[0]), (80, 0, out_z[1]), mat((0.35, 0.34, 0.32), "concrete", 0.5)),
        g.plane(1, 0.0, (-W / 2, 0, z0), (W / 2, 0, z1), tile),
        *_wall(-W / 2, z0, z1, H, plaster, holes[-1]),
        *_wall(W / 2, z0, z1, H, plaster, holes[1]),
        *side_prims,
        g.plane(1, H, (-W / 2, 0, z0), (W / 2, 0, z1), mat((0.8, 0.8, 0.78), "plaster", 0.6)),
        g.plane(2, door_z, (-60, 0, 0), (60, 12, 0), facade, hole_lo=(-door_w / 2, -1, 0), hole_hi=(door_w / 2, door_h, 0), shadow=True),
    ]
    far_end = z0 if variant == "exit" else z1
    prims.append(g.plane(2, far_end, (-W / 2, 0, 0), (W / 2, H, 0), plaster))
    # plaster walls, a white ceiling, a tile floor round the hall's section
    albedo = float(2 * H * (np.asarray(plaster.albedo) @ LUMA) + W * 0.8 + W * (np.array([0.45, 0.42, 0.38]) @ LUMA)) / (2 * (W + H))
    enc = Enclosure(np.array([-W / 2, 0.0, z0]), np.array([W / 2, H, z1]), [(door_z, door_w / 2, door_h)], wall_albedo=albedo)
    lights: list[Light] = []
    fixture_lum = rng.uniform(4000, 8000)
    z = z0 + 1.5
    spacing = rng.uniform(2.4, 3.6)
    while z < z1 - 0.5:
        # one row of troffers down the middle; wider halls get wider (brighter) fixtures
        half = 0.15 if W < 4.5 else 0.3
        intensity = fixture_lum * 1.2 * 2 * half  # luminance x emitting area, cd toward the floor
        prims.append(g.box((-half, H - 0.04, z - 0.6), (half, H, z + 0.6), Material(tuple(FLUORESCENT * 0.5), 0.5, emission=fixture_lum)))
        lights.append(Light(np.array([0.0, H - 0.05, z]), intensity, FLUORESCENT, IR_FLUORESCENT, "down", inside=True))
        z += spacing
    # doors along the hall, pillars, bins, plants
    door_mat = mat(np.array([0.45, 0.3, 0.18]) * rng.uniform(0.6, 1.3), "wood", 0.5, DISTRACTOR)
    z = z0 + rng.uniform(1, 4)
    while z < z1 - 1:
        kind = rng.integers(4)
        side = rng.choice([-1, 1])
        x = side * W / 2
        if any(za - 1.0 < z < zb + 1.0 for za, zb, _ in holes[int(side)]):
            pass  # keep the side door clear
        elif kind == 0:
            prims.append(g.box((x - 0.04, 0, z - 0.45), (x + 0.04, 2.1, z + 0.45), door_mat))
        elif kind == 1:
            xs = side * (W / 2 - 0.25)
            prims.append(g.box((xs - 0.2, 0, z - 0.2), (xs + 0.2, H, z + 0.2), mat((0.6, 0.6, 0.58), "concrete", 0.5, DISTRACTOR)))
        elif kind == 2:
            prims.append(g.cylinder(side * (W / 2 - 0.3), z, 0.2, 0, 0.7, mat((0.2, 0.25, 0.3), "", 0.4, DISTRACTOR)))
        else:
            xs = side * (W / 2 - 0.35)
            prims.append(g.cylinder(xs, z, 0.2, 0, 0.5, mat((0.4, 0.25, 0.15), "", 0.4)))
            prims.append(g.ellipsoid((xs, 0.95, z), (0.3, 0.5, 0.3), mat((0.08, 0.2, 0.06), "foliage", 0.7, DISTRACTOR)))
        z += rng.uniform(2.5, 5.0)
    on = sky.horizontal < PHOTOCELL_ON_LUX
    out_range = (zmin, z0 - 1) if variant == "enter" else (z1 + 1, zmax)
    prims += _outdoor_clutter(rng, [out_range], ["tree", "bollard", "bench", "post", "bush", "sign"], 0.3, (1.8, 10))
    z = out_range[0] + rng.uniform(3, 10)
    while z < out_range[1]:
        p, light = _street_lamp(rng, rng.choice([-1, 1]) * rng.uniform(2.5, 4.0), z, on, "led")
        prims += p
        lights += [light] if light else []
        z += rng.uniform(18, 30)
    person = Person.random(rng)
    robot = ("husky", "jackal")[int(rng.integers(2))]
    meta = {
        "scene": f"building hall {W:.1f} m wide, {H:.1f} m high, door {door_w:.1f} m; {variant}",
        "lighting": f"fluorescent fixtures every {spacing:.1f} m inside; outside: sun {np.degrees(el):.0f} deg above the horizon, cloud cover {cloud:.2f}",
        "date": _date(day), "time_of_day": _clock(hour), "door_z_m": round(door_z, 2),
    }
    meta["turn_offs"] = len(traj.turns)
    return _scene(2, variant, prims, lights, [enc, *rooms], sky, traj, person, robot, rng, meta, el, cloud)


# --- Scenario III ----------------------------------------------------------------------


def sun_hours(day: int) -> tuple[float, float]:
    """Solar sunrise and sunset hours on a day of the year at the site."""
    decl = np.radians(23.44) * np.sin(2 * np.pi * (284 + day) / 365.0)
    ha = np.degrees(np.arccos(np.clip(-np.tan(np.radians(LATITUDE)) * np.tan(decl), -1, 1)))
    return 12 - ha / 15, 12 + ha / 15


def campus(rng, instance: int, n_frames: int, fps: float, n_instances: int) -> Scene:
    # instances spread over the day, from before sunrise until after dusk, on dates across the year
    day = int(1 + (instance * 137 + rng.integers(0, 40)) % 365)
    rise, sset = sun_hours(day)
    # the first instance in dawn twilight, the last at night after dusk, the others between
    frac = float(np.clip((instance - 1) / max(n_instances - 1, 1) + rng.uniform(-0.03, 0.03), 0, 1))
    hour = float(rise - 0.6 + frac * (sset - rise + 2.1))
    cloud = float(rng.uniform(0.0, 0.6))
    heading = rng.uniform(0, 2 * np.pi)
    sky, el = _daylight(day, hour, heading, cloud)
    sky.ground_albedo = 0.18
    traj = follow(rng, n_frames, fps, half_width=4.5)
    zmin, zmax = _span(traj)
    prims = [
        g.plane(1, 0.0, (-1.6, 0, zmin - 40), (1.6, 0, zmax + 60), mat((0.42, 0.41, 0.39), "concrete", 0.5)),
        g.plane(1, 0.0, (-80, 0, zmin - 40), (-1.6, 0, zmax + 60), mat((0.09, 0.16, 0.06), "grass", 0.7)),
        g.plane(1, 0.0, (1.6, 0, zmin - 40), (80, 0, zmax + 60), mat((0.09, 0.16, 0.06), "grass", 0.7)),
    ]
    z = zmin - 10
    while z < zmax + 40:  # buildings along both sides
        length = rng.uniform(15, 40)
        for side in (-1, 1):
            if rng.random() < 0.7:
                x0 = side * rng.uniform(9, 16)
                x1 = x0 + side * rng.uniform(10, 20)
                h = rng.uniform(7, 16)
                c = np.array([0.5, 0.4, 0.33]) * rng.uniform(0.7, 1.3)
                prims.append(g.box((min(x0, x1), 0, z), (max(x0, x1), h, z + length), mat(c, "concrete", 0.5), shadow=True))
        z += length + rng.uniform(5, 15)
    on = sky.horizontal < PHOTOCELL_ON_LUX
    lights: list[Light] = []
    kind = "sodium" if rng.random() < 0.5 else "led"
    z = zmin + rng.uniform(0, 15)
    side = rng.choice([-1, 1])
    while z < zmax + 30:
        p, light = _street_lamp(rng, side * rng.uniform(2.0, 2.6), z, on, kind)
        prims += p
        lights += [light] if light else []
        side = -side
        z += rng.uniform(20, 32)
    prims += _outdoor_clutter(rng, [(zmin, zmax)], ["tree", "tree", "bench", "bollard", "bush", "post", "sign"], 0.35, (2.0, 8.5))
    # a kiosk or utility shed beside the path where the person turns off and steps behind it
    prims += _turn_offs(rng, traj, 4.5 - 0.45, None, mat((0.45, 0.42, 0.38), "concrete", 0.5, DISTRACTOR))[0]
    person = Person.random(rng)
    robot = ("husky", "jackal")[int(rng.integers(2))]
    period = "night" if np.degrees(el) < -6 else "twilight" if el < 0 else "day"
    meta = {
        "scene": "campus path between buildings, trees, benches and lamp posts",
        "lighting": f"sun {np.degrees(el):.1f} deg above the horizon ({period}), cloud cover {cloud:.2f}; "
        f"{kind} street lights {'on' if on else 'off'} (photocell switches below {PHOTOCELL_ON_LUX:.0f} lux)",
        "date": _date(day), "time_of_day": _clock(hour), "period": period,
        "sunrise": _clock(rise), "sunset": _clock(sset), "street_lights_on": bool(on), "turn_offs": len(traj.turns),
    }
    return _scene(3, period, prims, lights, [], sky, traj, person, robot, rng, meta, el, cloud)


def _scene(scenario, variant, prims, lights, enclosures, sky, traj, person, robot, rng, meta, el, cloud) -> Scene:
    cam_h, sensor_h = ROBOTS[robot]
    lux = LuxSensor(calibration=float(rng.uniform(0.93, 1.07)))
    meta = {
        "scenario": scenario, "scenario_name": SCENARIO_NAMES[scenario], "variant": variant, "robot": robot,
        "synthetic": True, "sun_elevation_deg": round(float(np.degrees(el)), 2), "cloud_cover": round(cloud, 3),
        "person_height_m": round(person.height, 3), "top_albedo": [round(c, 3) for c in person.top.albedo],
        "bottom_albedo": [round(c, 3) for c in person.bottom.albedo], "solar_time": True, **meta,
    }
    return Scene(scenario, variant, prims, lights, enclosures, sky, traj, person, robot, cam_h, sensor_h,
                 float(np.radians(rng.uniform(2.0, 6.0))), lux, meta)


def build_scene(scenario: int, instance: int, n_frames: int, fps: float, n_instances: int, rng) -> Scene:
    if scenario == 1:
        return mine(rng, instance, n_frames, fps)
    if scenario == 2:
        return building(rng, instance, n_frames, fps)
    return campus(rng, instance, n_frames, fps, n_instances)
