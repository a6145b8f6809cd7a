"""What every figure of the report shares: sensor colors, method colors, titles, saving.

Figures use matplotlib's object API (no pyplot state) and carry no timestamp in their
metadata, so equal CSVs give equal PNGs.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib import colormaps
from matplotlib.figure import Figure

from peac.atomic import atomic_path
from peac.layout import Layout
from peac.report.tables import ROMAN

SENSOR_COLORS = {"color": "#d95f02", "depth": "#1b6ac9"}


def save_figure(fig: Figure, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, metadata={"Software": None}, bbox_inches="tight")
    return path


def scenario_title(s: int, names: dict[int, str] | None = None) -> str:
    names = names if names is not None else _scenario_names()
    label = f"Scenario {ROMAN.get(int(s), s)}"
    return f"{label} ({names[int(s)]})" if int(s) in names else label


def _scenario_names() -> dict[int, str]:
    try:
        return dict(Layout.load().scenario_names)
    except Exception:  # a figure title must never stop a report
        return {}


def method_colors(methods: list[str]) -> dict[str, tuple]:
    # ten distinct colors first, then the light shades of the same palette
    palette = list(colormaps["tab10"].colors) + list(colormaps["tab20"].colors[1::2])
    return {name: palette[k % len(palette)] for k, name in enumerate(methods)}
