"""The closed-loop runs (*episodes*) of one test instance, side by side: ``run_episodes``.

Per control step (the dataset's frame rate): the renderer draws color, depth and lux from
each robot's current pose; proposals, descriptors and each method's score run exactly as in
``peac extract`` and ``peac eval`` (``peac.follow.perception``); each method's tracker picks
the teammate and its controller drives its robot, which the scene's solids may stop. Every
method sees the same scene, the same person and the same sensor-noise stream (seeded by
(seed, scenario, instance)), so runs differ only by what the method's decisions did to the
robot's view.

The methods run step by step together: while their robots stand in the same place they see
the same frame, which is rendered, proposed and described once for all of them; where their
decisions part the robots, each goes on with its own frames. A method's run is the same,
bit for bit, alone or beside others.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from peac.boxes import box_iou
from peac.follow.controller import Controller, ControllerParams
from peac.follow.perception import Perception, RunInputs
from peac.follow.tracker import Mount, Tracker, TrackerParams
from peac.follow.world import World
from peac.synth.camera import intrinsics
from peac.synth.render import Renderer
from peac.synth.writer import InstanceFiles, instance_scene

ORACLE = "Oracle"  # the true box as the score: what the loop does with a perfect detector
TRAJECTORY_COLUMNS = [
    "step", "t", "robot_x", "robot_z", "robot_yaw", "person_x", "person_z", "distance_m", "person_visible",
    "proposals", "chosen", "chosen_iou", "correct", "status", "est_x", "est_z", "v", "w", "collision", "lux",
]


@dataclass(frozen=True)
class Episode:
    method: str
    scenario: int
    instance: int

    @property
    def stem(self) -> str:
        return f"scenario{self.scenario}_instance{self.instance:02d}"


def episode_rng(seed: int, scenario: int, instance: int) -> np.random.Generator:
    """The sensor noise of a closed-loop run: the same stream for every method."""
    return np.random.default_rng([int(seed), 7919, int(scenario), int(instance)])


class _Follower:
    """One method's side of a closed-loop run: its robot (a copy of the world, which shares the
    scene and floor plan), tracker, controller, trajectory rows and recording."""

    def __init__(self, name: str, method, world: World, tracker: Tracker, controller: Controller, files):
        self.name, self.method, self.world, self.tracker, self.controller, self.files = name, method, world, tracker, controller, files
        self.rows: list[tuple] = []


class _Branch:
    """The methods whose robots have stood in the same places at every step so far: they see the
    same frames (the same pose, the same noise stream), so each frame is rendered, proposed and
    described once for all of them. When their robots part, so does the branch, each part with
    a copy of the noise stream and of the proposals' state, so every method's run is bit for bit
    the run it would have alone."""

    def __init__(self, followers: list[_Follower], rng: np.random.Generator, perception: Perception):
        self.followers, self.rng, self.perception = followers, rng, perception

    def split(self) -> list["_Branch"]:
        """The branch itself while every robot is where the first one is, else one branch per pose."""
        parts: dict[bytes, list[_Follower]] = {}
        for f in self.followers:
            r = f.world.robot  # compared bit for bit (0.0 and -0.0 are two poses here)
            parts.setdefault(np.array([r.x, r.z, r.yaw], np.float64).tobytes(), []).append(f)
        if len(parts) == 1:
            return [self]
        return [_Branch(group, copy.deepcopy(self.rng), self.perception.fork([f.method for f in group]))
                for group in parts.values()]


def run_episodes(inputs: RunInputs, scenario: int, instance: int, methods: dict, seed: int, tracker_p: TrackerParams,
                 controller_p: ControllerParams, record_tmp: dict[str, Path] | None = None, steps: int | None = None,
                 timings: dict[str, float] | None = None) -> dict[str, pd.DataFrame]:
    """The closed-loop runs of ``methods`` (name -> method) in one test instance, side by side;
    returns each one's trajectory table (and writes its recording into ``record_tmp[name]``, if
    asked). ``steps`` cuts the runs short; ``timings`` collects CPU seconds per part (render,
    perception, control)."""
    preset = inputs.preset
    scene, _ = instance_scene(preset, inputs.dataset_seed, scenario, instance)
    renderer = Renderer(scene, intrinsics(preset.width, preset.height))
    world = World(scene, preset.fps)
    cam = inputs.camera
    mount = Mount(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, scene.camera_height, scene.pitch)
    start = world.person(0)
    followers = []
    for name, method in methods.items():
        tracker = Tracker(mount, tracker_p)
        tracker.designate(start.x, start.z, 0.0)
        tmp = (record_tmp or {}).get(name)
        files = InstanceFiles(tmp, preset.fps) if tmp is not None else None
        followers.append(_Follower(name, method, copy.copy(world), tracker, Controller(world.dt, controller_p), files))
    branches = [_Branch(followers, episode_rng(seed, scenario, instance),
                        Perception(inputs, [f.method for f in followers], scenario, instance))]
    clock = _Clock(timings)
    for k in range(world.steps if steps is None else min(steps, world.steps)):
        t = k * world.dt
        person = world.person(k)
        for branch in branches:
            robot = branch.followers[0].world.robot
            frame = renderer.render(robot, person, branch.rng)
            clock("render")
            for f in branch.followers:
                if f.files is not None:
                    f.files.add(k, frame)
            boxes, scores = branch.perception(k, t, frame.color, frame.depth, frame.lux, frame.box)
            clock("perception")
            depth_m = frame.depth.astype(np.float64) * cam.depth_unit_m
            for f, score in zip(branch.followers, scores):
                chosen, est = f.tracker.update(t, boxes, score, depth_m, robot)
                iou = float(box_iou(boxes[chosen], frame.box)[0]) if chosen is not None and frame.box is not None else 0.0
                v, w = f.controller.command(robot, est, f.tracker.vel)
                hit = f.world.drive(v, w)
                if hit:
                    f.controller.stopped()
                f.rows.append((
                    k, t, robot.x, robot.z, robot.yaw, person.x, person.z, frame.truth["distance_m"], frame.box is not None,
                    len(boxes), -1 if chosen is None else chosen, iou, iou >= inputs.iou_threshold,
                    est.status if est else "lost", est.x if est else np.nan, est.z if est else np.nan, v, w, hit, frame.lux,
                ))
            clock("control")
        branches = [part for branch in branches for part in branch.split()]
    out = {}
    for f in followers:
        if f.files is not None:
            f.files.finish(dict(scene.meta, frames=world.steps, fps=preset.fps, preset=preset.name, seed=inputs.dataset_seed,
                                follow_method=f.name, follow_seed=int(seed)))
        traj = pd.DataFrame(f.rows, columns=TRAJECTORY_COLUMNS)
        for col in ("person_visible", "correct", "collision"):
            traj[col] = traj[col].astype(int)
        out[f.name] = traj
    return out


class _Clock:
    """CPU seconds since the last call, added to ``timings[part]`` (nothing when timings is None)."""

    def __init__(self, timings: dict[str, float] | None):
        self.timings, self._now = timings, time.process_time
        self.last = self._now()

    def __call__(self, part: str) -> None:
        if self.timings is not None:
            now = self._now()
            self.timings[part] = self.timings.get(part, 0.0) + now - self.last
            self.last = now


class OracleMethod:
    """Scores a proposal by its overlap with the true box (> 0 at IoU >= the threshold):
    the closed loop with a perfect detector, what the tracker and controller alone lose."""

    name = display_name = ORACLE
    consumes = "truth"

    def __init__(self, threshold: float):
        self.threshold = float(threshold)
