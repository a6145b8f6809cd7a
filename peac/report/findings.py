"""What a run shows beyond Table 1: whether it reproduces the paper's claims (``claims``) and how
much adaptation could gain on its data (``headroom``), computed once in ``summarize`` and
written beside the report's other files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from peac.report.claims import Claim, claim_spec, claims_info, claims_table, evaluate_claims
from peac.report.headroom import PART_COLUMNS, Headroom, summarize_headroom, write_headroom
from peac.report.names import CLAIMS_CSV
from peac.report.tables import write_csv


@dataclass
class Findings:
    claims: list[Claim]
    headroom: Headroom | None
    info: dict                       # results.json's "claims" and "headroom"


def summarize_findings(rows: pd.DataFrame, scores: pd.DataFrame, sensor_parts: dict[str, pd.DataFrame],
                       train_parts: dict[str, pd.DataFrame], per_instance: pd.DataFrame,
                       frame_weights: dict[str, pd.DataFrame], cfg: dict, display_names: dict[str, str],
                       iou_threshold: float, bins: int, samples: int, confidence: float, seed: int) -> Findings:
    """``rows``/``scores``: the test proposal rows and each method's scores; ``sensor_parts`` and
    ``train_parts``: the split methods' parts on them and on the training frames;
    ``frame_weights``: the adaptive methods' per-frame sensor shares (``adaptation.frame_weights``);
    ``cfg``: the run's config (``[claims]``, ``[paper.table1]``)."""
    spec = claim_spec(cfg.get("claims"))
    paper = cfg.get("paper", {}).get("table1", {})
    claims = evaluate_claims(per_instance, frame_weights.get(spec["method"]), spec, paper, samples, confidence, seed,
                             bins, display_names)
    train = {name: (t, t["score"].to_numpy(dtype=np.float64), t[PART_COLUMNS + ["depth_valid"]])
             for name, t in train_parts.items()}
    headroom = summarize_headroom(rows, {name: scores[name].to_numpy() for name in sensor_parts}, sensor_parts, train,
                                  iou_threshold, bins, samples, confidence, seed)
    info = {"claims": claims_info(claims), "headroom": headroom.info if headroom is not None else None}
    return Findings(claims, headroom, info)


def write_findings(out: str | Path, findings: Findings | None) -> None:
    """claims.csv and the headroom CSVs into the report folder ``out``."""
    out = Path(out)
    if findings is None:
        (out / CLAIMS_CSV).unlink(missing_ok=True)
        write_headroom(out, None)
        return
    write_csv(out / CLAIMS_CSV, claims_table(findings.claims))
    write_headroom(out, findings.headroom)
