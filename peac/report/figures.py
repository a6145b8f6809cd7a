"""The report's figures, drawn only from the CSVs eval and sweep write.

``redraw(report_dir)`` redraws every figure whose CSV is present, so a figure can be
restyled or regenerated without recomputing anything. Figures use matplotlib's
object API (no pyplot state) and carry no timestamp in their metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from peac.report.adaptation_figures import redraw_adaptation
from peac.report.headroom_figures import redraw_headroom
from peac.report.drawing import SENSOR_COLORS, method_colors, save_figure
from peac.report.names import FIG6_CONTEXT_CSV, FIG6_CSV, FIGURES_DIR, LIGHT_CSV, SWEEP_CSV, weights_method


def draw_fig6(csv_path: Path, png: Path, method: str = "ROPA") -> Path:
    """Fig. 6: how important each modality is, and how much it is calibrated by the context."""
    t = pd.read_csv(csv_path)
    fig = Figure(figsize=(9, 3.4))
    axes = fig.subplots(1, 2)
    colors = [SENSOR_COLORS.get(s, "#555555") for s in t["sensor"]]
    for ax, col, title in (
        (axes[0], "importance", "modality importance  (||w_j||, normalized)"),
        (axes[1], "calibration", "modality calibration  (||V_j||, normalized)"),
    ):
        ax.bar(t["modality"], t[col], color=colors)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("feature modality")
        ax.set_ylabel("share (sums to 1)")
        top = float(np.nanmax(t[col])) if len(t) and np.isfinite(np.nanmax(t[col])) else 1.0
        ax.set_ylim(0, max(top * 1.15, 1e-9))
        ax.grid(axis="y", alpha=0.3)
    handles = [Patch(color=c, label=f"{s} sensor") for s, c in SENSOR_COLORS.items() if s in set(t["sensor"])]
    axes[1].legend(handles=handles, fontsize=8, frameon=False)
    fig.suptitle(f"Fig. 6: {method} feature modality analysis (trained on Scenario I)")
    fig.tight_layout()
    return save_figure(fig, png)


def draw_fig6_context(csv_path: Path, png: Path) -> Path:
    """Fig. 6, context map: per method, how strongly each context variable recalibrates each modality."""
    t = pd.read_csv(csv_path)
    methods = list(dict.fromkeys(t["method"]))
    fig = Figure(figsize=(1.2 * t["context"].nunique() + 3.2, 3.0 * len(methods) + 0.6))
    axes = fig.subplots(len(methods), 1, squeeze=False)[:, 0]
    for ax, name in zip(axes, methods):
        m = t[t["method"] == name]
        mods, ctxs = list(dict.fromkeys(m["modality"])), list(dict.fromkeys(m["context"]))
        grid = m.pivot(index="modality", columns="context", values="calibration").loc[mods, ctxs].to_numpy()
        im = ax.imshow(grid, cmap="magma", aspect="auto", vmin=0)
        ax.set_xticks(range(len(ctxs)), ctxs, rotation=25, ha="right", fontsize=8)
        ax.set_yticks(range(len(mods)), mods, fontsize=8)
        top = float(np.nanmax(grid)) if grid.size else 0.0
        for i in range(len(mods)):
            for j in range(len(ctxs)):
                ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="black" if grid[i, j] > 0.6 * top else "white")
        ax.set_title(f"{name}: share of the context calibration per (modality, context variable)", fontsize=9)
        fig.colorbar(im, ax=ax, label="share (all cells sum to 1)")
    fig.suptitle("Fig. 6 (context): which conditions move which modality's weights")
    fig.tight_layout()
    return save_figure(fig, png)


def draw_light(csv_path: Path, png: Path) -> Path:
    """Frame accuracy per bin of normalized lux, one line per method; frame counts underneath."""
    t = pd.read_csv(csv_path)
    fig = Figure(figsize=(9.5, 5.2))
    ax, axn = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    methods = list(dict.fromkeys(t["method"]))
    cmap = method_colors(methods)
    first = t[t["method"] == methods[0]] if methods else t
    width = float((first["lux_high"] - first["lux_low"]).iloc[0]) if len(first) else 0.1
    for name in methods:
        m = t[t["method"] == name]
        centre = (m["lux_low"] + m["lux_high"]) / 2
        style = {"lw": 2.6, "zorder": 5} if name == "ROPA" else {"lw": 1.3}
        ax.plot(centre, 100 * m["frame_accuracy"], marker="o", ms=3.5, color=cmap[name], label=name, **style)
    ax.set_ylabel("frame accuracy (%)")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.set_title("Frame accuracy against light (all test frames pooled per lux bin)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    axn.bar((first["lux_low"] + first["lux_high"]) / 2, first["n_frames"], width=width * 0.9, color="#bbbbbb")
    axn.set_ylabel("test frames")
    axn.set_xlabel("normalized lux (0 = dark, 1 = bright sunlight)")
    axn.set_xlim(0, 1)
    axn.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, png)


def draw_sweep(csv_path: Path, png: Path) -> Path:
    """Fig. 7: cross-validated frame accuracy over the grid: alpha x beta as a heat map at the
    chosen feature_scale and, when more than one scale was tried, accuracy against feature_scale."""
    t = pd.read_csv(csv_path)
    if "feature_scale" not in t.columns:
        t["feature_scale"] = 1.0
    method = str(t["method"].iloc[0]) if "method" in t.columns and len(t) else "ROPA"
    best = t.assign(_neg=-t["frame_accuracy"], _negk=-t["feature_scale"]).sort_values(
        ["_neg", "_negk", "alpha", "beta"], kind="stable").iloc[0]
    k_best, a_best = float(best["feature_scale"]), float(best["alpha"])
    scales = sorted(t["feature_scale"].unique())
    at_k = t[t["feature_scale"] == k_best]
    alphas = sorted(at_k["alpha"].unique())
    betas = sorted(at_k["beta"].unique())
    grid = np.full((len(alphas), len(betas)), np.nan)
    for r in at_k.itertuples():
        grid[alphas.index(r.alpha), betas.index(r.beta)] = 100 * r.frame_accuracy
    panels = 2 if len(scales) > 1 else 1
    fig = Figure(figsize=(1.3 * len(betas) + 3.0 + (5.2 if panels == 2 else 0), max(1.0 * len(alphas) + 1.8, 3.6)))
    axes = fig.subplots(1, panels, squeeze=False, gridspec_kw={"width_ratios": [1, 1.2][:panels]})[0]
    ax = axes[0]
    im = ax.imshow(grid, cmap="viridis", origin="lower", aspect="auto")
    ax.set_xticks(range(len(betas)), [f"{b:g}" for b in betas])
    ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas])
    ax.set_xlabel("beta (calibration regularization)")
    ax.set_ylabel("alpha (fusion regularization)")
    finite = grid[np.isfinite(grid)]
    mid = (finite.min() + finite.max()) / 2 if finite.size else 0
    for i in range(len(alphas)):
        for j in range(len(betas)):
            if np.isfinite(grid[i, j]):
                bold = alphas[i] == a_best and betas[j] == float(best["beta"])
                ax.text(j, i, f"{grid[i, j]:.1f}", ha="center", va="center", fontsize=9,
                        fontweight="bold" if bold else "normal", color="black" if grid[i, j] > mid else "white")
    fig.colorbar(im, ax=ax, label="frame accuracy (%)")
    ax.set_title(f"alpha x beta at feature_scale = {k_best:g}", fontsize=9)
    if panels == 2:
        axk = axes[1]
        at_a = t[t["alpha"] == a_best]
        colors = method_colors([f"{b:g}" for b in sorted(at_a["beta"].unique())])
        for beta, g in at_a.groupby("beta", sort=True):
            g = g.sort_values("feature_scale")
            axk.plot(g["feature_scale"], 100 * g["frame_accuracy"], marker="o", ms=4, color=colors[f"{beta:g}"],
                     label=f"beta = {beta:g}")
        axk.plot([k_best], [100 * float(best["frame_accuracy"])], marker="*", ms=14, color="black", ls="none",
                 label="chosen")
        axk.set_xscale("log")
        axk.set_xlabel("feature_scale k  (G = pinv(k x); smaller k = stronger calibration)")
        axk.set_ylabel("frame accuracy (%)")
        curves = [tuple(g.sort_values("feature_scale")["frame_accuracy"].round(9)) for _, g in at_a.groupby("beta")]
        same = len(curves) > 1 and len(set(curves)) == 1
        axk.set_title(f"against feature_scale at alpha = {a_best:g}" + ("  (every beta gives the same curve)" if same else ""),
                      fontsize=9)
        axk.grid(alpha=0.3, which="both")
        axk.legend(fontsize=8, frameon=False)
    folds = int(t["folds"].iloc[0]) if "folds" in t.columns and len(t) else None
    how = f"{folds}-fold cross-validation by instance" if folds else "cross-validation by instance"
    fig.suptitle(f"Fig. 7: {method} on Scenario I training instances ({how})", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, png)


def redraw(report_dir: str | Path) -> list[Path]:
    """Draw every figure whose CSV is in ``report_dir``; returns the PNGs written."""
    report_dir = Path(report_dir)
    out_dir = report_dir / FIGURES_DIR
    method = weights_method(report_dir)
    written = redraw_adaptation(report_dir)  # sensor weights along the runs (Fig. 3-5) and adaptation.png
    written += redraw_headroom(report_dir)   # headroom.png, sensors_by_light.png
    if (report_dir / FIG6_CSV).is_file():
        written.append(draw_fig6(report_dir / FIG6_CSV, out_dir / "fig6_modalities.png", method))
    if (report_dir / FIG6_CONTEXT_CSV).is_file():
        written.append(draw_fig6_context(report_dir / FIG6_CONTEXT_CSV, out_dir / "fig6_context.png"))
    if (report_dir / LIGHT_CSV).is_file() and len(pd.read_csv(report_dir / LIGHT_CSV)):
        written.append(draw_light(report_dir / LIGHT_CSV, out_dir / "accuracy_vs_light.png"))
    if (report_dir / SWEEP_CSV).is_file():
        written.append(draw_sweep(report_dir / SWEEP_CSV, report_dir / FIGURES_DIR / "fig7_sweep.png"))
    return written
