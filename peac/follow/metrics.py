"""The figures of one closed-loop run, computed from its trajectory table alone.

A step has a *correct detection* when the proposal the tracker chose overlaps the
person's true box with IoU >= the labels' threshold. The person is *lost* once more than
``loss_after_s`` pass without a correct detection (the designation at the start counts as
one); the next correct detection *re-acquires* them. See docs/follow.md.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

LOSS_AFTER_S = 2.0
COMPLETE_WITHIN_M = 8.0

METRIC_COLUMNS = [
    "steps", "duration_s", "time_to_first_loss_s", "ever_lost", "in_band", "distance_error_m", "mean_distance_m",
    "correct_detections", "losses", "reacquisitions", "collisions", "path_ratio", "final_distance_m", "completes",
]


def loss_events(t: np.ndarray, correct: np.ndarray, after_s: float = LOSS_AFTER_S) -> tuple[np.ndarray, np.ndarray]:
    """Boolean per step: a loss happens here (the gap since the last correct detection
    first exceeds ``after_s``), a re-acquisition happens here (the first correct detection
    after a loss)."""
    lost = np.zeros(len(t), bool)
    back = np.zeros(len(t), bool)
    last, is_lost = float(t[0]) if len(t) else 0.0, False
    for k in range(len(t)):
        if correct[k]:
            if is_lost:
                back[k] = True
            last, is_lost = float(t[k]), False
        elif not is_lost and t[k] - last > after_s + 1e-9:
            lost[k], is_lost = True, True
    return lost, back


def run_metrics(traj: pd.DataFrame, near_m: float, far_m: float, after_s: float = LOSS_AFTER_S) -> dict:
    """One row of follow.csv from a trajectory table (``runner.TRAJECTORY_COLUMNS``)."""
    t = traj["t"].to_numpy(float)
    d = traj["distance_m"].to_numpy(float)
    correct = traj["correct"].to_numpy(bool)
    lost, back = loss_events(t, correct, after_s)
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
