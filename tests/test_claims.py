"""The paper's claims (a)-(e) on hand-made per-instance tables where each holds, fails or is
undecided, the verdict rules, the paper's own Table 1 against its claims, and the config check."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from peac.config import load_config
from peac.errors import PeacError
from peac.experiment.protocol import load_experiment_config
from peac.jsonable import jsonable
from peac.report.claims import (FAILS, HOLDS, UNDECIDED, Estimate, claim_spec, claims_info, claims_table, combine,
                                compare, evaluate_claims)
from peac.report.claims_report import claims_lines

SPEC = {"color_rows": ["HOG", "LBP", "GIST"], "depth_rows": ["HOG-D", "LBP-D", "GIST-D"], "fusion_rows": ["SRAL", "mCNN"],
        "method": "ROPA", "rivals": [], "shift": 0.2, "scenarios_ab": [1, 2], "scenario_c": 3}
PAPER = load_config("experiment")["paper"]["table1"]
ROWS = ["ROPA", "HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D", "SRAL", "mCNN", "YOLO"]


def per_instance(levels: dict[str, tuple[float, float, float]], noise: float = 0.005, n: int = 4) -> pd.DataFrame:
    """Every row's frame accuracy per scenario (``levels[method]`` for I, II, III), instances
    spread by +-``noise`` around it in a fixed pattern."""
    wiggle = np.linspace(-noise, noise, n)
    return pd.DataFrame([{"method": m, "scenario": s + 1, "instance": i, "frame_accuracy": lv[s] + wiggle[i]}
                         for m, lv in levels.items() for s in range(3) for i in range(n)])


# the shape of the paper's Table 1 (fractions)
PAPER_LIKE = {"ROPA": (0.97, 0.90, 0.79), "HOG": (0.89, 0.79, 0.28), "LBP": (0.81, 0.72, 0.45),
              "GIST": (0.80, 0.71, 0.55), "HOG-D": (0.70, 0.65, 0.47), "LBP-D": (0.61, 0.70, 0.47),
              "GIST-D": (0.68, 0.49, 0.51), "YOLO": (0.88, 0.78, 0.47), "SRAL": (0.92, 0.85, 0.51),
              "mCNN": (0.91, 0.87, 0.49)}


def frames(dark: float, bright: float, spread: float = 0.0, n: int = 4) -> pd.DataFrame:
    """ROPA's per-frame shares: color ``dark`` at lux 0.05, ``bright`` at lux 0.95, per instance
    shifted by up to +-``spread``."""
    recs = []
    for i, d in enumerate(np.linspace(-spread, spread, n)):
        for f, (lux, color) in enumerate([(0.05, dark), (0.5, (dark + bright) / 2), (0.95, bright + d)] * 3):
            recs.append({"scenario": 1 + i % 3, "instance": i, "frame": f, "lux_norm": lux,
                         "color_weight": color, "depth_weight": 1 - color})
    return pd.DataFrame(recs)


def run(levels, weights=None, noise=0.005, spec=SPEC):
    claims = evaluate_claims(per_instance(levels, noise), weights, spec, PAPER, 500, 0.95, 0, 10)
    return {c.id: c for c in claims}


def test_verdict_rules():
    a, b = Estimate("a", 2, 1.5, 2.5), Estimate("b", 1, 0.5, 1.4)
    assert compare(a, b) == HOLDS and compare(b, a) == FAILS
    assert compare(a, Estimate("c", 1.5, 1.0, 1.5)) == UNDECIDED        # touching intervals overlap
    assert compare(a, Estimate("nan", np.nan, np.nan, np.nan)) == UNDECIDED
    assert combine([HOLDS, HOLDS], "all") == HOLDS and combine([HOLDS, UNDECIDED], "all") == UNDECIDED
    assert combine([HOLDS, FAILS, UNDECIDED], "all") == FAILS
    assert combine([FAILS, HOLDS], "any") == HOLDS and combine([FAILS, UNDECIDED], "any") == UNDECIDED
    assert combine([FAILS, FAILS], "any") == FAILS and combine([], "all") == UNDECIDED


def test_every_claim_holds_on_a_run_shaped_like_the_paper():
    claims = run(PAPER_LIKE, frames(0.3, 0.7))
    assert {k: c.verdict for k, c in claims.items()} == dict.fromkeys("abcde", HOLDS)
    a = claims["a"].groups[0].comparisons[0]
    assert a.left.mean == pytest.approx(100 * (0.89 + 0.81 + 0.80) / 3) and a.left.lo < a.left.mean < a.left.hi
    assert a.paper_left == pytest.approx((89.22 + 81.40 + 79.53) / 3)
    # (d) compares ROPA with every row that has a paper figure, in every scenario
    assert [len(g.comparisons) for g in claims["d"].groups] == [9, 9, 9]
    e = claims["e"].groups[0].comparisons
    assert [k.left.mean for k in e] == pytest.approx([0.4, 0.4]) and e[0].right.mean == 0.2


def test_the_papers_own_table_satisfies_its_claims():
    claims = run(PAPER_LIKE, frames(0.3, 0.7))
    assert [c.paper_verdict for k, c in sorted(claims.items()) if k != "e"] == [HOLDS] * 4
    assert claims["e"].paper_verdict == ""          # Fig. 3-5 print no numbers


def test_each_claim_fails_where_the_table_says_otherwise():
    levels = dict(PAPER_LIKE)
    levels.update({"HOG-D": (0.95, 0.95, 0.47), "LBP-D": (0.95, 0.95, 0.47), "GIST-D": (0.95, 0.95, 0.51)})   # (a), (b)
    levels["mCNN"] = (0.91, 0.87, 0.10)              # (c): mCNN below every single row: fine; SRAL above every one:
    levels["SRAL"] = (0.92, 0.85, 0.70)
    levels["ROPA"] = (0.97, 0.90, 0.60)              # (d): SRAL above ROPA in III; (c): ROPA below SRAL
    claims = run(levels, frames(0.45, 0.55))         # (e): a swing of 0.1 < 0.2
    assert {k: c.verdict for k, c in claims.items()} == dict.fromkeys("abcde", FAILS)
    c = claims["c"]
    assert [g.verdict for g in c.groups] == [FAILS, HOLDS, FAILS]   # SRAL above every single row; mCNN below some


def test_each_claim_is_undecided_where_the_intervals_overlap():
    levels = {m: tuple(0.8 for _ in range(3)) for m in PAPER_LIKE}   # every row equal, instances spread +-5 points
    claims = run(levels, frames(0.3, 0.5, spread=0.1), noise=0.05)   # (e): swing 0.2, +-0.1 over instances
    assert {k: c.verdict for k, c in claims.items()} == dict.fromkeys("abcde", UNDECIDED)


def test_rows_not_run_are_left_out_and_named_and_a_plugin_can_take_a_part():
    levels = {k: v for k, v in PAPER_LIKE.items() if k != "mCNN"}
    levels["Mine"] = (0.99, 0.99, 0.99)
    spec = dict(SPEC, method="Mine", rivals=["ROPA", "SRAL"])
    claims = run(levels, None, spec=spec)
    assert claims["b"].not_run == ("mCNN",) and len(claims["b"].groups) == 1       # SRAL alone
    assert claims["d"].verdict == HOLDS and claims["d"].statement.startswith("Mine is the best row")
    assert [k.right.label for k in claims["d"].groups[0].comparisons] == ["ROPA", "SRAL"]
    assert claims["e"].verdict == UNDECIDED and claims["e"].not_run == ("Mine",)   # no sensor shares


def test_csv_and_report_lines_carry_the_numbers_and_the_verdicts():
    claims = list(run(PAPER_LIKE, frames(0.3, 0.7)).values())
    table = claims_table(claims)
    assert set(table["claim"]) == set("abcde") and (table["claim_verdict"] == HOLDS).all()
    row = table[(table["claim"] == "a") & (table["scope"] == "Scenario II")].iloc[0]
    assert row["left"] == "mean of HOG, LBP, GIST" and row["verdict"] == HOLDS and row["unit"] == "%"
    lines = "\n".join(claims_lines({"claims": claims_info(claims)}))
    assert "## Does this run reproduce the paper?" in lines and "| (a) The color-feature rows" in lines
    assert "Scenario I: mean of HOG, LBP, GIST 83." in lines and "above mean of HOG-D, LBP-D, GIST-D" in lines


def test_shipped_spec_and_config_check(tmp_path):
    assert claim_spec(None) == SPEC
    assert claim_spec({"method": "ROPA (CV)"})["method"] == "ROPA (CV)"
    with pytest.raises(PeacError, match=r"claims.fusion_rows: no method named Nope"):
        load_experiment_config(overrides=['claims.fusion_rows=["SRAL", "Nope"]'])
    with pytest.raises(PeacError, match=r"claims.shift must be a number in \[0, 1\]"):
        load_experiment_config(overrides=["claims.shift=2"])
    assert load_experiment_config(overrides=['claims.method="Fusion"'])["claims"]["method"] == "Fusion"


def test_report_lines_read_the_claims_back_from_results_json():
    """Missing numbers (a row not run, no sensor shares) are null in results.json; the section still renders."""
    levels = {k: v for k, v in PAPER_LIKE.items() if k not in ("HOG-D", "LBP-D", "GIST-D")}
    info = json.loads(json.dumps(jsonable(claims_info(list(run(levels, None).values())), digits=10)))
    text = "\n".join(claims_lines({"claims": info}))
    assert "| (a) The color-feature rows" in text and "**(a) undecided.** (not run, left out: HOG-D, LBP-D, GIST-D)" in text
    assert "**(e) undecided.** (not run, left out: ROPA)" in text
