"""A short account of a synthesized root: counts and lux range, from its index."""

from __future__ import annotations

from pathlib import Path

from peac.index import build_index


def summarize(root: Path) -> dict:
    df = build_index(root)
    return {
        "instances": int(df.groupby(["scenario", "instance"]).ngroups),
        "frames": int(len(df)),
        "labelled": int(df["has_box"].sum()),
        "lux_min": float(df["lux"].min()),
        "lux_max": float(df["lux"].max()),
    }
