"""The adaptation section of the report: how a method's reliance on each sensor moves with light.

Any method whose ``sensor_weights(data)`` hook returns a ``peac.baselines.base.SensorWeights``
(ROPA, ROPA (CV), any later adaptive method) gets, per test frame, taken at the proposal
the method chose (its best-scoring one):

- each sensor's *share of the decision weights* (the hook; Fig. 3-5);
- the median *calibration factor* over the features (the multiplier of rule (5), 1 + V^T e);
- each sensor's *representativeness*: the norm of g = pinv(x) over that sensor's columns,
  normalized to sum to one. g_s = x_s / ||x||^2, so the share is ||x_s|| / sum ||x_s'||: it
  says how much each sensor's features carry in the data themselves (a blank depth image
  gives depth 0), whatever the method learned, and it does not depend on the feature scale.

``sensor_rows`` takes those per proposal row while the method scores; ``frame_weights``
keeps the chosen proposal's once the frame decisions are made. From those per-frame tables
(``weights/<method>/scenarioS_instanceNN.csv``) come
``adaptation.csv`` (per method, scope and lux bin) and ``transitions.csv`` (frame accuracy
in the seconds after every large, fast change of light, against Fusion on the same frames).
Everything here is a function of DataFrames, so the tables can be recomputed from the CSVs.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from peac.errors import PeacError
from peac.report.names import ADAPTATION_CSV, TRANSITIONS_CSV, WEIGHTS_DIR
from peac.report import tables as _tables
from peac.features import SENSORS

REFERENCE = "Fusion"          # the same W without calibration: what adaptation is measured against
CHANGE_RATIO = 10.0           # a large change of light: lux changing by this factor ...
CHANGE_WITHIN_S = 1.0         # ... within this many seconds
AFTER_S = 2.0                 # the frames scored after a change start at it and last this long
LUX_FLOOR = 0.1               # lux below the TSL2561's floor (0.1 lux) counts as 0.1 in the ratio

FRAME_COLUMNS = ["scenario", "instance", "frame", "timestamp_s", "lux", "lux_norm"]


def method_slug(name: str) -> str:
    """A file-system name for a method ("ROPA (CV)" -> "ROPA-CV", "ROPA+" -> "ROPA-plus").

    "+" is spelt out: dropped, "ROPA+" would write into ROPA's folder."""
    return re.sub(r"[^A-Za-z0-9._]+", "-", name.replace("+", " plus ")).strip("-") or "method"


def representativeness(X: np.ndarray, modalities: list, sensors: list[str]) -> np.ndarray:
    """(n, l) per row: ||g over sensor k's columns|| normalized to sum to one (zero rows stay zero).

    g = x / (k ||x||^2) has the direction of x, so the shares are ||x_k|| / sum_k' ||x_k'||
    for any feature scale k.
    """
    X = np.asarray(X)
    out = np.zeros((X.shape[0], len(sensors)))
    start = 0
    for name, sensor, width in modalities:
        block = np.asarray(X[:, start:start + int(width)], dtype=np.float64)
        if sensor in sensors:
            out[:, sensors.index(sensor)] += np.einsum("ij,ij->i", block, block)
        start += int(width)
    out = np.sqrt(out)
    tot = out.sum(axis=1, keepdims=True)
    return np.divide(out, tot, out=np.zeros_like(out), where=tot > 0)


def row_weights(rows: pd.DataFrame, sw, rep: np.ndarray) -> pd.DataFrame:
    """One row per proposal row of a run: its frame keys, the method's sensor shares and
    calibration factor (``sw``, in the order of ``rows``) and the representativeness ``rep``."""
    per_row = rows[FRAME_COLUMNS + ["proposal"]].reset_index(drop=True).copy()
    for k, sensor in enumerate(sw.sensors):
        per_row[f"{sensor}_weight"] = np.asarray(sw.weights, dtype=np.float64)[:, k]
    per_row["calibration_factor"] = (np.asarray(sw.calibration, dtype=np.float64) if sw.calibration is not None
                                     else np.nan)
    for k, sensor in enumerate(sw.sensors):
        per_row[f"{sensor}_representativeness"] = rep[:, k]
    return per_row


def frame_weights(per_row: pd.DataFrame, frames: pd.DataFrame) -> pd.DataFrame:
    """One row per frame of one run: lux, the method's sensor shares, calibration factor and the
    representativeness of the chosen proposal, and whether the frame is right.

    ``per_row`` is ``row_weights`` of the run's proposal rows, ``frames`` the method's
    ``metrics.frame_decisions`` of them.
    """
    sensors = sensors_of(per_row)
    chosen = frames[["scenario", "instance", "frame", "best_proposal", "correct"]].rename(columns={"best_proposal": "proposal"})
    keys = per_row[FRAME_COLUMNS].drop_duplicates(["scenario", "instance", "frame"])
    table = keys.merge(chosen, on=["scenario", "instance", "frame"], how="inner")
    table = table.merge(per_row.drop(columns=FRAME_COLUMNS[3:]), on=["scenario", "instance", "frame", "proposal"], how="left")
    table = table.rename(columns={"proposal": "best_proposal"})
    table["correct"] = table["correct"].astype(np.int64)
    order = (FRAME_COLUMNS + [f"{s}_weight" for s in sensors] + ["calibration_factor"]
             + [f"{s}_representativeness" for s in sensors] + ["best_proposal", "correct"])
    return table[order].sort_values(["scenario", "instance", "frame"], kind="stable").reset_index(drop=True)


def sensors_of(table: pd.DataFrame) -> list[str]:
    return [c[: -len("_weight")] for c in table.columns if c.endswith("_weight")]


def _with_reference(table: pd.DataFrame, reference: pd.DataFrame | None) -> pd.DataFrame:
    keys = ["scenario", "instance", "frame"]
    if reference is None or not len(reference):
        return table.assign(reference_correct=np.nan)
    ref = reference[keys + ["correct"]].rename(columns={"correct": "reference_correct"})
    out = table.merge(ref, on=keys, how="left")
    out["reference_correct"] = out["reference_correct"].astype(np.float64)
    return out


def _scopes(table: pd.DataFrame):
    yield "all", table
    for s, g in table.groupby("scenario", sort=True):
        yield f"scenario{int(s)}", g


def by_light(tables: dict[str, pd.DataFrame], reference: pd.DataFrame | None, bins: int) -> pd.DataFrame:
    """adaptation.csv: per method, scope (all test frames, then each scenario) and equal-width bin
    of normalized lux: frames, mean sensor shares and representativeness, median calibration
    factor, frame accuracy, Fusion's on the same frames and the gain over it."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    sensors = sorted({s for t in tables.values() for s in sensors_of(t)}, key=lambda s: (SENSORS.index(s) if s in SENSORS else len(SENSORS), s))
    records = []
    for name, table in tables.items():
        t = _with_reference(table, reference)
        for scope, g in _scopes(t):
            lux = g["lux_norm"].to_numpy(dtype=np.float64)  # NaN: recorded without lux, in no bin
            which = np.where(np.isnan(lux), -1, np.clip(np.floor(np.nan_to_num(lux) * bins).astype(np.int64), 0, bins - 1))
            for b in range(bins):
                part = g[which == b]
                rec = {"method": name, "scope": scope, "lux_low": edges[b], "lux_high": edges[b + 1], "n_frames": len(part)}
                for sensor in sensors:
                    col = f"{sensor}_weight"
                    rec[f"{sensor}_share"] = float(part[col].mean()) if len(part) and col in part else np.nan
                for sensor in sensors:
                    col = f"{sensor}_representativeness"
                    rec[f"{sensor}_representativeness"] = float(part[col].mean()) if len(part) and col in part else np.nan
                rec["median_calibration_factor"] = float(part["calibration_factor"].median()) if len(part) else np.nan
                acc = float(part["correct"].mean()) if len(part) else np.nan
                ref = float(part["reference_correct"].mean()) if len(part) else np.nan
                rec.update({"frame_accuracy": acc, "fusion_frame_accuracy": ref, "gain_over_fusion": acc - ref})
                records.append(rec)
    return pd.DataFrame.from_records(records)


def light_changes(t: np.ndarray, lux: np.ndarray, ratio: float = CHANGE_RATIO, within_s: float = CHANGE_WITHIN_S,
                  floor: float = LUX_FLOOR) -> list[tuple[int, int, int]]:
    """The large, fast changes of light in one run (frames in time order).

    A frame is flagged when its lux differs by ``ratio`` or more from that of a frame at most
    ``within_s`` earlier; flagged frames less than ``within_s`` apart make one change.
    Returns (first flagged frame, the frame ``within_s`` before it, last flagged frame) as
    positions, one per change.
    """
    t = np.asarray(t, dtype=np.float64)
    level = np.log10(np.maximum(np.asarray(lux, dtype=np.float64), floor))
    step = np.log10(ratio)
    flagged, starts = [], []
    i = 0
    for j in range(len(t)):
        while t[j] - t[i] > within_s:
            i += 1
        window = level[i:j + 1]
        if window.size and (level[j] - window.min() >= step or window.max() - level[j] >= step):
            flagged.append(j)
            starts.append(i)
    changes: list[tuple[int, int, int]] = []
    for j, i in zip(flagged, starts):
        if changes and t[j] - t[changes[-1][2]] < within_s:
            changes[-1] = (changes[-1][0], changes[-1][1], j)
        else:
            changes.append((j, i, j))
    return changes


def transitions(tables: dict[str, pd.DataFrame], reference: pd.DataFrame | None, after_s: float = AFTER_S) -> pd.DataFrame:
    """transitions.csv: per method and large change of light, frame accuracy over the ``after_s``
    seconds from the change on, and Fusion's on the same frames."""
    records = []
    columns = ["method", "scenario", "instance", "change", "frame", "t_s", "lux_before", "lux_after", "direction",
               "n_frames", "frame_accuracy", "fusion_frame_accuracy", "gain_over_fusion"]
    for name, table in tables.items():
        t_all = _with_reference(table, reference)
        for (s, i), g in t_all.groupby(["scenario", "instance"], sort=True):
            g = g.sort_values("timestamp_s", kind="stable")
            ts = g["timestamp_s"].to_numpy(dtype=np.float64)
            lux = g["lux"].to_numpy(dtype=np.float64)
            for n, (first, before, last) in enumerate(light_changes(ts, lux)):
                window = g[(ts >= ts[first]) & (ts <= ts[first] + after_s)]
                acc = float(window["correct"].mean())
                ref = float(window["reference_correct"].mean())
                records.append({
                    "method": name, "scenario": int(s), "instance": int(i), "change": n + 1,
                    "frame": int(g["frame"].iloc[first]), "t_s": float(ts[first] - ts[0]),
                    "lux_before": float(lux[before]), "lux_after": float(lux[last]),
                    "direction": "brighter" if lux[last] > lux[before] else "darker",
                    "n_frames": int(len(window)), "frame_accuracy": acc, "fusion_frame_accuracy": ref,
                    "gain_over_fusion": acc - ref,
                })
    return pd.DataFrame.from_records(records, columns=columns)


def swing(adaptation: pd.DataFrame, method: str, scope: str = "all") -> dict | None:
    """Sensor shares in the darkest and the brightest lux bin that hold frames, for the report."""
    t = adaptation[(adaptation["method"] == method) & (adaptation["scope"] == scope) & (adaptation["n_frames"] > 0)]
    if not len(t):
        return None
    dark, bright = t.iloc[0], t.iloc[-1]
    sensors = [c[: -len("_share")] for c in t.columns if c.endswith("_share")]
    return {
        "dark_bin": [float(dark["lux_low"]), float(dark["lux_high"])],
        "bright_bin": [float(bright["lux_low"]), float(bright["lux_high"])],
        "dark": {s: float(dark[f"{s}_share"]) for s in sensors},
        "bright": {s: float(bright[f"{s}_share"]) for s in sensors},
        "dark_representativeness": {s: float(dark[f"{s}_representativeness"]) for s in sensors},
        "bright_representativeness": {s: float(bright[f"{s}_representativeness"]) for s in sensors},
        "dark_calibration": float(dark["median_calibration_factor"]),
        "bright_calibration": float(bright["median_calibration_factor"]),
    }


def transition_summary(table: pd.DataFrame) -> list[dict]:
    """Per method and direction (and both): changes, frames, pooled frame accuracy and Fusion's."""
    out = []
    for name, g in table.groupby("method", sort=False):
        for direction, part in [("all", g)] + [(d, g[g["direction"] == d]) for d in ("darker", "brighter")]:
            n = part["n_frames"].to_numpy(dtype=np.float64)
            if not len(part) or n.sum() == 0:
                continue
            acc = float((part["frame_accuracy"] * n).sum() / n.sum())
            ref = float((part["fusion_frame_accuracy"] * n).sum() / n.sum())
            out.append({"method": name, "direction": direction, "changes": int(len(part)), "frames": int(n.sum()),
                        "frame_accuracy": acc, "fusion_frame_accuracy": ref, "gain_over_fusion": acc - ref})
    return out


def sensor_rows(name: str, method, data, rows: pd.DataFrame, others: Iterable[str] = ()) -> pd.DataFrame | None:
    """``row_weights`` of ``method`` on one run (``data``, whose proposal rows are ``rows``), or
    None for a method without a ``sensor_weights`` hook. ``others`` are the adaptive methods
    already seen: two whose folder names (``method_slug``) clash are refused."""
    sw = method.sensor_weights(data)
    if sw is None:
        return None
    twin = next((other for other in others if other != name and method_slug(other) == method_slug(name)), None)
    if twin is not None:
        raise PeacError(f"methods {twin!r} and {name!r} would share the folder weights/{method_slug(name)}; rename one")
    fs = data.features
    return row_weights(rows, sw, representativeness(fs.X, fs.modalities, list(sw.sensors)))


@dataclass
class Adaptation:
    """The adaptation section as data: per adaptive method one row per test frame
    (``weights/<method>/``), ``adaptation.csv``, ``transitions.csv`` and what results.json records."""

    tables: dict[str, pd.DataFrame]
    by_light: pd.DataFrame | None
    transitions: pd.DataFrame | None
    info: dict


def run_files(name: str, table: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """``weights/``-relative file name -> per-frame table of each run of ``table``."""
    return {f"{method_slug(name)}/scenario{int(s)}_instance{int(i):02d}.csv": g.drop(columns=["scenario", "instance"])
            for (s, i), g in table.groupby(["scenario", "instance"], sort=True)}


def summarize_adaptation(tables: dict[str, pd.DataFrame], reference: pd.DataFrame | None, bins: int) -> Adaptation:
    """``tables``: per adaptive method, ``frame_weights`` of every test run; ``reference``: Fusion's
    frame decisions on the same runs (None when Fusion was not run)."""
    ref_name = REFERENCE if reference is not None else None
    if not tables:
        return Adaptation({}, None, None, {"methods": {}, "reference": ref_name})
    light = by_light(tables, reference, bins)
    changes = transitions(tables, reference)
    info = {
        "reference": ref_name,
        "change_rule": {"ratio": CHANGE_RATIO, "within_s": CHANGE_WITHIN_S, "after_s": AFTER_S},
        "methods": {name: {"slug": method_slug(name), "files": sorted(run_files(name, table)),
                           "swing": swing(light, name),
                           "swing_by_scenario": {scope: swing(light, name, scope)
                                                 for scope in sorted(set(light["scope"])) if scope != "all"}}
                    for name, table in tables.items()},
        "transitions": transition_summary(changes),
    }
    return Adaptation(tables, light, changes, info)


def write_adaptation(out: str | Path, adaptation: Adaptation) -> None:
    """``weights/<method>/``, ``adaptation.csv`` and ``transitions.csv`` into the report folder
    ``out``; the per-run weights of an earlier eval, and its tables when there is no adaptive
    method now, are removed."""
    out = Path(out)
    weights = out / WEIGHTS_DIR
    # the weights of an earlier eval must not be drawn as this one's
    for old in list(weights.glob("scenario*_instance*.csv")) + list(weights.glob("*/scenario*_instance*.csv")):
        old.unlink()
    for name, table in adaptation.tables.items():
        for fname, run in run_files(name, table).items():
            _tables.write_csv(weights / fname, run)
    if adaptation.by_light is None:
        for name in (ADAPTATION_CSV, TRANSITIONS_CSV):
            (out / name).unlink(missing_ok=True)
        return
    _tables.write_csv(out / ADAPTATION_CSV, adaptation.by_light)
    _tables.write_csv(out / TRANSITIONS_CSV, adaptation.transitions)
