"""Top-down picture of one closed-loop run: the scene's floor plan at the robot's height,
the person's path and the robot's, where the person was lost and re-acquired, and where
the robot bumped into something. Drawn from the trajectory CSV (and the rebuilt scene)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from peac.atomic import atomic_path
from peac.follow.metrics import run_losses, run_metrics
from peac.follow.world import FloorPlan
from peac.report.tables import scenario_label
from peac.synth.writer import instance_scene

PERSON_COLOR, ROBOT_COLOR, PLAN_COLOR = "#1b6ac9", "#d95f02", "#9a9a9a"


def draw_trajectory(traj: pd.DataFrame, plan, png: Path, title: str, max_gap_s: float, near_m: float = 1.5,
                    far_m: float = 3.0) -> Path:
    """The path runs along +z: z is drawn left to right, x (across the path) upward."""
    t = traj["t"].to_numpy(float)
    px, pz = traj["person_x"].to_numpy(float), traj["person_z"].to_numpy(float)
    rx, rz = traj["robot_x"].to_numpy(float), traj["robot_z"].to_numpy(float)
    lost, back = run_losses(t, traj["correct"].to_numpy(bool), max_gap_s)
    hit = traj["collision"].to_numpy(bool)
    z0, z1 = min(pz.min(), rz.min()) - 3, max(pz.max(), rz.max()) + 3
    x0, x1 = min(px.min(), rx.min(), -3.0) - 1.5, max(px.max(), rx.max(), 3.0) + 1.5
    width = float(np.clip((z1 - z0) / 6.0, 6, 16))
    fig = Figure(figsize=(width, max(2.2, width * (x1 - x0) / (z1 - z0)) + 1.0))
    ax = fig.subplots()
    if plan is not None:
        segs = [((s[1], s[0]), (s[3], s[2])) for s in plan.segments]
        if segs:
            ax.add_collection(LineCollection(segs, colors=PLAN_COLOR, linewidths=1.5, zorder=1))
        for r in plan.rects:
            ax.add_patch(Rectangle((r[1], r[0]), r[3] - r[1], r[2] - r[0], color=PLAN_COLOR, alpha=0.5, lw=0, zorder=1))
        for c in plan.circles:
            ax.add_patch(Circle((c[1], c[0]), c[2], color=PLAN_COLOR, alpha=0.5, lw=0, zorder=1))
    ax.plot(pz, px, color=PERSON_COLOR, lw=1.6, label="person", zorder=3)
    d = traj["distance_m"].to_numpy(float)
    band = (d >= near_m) & (d <= far_m)
    ax.plot(rz, rx, color=ROBOT_COLOR, lw=1.0, alpha=0.6, zorder=3)
    ax.scatter(rz[band], rx[band], s=5, color=ROBOT_COLOR, label="robot (in the 1.5-3 m band)", zorder=4)
    ax.scatter(rz[~band], rx[~band], s=5, facecolors="none", edgecolors=ROBOT_COLOR, lw=0.6, label="robot (outside the band)", zorder=4)
    ax.scatter(rz[:1], rx[:1], marker="s", s=30, color=ROBOT_COLOR, zorder=5)
    ax.scatter(pz[:1], px[:1], marker="s", s=30, color=PERSON_COLOR, zorder=5)
    if lost.any():
        ax.scatter(pz[lost], px[lost], marker="x", s=60, color="#c00000", lw=2, label=f"person lost (no correct detection > {max_gap_s:g} s)", zorder=6)
    if back.any():
        ax.scatter(pz[back], px[back], marker="o", s=50, facecolors="none", edgecolors="#1a9641", lw=1.6, label="re-acquired", zorder=6)
    if hit.any():
        ax.scatter(rz[hit], rx[hit], marker="*", s=70, color="black", label="collision", zorder=6)
    ax.set_xlim(z0, z1)
    ax.set_ylim(x0, x1)
    ax.set_aspect("equal")
    ax.set_xlabel("along the path z (m)")
    ax.set_ylabel("across x (m)")
    ax.set_title(title, fontsize=10)
    # below the axes: inside, it would hide the walls along the path
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.28), fontsize=7, ncol=4, frameon=False)
    ax.grid(alpha=0.2)
    with atomic_path(png) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None}, bbox_inches="tight")
    return png


def draw_episode(inputs, ep, traj: pd.DataFrame, png: Path) -> Path:
    scene, _ = instance_scene(inputs.preset, inputs.dataset_seed, ep.scenario, ep.instance)
    m = run_metrics(traj, 1.5, 3.0, inputs.max_gap_s)
    title = (f"{ep.method}: {scenario_label(ep.scenario)} instance {ep.instance} ({scene.variant}); "
             f"in band {100 * m['in_band']:.0f} %, {m['losses']} loss(es), {m['collisions']} collision(s), "
             f"{'completes' if m['completes'] else 'does not complete'} ({m['final_distance_m']:.1f} m at the end)")
    return draw_trajectory(traj, FloorPlan.of(scene.prims), png, title, inputs.max_gap_s)
