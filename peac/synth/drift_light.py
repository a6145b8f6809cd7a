"""Daylight against distance into the unlit drifts of a preset: the light model alone, no rendering.

``python -m peac.synth.drift_light OUT_DIR [--preset small] [--seed 0]`` writes
``drift_lux.csv`` and ``drift_lux.png``: for every unlit Scenario I instance, the
illuminance the upward-facing lux sensor (at the robot's sensor height, on the drift's
centre line) receives at each distance from the portal, with its own day's sky and rock;
the direct light of the portal alone (dashed) beside the total with the walls'
inter-reflection, and the stretch of distances the instance's run covers.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from peac.atomic import write_bytes
from peac.synth.illumination import LUMA, Enclosure, irradiance
from peac.synth.presets import get_preset
from peac.synth.writer import instance_scene

DISTANCES_M = np.concatenate([np.arange(0.25, 10, 0.25), np.arange(10, 120.5, 1.0)])


def profiles(preset: str = "small", seed: int = 0) -> pd.DataFrame:
    """Rows: instance, distance from the portal (m), lux with and without inter-reflection,
    and whether the instance's run covers that distance."""
    p = get_preset(preset)
    rows = []
    up = np.array([[0.0, 1.0, 0.0]])
    for instance in range(1, p.instances[1] + 1):
        scene, _ = instance_scene(p, seed, 1, instance)
        if scene.meta.get("bulbs"):
            continue
        drift = scene.enclosures[0]
        z_portal = drift.openings[0][0]
        inward = 1.0 if abs(z_portal - drift.lo[2]) < 1e-6 else -1.0
        depth = inward * (scene.traj.robot_z - z_portal)
        dark = Enclosure(drift.lo, drift.hi, drift.openings, wall_albedo=0.0)
        for d in DISTANCES_M:
            z = z_portal + inward * d
            if not drift.lo[2] < z < drift.hi[2]:
                continue
            point = np.array([[0.0, scene.sensor_height, z]])
            total = float(irradiance(point, up, scene.sky, [], [drift], [], 0.0)[0][0] @ LUMA)
            direct = float(irradiance(point, up, scene.sky, [], [dark], [], 0.0)[0][0] @ LUMA)
            rows.append({"instance": instance, "variant": scene.variant, "distance_m": float(d), "lux": total,
                         "direct_lux": direct, "in_run": bool(depth.min() <= d <= depth.max()),
                         "wall_albedo": round(drift.wall_albedo, 3)})
    return pd.DataFrame(rows)


def plot(df: pd.DataFrame, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.6), dpi=110)
    for i, (inst, g) in enumerate(df.groupby("instance")):
        color = f"C{i}"
        ax.plot(g.distance_m, g.lux, color=color, lw=1.0, alpha=0.5)
        ax.plot(g.distance_m, g.direct_lux, color=color, lw=0.8, ls="--", alpha=0.5)
        run = g[g.in_run]
        ax.plot(run.distance_m, run.lux, color=color, lw=2.6, label=f"instance {inst} ({g.variant.iloc[0]}), rock albedo {g.wall_albedo.iloc[0]:.2f}")
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.text(118, 1.15, "1 lux", ha="right", va="bottom", fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("distance from the portal into the drift (m)")
    ax.set_ylabel("illuminance at the upward lux sensor (lux)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="lower left", title="thick: where the run is; dashed: without inter-reflection", title_fontsize=7)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m peac.synth.drift_light")
    ap.add_argument("out", type=Path)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    df = profiles(args.preset, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    write_bytes(args.out / "drift_lux.csv", df.to_csv(index=False, float_format="%.5g").encode())
    write_bytes(args.out / "drift_lux.png", plot(df, f"Unlit drifts of `{args.preset}`, seed {args.seed}: daylight from the portal"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
