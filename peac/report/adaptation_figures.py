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
    # the transitions panel is drawn whenever transitions.csv exists, empty or not: "no change" is a result
    has_changes = transitions_csv is not None and transitions_csv.is_file()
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
        draw_transitions(fig.add_subplot(grid[:, 1]), pd.read_csv(transitions_csv), methods, colors)
    fig.tight_layout()
    return save_figure(fig, png)


def draw_transitions(axt, c: pd.DataFrame, methods: list[str], colors: dict) -> None:
    """Each method's frame accuracy over the seconds after the large changes of light, per
    direction, with Fusion's on the same frames (black tick) and the count of changes and frames;
    with no change at all, the panel says so."""
    width = 0.8 / max(len(methods), 1)
    labels = []
    for k, direction in enumerate(("darker", "brighter")):
        ref = c[(c["method"] == methods[0]) & (c["direction"] == direction)] if methods else c.iloc[0:0]
        frames = int(ref["n_frames"].sum()) if len(ref) else 0
        labels.append(f"to {direction}\n{len(ref)} change{'s' if len(ref) != 1 else ''}\n{frames} frames")
        for j, name in enumerate(methods):
            d = c[(c["method"] == name) & (c["direction"] == direction)]
            n = d["n_frames"].to_numpy(dtype=np.float64)
            if not len(d) or n.sum() == 0:
                continue
            acc = 100 * float((d["frame_accuracy"] * n).sum() / n.sum())
            ref = d["fusion_frame_accuracy"].to_numpy(dtype=np.float64)
            ref_acc = 100 * float((ref * n).sum() / n.sum())          # NaN without Fusion
            x = k + (j - (len(methods) - 1) / 2) * width
            axt.bar(x, acc, width=width * 0.9, color=colors[name], label=name)
            axt.text(x, acc + 1.5, f"{acc:.0f}", ha="center", va="bottom", fontsize=7)
            if np.isfinite(ref_acc):
                axt.plot([x - width * 0.45, x + width * 0.45], [ref_acc, ref_acc], color="black", lw=1.6,
                         label="Fusion on the same frames")
    if not len(c):
        axt.text(0.5, 50, "no 10x change of lux within 1 s\nin any test run: 0 changes, nothing to score",
                 ha="center", va="center", fontsize=9, color="#444444")
    axt.set_xticks([0, 1], labels)
    axt.set_xlim(-0.6, 1.6)
    axt.set_ylim(0, 135)                                       # room above 100 % for the legend
    axt.set_yticks(range(0, 101, 20))
    axt.set_ylabel("frame accuracy (%)")
    axt.set_title(f"{AFTER_S:g} s after a 10x change of lux within 1 s ({len(c[c['method'] == methods[0]]) if methods else 0} "
                  "changes in the test runs)", fontsize=9)
    axt.grid(axis="y", alpha=0.3)
    handles, names = axt.get_legend_handles_labels()
    seen = dict(zip(names, handles))
    if seen:
        axt.legend(seen.values(), seen.keys(), fontsize=8, frameon=False, loc="upper center", ncol=2)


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
