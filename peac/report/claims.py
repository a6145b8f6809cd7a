"""The paper's qualitative claims (Section 5, Table 1 and Fig. 3-5), checked on a run.

Each claim is stated once here as a function of the run's per-instance frame accuracies
(``per_instance.csv``) and, for (e), of ROPA's per-frame sensor shares (``weights/``):

- (a) the color-feature rows beat the depth-feature rows in Scenarios I and II (the mean of
  the color rows against the mean of the depth rows);
- (b) the fusion rows beat every single-modality row in Scenarios I and II;
- (c) in Scenario III every fusion row falls below at least one single-modality row, while
  ROPA stays above all of those rows;
- (d) ROPA is the best row in every scenario;
- (e) ROPA's color share is higher in the brightest lux bin than in the darkest, and depth's
  the reverse, by at least ``shift``.

A claim is a list of *groups* of comparisons; a comparison is "left beats right" between two
means with their bootstrap intervals over instances (the report's intervals: the draws depend
only on the seed and the number of instances, so rows on the same instances are resampled
alike). A comparison **holds** when left's interval lies wholly above right's, **does not
hold** when it lies wholly below, and is **undecided** when the two overlap. A group of mode
``all`` holds when every comparison holds, fails when one fails, else is undecided; mode ``any``
holds when one holds, fails when every one fails, else is undecided. A claim combines its
groups as ``all``. The same claims are evaluated on the paper's Table 1 (points, no interval),
so each verdict sits beside the paper's own.

Which rows play which part comes from the ``[claims]`` table of the experiment config
(``color_rows``, ``depth_rows``, ``fusion_rows``, ``method``, ``rivals``), so a plug-in method
can be named in a claim; rows the run did not train are listed as not run and left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
import pandas as pd

from peac.config import load_config
from peac.report.metrics import bootstrap_interval
from peac.report.tables import ROMAN

HOLDS, FAILS, UNDECIDED, NOT_RUN = "holds", "does not hold", "undecided", "not run"
CLAIM_IDS = ("a", "b", "c", "d", "e")
@dataclass(frozen=True)
class Estimate:
    """A mean with its bootstrap interval (a point has lo = hi = mean)."""

    label: str
    mean: float
    lo: float
    hi: float

    @classmethod
    def point(cls, label: str, value: float) -> "Estimate":
        return cls(label, float(value), float(value), float(value))


@dataclass(frozen=True)
class Comparison:
    scope: str                      # "Scenario I", "all test frames", ...
    left: Estimate
    right: Estimate
    unit: str                       # "%" (frame accuracy) or "share"
    paper_left: float = float("nan")
    paper_right: float = float("nan")

    @property
    def verdict(self) -> str:
        return compare(self.left, self.right)

    @property
    def paper_verdict(self) -> str:
        if np.isnan(self.paper_left) or np.isnan(self.paper_right):
            return ""
        return compare(Estimate.point("", self.paper_left), Estimate.point("", self.paper_right))

    @property
    def gap(self) -> float:
        """How clearly left's interval clears right's (negative when they overlap or reverse)."""
        return self.left.lo - self.right.hi


@dataclass(frozen=True)
class Group:
    label: str
    mode: str                        # "all" or "any"
    comparisons: tuple[Comparison, ...]

    @property
    def verdict(self) -> str:
        return combine([c.verdict for c in self.comparisons], self.mode)

    @property
    def paper_verdict(self) -> str:
        v = [c.paper_verdict for c in self.comparisons]
        return combine(v, self.mode) if v and all(v) else ""


@dataclass(frozen=True)
class Claim:
    id: str
    statement: str
    groups: tuple[Group, ...]
    not_run: tuple[str, ...] = ()
    note: str = ""

    @property
    def verdict(self) -> str:
        return combine([g.verdict for g in self.groups], "all")

    @property
    def paper_verdict(self) -> str:
        v = [g.paper_verdict for g in self.groups]
        return combine(v, "all") if v and all(v) else ""


def compare(left: Estimate, right: Estimate) -> str:
    """"left beats right": holds when left's interval is wholly above right's, does not hold
    when wholly below, undecided when they overlap (or a value is missing)."""
    if any(np.isnan(v) for v in (left.lo, left.hi, right.lo, right.hi)):
        return UNDECIDED
    if left.lo > right.hi:
        return HOLDS
    if left.hi < right.lo:
        return FAILS
    return UNDECIDED


def combine(verdicts: Iterable[str], mode: str) -> str:
    v = list(verdicts)
    if not v:
        return UNDECIDED
    if mode == "all":
        return FAILS if FAILS in v else (HOLDS if all(x == HOLDS for x in v) else UNDECIDED)
    if mode == "any":
        return HOLDS if HOLDS in v else (FAILS if all(x == FAILS for x in v) else UNDECIDED)
    raise ValueError(f"mode must be 'all' or 'any', not {mode!r}")


def claim_spec(cfg_claims: dict | None) -> dict:
    """The run's [claims] table over the shipped one (a run trained before the table existed
    has none)."""
    shipped = load_config("experiment").get("claims", {})
    return {**shipped, **{k: v for k, v in (cfg_claims or {}).items() if k in shipped}}


# --- the numbers the claims rest on ---------------------------------------------------------
class Rows:
    """Per-instance frame accuracy (%) of every row, per scenario, with the report's bootstrap."""

    def __init__(self, per_instance: pd.DataFrame, samples: int, confidence: float, seed: int,
                 paper: dict | None = None, display: dict | None = None):
        t = per_instance[["method", "scenario", "instance", "frame_accuracy"]].copy()
        t["frame_accuracy"] = 100.0 * t["frame_accuracy"].astype(np.float64)
        self.wide = {int(s): g.pivot(index="instance", columns="method", values="frame_accuracy")
                     for s, g in t.groupby("scenario", sort=True)}
        self.methods = list(dict.fromkeys(t["method"]))
        self.samples, self.confidence, self.seed = samples, confidence, seed
        self.paper = paper or {}
        self.display = display or {}

    def ran(self, name: str) -> bool:
        return name in self.methods

    def name(self, name: str) -> str:
        return self.display.get(name, name)

    def estimate(self, names: list[str], scenario: int, label: str | None = None) -> Estimate:
        """The mean over instances of the mean of ``names``' accuracies, with its interval."""
        wide = self.wide.get(int(scenario))
        if wide is None or any(n not in wide.columns for n in names):
            return Estimate(label or " + ".join(names), np.nan, np.nan, np.nan)
        per = wide[names].mean(axis=1).to_numpy(dtype=np.float64)
        per = per[~np.isnan(per)]
        lo, hi = bootstrap_interval(per, self.samples, self.confidence, np.random.default_rng([self.seed, len(per)]))
        return Estimate(label or self.name(names[0]), float(per.mean()) if len(per) else np.nan, lo, hi)

    def paper_value(self, names: list[str], scenario: int, scenarios: tuple[int, ...] = (1, 2, 3)) -> float:
        k = list(scenarios).index(int(scenario)) if int(scenario) in scenarios else None
        values = [self.paper.get(n) for n in names]
        if k is None or any(v is None or len(v) <= k for v in values):
            return float("nan")
        return float(np.mean([v[k] for v in values]))

    def beats(self, left: list[str], right: list[str], scenario: int, left_label: str | None = None,
              right_label: str | None = None) -> Comparison:
        return Comparison(f"Scenario {ROMAN.get(int(scenario), scenario)}",
                          self.estimate(left, scenario, left_label), self.estimate(right, scenario, right_label), "%",
                          self.paper_value(left, scenario), self.paper_value(right, scenario))


def share_swing(frames: pd.DataFrame, sensor: str, bins: int, samples: int, confidence: float, seed: int,
                reverse: bool = False) -> tuple[Estimate, tuple[float, float], tuple[float, float]]:
    """``sensor``'s mean share in the brightest lux bin holding frames minus the darkest's
    (``reverse``: darkest minus brightest), frames pooled over every test instance, with a
    bootstrap interval over instances (the bins are those of all the frames; a resample
    that leaves a bin empty is skipped). Returns the estimate and the two bins."""
    lux = frames["lux_norm"].to_numpy(dtype=np.float64)
    ok = ~np.isnan(lux)
    f = frames[ok]
    which = np.clip(np.floor(lux[ok] * bins).astype(np.int64), 0, bins - 1)
    label = f"{sensor} share, {'darkest - brightest' if reverse else 'brightest - darkest'} lux bin"
    if not len(f):
        return Estimate(label, np.nan, np.nan, np.nan), (np.nan, np.nan), (np.nan, np.nan)
    dark, bright = int(which.min()), int(which.max())
    share = f[f"{sensor}_weight"].to_numpy(dtype=np.float64)
    code = f.groupby(["scenario", "instance"], sort=True).ngroup().to_numpy()
    n_inst = int(code.max()) + 1
    sums = np.zeros((2, n_inst))
    counts = np.zeros((2, n_inst))
    for k, b in enumerate((dark, bright)):
        at = which == b
        sums[k] = np.bincount(code[at], weights=share[at], minlength=n_inst)
        counts[k] = np.bincount(code[at], minlength=n_inst)
    sign = -1.0 if reverse else 1.0

    def diff(s, c):
        with np.errstate(invalid="ignore", divide="ignore"):
            return sign * (s[..., 1] / c[..., 1] - s[..., 0] / c[..., 0])

    point = float(diff(sums.sum(axis=1), counts.sum(axis=1)))
    rng = np.random.default_rng([seed, n_inst])
    if n_inst > 1 and samples > 0:
        draw = rng.integers(0, n_inst, size=(samples, n_inst))
        s = np.stack([sums[0][draw].sum(axis=1), sums[1][draw].sum(axis=1)], axis=-1)
        c = np.stack([counts[0][draw].sum(axis=1), counts[1][draw].sum(axis=1)], axis=-1)
        d = diff(s, c)
        d = d[np.isfinite(d)]
        tail = (1.0 - confidence) / 2.0
        lo, hi = (np.quantile(d, [tail, 1.0 - tail]) if len(d) else (np.nan, np.nan))
    else:
        lo = hi = point
    edges = np.linspace(0.0, 1.0, bins + 1)
    return (Estimate(label, point, float(lo), float(hi)), (float(edges[dark]), float(edges[dark + 1])),
            (float(edges[bright]), float(edges[bright + 1])))


# --- the claims -------------------------------------------------------------------------------
def evaluate_claims(per_instance: pd.DataFrame, method_frames: pd.DataFrame | None, spec: dict, paper: dict,
                    samples: int, confidence: float, seed: int, bins: int,
                    display: dict | None = None) -> list[Claim]:
    """Claims (a)-(e) on a run: ``per_instance`` (method, scenario, instance, frame_accuracy as a
    fraction), ``method_frames`` the per-frame sensor shares of ``spec['method']`` (scenario,
    instance, lux_norm, <sensor>_weight; None when it exposes none)."""
    rows = Rows(per_instance, samples, confidence, seed, paper, display)
    method = spec["method"]
    color = [n for n in spec["color_rows"] if rows.ran(n)]
    depth = [n for n in spec["depth_rows"] if rows.ran(n)]
    fusion = [n for n in spec["fusion_rows"] if rows.ran(n)]
    singles = color + depth
    missing = lambda names: tuple(n for n in names if not rows.ran(n))  # noqa: E731
    ab = [int(s) for s in spec["scenarios_ab"]]
    c3 = int(spec["scenario_c"])
    scen = lambda ss: " and ".join(ROMAN.get(s, str(s)) for s in ss)  # noqa: E731
    claims: list[Claim] = []

    # (a)
    groups = []
    if color and depth:
        groups.append(Group("color rows against depth rows", "all", tuple(
            rows.beats(color, depth, s, f"mean of {', '.join(color)}", f"mean of {', '.join(depth)}") for s in ab)))
    claims.append(Claim("a", f"The color-feature rows beat the depth-feature rows in Scenarios {scen(ab)} "
                             "(mean of the color rows against the mean of the depth rows).",
                        tuple(groups), missing(spec["color_rows"] + spec["depth_rows"])))

    # (b)
    groups = [Group(f"{rows.name(f)} against every single-modality row", "all",
                    tuple(rows.beats([f], [x], s) for s in ab for x in singles)) for f in fusion] if singles else []
    claims.append(Claim("b", f"The fusion rows ({', '.join(spec['fusion_rows'])}) beat every single-modality row in "
                             f"Scenarios {scen(ab)}.", tuple(groups),
                        missing(spec["fusion_rows"] + spec["color_rows"] + spec["depth_rows"])))

    # (c)
    groups = [Group(f"some single-modality row above {rows.name(f)}", "any",
                    tuple(rows.beats([x], [f], c3) for x in singles)) for f in fusion] if singles else []
    if rows.ran(method):
        groups.append(Group(f"{rows.name(method)} above every single-modality and fusion row", "all",
                            tuple(rows.beats([method], [x], c3) for x in singles + fusion)))
    claims.append(Claim("c", f"In Scenario {ROMAN.get(c3, c3)} the fusion rows fall below at least one "
                             f"single-modality row, while {method} stays above all of them.", tuple(groups),
                        missing(spec["fusion_rows"] + spec["color_rows"] + spec["depth_rows"] + [method])))

    # (d)
    named = list(spec["rivals"]) or [n for n in paper if n != method]
    rivals = [n for n in named if rows.ran(n) and n != method]
    scenarios = sorted(rows.wide)
    groups = [Group(f"{rows.name(method)} above every other row in Scenario {ROMAN.get(s, s)}", "all",
                    tuple(rows.beats([method], [x], s) for x in rivals)) for s in scenarios] if rows.ran(method) else []
    claims.append(Claim("d", f"{method} is the best row in every scenario (against "
                             f"{'the rows with a figure in the paper' if not spec['rivals'] else ', '.join(named)}).",
                        tuple(groups), missing(named + [method])))

    # (e)
    shift = float(spec["shift"])
    groups, bins_note = [], ""
    if method_frames is not None and len(method_frames):
        comps = []
        for sensor, reverse in (("color", False), ("depth", True)):
            if f"{sensor}_weight" not in method_frames.columns:
                continue
            est, dark, bright = share_swing(method_frames, sensor, bins, samples, confidence, seed, reverse)
            comps.append(Comparison("all test frames", est, Estimate.point("", shift), "share"))   # "" = a threshold
            bins_note = f"darkest bin holding frames: lux {dark[0]:g}-{dark[1]:g}; brightest: lux {bright[0]:g}-{bright[1]:g}"
        groups.append(Group(f"{rows.name(method)}'s sensor shares across light", "all", tuple(comps)))
    claims.append(Claim("e", f"{method}'s color weight share is higher in the brightest lux bin than in the darkest, "
                             f"and depth's the reverse (Fig. 3-5), by at least {shift:g}.", tuple(groups),
                        () if method_frames is not None else (method,), bins_note))
    return claims


# --- claims.csv and results.json ----------------------------------------------------------------
CSV_COLUMNS = ["claim", "claim_verdict", "paper_verdict", "group", "group_mode", "group_verdict", "scope", "unit",
               "left", "left_mean", "left_ci_low", "left_ci_high", "right", "right_mean", "right_ci_low",
               "right_ci_high", "verdict", "paper_left", "paper_right", "comparison_paper_verdict"]


def claims_table(claims: list[Claim]) -> pd.DataFrame:
    """claims.csv: one row per comparison, with its group's and its claim's verdicts; a claim
    with no comparison (its rows were not run) gets one row with the verdict alone."""
    records = []
    for c in claims:
        base = {"claim": c.id, "claim_verdict": c.verdict, "paper_verdict": c.paper_verdict}
        if not any(g.comparisons for g in c.groups):
            records.append(base)
        for g in c.groups:
            for k in g.comparisons:
                records.append({**base, "group": g.label, "group_mode": g.mode, "group_verdict": g.verdict,
                                "scope": k.scope, "unit": k.unit,
                                "left": k.left.label, "left_mean": k.left.mean, "left_ci_low": k.left.lo,
                                "left_ci_high": k.left.hi, "right": k.right.label or "threshold", "right_mean": k.right.mean,
                                "right_ci_low": k.right.lo, "right_ci_high": k.right.hi, "verdict": k.verdict,
                                "paper_left": k.paper_left, "paper_right": k.paper_right,
                                "comparison_paper_verdict": k.paper_verdict})
    return pd.DataFrame.from_records(records, columns=CSV_COLUMNS)


def _estimate(e: Estimate) -> dict:
    return {"label": e.label, "mean": e.mean, "ci_low": e.lo, "ci_high": e.hi}


def claims_info(claims: list[Claim]) -> list[dict]:
    """What results.json records (and report.md renders): per claim its statement, verdict, the
    paper's verdict, rows not run, and per group its verdict and comparisons."""
    return [{
        "id": c.id, "statement": c.statement, "verdict": c.verdict, "paper_verdict": c.paper_verdict,
        "not_run": list(c.not_run), "note": c.note,
        "groups": [{"label": g.label, "mode": g.mode, "verdict": g.verdict, "comparisons": [
            {"scope": k.scope, "unit": k.unit, "left": _estimate(k.left), "right": _estimate(k.right),
             "verdict": k.verdict, "gap": k.gap, "paper_left": k.paper_left, "paper_right": k.paper_right}
            for k in g.comparisons]} for g in c.groups],
    } for c in claims]
