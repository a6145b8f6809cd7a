"""Synthetic PEAC: layout, determinism, resume, physics, realism and the command line."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from scipy.stats import spearmanr
from typer.testing import CliRunner

import peac.cli.main
import peac.synth.writer as writer
from peac.cli.app import app
from peac.dataset import read_dataset_info
from peac.errors import PeacError
from peac.index import build_index, read_depth
from peac.synth import PRESETS, Preset, synthesize
from peac.synth.camera import intrinsics
from peac.synth.realism import realism
from peac.synth.geometry import cast
from peac.synth.render import Renderer, _unclipped_rect
from peac.synth.scenes import build_scene

TINY = Preset("tiny", 96, 72, 4.0, {1: 2, 2: 1, 3: 1}, (4, 6))


@pytest.fixture(scope="module")
def mini_root(tmp_path_factory) -> Path:
    return synthesize(tmp_path_factory.mktemp("synth") / "mini", preset="mini", seed=0, jobs=2, progress=False)


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setitem(PRESETS, "tiny", TINY)
    return "tiny"


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.slow
def test_mini_is_a_valid_dataset_root(mini_root):
    df = build_index(mini_root)
    per = df.groupby(["scenario", "instance"]).size()
    assert per.groupby(level=0).size().to_dict() == {1: 4, 2: 2, 3: 2}
    assert per.between(28, 32).all()
    info = read_dataset_info(mini_root)
    assert info.source == "synthetic" and info.extra["preset"] == "mini" and info.extra["seed"] == 0
    assert (info.camera.width, info.camera.height, info.fps) == (160, 120, 2.0)
    one = df[(df.scenario == 1) & (df.instance == 1)]
    assert np.allclose(np.diff(one.timestamp_s), 1 / info.fps)
    meta = json.loads((mini_root / "scenario1" / "instance_01" / "meta.json").read_text())
    assert {"time_of_day", "date", "robot", "scene", "lighting"} <= set(meta)
    assert meta["robot"] in ("husky", "jackal")
    depth = read_depth(df.depth_path.iloc[0])
    assert depth.shape == (120, 160)
    valid = depth[depth > 0]
    assert valid.size and valid.min() >= 450 and valid.max() <= 8800  # the sensor's range, plus noise


@pytest.mark.slow
def test_boxes_are_the_visible_person_inside_the_image(mini_root):
    df = build_index(mini_root)
    b = df[df.has_box]
    assert len(b) > 0.5 * len(df)
    assert (b.box_x >= 0).all() and (b.box_y >= 0).all() and (b.box_w > 0).all() and (b.box_h > 0).all()
    assert (b.box_x + b.box_w <= 160).all() and (b.box_y + b.box_h <= 120).all()
    for (s, i), rows in df.groupby(["scenario", "instance"]):
        truth = pd.read_csv(mini_root / f"scenario{s}" / f"instance_{i:02d}" / "truth.csv")
        merged = rows.merge(truth, on="frame")
        assert (merged.loc[merged.has_box, "visible_fraction"] >= 0.15).all()
        assert (merged.loc[~merged.has_box, "visible_fraction"] < 0.15).all()
        along = np.sqrt(merged.distance_m**2 - merged.lateral_m**2)  # along the path, behind the person
        assert along.between(1.4, 6.1).all()


@pytest.mark.slow
def test_the_person_leaves_the_view_in_every_scenario(mini_root):
    df = build_index(mini_root)
    for s, rows in df.groupby("scenario"):
        missing = int((~rows.has_box).sum())
        assert 3 <= missing <= 0.5 * len(rows), (s, missing)
    for meta in mini_root.glob("scenario*/instance_*/meta.json"):
        assert json.loads(meta.read_text())["turn_offs"] >= 1


def test_a_person_cut_by_the_image_border_counts_only_its_visible_part():
    scene = build_scene(3, 2, 10, 4.0, 3, np.random.default_rng([9, 3, 2]))
    tr, k = scene.traj, 5
    tr.person_x[k], tr.person_z[k] = tr.robot_x[k], tr.robot_z[k] + 3.5  # on the path, 3.5 m ahead
    tr.yaw[k] = 0.0
    cam = intrinsics(160, 120)
    renderer = Renderer(scene, cam)
    whole = renderer.frame(k, np.random.default_rng(0))
    assert whole.truth["visible_fraction"] > 0.9
    # turn the camera so the person's centre line falls on the left image border
    bearing = np.arctan2(tr.person_x[k] - tr.robot_x[k], tr.person_z[k] - tr.robot_z[k])
    tr.yaw[k] = bearing + np.arctan((cam.cx + 0.5) / cam.fx)
    half = renderer.frame(k, np.random.default_rng(0))
    assert 0.3 < half.truth["visible_fraction"] < 0.7
    assert half.box is not None and half.box[0] == 0
    assert half.box[2] < 0.75 * whole.box[2]
    tr.yaw[k] = bearing + 2 * np.arctan((cam.cx + 0.5) / cam.fx)  # far out of the frame
    out = renderer.frame(k, np.random.default_rng(0))
    assert out.box is None and out.truth["visible_fraction"] == 0.0
    # the silhouette count the renderer skips when nothing is visible: a whole body off the
    # image, so 0 visible pixels over it is the same 0.0
    pose = renderer.camera_at(tr.robot_pose(k))
    p = tr.person_pose(k)
    body = scene.person.parts(p.x, p.z, p.heading, p.phase)
    assert renderer._silhouette_px(body, pose, np.full((cam.height, cam.width), np.inf, np.float32)) > 0


def test_render_from_a_pose_is_the_frame_of_that_pose():
    scene = build_scene(1, 1, 12, 4.0, 2, np.random.default_rng([5, 1, 1]))
    renderer, k = Renderer(scene, intrinsics(96, 72)), 3
    tr = scene.traj
    by_index = renderer.frame(k, np.random.default_rng(1))
    by_pose = renderer.render(tr.robot_pose(k), tr.person_pose(k), np.random.default_rng(1))
    assert np.array_equal(by_index.color, by_pose.color) and np.array_equal(by_index.depth, by_pose.depth)
    assert (by_index.lux, by_index.box, by_index.truth) == (by_pose.lux, by_pose.box, by_pose.truth)
    # one metre closer to the person: the distance shrinks by it and the person grows in the image
    pose, person = tr.robot_pose(k), tr.person_pose(k)
    step = 1.0 / max(by_pose.truth["distance_m"], 1e-6)
    closer = type(pose)(pose.x + step * (person.x - pose.x), pose.z + step * (person.z - pose.z), pose.yaw)
    near = renderer.render(closer, person, np.random.default_rng(1))
    assert near.truth["distance_m"] == pytest.approx(by_pose.truth["distance_m"] - 1.0, abs=1e-9)
    assert by_pose.box is not None and near.box is not None and near.box[3] > by_pose.box[3]


@pytest.mark.slow
def test_same_seed_same_bytes_whatever_jobs(tmp_path, tiny):
    a = synthesize(tmp_path / "a", preset=tiny, seed=5, jobs=1, progress=False)
    b = synthesize(tmp_path / "b", preset=tiny, seed=5, jobs=2, progress=False)
    c = synthesize(tmp_path / "c", preset=tiny, seed=6, jobs=1, progress=False)
    fa, fb, fc = _files(a), _files(b), _files(c)
    assert len(fa) > 40 and fa == fb
    common = fa.keys() & fc.keys()
    assert {k.split("/")[1] for k in common if "/" in k} == {k.split("/")[1] for k in fa if "/" in k}
    assert all(fa[k] != fc[k] for k in common if k.endswith(".png"))


@pytest.mark.slow
def test_mini_instance_rerendered_alone_is_identical(mini_root, tmp_path):
    job = next(j for j in writer.plan(PRESETS["mini"], 0) if (j.scenario, j.instance) == (2, 1))
    again = writer.render_instance(tmp_path, PRESETS["mini"], 0, job)
    orig = mini_root / "scenario2" / "instance_01"
    assert _files(again) == _files(orig)


@pytest.mark.slow
def test_interrupted_run_resumes_and_complete_run_does_nothing(tmp_path, tiny, monkeypatch):
    root = tmp_path / "r"
    real = writer.render_instance
    calls = []

    def dies_on_third(*args, **kwargs):
        calls.append(args[3])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(writer, "render_instance", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        synthesize(root, preset=tiny, seed=1, progress=False)
    monkeypatch.setattr(writer, "render_instance", real)
    assert not (root / "dataset.toml").exists()
    done = sorted(p.name for p in (root / "scenario1").iterdir())
    assert done == ["instance_01", "instance_02"]
    (root / "scenario2").mkdir()
    (root / "scenario2" / ".instance_01.partial-999").mkdir()  # a crashed worker's leftovers
    mtime = (root / "scenario1" / "instance_01" / "lux.csv").stat().st_mtime_ns
    synthesize(root, preset=tiny, seed=1, progress=False)
    assert not (root / "scenario2" / ".instance_01.partial-999").exists()
    assert (root / "scenario1" / "instance_01" / "lux.csv").stat().st_mtime_ns == mtime
    fresh = synthesize(tmp_path / "fresh", preset=tiny, seed=1, progress=False)
    assert _files(root) == _files(fresh)
    stamp = (root / "dataset.toml").stat().st_mtime_ns
    synthesize(root, preset=tiny, seed=1, progress=False)
    assert (root / "dataset.toml").stat().st_mtime_ns == stamp
    with pytest.raises(PeacError, match="seed 1 \\(asked for 2\\)"):
        synthesize(root, preset=tiny, seed=2, progress=False)
    with pytest.raises(PeacError, match="preset 'tiny' \\(asked for 'mini'\\)"):
        synthesize(root, preset="mini", seed=1, progress=False)


def test_refuses_a_folder_that_is_not_a_synthetic_root(tmp_path, tiny, fake_root):
    with pytest.raises(PeacError, match="recorded dataset"):
        synthesize(fake_root, preset=tiny, progress=False)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(PeacError, match="not empty"):
        synthesize(other, preset=tiny, progress=False)
    with pytest.raises(PeacError, match="unknown preset"):
        synthesize(tmp_path / "x", preset="huge", progress=False)


def _noon_campus_frame(direct_scale: float) -> tuple[np.ndarray, np.ndarray]:
    scene = build_scene(3, 2, 10, 4.0, 3, np.random.default_rng([9, 3, 2]))  # the middle of the day
    assert scene.sky.direct > 20000
    scene.sky.direct *= direct_scale
    f = Renderer(scene, intrinsics(160, 120)).frame(5, np.random.default_rng(0))
    return f.color, f.depth


def test_sunlight_erases_depth_and_brightens_color():
    holes, brightness = [], []
    for scale in (0.0, 0.05, 1.0):
        color, depth = _noon_campus_frame(scale)
        holes.append(float(np.mean(depth == 0)))
        brightness.append(float(color.mean()))
    assert holes[0] < holes[1] < holes[2]
    assert brightness[0] < brightness[1] < brightness[2]


@pytest.mark.slow
def test_color_mean_follows_lux_and_dark_frames_are_black(mini_root):
    df = build_index(mini_root).iloc[::3]
    means = np.array([cv2.imread(p).mean() for p in df.color_path])
    rho, _ = spearmanr(df.lux, means)
    assert rho > 0.6
    dark = means[df.lux.to_numpy() < 5]
    assert dark.size and dark.max() < 30


@pytest.mark.slow
def test_scenario_three_runs_from_dawn_to_night(mini_root):
    metas = [json.loads((mini_root / "scenario3" / f"instance_{i:02d}" / "meta.json").read_text()) for i in (1, 2)]
    assert metas[0]["time_of_day"] < metas[0]["sunrise"]
    assert metas[1]["time_of_day"] > metas[1]["sunset"] and metas[1]["period"] == "night"
    assert metas[1]["street_lights_on"]
    lux = [pd.read_csv(mini_root / "scenario3" / f"instance_{i:02d}" / "lux.csv").lux.median() for i in (1, 2)]
    assert lux[1] < 50


@pytest.mark.slow
def test_mine_portals_make_fast_lux_changes_and_unlit_drifts_are_dark(mini_root):
    for i in (1, 3):  # bulb-lit drifts, walked in from daylight or through
        lux = pd.read_csv(mini_root / "scenario1" / f"instance_{i:02d}" / "lux.csv").lux.to_numpy()
        assert lux.max() / max(lux.min(), 0.1) > 10  # a decade within a few seconds' walk
    for i in (2, 4):  # unlit drifts: the run lies beyond the portal's reach
        lux = pd.read_csv(mini_root / "scenario1" / f"instance_{i:02d}" / "lux.csv").lux.to_numpy()
        assert lux.max() < 5


@pytest.mark.slow
def test_hog_people_detector_finds_the_synthetic_person(mini_root):
    r = realism(mini_root, every=2)
    assert r.well_lit_frames >= 20 and r.well_lit_rate >= 0.5
    assert r.dark_found <= 0.2 * r.dark_frames  # mini holds few: see the next test
    # structured light: blind in direct sun, reading in shade and indoors
    assert r.sun_depth_frames >= 3 and r.sun_depth_valid <= 0.1
    assert r.shade_depth_frames >= 20 and r.shade_depth_valid >= 0.25
    assert set(r.unlit_dark_share) == {2, 4} and r.scenario1_low_share > 0.1
    assert r.ssd_frames == 0 and np.isnan(r.ssd_rate)


@pytest.mark.slow
def test_hog_people_detector_misses_the_person_deep_in_an_unlit_drift():
    """Below 1 lux on the person the fixed-exposure camera records noise (mini's runs are too
    short to hold many such frames, so a small run deep in an unlit drift is rendered here)."""
    from peac.boxes import box_iou
    from peac.synth.presets import get_preset
    from peac.synth.realism import MIN_HEIGHT_AT_640, detect
    from peac.synth.writer import instance_scene

    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    scene, rng = instance_scene(get_preset("small"), 0, 1, 2)
    assert scene.variant == "deep exit" and not scene.lights
    renderer = Renderer(scene, intrinsics(320, 240))
    tried = found = 0
    for k in range(0, len(scene.traj.t), 12):
        f = renderer.frame(k, rng)
        if f.box is None:
            continue
        x, y, w, h = f.box
        whole = x > 0 and y > 0 and x + w < 319 and y + h < 239 and f.truth["visible_fraction"] >= 0.95
        if whole and 2 * h >= MIN_HEIGHT_AT_640 and f.truth["person_lux"] < 1.0:
            tried += 1
            found += any(box_iou([f.box], d)[0] >= 0.3 for d in detect(f.color, f.box, 2.0, hog))
    assert tried >= 5 and found <= 0.1 * tried


@pytest.mark.slow
def test_realism_runs_a_second_detector_on_the_lit_frames(mini_root):
    class Everywhere:  # finds a person filling the whole frame, always
        def detect(self, image):
            h, w = image.shape[:2]
            return np.array([[0.0, 0.0, w, h]]), np.array([0.9])

    r = realism(mini_root, every=4, ssd=Everywhere())
    assert r.ssd_frames == (r.well_lit_frames) and 0 <= r.ssd_found <= r.ssd_frames


@pytest.mark.slow
def test_cli_synth(tmp_path, tiny):
    runner = CliRunner()
    out = tmp_path / "cli"
    res = runner.invoke(app, ["synth", str(out), "--preset", tiny, "--seed", "3", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "4 instances" in res.output and (out / "dataset.toml").is_file()
    res = runner.invoke(app, ["synth", str(out), "--preset", tiny, "--seed", "4", "--no-progress"])
    assert res.exit_code == 2
    assert res.stderr.startswith("error: ") and "seed 3 (asked for 4)" in res.stderr
    assert "Traceback" not in res.output
    res = runner.invoke(app, ["synth", str(tmp_path / "y"), "--preset", "huge"])
    assert res.exit_code == 2 and "unknown preset 'huge'" in res.stderr


def _silhouette_on_one_virtual_image(body, cam, t_body):
    """The reference count: the whole body cast on one virtual image around the frame."""
    full = int(np.isfinite(t_body).sum())
    rect = _unclipped_rect(body, cam)
    if rect is None:
        return full
    y0, y1, x0, x1 = rect
    if y0 >= 0 and x0 >= 0 and y1 <= cam.height and x1 <= cam.width:
        return full
    y0, y1 = max(y0, -4 * cam.height), min(y1, 5 * cam.height)
    x0, x1 = max(x0, -4 * cam.width), min(x1, 5 * cam.width)
    wide = replace(cam, width=x1 - x0, height=y1 - y0, cx=cam.cx - x0, cy=cam.cy - y0)
    ys, xs = np.nonzero(np.isfinite(cast(body, wide, wide.rays()[0])[0]))
    inside = (ys + y0 >= 0) & (ys + y0 < cam.height) & (xs + x0 >= 0) & (xs + x0 < cam.width)
    return full + int((~inside).sum())


def test_silhouette_count_cut_by_the_border_equals_one_virtual_image():
    """Close up (cut at the top and bottom) and at the sides: the count of the rows-only cast is
    exactly the count on one virtual image extending the frame."""
    from peac.synth.geometry import cast

    scene = build_scene(1, 1, 12, 4.0, 2, np.random.default_rng([5, 1, 1]))
    renderer, cam = Renderer(scene, intrinsics(160, 120)), intrinsics(160, 120)
    tr, k = scene.traj, 4
    p = tr.person_pose(k)
    body = scene.person.parts(p.x, p.z, p.heading, p.phase)
    cut = 0
    for dist in (0.6, 0.9, 1.3, 2.0):
        for turn in (0.0, 0.25, 0.45, 0.7):
            pose = type(tr.robot_pose(k))(p.x, p.z - dist, turn)
            pc = renderer.camera_at(pose)
            dirs, _ = renderer._rays(pc)
            _, _, t_body = cast(scene.prims + body, pc, dirs, track_from=len(scene.prims))
            want = _silhouette_on_one_virtual_image(body, pc, t_body)
            assert renderer._silhouette_px(body, pc, t_body) == want
            cut += want > int(np.isfinite(t_body).sum())
    assert cut >= 8  # most of these views cut the body at the border


def test_culled_cast_equals_casting_every_pixel():
    """Each solid is cast only inside its screen rectangle (a cylinder's or ellipsoid's cut to its
    box's): the distances and ids equal casting every solid on every pixel, for a body seen
    near and far, turned and from beside, and for the trees, lamps and rocks of a scene."""
    from peac.synth import geometry
    from peac.synth.geometry import cast, screen_rect

    scene = build_scene(3, 1, 12, 4.0, 2, np.random.default_rng([5, 3, 1]))
    renderer = Renderer(scene, intrinsics(160, 120))
    tr, k = scene.traj, 4
    p = tr.person_pose(k)
    body = scene.person.parts(p.x, p.z, p.heading, p.phase)
    prims = scene.prims + body
    whole = lambda prim, cam: (0, cam.height, 0, cam.width)  # noqa: E731
    kinds = {q.kind for q in prims}
    assert {"cylinder", "ellipsoid"} <= kinds
    tighter = 0
    for dist in (0.4, 1.0, 2.5, 6.0):
        for turn in (0.0, 0.6, 1.4):
            pc = renderer.camera_at(type(tr.robot_pose(k))(p.x + 0.3, p.z - dist, turn))
            dirs, _ = renderer._rays(pc)
            culled = cast(prims, pc, dirs, track_from=len(scene.prims))
            with pytest.MonkeyPatch.context() as patch:
                patch.setattr(geometry, "screen_rect", whole)
                every = cast(prims, pc, dirs, track_from=len(scene.prims))
            # the same pixels hit by the same solids (the kernels' float32 products on a smaller
            # slice may round otherwise on another CPU's BLAS, hence the tolerance on distances)
            np.testing.assert_array_equal(culled[1], every[1])
            for a, b in zip(culled[::2], every[::2]):
                np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
                np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-6)
            for q in body:
                r, s = screen_rect(q, pc), geometry.project_sphere(*q.bounding_sphere(), pc)
                tighter += r is not None and s is not None and (r[1] - r[0]) * (r[3] - r[2]) < (s[1] - s[0]) * (s[3] - s[2])
    assert tighter > 20  # the limbs' boxes cut their spheres' rectangles
