"""The adaptation section of report.md, rendered from results.json and the adaptation CSVs."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from peac.report.names import ADAPTATION_CSV, FIGURES_DIR, TRANSITIONS_CSV


def _pct(x) -> str:
    return "-" if x is None or pd.isna(x) else f"{100 * float(x):.1f}"


def _num(x, spec: str = ".2f") -> str:
    return "-" if x is None or pd.isna(x) else format(float(x), spec)


def adaptation_lines(report_dir: Path, results: dict) -> list[str]:
    info = results.get("adaptation") or {}
    methods = info.get("methods") or {}
    if not methods or not (report_dir / ADAPTATION_CSV).is_file():
        return []
    ref = info.get("reference")
    rule = info.get("change_rule", {})
    lines = ["## Adaptation to light", "",
             f"For every method that exposes sensor weights ({', '.join(methods)}): per test frame, at the proposal "
             "the method chose, each sensor's share of the calibrated decision weights, the median calibration factor "
             "(1 + V^T e over the features) and each sensor's *representativeness*, the norm of g = pinv(x) over "
             "that sensor's columns normalized to sum to one: how much the data themselves carry in each sensor "
             "(a blank depth image gives depth 0), not something the method learned. "
             + (f"Gains are in frame accuracy over {ref} (the same W without calibration) on the same frames."
                if ref else "Fusion was not run, so no gain over it is given."), ""]
    for name, m in methods.items():
        sw = m.get("swing")
        if not sw:
            continue
        sensors = list(sw["dark"])
        shares = "; ".join(f"{s} {sw['dark'][s]:.3f} -> {sw['bright'][s]:.3f}" for s in sensors)
        reps = "; ".join(f"{s} {sw['dark_representativeness'][s]:.3f} -> {sw['bright_representativeness'][s]:.3f}"
                         for s in sensors)
        lines.append(f"- **{name}**, darkest bin (lux {sw['dark_bin'][0]:g}-{sw['dark_bin'][1]:g}) to brightest "
                     f"(lux {sw['bright_bin'][0]:g}-{sw['bright_bin'][1]:g}): sensor shares {shares}; median "
                     f"calibration factor {_num(sw['dark_calibration'], '.3f')} -> {_num(sw['bright_calibration'], '.3f')}; "
                     f"representativeness of the data {reps}.")
    lines.append("")
    if (report_dir / FIGURES_DIR / "adaptation.png").is_file():
        lines += [f"![adaptation]({FIGURES_DIR}/adaptation.png)", ""]
    t = pd.read_csv(report_dir / ADAPTATION_CSV)
    t = t[(t["scope"] == "all") & (t["n_frames"] > 0)]
    sensors = [c[: -len("_share")] for c in t.columns if c.endswith("_share")]
    head = (["Method", "lux", "frames"] + [f"{s} share" for s in sensors] + [f"{s} repr." for s in sensors]
            + ["median calib.", "frame acc. (%)", "Fusion (%)", "gain (points)"])
    lines += ["All test frames per bin of normalized lux (`adaptation.csv` also has each scenario):", "",
              "| " + " | ".join(head) + " |", "| --- | --- | " + " | ".join(["---:"] * (len(head) - 2)) + " |"]
    for r in t.to_dict("records"):
        cells = [r["method"], f"{r['lux_low']:.1f}-{r['lux_high']:.1f}", str(int(r["n_frames"]))]
        cells += [_num(r[f"{s}_share"], ".3f") for s in sensors] + [_num(r[f"{s}_representativeness"], ".3f") for s in sensors]
        cells += [_num(r["median_calibration_factor"], ".3f"), _pct(r["frame_accuracy"]), _pct(r["fusion_frame_accuracy"]),
                  _num(None if pd.isna(r["gain_over_fusion"]) else 100 * r["gain_over_fusion"], "+.1f")]
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    lines.append("")
    summary = info.get("transitions") or []
    lines += [f"### After large changes of light", "",
              f"Frame accuracy over the {rule.get('after_s', 2):g} s from every change of lux by "
              f"{rule.get('ratio', 10):g}x or more within {rule.get('within_s', 1):g} s (entering or leaving the mine, "
              "a building, a street light), against Fusion on the same frames; per change: `transitions.csv`.", ""]
    if summary:
        lines += ["| Method | change | changes | frames | frame acc. (%) | Fusion (%) | gain (points) |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
        for r in summary:
            lines.append(f"| {r['method']} | {r['direction']} | {r['changes']} | {r['frames']} | {_pct(r['frame_accuracy'])} | "
                         f"{_pct(r['fusion_frame_accuracy'])} | {_num(100 * r['gain_over_fusion'], '+.1f')} |")
    else:
        lines.append("No test run has such a change." if (report_dir / TRANSITIONS_CSV).is_file() else "")
    lines.append("")
    figs = report_dir / FIGURES_DIR
    for name, m in methods.items():
        pngs = sorted(figs.glob(f"weights_{m['slug']}_scenario*.png"),
                      key=lambda p: int(p.stem.rsplit("scenario", 1)[1]))
        if pngs:
            lines += [f"### {name}: sensor weights along the test runs (Fig. 3-5)", "",
                      f"Normalized lux (dashed), {name}'s weight of each sensor (thick) and the representativeness of "
                      "each sensor in the chosen proposal (thin: the data, not the model); shaded: the seconds after a "
                      f"large change of light. CSVs: `weights/{m['slug']}/`.", ""]
            lines += [f"![{p.stem}]({FIGURES_DIR}/{p.name})" for p in pngs] + [""]
    return lines
