"""The adaptation section's figures, drawn only from the CSVs of ``peac.report.adaptation``.

- ``weights_<method>_scenarioS.png``: per test run, normalized lux, the method's sensor
  weights and the representativeness of each sensor in the chosen proposal (Fig. 3-5);
- ``adaptation.png``: sensor shares and representativeness per lux bin, and the gain in
  frame accuracy over Fusion per lux bin and after large changes of light.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from peac.report.adaptation import AFTER_S, light_changes, method_slug
from peac.report.drawing import SENSOR_COLORS, method_colors, save_figure, scenario_title
from peac.report.names import ADAPTATION_CSV, FIGURES_DIR, TRANSITIONS_CSV, WEIGHTS_DIR, read_results

_RUN_FILE = re.compile(r"scenario(?P<s>\d+)_instance(?P<i>\d+)\.csv")


def draw_method_weights(csv_paths: list[Path], png: Path, scenario: int, method: str) -> Path:
    """One panel per run: lux, each sensor's weight (solid) and representativeness (thin)."""
    csv_paths = sorted(csv_paths)
    n = len(csv_paths)
    height = 2.0 * n + 1.2
    fig = Figure(figsize=(9.5, height))
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, path in zip(axes, csv_paths):
        t = pd.read_csv(path)
        m = _RUN_FILE.fullmatch(path.name)
        ts = t["timestamp_s"].to_numpy(dtype=np.float64)
        time = ts - ts[0]
        ax.fill_between(time, 0, t["lux_norm"], color="#7f7f7f", alpha=0.15, lw=0)
        ax.plot(time, t["lux_norm"], color="#444444", lw=1.0, ls="--", label="normalized lux")
        for first, _, _ in light_changes(ts, t["lux"].to_numpy(dtype=np.float64)):
            ax.axvspan(time[first], time[first] + AFTER_S, color="#ffd400", alpha=0.25, lw=0)
        for col in [c for c in t.columns if c.endswith("_representativeness")]:
            sensor = col[: -len("_representativeness")]
            ax.plot(time, t[col], color=SENSOR_COLORS.get(sensor), lw=0.7, alpha=0.45,
                    label=f"{sensor} representativeness (data)")
        for col in [c for c in t.columns if c.endswith("_weight")]:
            sensor = col[: -len("_weight")]
            ax.plot(time, t[col], color=SENSOR_COLORS.get(sensor), lw=1.8, label=f"{sensor} sensor weight ({method})")
        ax.set_ylim(0, 1.02)
        ax.set_xlim(time[0], time[-1] if len(time) > 1 and time[-1] > time[0] else time[0] + 1)
        ax.set_ylabel("share / lux")
        ax.set_title(f"instance {int(m.group('i'))}" if m else path.stem, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(f"time since the start of the run (s); shaded: {AFTER_S:g} s after each 10x change of lux within 1 s")
    handles, labels = axes[0].get_legend_handles_labels()
    top = 1.0 - 0.7 / height                                # room for the title and a two-row legend
    fig.suptitle(f"{scenario_title(scenario)}: {method} sensor weights and the data's sensor representativeness",
                 x=0.01, ha="left", y=1.0 - 0.05 / height)
    fig.legend(handles, labels, loc="upper center", ncol=3, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 1.0 - 0.3 / height))
    fig.tight_layout(rect=(0, 0, 1, top))
    return save_figure(fig, png)


def draw_adaptation(csv_path: Path, png: Path, transitions_csv: Path | None = None) -> Path:
    """Sensor shares per lux bin (all test frames) and the gain over Fusion, per adaptive method."""
    t = pd.read_csv(csv_path)
    t = t[t["scope"] == "all"]
    methods = list(dict.fromkeys(t["method"]))
    colors = method_colors(methods)
    sensors = [c[: -len("_share")] for c in t.columns if c.endswith("_share")]
    has_changes = transitions_csv is not None and transitions_csv.is_file() and len(pd.read_csv(transitions_csv))
    fig = Figure(figsize=(12.5 if has_changes else 9.5, 6.4))
    grid = fig.add_gridspec(2, 2 if has_changes else 1, width_ratios=[2.2, 1] if has_changes else [1],
                            height_ratios=[3, 2])
    ax = fig.add_subplot(grid[0, 0])
    axg = fig.add_subplot(grid[1, 0], sharex=ax)
    for name in methods:
        m = t[t["method"] == name]
        centre = (m["lux_low"] + m["lux_high"]) / 2
        for k, sensor in enumerate(sensors):
            style = "-" if k == 0 else "-."
            ax.plot(centre, m[f"{sensor}_share"], ls=style, marker="o", ms=3.5, color=colors[name],
                    label=f"{name}: {sensor} weight share")
        axg.plot(centre, 100 * m["gain_over_fusion"], marker="o", ms=3.5, color=colors[name], label=name)
    first = t[t["method"] == methods[0]] if methods else t
    centre = (first["lux_low"] + first["lux_high"]) / 2
    for k, sensor in enumerate(sensors):
        ax.plot(centre, first[f"{sensor}_representativeness"], ls=":" if k == 0 else (0, (3, 2, 1, 2)), lw=1.6,
                color="#222222" if k == 0 else "#888888",
                label=f"{sensor} representativeness (data, {methods[0] if methods else ''}'s chosen proposal)")
    # shares sum to one and move little: zoom on them, keeping 0.5 in view
    shown = pd.concat([t[c] for c in t.columns if c.endswith("_share") or c.endswith("_representativeness")]).dropna()
    lo, hi = (min(float(shown.min()), 0.5), max(float(shown.max()), 0.5)) if len(shown) else (0.0, 1.0)
    pad = max(0.02, 0.08 * (hi - lo))
    ax.set_ylim(max(0.0, lo - pad), min(1.0, hi + 3 * pad))     # room for the legend above the lines
    ax.set_ylabel("share (sensors sum to 1)")
    ax.set_title("Sensor reliance against light (all test frames pooled per lux bin)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False, loc="upper center", ncol=2)
    axg.axhline(0, color="#444444", lw=0.8)
    axg.set_ylabel("gain over Fusion\n(frame accuracy, points)")
    axg.set_xlabel("normalized lux (0 = dark, 1 = bright sunlight)")
    axg.set_xlim(0, 1)
    axg.grid(alpha=0.3)
    axg.legend(fontsize=8, frameon=False)
    if has_changes:
        axt = fig.add_subplot(grid[:, 1])
        c = pd.read_csv(transitions_csv)
        width = 0.8 / max(len(methods), 1)
        gains = []
        counts = {d: int((c[c["method"] == methods[0]]["direction"] == d).sum()) if methods else 0
                  for d in ("darker", "brighter")}
        for j, name in enumerate(methods):
            part = c[c["method"] == name]
            for k, direction in enumerate(("darker", "brighter")):
                d = part[part["direction"] == direction]
                if not len(d):
                    continue
                n = d["n_frames"].to_numpy(dtype=np.float64)
                gain = 100 * float(((d["frame_accuracy"] - d["fusion_frame_accuracy"]) * n).sum() / n.sum())
                gains.append(gain)
                axt.bar(k + (j - (len(methods) - 1) / 2) * width, gain, width=width * 0.9, color=colors[name], label=name)
        labels, xs = [f"to darker\n({counts['darker']} changes)", f"to brighter\n({counts['brighter']} changes)"], [0, 1]
        top = max([abs(g) for g in gains] + [1.0]) * 1.3
        axt.set_ylim(-top, top)
        axt.set_xticks(xs, labels)
        axt.axhline(0, color="#444444", lw=0.8)
        axt.set_ylabel("gain over Fusion (points)")
        axt.set_title(f"{AFTER_S:g} s after a 10x change of lux within 1 s", fontsize=9)
        axt.grid(axis="y", alpha=0.3)
        handles, names = axt.get_legend_handles_labels()
        seen = dict(zip(names, handles))
        axt.legend(seen.values(), seen.keys(), fontsize=8, frameon=False)
    fig.tight_layout()
    return save_figure(fig, png)


def redraw_adaptation(report_dir: str | Path) -> list[Path]:
    """Every adaptation figure whose CSVs are in ``report_dir``; stale PNGs are removed."""
    report_dir = Path(report_dir)
    out_dir = report_dir / FIGURES_DIR
    names = {method_slug(n): n for n in ((read_results(report_dir) or {}).get("adaptation") or {}).get("methods", {})}
    wanted, written = set(), []
    for folder in sorted(p for p in (report_dir / WEIGHTS_DIR).glob("*") if p.is_dir()):
        by_scenario: dict[int, list[Path]] = {}
        for path in folder.glob("scenario*_instance*.csv"):
            m = _RUN_FILE.fullmatch(path.name)
            if m:
                by_scenario.setdefault(int(m.group("s")), []).append(path)
        for s, paths in sorted(by_scenario.items()):
            png = out_dir / f"weights_{folder.name}_scenario{s}.png"
            wanted.add(png.name)
            written.append(draw_method_weights(paths, png, s, names.get(folder.name, folder.name)))
    for old in out_dir.glob("weights_*scenario*.png"):
        if old.name not in wanted:
            old.unlink()
    if (report_dir / ADAPTATION_CSV).is_file():
        written.append(draw_adaptation(report_dir / ADAPTATION_CSV, out_dir / "adaptation.png",
                                       report_dir / TRANSITIONS_CSV))
    else:
        (out_dir / "adaptation.png").unlink(missing_ok=True)
    return written
