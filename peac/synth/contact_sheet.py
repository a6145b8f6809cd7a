"""Contact sheets: sample color and depth frames per scenario, drawn from a dataset root.

``python -m peac.synth.contact_sheet ROOT OUT_DIR`` writes ``synth_scenario{1,2,3}.png``:
per scenario, a row of color frames with the labelled box and lux, and below each its
depth frame (near = warm, far = cool, black = no reading).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from peac.atomic import write_bytes
from peac.index import build_index, read_color, read_depth

COLUMNS = 5


def _depth_view(depth: np.ndarray) -> np.ndarray:
    scaled = (255 * (1 - np.clip((depth.astype(np.float32) - 500) / 7500, 0, 1))).astype(np.uint8)
    img = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    img[depth == 0] = 0
    return img


def _label(img: np.ndarray, text: str) -> None:
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)


def scenario_sheet(root: Path, scenario: int, columns: int = COLUMNS, width: int = 256) -> np.ndarray:
    """One scenario: ``columns`` frames spread over its instances and their runs."""
    df = build_index(root)
    rows = df[df.scenario == scenario]
    instances = sorted(rows.instance.unique())
    tiles = []
    for c in range(columns):
        inst = instances[c % len(instances)]
        run = rows[rows.instance == inst].reset_index(drop=True)
        pos = (c + 0.5) / columns  # early to late in the run: before and after the portal
        r = run.iloc[min(int(pos * len(run)), len(run) - 1)]
        color, depth = read_color(r.color_path), _depth_view(read_depth(r.depth_path))
        if r.has_box:
            x, y, w, h = (int(round(v)) for v in (r.box_x, r.box_y, r.box_w, r.box_h))
            cv2.rectangle(color, (x, y), (x + w - 1, y + h - 1), (0, 255, 0), 1)
        scale = width / color.shape[1]
        color = cv2.resize(color, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        depth = cv2.resize(depth, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        _label(color, f"inst {inst} frame {int(r.frame)}  {r.lux:.0f} lux")
        tiles.append(np.vstack([color, depth]))
    return np.hstack(tiles)


def write_contact_sheets(root: Path, out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    paths = []
    for scenario in sorted(build_index(root).scenario.unique()):
        ok, buf = cv2.imencode(".png", scenario_sheet(Path(root), int(scenario)))
        path = out_dir / f"synth_scenario{scenario}.png"
        write_bytes(path, buf.tobytes())
        paths.append(path)
    return paths


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: python -m peac.synth.contact_sheet ROOT OUT_DIR", file=sys.stderr)
        sys.exit(2)
    for p in write_contact_sheets(Path(sys.argv[1]), Path(sys.argv[2])):
        print(p)
