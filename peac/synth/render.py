"""One frame: cast the geometry once, light it, and derive color, depth, lux and the person box."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from peac.dataset import Camera
from peac.synth.camera import PoseCamera
from peac.synth.color_sensor import ColorSensor
from peac.synth.depth_sensor import DepthSensor
from peac.synth.geometry import cast, normals
from peac.synth.illumination import LUMA, LampSet, irradiance
from peac.synth.person import PERSON
from peac.synth.scenes import Scene
from peac.synth.trajectory import PersonPose, RobotPose
from peac.synth import textures

SHADOW_RANGE_M = 45.0  # solids farther than this from the robot cast no shadow into the view
# A frame is labelled only when at least this share of the person's whole silhouette (as if
# nothing stood in front and the image had no border) is visible in it.
MIN_VISIBLE_FRACTION = 0.15


@dataclass
class Frame:
    color: np.ndarray  # (H, W, 3) uint8 BGR
    depth: np.ndarray  # (H, W) uint16 mm, 0 = no reading
    lux: float  # TSL2561 reading at the robot
    box: tuple[int, int, int, int] | None  # visible person extent x, y, w, h (pixels)
    truth: dict


class Renderer:
    def __init__(self, scene: Scene, camera: Camera, color: ColorSensor | None = None, depth: DepthSensor | None = None):
        self.scene, self.camera = scene, camera
        self.color_sensor = color or ColorSensor()
        self.depth_sensor = depth or DepthSensor()
        self.min_visible_px = max(8, int(0.0004 * camera.width * camera.height))
        self._base = None
        # per instance, once: the lamps as arrays, where the shadow casters are
        self.lamps = LampSet(scene.lights)
        self.casters = scene.shadow_casters
        spheres = [q.bounding_sphere() for q in self.casters]
        self._caster_c = np.array([sp[0] if sp else (0.0, 0.0, 0.0) for sp in spheres], float).reshape(-1, 3)
        self._caster_r = np.array([sp[1] if sp else np.inf for sp in spheres], float)

    def camera_at(self, robot: RobotPose) -> PoseCamera:
        """The camera of the robot at ``robot`` (the scene's mount height and pitch)."""
        origin = (robot.x, self.scene.camera_height, robot.z)
        return PoseCamera.at(self.camera, origin, robot.yaw, self.scene.pitch)

    def pose(self, k: int) -> PoseCamera:
        return self.camera_at(self.scene.traj.robot_pose(k))

    def frame(self, k: int, rng: np.random.Generator) -> Frame:
        """Frame ``k`` of the scene's recorded run (robot and person where the trajectory has them)."""
        tr = self.scene.traj
        return self.render(tr.robot_pose(k), tr.person_pose(k), rng)

    def render(self, robot: RobotPose, person: PersonPose, rng: np.random.Generator) -> Frame:
        """Color, depth, lux, the person box and the truth seen from ``robot`` with the person at ``person``."""
        s = self.scene
        cam = self.camera_at(robot)
        dirs, axial = self._rays(cam)
        body = s.person.parts(person.x, person.z, person.heading, person.phase)
        prims = s.prims + body
        t, idx, t_body = cast(prims, cam, dirs, track_from=len(s.prims))

        h, w = t.shape
        flat_idx = idx.ravel()
        hit_px = np.flatnonzero(flat_idx >= 0)
        order = hit_px[np.argsort(flat_idx[hit_px], kind="stable")]
        d = dirs.reshape(-1, 3)[order].astype(np.float32)
        p = cam.origin.astype(np.float32) + t.ravel()[order, None] * d
        n = np.empty_like(p)
        albedo = np.empty_like(p)
        emission = np.zeros(len(order), np.float32)
        a_ir = np.empty(len(order), np.float32)
        label = np.zeros(h * w, np.int8)
        keys = flat_idx[order]
        bounds = np.flatnonzero(np.diff(keys)) + 1
        texture_of = np.full(len(order), -1, np.int8)
        for lo, hi in zip(np.concatenate([[0], bounds]), np.concatenate([bounds, [len(keys)]])):
            prim = prims[keys[lo]]
            m = prim.material
            sl = slice(lo, hi)
            n[sl] = normals(prim, p[sl], d[sl])
            albedo[sl] = m.albedo
            a_ir[sl] = m.albedo_ir
            emission[sl] = m.emission
            label[order[sl]] = m.label
            if m.texture:
                texture_of[sl] = textures.TEXTURE_IDS[m.texture]
        for name, tid in textures.TEXTURE_IDS.items():  # one call per texture, over all its pixels
            sel = np.flatnonzero(texture_of == tid)
            if len(sel):
                albedo[sel], n[sel] = textures.apply(name, p[sel], albedo[sel], n[sel])
        e_rgb, e_ir = irradiance(p, n, s.sky, self.lamps, s.enclosures, self._near_casters(cam.origin))

        # scene as white-equivalent lux (pi x radiance) per pixel
        white = np.empty((h * w, 3), np.float32)
        sky_px = flat_idx < 0
        up = dirs.reshape(-1, 3)[sky_px, 1]
        white[sky_px] = s.sky.diffuse * (0.7 + 0.6 * (1 - np.clip(up, 0, 1)) ** 3)[:, None] * s.sky.sky_color
        lit = albedo * e_rgb
        glow = emission > 0
        if glow.any():
            tint = albedo[glow] / (albedo[glow] @ LUMA)[:, None]
            lit[glow] += np.pi * emission[glow, None] * tint
        white[order] = lit
        color = self.color_sensor.expose(white.reshape(h, w, 3), rng)

        z = np.full(h * w, np.inf, np.float32)
        z[order] = t.ravel()[order] * axial.ravel()[order]
        amb = np.zeros(h * w, np.float32)
        amb[order] = e_ir
        air = np.zeros(h * w, np.float32)
        air[order] = a_ir
        cos = np.zeros(h * w, np.float32)
        cos[order] = -np.sum(d * n, axis=1)
        depth = self.depth_sensor.measure(z.reshape(h, w), amb.reshape(h, w), air.reshape(h, w), cos.reshape(h, w), cam.fx, rng)

        lux_true = self._illuminance(np.array([robot.x, s.sensor_height, robot.z]), np.array([0.0, 1.0, 0.0]))
        lux = s.lux_sensor.read(lux_true, rng)

        visible = (label == PERSON).reshape(h, w)
        n_vis = int(visible.sum())
        # nothing visible: no box and a visible fraction of 0 whatever the silhouette, whose
        # count (a virtual image up to 9 x 9 frames when the person is out of view) is skipped
        full = self._silhouette_px(body, cam, t_body) if n_vis else 0
        box = None
        if n_vis >= self.min_visible_px and n_vis >= MIN_VISIBLE_FRACTION * full:
            ys, xs = np.nonzero(visible)
            box = (int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1))
        to_robot = np.array([robot.x - person.x, 0.0, robot.z - person.z])
        to_robot /= max(np.linalg.norm(to_robot), 1e-6)
        torso = np.array([person.x, 0.7 * s.person.height, person.z]) + 0.12 * to_robot
        truth = {
            "distance_m": float(np.hypot(person.x - robot.x, person.z - robot.z)),
            "lateral_m": float(person.x - robot.x),
            "visible_fraction": n_vis / full if full else 0.0,
            "person_lux": self._illuminance(torso, to_robot),
            "true_lux": lux_true,
            "inside": bool(any(e.contains(cam.origin) for e in s.enclosures)),
        }
        return Frame(color, depth, lux, box, truth)

    def _rays(self, cam: PoseCamera) -> tuple[np.ndarray, np.ndarray]:
        """World rays for this pose: the unit camera-frame rays are the same every frame."""
        if self._base is None:
            d = cam.base_rays()
            norm = np.linalg.norm(d, axis=-1)
            self._base = ((d / norm[..., None]).astype(np.float32), (1.0 / norm).astype(np.float32))
        base, axial = self._base
        return base @ cam.rot.T.astype(np.float32), axial

    def _illuminance(self, point: np.ndarray, normal: np.ndarray) -> float:
        """Illuminance at one point, every lamp included (no floor: one point costs nothing)."""
        s = self.scene
        rgb, _ = irradiance(point[None], normal[None], s.sky, self.lamps, s.enclosures, self._near_casters(point), lamp_floor_lux=0.0)
        return float(rgb[0].astype(float) @ LUMA)

    def _near_casters(self, origin) -> list:
        gap = np.linalg.norm(self._caster_c - np.asarray(origin, float), axis=1) - self._caster_r
        return [q for q, g in zip(self.casters, gap) if not g >= SHADOW_RANGE_M]  # inf radius (planes): always

    def _silhouette_px(self, body, cam: PoseCamera, t_body: np.ndarray) -> int:
        """Pixels the whole body would cover with nothing in front and no image border: the
        in-image count, plus the parts beyond the border cast on a virtual image extending it."""
        full = int(np.isfinite(t_body).sum())
        rect = _unclipped_rect(body, cam)
        if rect is None:
            return full
        y0, y1, x0, x1 = rect
        if y0 >= 0 and x0 >= 0 and y1 <= cam.height and x1 <= cam.width:
            return full
        y0, y1 = max(y0, -4 * cam.height), min(y1, 5 * cam.height)  # bounded work when very close
        x0, x1 = max(x0, -4 * cam.width), min(x1, 5 * cam.width)
        # the virtual image's rows, whole: cast row by row the numbers are those of one cast of
        # the whole virtual image; when the body lies within the image's columns, the rows
        # beside the image hold nothing outside it and are not cast
        rows = [(y0, y1)]
        if x0 >= 0 and x1 <= cam.width:
            rows = [(a, b) for a, b in ((y0, min(y1, 0)), (max(y0, cam.height), y1)) if b > a]
        outside = 0
        for r0, r1 in rows:
            band = replace(cam, width=x1 - x0, height=r1 - r0, cx=cam.cx - x0, cy=cam.cy - r0)
            t_band, _ = cast(body, band, band.rays()[0])
            ys, xs = np.nonzero(np.isfinite(t_band))
            inside = (ys + r0 >= 0) & (ys + r0 < cam.height) & (xs + x0 >= 0) & (xs + x0 < cam.width)
            outside += int((~inside).sum())
        return full + outside


def _unclipped_rect(body, cam: PoseCamera):
    """Screen rectangle (y0, y1, x0, x1) of the body's parts, not clipped to the image; None
    when a part reaches behind the camera (then only the in-image part counts)."""
    rects = []
    for prim in body:
        c, r = prim.bounding_sphere()
        q = cam.world_to_cam(c)
        if q[2] - r <= 0.05:
            return None
        span = r / np.sqrt(q[2] ** 2 - r * r)
        xn, yn = q[0] / q[2], q[1] / q[2]
        grow = (1.0 + 0.5 * (xn * xn + yn * yn)) * span
        rects.append((cam.cy + cam.fy * (yn - grow * (1 + abs(yn))), cam.cy + cam.fy * (yn + grow * (1 + abs(yn))),
                      cam.cx + cam.fx * (xn - grow * (1 + abs(xn))), cam.cx + cam.fx * (xn + grow * (1 + abs(xn)))))
    a = np.array(rects)
    return int(np.floor(a[:, 0].min())) - 1, int(np.ceil(a[:, 1].max())) + 2, int(np.floor(a[:, 2].min())) - 1, int(np.ceil(a[:, 3].max())) + 2
