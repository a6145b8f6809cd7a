"""Daylight inside drifts and halls: the exact configuration factor of an opening, the walls'
inter-reflection, and unlit drifts that go dark while bulb-lit ones keep their lamps."""

from __future__ import annotations

import numpy as np
import pytest

from peac.synth.illumination import Enclosure, Sky, illuminant, irradiance, polygon_factor
from peac.synth.presets import get_preset
from peac.synth.render import Renderer
from peac.synth.camera import intrinsics
from peac.synth.writer import instance_scene

W, H = 4.0, 3.6
DRIFT = Enclosure(np.array([-W / 2, 0.0, 0.0]), np.array([W / 2, H, 120.0]), [(0.0, W / 2, H)], wall_albedo=0.25)


def _quadrature(p, n, hw=W / 2, h=H, z=0.0, cells=300) -> float:
    """The configuration factor by brute force: the opening cut into cells, each a small
    source cos(receiver) cos(opening) / (pi r^2) dA, the receiver's back half left out."""
    xs = -hw + (np.arange(cells) + 0.5) * (2 * hw / cells)
    ys = (np.arange(cells) + 0.5) * (h / cells)
    x, y = np.meshgrid(xs, ys)
    v = np.stack([x - p[0], y - p[1], np.full_like(x, z - p[2])], -1)
    r2 = (v * v).sum(-1)
    r = np.sqrt(r2)
    cos_r = np.clip(v @ n / r, 0, None)
    cos_s = np.abs(v[..., 2]) / r
    return float((cos_r * cos_s / (np.pi * r2)).sum() * (2 * hw / cells) * (h / cells))


def test_opening_factor_equals_the_integral_over_the_opening():
    rng = np.random.default_rng(3)
    p = np.column_stack([rng.uniform(-1.9, 1.9, 40), rng.uniform(0.05, 3.5, 40), rng.uniform(0.5, 60, 40)])
    n = rng.normal(size=(40, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # and the cases that matter most: the upward lux sensor, walls seeing the opening edge-on
    p = np.vstack([p, [[0, 0.86, 30], [0, 0.58, 60], [1.99, 1.5, 3], [0, 3.59, 2]]])
    n = np.vstack([n, [[0, 1, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]])
    got = DRIFT.portal_factor(p.astype(np.float32), n.astype(np.float32))
    want = np.array([_quadrature(a, b) for a, b in zip(p, n)])
    assert np.allclose(got, want, rtol=2e-3, atol=2e-6)
    one = np.array([[-1, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 1, 0]], float)
    clipped = polygon_factor(one, np.array([[0, 0.5, -1.0]], np.float32), np.array([[0, 1, 0]], np.float32))
    assert clipped[0] == pytest.approx(_quadrature([0, 0.5, -1.0], np.array([0, 1, 0.0]), hw=1, h=1), rel=2e-3)


def test_an_upward_sensor_deep_in_a_drift_gets_the_inverse_cube():
    up = np.array([[0, 1, 0]], np.float32)
    f = [DRIFT.portal_factor(np.array([[0, 0.86, d]], np.float32), up)[0] for d in (40.0, 80.0)]
    assert f[0] / f[1] == pytest.approx(8.0, rel=0.03)  # a small opening seen at grazing incidence
    facing = [DRIFT.portal_factor(np.array([[0, 1.8, d]], np.float32), np.array([[0, 0, -1]], np.float32))[0] for d in (40.0, 80.0)]
    assert facing[0] / facing[1] == pytest.approx(4.0, rel=0.03)  # facing it: the inverse square


def _sky() -> Sky:
    s = np.array([0.3, 0.8, -0.52])
    return Sky(s / np.linalg.norm(s), 60000.0, 15000.0, illuminant((1, 1, 1)), illuminant((0.8, 0.9, 1.2)))


def test_inter_reflection_grows_with_the_walls_albedo_and_stays_bounded():
    sky = _sky()
    lux = {}
    for rho in (0.0, 0.1, 0.3, 0.6):
        enc = Enclosure(DRIFT.lo, DRIFT.hi, DRIFT.openings, wall_albedo=rho)
        z, e = enc.indirect(sky)
        lux[rho] = e
    assert np.all(lux[0.0] == 0)
    at20 = [float(np.interp(20.0, z, lux[r])) for r in (0.1, 0.3, 0.6)]
    assert 0 < at20[0] < at20[1] < at20[2]
    # inter-reflected light falls with depth, and dark walls pass on little of it
    assert np.all(np.diff(lux[0.1][z > 5]) < 0)
    direct20 = float(DRIFT.portal_factor(np.array([[0, 0.86, 20.0]], np.float32), np.array([[0, 1, 0]], np.float32))[0])
    assert at20[0] < direct20 * (0.5 * sky.diffuse + 0.5 * sky.ground_albedo * sky.horizontal)


def test_light_inside_a_closed_room_is_its_lamps_only():
    room = Enclosure(np.array([0.0, 0.0, 0.0]), np.array([2.0, 2.4, 3.0]))
    rgb, _ = irradiance(np.array([[1.0, 0.5, 1.5]]), np.array([[0.0, 1.0, 0.0]]), _sky(), [], [room], [])
    assert np.all(rgb == 0)


def _sensor_lux(scene) -> np.ndarray:
    r = Renderer(scene, intrinsics(160, 120))
    tr = scene.traj
    return np.array([r._illuminance(np.array([tr.robot_x[k], scene.sensor_height, tr.robot_z[k]]), np.array([0.0, 1.0, 0.0]))
                     for k in range(len(tr.t))])


@pytest.mark.parametrize("seed", [0, 1])
def test_unlit_drifts_go_dark_and_lit_ones_keep_their_lamps(seed):
    preset = get_preset("small")
    dark_shares = []
    for instance in range(1, preset.instances[1] + 1):
        scene, _ = instance_scene(preset, seed, 1, instance)
        lux = _sensor_lux(scene)
        if scene.meta["bulbs"]:
            assert scene.lights and lux.min() > 1  # bulbs every 7-11 m, a few burned out
        else:
            assert not scene.lights
            dark_shares.append(float(np.mean(lux < 1.0)))
    assert len(dark_shares) == 5 and min(dark_shares) >= 0.3


def test_drift_profiles_fall_to_darkness_where_the_runs_are():
    from peac.synth.drift_light import profiles

    df = profiles("mini", 0)
    assert set(df.instance) == {2, 4} and set(df.variant) == {"deep exit", "deep enter"}
    for _, g in df.groupby("instance"):
        far = g[g.distance_m >= 5].sort_values("distance_m")
        assert np.all(np.diff(far.lux.to_numpy()) < 0)  # past the sun patch: darker with depth
        assert np.all(far.lux >= far.direct_lux)  # the walls only add
        assert g[g.in_run].distance_m.min() >= 40 and g[g.in_run].lux.max() < 5


def test_noise_estimate_recovers_the_noise_of_a_smooth_image():
    from peac.synth.sensor_study import noise_sigma

    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:240, 0:320]
    smooth = 60 + 40 * np.sin(x / 40.0) * np.cos(y / 30.0)
    for sigma in (1.0, 3.0, 8.0):
        assert noise_sigma(smooth + rng.normal(0, sigma, smooth.shape)) == pytest.approx(sigma, rel=0.06)
