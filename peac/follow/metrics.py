"""The figures of one closed-loop run, computed from its trajectory table alone.

A step has a *correct detection* when the proposal the tracker chose overlaps the
person's true box with IoU >= the labels' threshold. Losses and re-acquisitions are those
of the open-loop report, one definition (``peac.report.metrics.loss_events``) and one
setting (``metrics.max_gap_s`` of the run's experiment config): the person is *lost* once
more than ``max_gap_s`` pass without a correct detection; the next correct detection
*re-acquires* them. Two things differ by nature: every step counts, a step where the
person is out of view included (in the closed loop the robot's own driving took the view
away), and the operator's designation at the start counts as a correct detection. See
docs/follow.md.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from peac.report.metrics import loss_events

COMPLETE_WITHIN_M = 8.0

METRIC_COLUMNS = [
    "steps", "duration_s", "time_to_first_loss_s", "ever_lost", "in_band", "distance_error_m", "mean_distance_m",
    "correct_detections", "losses", "reacquisitions", "collisions", "path_ratio", "final_distance_m", "completes",
]


def run_losses(t: np.ndarray, correct: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Boolean per step of a run: a loss happens here, a re-acquisition happens here
    (``peac.report.metrics.loss_events`` over every step, the first one counted as a correct
    detection: the designation)."""
    hit = np.asarray(correct, bool).copy()
    hit[:1] = True
    lost, back, _ = loss_events(t, hit, max_gap_s)
    return lost, back


def run_metrics(traj: pd.DataFrame, near_m: float, far_m: float, max_gap_s: float) -> dict:
    """One row of follow.csv from a trajectory table (``episodes.TRAJECTORY_COLUMNS``)."""
    t = traj["t"].to_numpy(float)
    d = traj["distance_m"].to_numpy(float)
    correct = traj["correct"].to_numpy(bool)
    lost, back = run_losses(t, correct, max_gap_s)
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    duration = float(t[-1] - t[0] + dt) if len(t) else 0.0
    hit = traj["collision"].to_numpy(bool)
    robot = traj[["robot_x", "robot_z"]].to_numpy(float)
    person = traj[["person_x", "person_z"]].to_numpy(float)
    robot_path = float(np.hypot(*np.diff(robot, axis=0).T).sum())
    person_path = float(np.hypot(*np.diff(person, axis=0).T).sum())
    first = np.flatnonzero(lost)
    return {
        "steps": int(len(t)),
        "duration_s": duration,
        "time_to_first_loss_s": float(t[first[0]] - t[0]) if len(first) else duration,
        "ever_lost": bool(len(first)),
        "in_band": float(np.mean((d >= near_m) & (d <= far_m))) if len(d) else 0.0,
        "distance_error_m": float(np.mean(np.maximum(np.maximum(near_m - d, d - far_m), 0.0))) if len(d) else 0.0,
        "mean_distance_m": float(np.mean(d)) if len(d) else 0.0,
        "correct_detections": float(np.mean(correct)) if len(correct) else 0.0,
        "losses": int(lost.sum()),
        "reacquisitions": int(back.sum()),
        "collisions": int(np.sum(hit & ~np.concatenate([[False], hit[:-1]]))),  # events, not stuck steps
        "path_ratio": robot_path / person_path if person_path > 0 else float("nan"),
        "final_distance_m": float(d[-1]) if len(d) else float("nan"),
        "completes": bool(len(d) and d[-1] <= COMPLETE_WITHIN_M),
    }
