"""peac follow: the closed loop on a tiny synthetic dataset, and its parts on their own."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from peac.check import check_dataset
from peac.cli.main import app
from peac.errors import PeacError
from peac.experiment.protocol import load_experiment_config
from peac.experiment.train import train
from peac.extract import extract_dataset
from peac.follow import follow
from peac.follow.controller import Controller, ControllerParams
from peac.follow.metrics import run_losses, run_metrics
from peac.follow.episodes import Episode
from peac.follow.runner import FOLLOW_CSV, TRAJ_DIR, tasks_for
from peac.follow.tracker import HELD, LOST, TRACKING, Estimate, Mount, Tracker
from peac.follow.world import FloorPlan, World
from peac.index import build_index
from peac.report.closed_loop_report import follow_section
from peac.report.metrics import following
from peac.synth import PRESETS, Preset, synthesize
from peac.synth import geometry as g
from peac.synth.trajectory import RobotPose

# end-to-end: synthesized data through the real stages
pytestmark = pytest.mark.slow

# small frames, runs of a few seconds: the loop, not the pictures, is under test
TINY = Preset("tinyfollow", 96, 72, 4.0, {1: 2, 2: 1, 3: 1}, (12, 14))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    mp = pytest.MonkeyPatch()
    mp.setitem(PRESETS, TINY.name, TINY)
    base = tmp_path_factory.mktemp("follow")
    root = synthesize(base / "data", preset=TINY.name, seed=0, progress=False)
    summary = extract_dataset(root, base / "cache", progress=False)
    train(summary.cache_dir, base / "run", load_experiment_config(), methods=["HOG"], progress=False)
    yield base / "run"
    mp.undo()


@pytest.fixture
def tiny_preset(monkeypatch):
    monkeypatch.setitem(PRESETS, TINY.name, TINY)


def test_follow_writes_the_table_and_plots_and_same_inputs_give_the_same_bytes(run_dir, tmp_path, tiny_preset):
    a = follow(run_dir, tmp_path / "a", methods=["HOG", "Oracle"], seed=3, progress=False)
    b = follow(run_dir, tmp_path / "b", methods=["HOG", "Oracle"], seed=3, progress=False)
    assert (tmp_path / "a" / FOLLOW_CSV).read_bytes() == (tmp_path / "b" / FOLLOW_CSV).read_bytes()
    table = pd.read_csv(tmp_path / "a" / FOLLOW_CSV)
    # one row per method and test instance (Scenario I's second instance, II and III's only one)
    assert list(zip(table["method"], table["scenario"], table["instance"])) == [
        ("HOG", 1, 2), ("HOG", 2, 1), ("HOG", 3, 1), ("Oracle", 1, 2), ("Oracle", 2, 1), ("Oracle", 3, 1)]
    assert ((table["in_band"] >= 0) & (table["in_band"] <= 1)).all()
    assert (table["steps"] >= 12).all() and (table["path_ratio"] >= 0).all()
    # the oracle's perception sees the person in every run, so its robot always follows; a color
    # method may stand still where the person is in the dark (Scenario I's unlit drift)
    assert (table.loc[table["method"] == "Oracle", "path_ratio"] > 0).all()
    for m, s, i in zip(table["method"], table["scenario"], table["instance"]):
        stem = tmp_path / "a" / TRAJ_DIR / m / f"scenario{s}_instance{i:02d}"
        assert stem.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        traj = pd.read_csv(stem.with_suffix(".csv"))
        assert len(traj) == table.loc[(table.method == m) & (table.scenario == s), "steps"].iloc[0]
    assert "Following, closed loop" in (tmp_path / "a" / "follow.md").read_text()
    assert len(a.ran) == 6 and not b.skipped
    # the robot's own driving moves its view: the methods' runs part ways
    ha = pd.read_csv(tmp_path / "a" / TRAJ_DIR / "HOG" / "scenario2_instance01.csv")
    oa = pd.read_csv(tmp_path / "a" / TRAJ_DIR / "Oracle" / "scenario2_instance01.csv")
    assert np.array_equal(ha["person_z"], oa["person_z"])  # the same person walk
    assert not np.allclose(ha[["robot_x", "robot_z"]].to_numpy(), oa[["robot_x", "robot_z"]].to_numpy())


def test_a_method_runs_the_same_alone_as_beside_the_others(run_dir, tmp_path, tiny_preset):
    # side by side the methods share the frames their robots see alike, until their robots part;
    # each run must still be the run it has alone, bit for bit (a worker given a share of an
    # instance's methods, ``tasks_for``, runs them as here)
    follow(run_dir, tmp_path / "both", methods=["HOG", "Oracle"], seed=3, progress=False)
    for m in ("HOG", "Oracle"):
        follow(run_dir, tmp_path / m, methods=[m], seed=3, progress=False)
        for stem in ("scenario1_instance02", "scenario2_instance01", "scenario3_instance01"):
            alone = (tmp_path / m / TRAJ_DIR / m / f"{stem}.csv").read_bytes()
            assert (tmp_path / "both" / TRAJ_DIR / m / f"{stem}.csv").read_bytes() == alone


def test_episodes_run_side_by_side_per_instance_and_split_for_idle_workers():
    eps = [Episode(m, s, i) for s, i in ((1, 1), (2, 1)) for m in ("A", "B", "C")]
    assert tasks_for(eps, 1) == [eps[:3], eps[3:]]
    assert tasks_for(eps, 2) == [eps[:3], eps[3:]]
    assert tasks_for(eps, 3) == [eps[:2], eps[2:3], eps[3:]]
    assert tasks_for(eps[:3], 8) == [[e] for e in eps[:3]]  # never fewer than one episode a task


def test_an_interrupted_follow_reruns_only_what_is_missing(run_dir, tmp_path, tiny_preset):
    out = tmp_path / "f"
    follow(run_dir, out, methods=["Oracle"], progress=False)
    first = (out / FOLLOW_CSV).read_bytes()
    (out / TRAJ_DIR / "Oracle" / "scenario3_instance01.json").unlink()  # as if killed before it finished
    again = follow(run_dir, out, methods=["Oracle"], progress=False)
    assert [e.stem for e in again.ran] == ["scenario3_instance01"] and len(again.skipped) == 2
    assert (out / FOLLOW_CSV).read_bytes() == first
    other = follow(run_dir, out, methods=["Oracle"], seed=1, progress=False)  # other settings: everything again
    assert len(other.ran) == 3


def test_record_writes_a_dataset_root_that_passes_check(run_dir, tmp_path, tiny_preset):
    follow(run_dir, tmp_path / "f", methods=["Oracle"], record=tmp_path / "rec", progress=False)
    root = tmp_path / "rec" / "Oracle"
    report = check_dataset(root, full=True, progress=False)
    assert report.ok, report.problems
    index = build_index(root)
    traj = pd.read_csv(tmp_path / "f" / TRAJ_DIR / "Oracle" / "scenario2_instance01.csv")
    rows = index[index["scenario"] == 2]
    assert len(rows) == len(traj)
    assert rows["has_box"].to_numpy().tolist() == traj["person_visible"].astype(bool).tolist()


def test_choices_are_checked(run_dir, tmp_path, tiny_preset):
    with pytest.raises(PeacError, match="no method 'SRAL'"):
        follow(run_dir, tmp_path / "x", methods=["SRAL"], progress=False)
    with pytest.raises(PeacError, match="no scenario 4"):
        follow(run_dir, tmp_path / "x", scenarios=[4], progress=False)
    res = follow(run_dir, tmp_path / "y", methods=["Oracle"], scenarios=[1], runs=1, progress=False)
    assert len(res.table) == 1


def test_cli_follow_and_its_one_line_errors(run_dir, tmp_path, tiny_preset):
    runner = CliRunner()
    ok = runner.invoke(app, ["follow", "--run", str(run_dir), "--out", str(tmp_path / "c"), "--methods", "Oracle", "--scenarios", "3"])
    assert ok.exit_code == 0, ok.output
    assert "Oracle" in ok.output and (tmp_path / "c" / FOLLOW_CSV).is_file()
    bad = runner.invoke(app, ["follow", "--run", str(tmp_path), "--out", str(tmp_path / "d")])
    assert bad.exit_code == 2 and "run.json" in bad.output and "Traceback" not in bad.output


# --- the parts ---------------------------------------------------------------------------------
def test_a_wall_stops_the_robot_and_its_door_lets_it_through():
    wall = g.Material((0.5, 0.5, 0.5))
    prims = [g.plane(2, 5.0, (-3, 0, 0), (3, 3, 0), wall, hole_lo=(-0.6, -1, 0), hole_hi=(0.6, 2.2, 0))]
    plan = FloorPlan.of(prims)
    assert len(plan.segments) == 2  # the wall left and right of the door
    world = World.__new__(World)
    world.plan, world.dt, world.radius = plan, 0.5, 0.3
    world.robot = RobotPose(2.0, 3.0, 0.0)  # facing the wall beside the door
    hits = [world.drive(1.0, 0.0) for _ in range(8)]
    assert any(hits) and world.robot.z < 5.0 - 0.29
    world.robot = RobotPose(0.0, 3.0, 0.0)  # facing the door
    assert not any(world.drive(1.0, 0.0) for _ in range(8)) and world.robot.z > 6.5


def test_a_robot_driving_into_a_wall_at_an_angle_slides_along_it():
    m = g.Material((0.5, 0.5, 0.5))
    world = World.__new__(World)
    world.plan, world.dt, world.radius = FloorPlan.of([g.plane(0, 1.0, (0, 0, -10), (0, 3, 10), m)]), 0.5, 0.3
    world.robot = RobotPose(0.5, 0.0, 0.6)  # heading toward the wall at x = 1
    hits = [world.drive(1.0, 0.0) for _ in range(6)]
    assert any(hits)
    assert world.robot.x <= 1.0 - 0.3 + 1e-9 and world.robot.z > 2.0  # blocked across, free along


def test_floor_plan_ignores_what_the_robot_passes_under_or_over():
    m = g.Material((0.5, 0.5, 0.5))
    prims = [g.plane(1, 0.0, (-5, 0, -5), (5, 0, 5), m),  # the floor
             g.box((-1, 2.5, 0), (1, 2.8, 0.2), m),  # a beam overhead
             g.cylinder(1.0, 1.0, 0.1, 0, 1.5, m),  # a post
             g.ellipsoid((0, 3.0, 2.0), (1.0, 1.0, 1.0), m)]  # a crown
    plan = FloorPlan.of(prims)
    assert len(plan.segments) == 0 and len(plan.rects) == 0 and len(plan.circles) == 1
    assert plan.clearance(1.0, 2.0) == pytest.approx(0.9)


MOUNT = Mount(fx=100.0, fy=100.0, cx=50.0, cy=40.0, width=100, height=80, camera_height_m=0.5, pitch_rad=0.0)


def test_tracker_gates_by_the_previous_estimate_holds_then_loses_and_reacquires():
    tr = Tracker(MOUNT)
    tr.designate(0.0, 3.0)
    robot = RobotPose(0.0, 0.0, 0.0)
    depth = np.zeros((80, 100))
    depth[:, 45:55] = 3.0  # the teammate straight ahead at 3 m
    depth[:, 70:80] = 6.0  # someone else at 6 m, 1.5 m to the right
    boxes = np.array([[45.0, 20.0, 10.0, 40.0], [70.0, 20.0, 10.0, 40.0]])
    chosen, est = tr.update(0.2, boxes, np.array([0.5, 2.0]), depth, robot)
    assert chosen == 0 and est.status == TRACKING and est.z == pytest.approx(3.0, abs=0.05)
    chosen, est = tr.update(0.4, boxes, np.array([-1.0, 2.0]), depth, robot)
    assert chosen is None and est.status == HELD
    chosen, est = tr.update(1.5, boxes, np.array([-1.0, 2.0]), depth, robot)
    assert chosen is None and est.status == LOST
    chosen, est = tr.update(1.7, boxes, np.array([-1.0, 2.0]), depth, robot)  # lost: the best anywhere
    assert chosen == 1 and est.status == TRACKING


def test_range_from_the_ground_plane_when_depth_is_missing():
    tr = Tracker(MOUNT)
    # feet 10 rows below the centre: 0.5 m camera height / tan(atan(0.1)) = 5 m
    r = tr.ranges(np.array([[45.0, 20.0, 10.0, 30.0]]), np.zeros((80, 100)))
    assert r[0] == pytest.approx(5.0)
    # feet cut off by the image border: from the box height (1.75 m person, fy 100 -> 35 px at 5 m)
    r = tr.ranges(np.array([[45.0, 45.0, 10.0, 35.0]]), np.zeros((80, 100)))
    assert r[0] == pytest.approx(5.0)


def test_controller_keeps_its_limits_faces_the_person_and_searches_when_lost():
    p = ControllerParams()
    c = Controller(0.2, p)
    robot = RobotPose(0.0, 0.0, 0.0)
    vs, ws = [], []
    for _ in range(20):
        v, w = c.command(robot, Estimate(3.0, 30.0, TRACKING), np.zeros(2))
        vs.append(v)
        ws.append(w)
    assert max(vs) == pytest.approx(p.v_max) and all(b - a <= p.a_max * 0.2 + 1e-9 for a, b in zip(vs, vs[1:]))
    assert all(0 < w <= p.w_max for w in ws)  # turning toward the person on the right (+x)
    c2 = Controller(0.2, p)
    assert c2.command(robot, Estimate(0.0, 2.25, TRACKING), np.zeros(2)) == (0.0, 0.0)  # at the target distance
    v, w = c2.command(robot, Estimate(0.0, 2.25, LOST), np.zeros(2))
    assert v == 0.0 and w != 0.0


def test_losses_and_reacquisitions_follow_the_max_gap_rule():
    t = np.arange(20) * 0.5
    correct = np.array([1, 1, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0], bool)
    lost, back = run_losses(t, correct, 2.0)
    # the gap since step 1 first exceeds 2 s at step 6; the one of steps 9-12 stays at 2 s (no loss);
    # the last one exceeds it at step 18
    assert np.flatnonzero(lost).tolist() == [6, 18] and np.flatnonzero(back).tolist() == [7]
    traj = pd.DataFrame({"t": t, "distance_m": np.linspace(1.0, 4.0, 20), "correct": correct, "collision": np.zeros(20, int),
                         "robot_x": 0.0, "robot_z": np.linspace(0, 9.5, 20), "person_x": 0.0, "person_z": np.linspace(2, 21, 20)})
    m = run_metrics(traj, 1.5, 3.0, 2.0)
    assert m["time_to_first_loss_s"] == 3.0 and m["losses"] == 2 and m["reacquisitions"] == 1 and m["ever_lost"]
    assert m["path_ratio"] == pytest.approx(0.5) and m["completes"]
    # the open-loop report's setting, 1 s: the gap of steps 9-12 is a loss too
    lost, back = run_losses(t, correct, 1.0)
    assert np.flatnonzero(lost).tolist() == [4, 11, 16] and np.flatnonzero(back).tolist() == [7, 13]
    assert run_metrics(traj, 1.5, 3.0, 1.0)["time_to_first_loss_s"] == 2.0


def test_closed_loop_losses_are_the_open_loop_ones_on_the_same_steps():
    # one definition: on steps that are all labelled, starting with a hit (the designation),
    # the closed loop counts the losses and the longest gap the open-loop report counts
    rng = np.random.default_rng(5)
    for _ in range(50):
        correct = rng.random(60) < rng.uniform(0.3, 0.9)
        correct[0] = True
        t = np.arange(60) * 0.2
        frames = pd.DataFrame({"timestamp_s": t, "has_person": True, "hit": correct})
        for max_gap in (0.5, 1.0, 2.0):
            assert int(run_losses(t, correct, max_gap)[0].sum()) == following(frames, max_gap)[0]


def test_report_section_puts_the_closed_loop_beside_open_loop_accuracy(run_dir, tmp_path, tiny_preset):
    assert follow_section(tmp_path) == []  # no follow stage yet: no section
    follow(run_dir, tmp_path / "follow", methods=["Oracle"], scenarios=[3], progress=False)
    results = {"methods": {"Oracle": {"display_name": "Oracle", "scenarios": {"3": {"frame_accuracy": {"mean": 0.5}}}}}}
    (tmp_path / "results.json").write_text(json.dumps(results))
    lines = follow_section(tmp_path)
    assert lines[0] == "## Following, closed loop"
    row = next(line for line in lines if line.startswith("| Oracle | III |"))
    assert "| 50.00 |" in row
    assert "![Oracle, Scenario III, instance 1](follow/follow_trajectories/Oracle/scenario3_instance01.png)" in lines
