"""The headroom section's figures, drawn only from ``headroom.csv`` and ``sensors_by_light.csv``.

- ``headroom.png``: per test scenario, each split method's frame accuracy as it is, with the
  weights a rule learns on Scenario I training frames, and the two oracles (hatched, labelled);
- ``sensors_by_light.png``: per lux bin, the proposal AUC of each sensor's part (both sensors,
  every split method), the frame accuracy of each sensor alone, and the share of blank depth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from peac.report.drawing import SENSOR_COLORS, method_colors, save_figure, scenario_title
from peac.report.names import FIGURES_DIR, HEADROOM_CSV, HEADROOM_PNG, SENSORS_BY_LIGHT_CSV, SENSORS_BY_LIGHT_PNG

SHOWN = (("as_is", "as is"), ("rule_training", "rule:\nlux-bin w from\nScenario I training"),
         ("oracle_lux_bins", "ORACLE:\nbest w per\nlux bin"),
         ("oracle_per_frame", "ORACLE:\nbest sensor\nper frame"))
MARKERS = ("o", "s", "^", "D", "v", "P", "X")


def draw_headroom(csv_path: Path, png: Path) -> Path:
    t = pd.read_csv(csv_path)
    scenarios = sorted(t["scenario"].unique())
    methods = list(dict.fromkeys(t["method"]))
    colors = method_colors(methods)
    fig = Figure(figsize=(4.2 * len(scenarios) + 1.0, 4.6))
    axes = fig.subplots(1, len(scenarios), squeeze=False, sharey=True)[0]
    width = 0.8 / max(len(methods), 1)
    drawn = t[t["variant"].isin([v for v, _ in SHOWN])]
    lo_all = np.nanmin(drawn["ci_low_pct"]) if len(drawn) else 0.0
    for ax, s in zip(axes, scenarios):
        for j, name in enumerate(methods):
            m = t[(t["scenario"] == s) & (t["method"] == name)].set_index("variant")
            for k, (variant, _) in enumerate(SHOWN):
                if variant not in m.index:
                    continue
                r = m.loc[variant]
                x = k + (j - (len(methods) - 1) / 2) * width
                oracle = variant.startswith("oracle")
                ax.bar(x, r["frame_accuracy_pct"], width=width * 0.9, color=colors[name], alpha=0.55 if oracle else 1.0,
                       hatch="//" if oracle else None, edgecolor="#333333" if oracle else colors[name], lw=0.6,
                       label=name if k == 0 else None)
                ax.errorbar(x, r["frame_accuracy_pct"], yerr=[[r["frame_accuracy_pct"] - r["ci_low_pct"]],
                                                              [r["ci_high_pct"] - r["frame_accuracy_pct"]]],
                            color="#222222", lw=0.8, capsize=2)
        ax.set_xticks(range(len(SHOWN)), [label for _, label in SHOWN], fontsize=7)
        ax.set_title(scenario_title(int(s)), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        ax.axvspan(1.5, len(SHOWN) - 0.5, color="#eeeeee", zorder=0)
    axes[0].set_ylabel("frame accuracy (%), 95% interval over instances")
    axes[0].set_ylim(max(0.0, float(lo_all) - 5.0), 100.5)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, frameon=False, loc="lower center", ncol=max(len(methods), 1))
    fig.suptitle("How much could re-weighting the two sensors gain? (shaded, hatched: ORACLES chosen on the test "
                 "frames, ceilings, not methods)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return save_figure(fig, png)


def draw_sensors_by_light(csv_path: Path, png: Path) -> Path:
    t = pd.read_csv(csv_path)
    t = t[t["scope"] == "all"]
    methods = list(dict.fromkeys(t["method"]))
    colors = method_colors(methods)
    fig = Figure(figsize=(10.5, 7.6))
    ax, axf = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for j, name in enumerate(methods):
        m = t[(t["method"] == name) & (t["n_frames"] > 0)]
        centre = (m["lux_low"] + m["lux_high"]) / 2
        for sensor, style in (("color", "-"), ("depth", "--")):
            look = {"ls": style, "marker": MARKERS[j % len(MARKERS)], "ms": 4, "lw": 1.3, "alpha": 0.85,
                    "color": SENSOR_COLORS.get(sensor, colors[name])}
            ax.plot(centre, m[f"{sensor}_auc"], label=f"{name}: {sensor} part", **look)
            axf.plot(centre, 100 * m[f"{sensor}_frame_accuracy"], label=f"{name}: {sensor} only", **look)
    ax.axhline(0.5, color="#888888", lw=0.8, ls=":")
    ax.set_ylabel("proposal AUC of the sensor's part\n(person vs not, per lux bin)")
    ax.set_title("What each sensor tells apart, against light (orange solid: color, blue dashed: depth; "
                 "one marker per method; all test proposals)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False, ncol=2, loc="lower center")
    first = t[(t["method"] == methods[0]) & (t["n_frames"] > 0)] if methods else t
    centre = (first["lux_low"] + first["lux_high"]) / 2
    width = float((first["lux_high"] - first["lux_low"]).iloc[0]) if len(first) else 0.1
    axb = axf.twinx()
    axb.bar(centre, 100 * first["blank_depth_share"], width=width * 0.85, color="#bbbbbb", alpha=0.45, zorder=0,
            label="proposals with blank depth (%)")
    axb.set_ylim(0, 100)
    axb.set_ylabel("blank depth (% of proposals)", color="#777777")
    axf.set_zorder(axb.get_zorder() + 1)
    axf.patch.set_visible(False)
    axf.set_ylabel("frame accuracy of one\nsensor alone (%)")
    axf.set_xlabel("normalized lux (0 = dark, 1 = bright sunlight)")
    axf.set_xlim(0, 1)
    axf.grid(alpha=0.3)
    h1, l1 = axf.get_legend_handles_labels()
    h2, l2 = axb.get_legend_handles_labels()
    axf.legend(h1 + h2, l1 + l2, fontsize=7, frameon=False, ncol=2, loc="lower center")
    fig.tight_layout()
    return save_figure(fig, png)


def redraw_headroom(report_dir: str | Path) -> list[Path]:
    """The headroom figures whose CSVs are in ``report_dir``; a figure without its CSV is removed."""
    report_dir = Path(report_dir)
    figs = report_dir / FIGURES_DIR
    written = []
    for csv, png, draw in ((HEADROOM_CSV, HEADROOM_PNG, draw_headroom),
                           (SENSORS_BY_LIGHT_CSV, SENSORS_BY_LIGHT_PNG, draw_sensors_by_light)):
        if (report_dir / csv).is_file() and len(pd.read_csv(report_dir / csv)):
            written.append(draw(report_dir / csv, figs / png))
        else:
            (figs / png).unlink(missing_ok=True)
    return written
