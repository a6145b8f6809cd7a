"""The report.md section "How much could adaptation gain here?", rendered from results.json and
the headroom CSVs."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from peac.report.names import (FIGURES_DIR, HEADROOM_CSV, HEADROOM_PNG, HEADROOM_WEIGHTS_CSV, SENSORS_BY_LIGHT_CSV,
                               SENSORS_BY_LIGHT_PNG)
from peac.report.tables import ROMAN

COLUMNS = (("as_is", "as is"), ("color_only", "color only (w = 1)"), ("depth_only", "depth only (w = 0)"),
           ("rule_training", "rule: lux-bin w from Scenario I training"),
           ("oracle_lux_bins", "ORACLE: best w per lux bin (test frames)"),
           ("oracle_per_frame", "ORACLE: best sensor per frame (test frames)"))


def _num(x, spec: str) -> str:
    return "-" if x is None or pd.isna(x) else format(float(x), spec)


def headroom_lines(report_dir: Path, results: dict) -> list[str]:
    info = results.get("headroom")
    if not info or not (Path(report_dir) / HEADROOM_CSV).is_file():
        return []
    t = pd.read_csv(Path(report_dir) / HEADROOM_CSV)
    methods = list(dict.fromkeys(t["method"]))
    lines = ["## How much could adaptation gain here?", "",
             f"For every method whose score splits into a color part C, a depth part D and a rest b, score = C + D + b "
             f"({', '.join(methods)}; `docs/metrics.md`, \"Sensor parts\"), the mix m(w) = 2wC + 2(1 - w)D + b "
             "re-weights the two sensors; w = 0.5 is the method itself. Frame accuracy (%, mean over test instances, "
             "95% bootstrap interval over instances) and, in brackets, the gain in points over the method as it is. "
             "The two **ORACLE** columns choose on the test frames themselves: they are ceilings of what "
             "re-weighting could gain on this data (any lux-driven weighting; any per-frame choice of sensor), not "
             "methods. The rule column chooses one weight per lux bin on the Scenario I training frames the methods "
             "were fitted on, and keeps w = 0.5 in bins those frames do not reach.", "",
             "| Method | Scenario | " + " | ".join(label for _, label in COLUMNS) + " |",
             "| --- | --- | " + " | ".join("---:" for _ in COLUMNS) + " |"]
    for name in methods:
        for s, g in t[t["method"] == name].groupby("scenario", sort=True):
            g = g.set_index("variant")
            cells = []
            for variant, _ in COLUMNS:
                if variant not in g.index:
                    cells.append("-")
                    continue
                r = g.loc[variant]
                value = (f"{_num(r['frame_accuracy_pct'], '.2f')} [{_num(r['ci_low_pct'], '.1f')}, "
                         f"{_num(r['ci_high_pct'], '.1f')}]")
                cells.append(value if variant == "as_is" else f"{value} ({_num(r['gain_points'], '+.2f')})")
            lines.append(f"| {name} | {ROMAN.get(int(s), s)} | " + " | ".join(cells) + " |")
    lines.append("")
    oracle = t[t["variant"] == "oracle_lux_bins"]["gain_points"]
    frame = t[t["variant"] == "oracle_per_frame"]["gain_points"]
    rule = t[t["variant"] == "rule_training"]["gain_points"]
    if len(oracle):
        lines += [f"Over these methods and scenarios, the lux-bin ORACLE gains {_num(oracle.min(), '+.2f')} to "
                  f"{_num(oracle.max(), '+.2f')} points, the per-frame ORACLE {_num(frame.min(), '+.2f')} to "
                  f"{_num(frame.max(), '+.2f')}, and the weights learned on Scenario I training frames "
                  f"{_num(rule.min(), '+.2f')} to {_num(rule.max(), '+.2f')}. Chosen weights per lux bin: "
                  f"`{HEADROOM_WEIGHTS_CSV}`; every figure: `{HEADROOM_CSV}`.", ""]
    if (Path(report_dir) / FIGURES_DIR / HEADROOM_PNG).is_file():
        lines += [f"![headroom]({FIGURES_DIR}/{HEADROOM_PNG})", ""]
    path = Path(report_dir) / SENSORS_BY_LIGHT_CSV
    if path.is_file():
        s = pd.read_csv(path)
        shown = results.get("weights_method") if results.get("weights_method") in set(s["method"]) else methods[0]
        s = s[(s["method"] == shown) & (s["scope"] == "all") & (s["n_frames"] > 0)]
        lines += [f"### Each sensor alone, per lux bin ({shown}, all test frames)", "",
                  "Frame accuracy with one sensor's part alone (m(1), m(0)), the proposal AUC of each part (person "
                  "against not), the within-frame spread of each part (standard deviation over a frame's proposals, "
                  f"mean over frames) and the share of proposals whose depth is blank (fewer than "
                  f"{100 * info.get('blank_depth_valid', 0.1):g}% of the box's pixels with a depth reading). Every "
                  f"method and scenario: `{SENSORS_BY_LIGHT_CSV}`.", "",
                  "| lux | frames | color only (%) | depth only (%) | fused (%) | color AUC | depth AUC | "
                  "color spread | depth spread | blank depth (%) |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for r in s.to_dict("records"):
            lines.append(f"| {r['lux_low']:.1f}-{r['lux_high']:.1f} | {int(r['n_frames'])} | "
                         f"{_num(100 * r['color_frame_accuracy'], '.1f')} | {_num(100 * r['depth_frame_accuracy'], '.1f')} | "
                         f"{_num(100 * r['fused_frame_accuracy'], '.1f')} | {_num(r['color_auc'], '.3f')} | "
                         f"{_num(r['depth_auc'], '.3f')} | {_num(r['color_spread'], '.3f')} | "
                         f"{_num(r['depth_spread'], '.3f')} | {_num(100 * r['blank_depth_share'], '.1f')} |")
        lines.append("")
        if (Path(report_dir) / FIGURES_DIR / SENSORS_BY_LIGHT_PNG).is_file():
            lines += [f"![sensors by light]({FIGURES_DIR}/{SENSORS_BY_LIGHT_PNG})", ""]
    return lines
