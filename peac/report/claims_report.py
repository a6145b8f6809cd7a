"""The report.md section "Does this run reproduce the paper?", rendered from results.json."""

from __future__ import annotations

from peac.report.claims import FAILS, HOLDS
from peac.report.names import CLAIMS_CSV

SHOWN_PER_GROUP = 3


def _f(x) -> float:
    """results.json writes a missing number as null."""
    return float("nan") if x is None else float(x)


def _value(e: dict, unit: str) -> str:
    spec = ".2f" if unit == "%" else ".4f"
    mean, lo, hi = _f(e["mean"]), _f(e["ci_low"]), _f(e["ci_high"])
    if mean != mean:
        return f"{e['label']} -"
    if not e["label"]:                       # a threshold
        return f"{mean:g}"
    interval = "" if lo == hi == mean or lo != lo else f" [{format(lo, spec)}, {format(hi, spec)}]"
    return f"{e['label']} {format(mean, spec)}{interval}"


def _distance(k: dict) -> float:
    """How near a comparison is to another verdict (the nearest first)."""
    left, right = k["left"], k["right"]
    if k["verdict"] == HOLDS:
        return _f(left["ci_low"]) - _f(right["ci_high"])
    if k["verdict"] == FAILS:
        return _f(right["ci_low"]) - _f(left["ci_high"])
    d = abs(_f(left["mean"]) - _f(right["mean"]))
    return d if d == d else float("inf")


def _relation(k: dict) -> str:
    return {HOLDS: "above", FAILS: "below"}.get(k["verdict"], "overlapping")


def claims_lines(results: dict) -> list[str]:
    claims = results.get("claims")
    if not claims:
        return []
    lines = ["## Does this run reproduce the paper?", "",
             "Each qualitative claim of the paper's Section 5 (Table 1, Fig. 3-5), checked on this run "
             "(`peac/report/claims.py`). A comparison \"A beats B\" **holds** when A's 95% bootstrap interval over "
             "instances lies wholly above B's, **does not hold** when it lies wholly below, and is **undecided** when "
             "the intervals overlap; a claim holds when all its parts hold. The last column applies the same test to "
             f"the paper's own Table 1 (points). Every comparison: `{CLAIMS_CSV}`.", "",
             "| Claim | This run | Paper's Table 1 |", "| --- | --- | --- |"]
    for c in claims:
        lines.append(f"| ({c['id']}) {c['statement']} | **{c['verdict']}** | {c['paper_verdict'] or '-'} |")
    lines.append("")
    for c in claims:
        head = f"**({c['id']}) {c['verdict']}.**"
        extra = []
        if c.get("not_run"):
            extra.append(f"not run, left out: {', '.join(c['not_run'])}")
        if c.get("note"):
            extra.append(c["note"])
        lines.append(f"- {head}" + (f" ({'; '.join(extra)})" if extra else ""))
        for g in c["groups"]:
            comps = [k for k in g["comparisons"] if k["verdict"] == g["verdict"]] or list(g["comparisons"])
            comps = sorted(comps, key=_distance)
            shown = "; ".join(f"{k['scope']}: {_value(k['left'], k['unit'])} {_relation(k)} "
                              f"{_value(k['right'], k['unit'])}" for k in comps[:SHOWN_PER_GROUP])
            more = len(g["comparisons"]) - min(len(comps), SHOWN_PER_GROUP)
            tail = f" ({more} more in `{CLAIMS_CSV}`)" if more > 0 else ""
            need = f"all {len(g['comparisons'])}" if g["mode"] == "all" else f"one of {len(g['comparisons'])}"
            lines.append(f"  - {g['label']} ({need} must hold): {g['verdict']}. {shown}{tail}.")
    lines.append("")
    return lines
