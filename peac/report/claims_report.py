"""The report.md section "Does this run reproduce the paper?", rendered from results.json."""

from __future__ import annotations

from peac.report.claims import FAILS, HOLDS
from peac.report.names import CLAIMS_CSV

SHOWN_PER_GROUP = 3


def _value(e: dict, unit: str) -> str:
    spec = ".2f" if unit == "%" else ".3f"
    if e["mean"] is None or e["mean"] != e["mean"]:
        return f"{e['label']} -"
    same = e["ci_low"] == e["ci_high"] == e["mean"]
    interval = "" if same else f" [{format(e['ci_low'], spec)}, {format(e['ci_high'], spec)}]"
    return f"{e['label']} {format(e['mean'], spec)}{interval}"


def _distance(k: dict) -> float:
    """How near a comparison is to another verdict (the nearest first)."""
    left, right = k["left"], k["right"]
    if k["verdict"] == HOLDS:
        return left["ci_low"] - right["ci_high"]
    if k["verdict"] == FAILS:
        return right["ci_low"] - left["ci_high"]
    return abs(left["mean"] - right["mean"]) if left["mean"] == left["mean"] else 0.0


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
            tail = f" ({more} more comparisons in `{CLAIMS_CSV}`)" if more > 0 else ""
            lines.append(f"  - {g['label']} ({'every' if g['mode'] == 'all' else 'one'} of "
                         f"{len(g['comparisons'])} must hold): {g['verdict']}. {shown}{tail}.")
    lines.append("")
    return lines
