"""One frame: cast the geometry once, light it, and derive color, depth, lux and the person box."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from peac.dataset import Camera
from peac.synth.camera import PoseCamera
from peac.synth.color_sensor import ColorSensor
from peac.synth.depth_sensor import DepthSensor
from peac.synth.geometry import cast, normals
from peac.synth.illumination import LUMA, irradiance
from peac.synth.person import PERSON
from peac.synth.scenes import Scene
from peac.synth import textures

SHADOW_RANGE_M = 45.0  # solids farther than this from the robot cast no shadow into the view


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

    def pose(self, k: int) -> PoseCamera:
        s, tr = self.scene, self.scene.traj
        origin = (tr.robot_x[k], s.camera_height, tr.robot_z[k])
        return PoseCamera.at(self.camera, origin, float(tr.yaw[k]), s.pitch)

    def frame(self, k: int, rng: np.random.Generator) -> Frame:
        s, tr = self.scene, self.scene.traj
        cam = self.pose(k)
        dirs, axial = cam.rays()
        body = s.person.parts(float(tr.person_x[k]), float(tr.person_z[k]), float(tr.heading[k]), float(tr.phase[k]))
        prims = s.prims + body
        t, idx, t_body = cast(prims, cam, dirs, track_from=len(s.prims))

        h, w = t.shape
        flat_idx = idx.ravel()
        hit_px = np.flatnonzero(flat_idx >= 0)
        order = hit_px[np.argsort(flat_idx[hit_px], kind="stable")]
        d = dirs.reshape(-1, 3)[order]
        p = cam.origin + t.ravel()[order, None].astype(np.float64) * d
        n = np.empty_like(p)
        albedo = np.empty_like(p)
        emission = np.zeros(len(order))
        a_ir = np.empty(len(order))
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
        near = [q for q in s.shadow_casters if _near(q, cam.origin)]
        e_rgb, e_ir = irradiance(p, n, s.sky, s.lights, s.enclosures, near)

        # scene as white-equivalent lux (pi x radiance) per pixel
        white = np.empty((h * w, 3))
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

        lux_true = self._illuminance(np.array([tr.robot_x[k], s.sensor_height, tr.robot_z[k]]), np.array([0.0, 1.0, 0.0]))
        lux = s.lux_sensor.read(lux_true, rng)

        visible = (label == PERSON).reshape(h, w)
        full = int(np.isfinite(t_body).sum())
        n_vis = int(visible.sum())
        box = None
        if n_vis >= self.min_visible_px and n_vis >= 0.15 * full:
            ys, xs = np.nonzero(visible)
            box = (int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1))
        to_robot = np.array([tr.robot_x[k] - tr.person_x[k], 0.0, tr.robot_z[k] - tr.person_z[k]])
        to_robot /= max(np.linalg.norm(to_robot), 1e-6)
        torso = np.array([tr.person_x[k], 0.7 * s.person.height, tr.person_z[k]]) + 0.12 * to_robot
        truth = {
            "distance_m": float(tr.distance[k]),
            "lateral_m": float(tr.person_x[k] - tr.robot_x[k]),
            "visible_fraction": n_vis / full if full else 0.0,
            "person_lux": self._illuminance(torso, to_robot),
            "true_lux": lux_true,
            "inside": bool(any(e.contains(cam.origin) for e in s.enclosures)),
        }
        return Frame(color, depth, lux, box, truth)

    def _illuminance(self, point: np.ndarray, normal: np.ndarray) -> float:
        s = self.scene
        near = [q for q in s.shadow_casters if _near(q, point)]
        rgb, _ = irradiance(point[None], normal[None], s.sky, s.lights, s.enclosures, near)
        return float(rgb[0] @ LUMA)


def _near(prim, origin) -> bool:
    sphere = prim.bounding_sphere()
    if sphere is None:
        return True
    return float(np.linalg.norm(sphere[0] - origin)) - sphere[1] < SHADOW_RANGE_M
