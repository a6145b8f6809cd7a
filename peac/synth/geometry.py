"""Vectorized ray casting from one camera centre against simple solids.

A frame is rendered as a visibility buffer: one pass finds, per pixel, the distance
``t`` to the nearest surface and which primitive it belongs to; normals and materials
are then evaluated once per visible pixel. Every solid is culled to the screen
rectangle it can cover (boxes and planes: their corners, clipped to the space in front
of the camera; other solids: their bounding sphere), so small objects cost little.

World frame: x right, y up, z forward (metres). Rays are unit vectors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

INF = np.float32(np.inf)


@dataclass
class Material:
    """Diffuse surface: RGB albedo, near-infrared albedo, optional emission, texture."""

    albedo: tuple[float, float, float]
    albedo_ir: float = 0.5
    emission: float = 0.0  # luminance in cd/m^2 (lamps); 0 = not a light
    texture: str = ""  # "" | "rock" | "gravel" | "grass" | "bark" | "plaster" | "asphalt" | "foliage"
    label: int = 0  # 0 scene, 1 person, 2 distractor


@dataclass
class Prim:
    kind: str  # "plane" | "box" | "cylinder" | "ellipsoid"
    material: Material
    # plane: axis (0,1,2), value, bounds lo/hi (3,), optional hole lo/hi (3,)
    # box: lo/hi (3,)
    # cylinder (vertical): centre (x, z), radius, y0, y1
    # ellipsoid: centre (3,), radii (3,), rotation R (3x3, columns = local axes in world)
    params: dict = field(default_factory=dict)
    shadow: bool = False  # casts a sun shadow (large solids only: shadow rays are not culled)
    _p32: dict | None = field(default=None, repr=False, compare=False)
    _sphere: tuple | None = field(default=None, repr=False, compare=False)
    _poly: tuple | None = field(default=None, repr=False, compare=False)

    def params32(self) -> dict:
        """The parameters as float32 arrays (cached), for casting float32 rays."""
        if self._p32 is None:
            self._p32 = {k: (v.astype(np.float32) if isinstance(v, np.ndarray) else v) for k, v in self.params.items()}
        return self._p32

    def bounding_sphere(self) -> tuple[np.ndarray, float] | None:
        if self._sphere is None:  # solids do not move once built: compute once
            self._sphere = (self._bounding_sphere(),)
        return self._sphere[0]

    def _bounding_sphere(self) -> tuple[np.ndarray, float] | None:
        p = self.params
        if self.kind == "plane":
            return None
        if self.kind == "box":
            c = (p["lo"] + p["hi"]) / 2
            return c, float(np.linalg.norm(p["hi"] - p["lo"]) / 2)
        if self.kind == "cylinder":
            c = np.array([p["x"], (p["y0"] + p["y1"]) / 2, p["z"]])
            return c, float(np.hypot(p["r"], (p["y1"] - p["y0"]) / 2))
        return np.asarray(p["c"]), float(np.max(p["radii"]))


def plane(axis, value, lo, hi, material, hole_lo=None, hole_hi=None, shadow=False) -> Prim:
    params = {"axis": axis, "value": float(value), "lo": np.asarray(lo, float), "hi": np.asarray(hi, float)}
    if hole_lo is not None:
        params["hole_lo"], params["hole_hi"] = np.asarray(hole_lo, float), np.asarray(hole_hi, float)
    return Prim("plane", material, params, shadow)


def box(lo, hi, material, shadow=False) -> Prim:
    return Prim("box", material, {"lo": np.asarray(lo, float), "hi": np.asarray(hi, float)}, shadow)


def cylinder(x, z, r, y0, y1, material, shadow=False) -> Prim:
    return Prim("cylinder", material, {"x": float(x), "z": float(z), "r": float(r), "y0": float(y0), "y1": float(y1)}, shadow)


def ellipsoid(c, radii, material, R=None, shadow=False) -> Prim:
    R = np.eye(3) if R is None else np.asarray(R, float)
    return Prim("ellipsoid", material, {"c": np.asarray(c, float), "radii": np.asarray(radii, float), "R": R}, shadow)


def segment_ellipsoid(a, b, thickness, material, overlap=1.12) -> Prim:
    """An ellipsoid spanning the limb segment a-b (long axis along it)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    ey = axis / length
    ex = np.array([1.0, 0.0, 0.0]) - ey[0] * ey
    ex /= np.linalg.norm(ex)
    ez = np.cross(ex, ey)
    R = np.stack([ex, ey, ez], axis=1)
    return ellipsoid((a + b) / 2, (thickness[0], length / 2 * overlap, thickness[1]), material, R)


# --- intersection kernels: o is (3,), d is (..., 3); return t (inf = miss) ---------------


def _hit_plane(o, d, p):
    ax = p["axis"]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (p["value"] - o[..., ax]) / d[..., ax]
    t = np.where(t > 1e-4, t, INF)
    ok = t < INF
    inside = np.ones(t.shape, bool) if "hole_lo" in p else None
    for k in range(3):
        if k == ax:
            continue
        hk = o[..., k] + t * d[..., k]  # only the two in-plane coordinates are needed
        ok &= (hk >= p["lo"][k]) & (hk <= p["hi"][k])
        if inside is not None:
            inside &= (hk > p["hole_lo"][k]) & (hk < p["hole_hi"][k])
    if inside is not None:
        ok &= ~inside
    return np.where(ok, t, INF)


def _hit_box(o, d, p):
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t0 = (p["lo"] - o) * inv
        t1 = (p["hi"] - o) * inv
    near, far = np.minimum(t0, t1), np.maximum(t0, t1)
    # a ray parallel to a slab gives nan there (0 * inf); fmax/fmin ignore it
    tn = np.fmax(np.fmax(near[..., 0], near[..., 1]), near[..., 2])
    tf = np.fmin(np.fmin(far[..., 0], far[..., 1]), far[..., 2])
    ok = (tf >= tn) & (tf > 1e-4)
    t = np.where(tn > 1e-4, tn, tf)
    return np.where(ok, t, INF)


def _hit_cylinder(o, d, p):
    ox, oz = o[..., 0] - p["x"], o[..., 2] - p["z"]
    dx, dz = d[..., 0], d[..., 2]
    a = dx * dx + dz * dz
    b = 2 * (ox * dx + oz * dz)
    c = ox * ox + oz * oz - p["r"] ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        t = (-b - sq) / (2 * a)
    y = o[..., 1] + t * d[..., 1]
    ok = (disc > 0) & (t > 1e-4) & (y >= p["y0"]) & (y <= p["y1"])
    return np.where(ok, t, INF)


def _hit_ellipsoid(o, d, p):
    R, r = p["R"], p["radii"]
    ol = ((o - p["c"]) @ R) / r
    dl = (d @ R) / r
    # the dot products written out: a reduction over an axis of length 3 is slow
    d0, d1, d2 = dl[..., 0], dl[..., 1], dl[..., 2]
    o0, o1, o2 = ol[..., 0], ol[..., 1], ol[..., 2]
    a = d0 * d0 + d1 * d1 + d2 * d2
    b = 2 * (d0 * o0 + d1 * o1 + d2 * o2)
    c = o0 * o0 + o1 * o1 + o2 * o2 - 1.0
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    return np.where((disc > 0) & (t > 1e-4), t, INF)


def hit_distance(prim: Prim, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance along rays to ``prim`` (inf = miss); ``o`` and ``d`` broadcast against each other."""
    return _KERNELS[prim.kind](o, d, prim.params)


_KERNELS = {"plane": _hit_plane, "box": _hit_box, "cylinder": _hit_cylinder, "ellipsoid": _hit_ellipsoid}


def normals(prim: Prim, hit: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Unit surface normals at hit points (N, 3), facing the incoming rays."""
    p = prim.params32() if hit.dtype == np.float32 else prim.params
    n = np.zeros_like(hit)
    if prim.kind == "plane":
        n[:, p["axis"]] = 1.0
    elif prim.kind == "box":
        c, h = (p["lo"] + p["hi"]) / 2, (p["hi"] - p["lo"]) / 2
        q = (hit - c) / h
        ax = np.argmax(np.abs(q), axis=1)
        n[np.arange(len(hit)), ax] = np.sign(q[np.arange(len(hit)), ax])
    elif prim.kind == "cylinder":
        n[:, 0] = hit[:, 0] - p["x"]
        n[:, 2] = hit[:, 2] - p["z"]
    else:
        R, r = p["R"], p["radii"]
        local = ((hit - p["c"]) @ R) / (r * r)
        n = local @ R.T
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    flip = np.einsum("ij,ij->i", n, d) > 0
    n[flip] *= -1
    return n


def project_sphere(c, radius, cam) -> tuple[int, int, int, int] | None:
    """Screen rectangle (y0, y1, x0, x1) that a sphere covers, or None if behind or off-screen."""
    rel = cam.world_to_cam(np.asarray(c, float))
    z = rel[2]
    if z + radius <= 0.05:
        return None
    if z - radius <= 0.05 or np.linalg.norm(rel) <= radius * 1.01:
        return 0, cam.height, 0, cam.width
    # angular radius of the sphere, widened for the perspective stretch at the image edges
    span = radius / np.sqrt(max(z * z - radius * radius, 1e-9))
    xn, yn = rel[0] / z, rel[1] / z
    grow = 1.0 + 0.5 * (xn * xn + yn * yn)
    x0 = int(np.floor(cam.cx + cam.fx * (xn - span * grow * (1 + abs(xn))))) - 1
    x1 = int(np.ceil(cam.cx + cam.fx * (xn + span * grow * (1 + abs(xn))))) + 2
    y0 = int(np.floor(cam.cy + cam.fy * (yn - span * grow * (1 + abs(yn))))) - 1
    y1 = int(np.ceil(cam.cy + cam.fy * (yn + span * grow * (1 + abs(yn))))) + 2
    x0, x1 = max(x0, 0), min(x1, cam.width)
    y0, y1 = max(y0, 0), min(y1, cam.height)
    if x0 >= x1 or y0 >= y1:
        return None
    return y0, y1, x0, x1


NEAR_M = 0.05  # the near clipping plane for screen rectangles


def _corners(prim: Prim) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Corners (K, 3) and edges of a bounded plane (a rectangle), a box, or the box holding a
    cylinder or an ellipsoid (computed once)."""
    if prim._poly is None:
        prim._poly = _corners_of(prim)
    return prim._poly


def _corners_of(prim: Prim) -> tuple[np.ndarray, list[tuple[int, int]]]:
    p = prim.params
    if prim.kind == "plane":
        ax = p["axis"]
        a, b = [k for k in range(3) if k != ax]
        pts = []
        for u, v in ((0, 0), (1, 0), (1, 1), (0, 1)):
            c = np.empty(3)
            c[ax], c[a], c[b] = p["value"], (p["lo"], p["hi"])[u][a], (p["lo"], p["hi"])[v][b]
            pts.append(c)
        return np.array(pts), [(0, 1), (1, 2), (2, 3), (3, 0)]
    edges = [(i, i | 1 << k) for i in range(8) for k in range(3) if not i >> k & 1]
    if prim.kind == "ellipsoid":  # its own axes times its radii
        signs = np.array([[(i >> k & 1) * 2 - 1 for k in range(3)] for i in range(8)], float)
        pts = np.asarray(p["c"], float) + (signs * np.asarray(p["radii"], float)) @ np.asarray(p["R"], float).T
        return pts, edges
    if prim.kind == "cylinder":  # vertical: its radius around (x, z), from y0 to y1
        lo, hi = (p["x"] - p["r"], p["y0"], p["z"] - p["r"]), (p["x"] + p["r"], p["y1"], p["z"] + p["r"])
    else:
        lo, hi = p["lo"], p["hi"]
    pts = np.array([[(lo, hi)[i >> 0 & 1][0], (lo, hi)[i >> 1 & 1][1], (lo, hi)[i >> 2 & 1][2]] for i in range(8)], float)
    return pts, edges


def polytope_rect(prim: Prim, cam) -> tuple[int, int, int, int] | None:
    """Screen rectangle of a box or a bounded plane: the bounding box of its corners in front
    of the camera and of the points where its edges cross the near plane (the projection of
    the solid clipped to the space in front of the camera); None when wholly behind."""
    pts, edges = _corners(prim)
    rel = (pts - cam.origin) @ cam.rot  # camera frame, y up
    front = rel[:, 2] > NEAR_M
    if not front.any():
        return None
    keep = [rel[front]]
    for i, j in edges:
        if front[i] != front[j]:
            a, b = rel[i], rel[j]
            keep.append((a + (NEAR_M - a[2]) / (b[2] - a[2]) * (b - a))[None])
    return _rect_of(np.concatenate(keep), cam)


def _rect_of(q: np.ndarray, cam) -> tuple[int, int, int, int] | None:
    """The pixels (y0, y1, x0, x1) around camera-frame points (K, 3) in front of the camera."""
    z = np.maximum(q[:, 2], NEAR_M)
    u = cam.cx + cam.fx * q[:, 0] / z
    v = cam.cy - cam.fy * q[:, 1] / z
    x0, x1 = max(int(np.floor(u.min())) - 1, 0), min(int(np.ceil(u.max())) + 2, cam.width)
    y0, y1 = max(int(np.floor(v.min())) - 1, 0), min(int(np.ceil(v.max())) + 2, cam.height)
    if x0 >= x1 or y0 >= y1:
        return None
    return y0, y1, x0, x1


def screen_rect(prim: Prim, cam) -> tuple[int, int, int, int] | None:
    """The pixels a solid can cover (y0, y1, x0, x1), or None when it is out of view. A
    cylinder or ellipsoid wholly in front of the camera: its bounding sphere's rectangle cut
    to its box's (a thin limb's sphere is many times its outline); else the sphere's alone."""
    if prim.kind in ("plane", "box"):
        return polytope_rect(prim, cam)
    sphere = prim.bounding_sphere()
    rect = project_sphere(sphere[0], sphere[1], cam)
    if rect is None:
        return None
    rel = (_corners(prim)[0] - cam.origin) @ cam.rot
    if not np.all(rel[:, 2] > NEAR_M):
        return rect
    box = _rect_of(rel, cam)
    if box is None:
        return None
    y0, y1, x0, x1 = max(rect[0], box[0]), min(rect[1], box[1]), max(rect[2], box[2]), min(rect[3], box[3])
    return (y0, y1, x0, x1) if y0 < y1 and x0 < x1 else None


def cast(prims: list[Prim], cam, dirs: np.ndarray, track_from: int | None = None):
    """Nearest hit per pixel: ``t`` (H, W) float32 (inf = sky) and primitive index (H, W) int32 (-1 = sky).

    With ``track_from``, also the nearest distance to primitives ``prims[track_from:]`` alone
    (e.g. the person's silhouette as if nothing stood in front of it).
    """
    h, w = dirs.shape[:2]
    tbuf = np.full((h, w), INF, np.float32)
    ibuf = np.full((h, w), -1, np.int32)
    track = np.full((h, w), INF, np.float32) if track_from is not None else None
    # single precision halves the memory traffic; distances stay exact to well under a mm
    o = cam.origin.astype(np.float32)
    dirs = dirs.astype(np.float32, copy=False)
    for k, prim in enumerate(prims):
        rect = screen_rect(prim, cam)
        if rect is None:
            continue
        y0, y1, x0, x1 = rect
        t = _KERNELS[prim.kind](o, dirs[y0:y1, x0:x1], prim.params32()).astype(np.float32, copy=False)
        tb = tbuf[y0:y1, x0:x1]
        closer = t < tb
        if closer.any():
            tb[closer] = t[closer]
            ibuf[y0:y1, x0:x1][closer] = k
        if track is not None and k >= track_from:
            np.minimum(track[y0:y1, x0:x1], t, out=track[y0:y1, x0:x1])
    if track is not None:
        return tbuf, ibuf, track
    return tbuf, ibuf
