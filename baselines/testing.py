"""Running the method contract (``peac.baselines.contract``) on a method, and data to run it on.

- ``check_method(cls, train, test, params, folder)`` runs every check and raises one
  ``AssertionError`` listing every failing check, not just the first;
- ``parametrize_with_checks(cases)`` makes one pytest test per (method, check);
- ``check_registered(cls, params)`` is ``peac methods --check NAME``;
- ``feature_data`` makes proposal rows in the cache's layout, for methods that consume
  ``"features"`` (``feature_split``: a train and a test set of them); a method that reads
  crops or frames needs ``MethodData`` with a dataset root and index. docs/adding-a-method.md
  shows both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from peac.baselines.base import Method, MethodData
from peac.baselines.contract import MethodCase, method_checks
from peac.cache import FeatureSet
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError
from peac.features import MODALITIES, MODALITY_NAMES

#: the sensor of each modality of the descriptor table (a made-up modality is a color one)
SENSOR_OF = dict(MODALITIES)


def feature_data(n_frames: int = 40, proposals: int = 4, width: int = 6, seed: int = 0,
                 config_hash: str = "c0ffee00c0ffee00", modalities=MODALITY_NAMES) -> MethodData:
    """Proposal rows of ``n_frames`` frames, every block of ``modalities`` ``width`` wide, in the
    cache's layout (keys, labels, lux, context columns), the person rows shifted along one
    direction so there is something to learn. For methods that consume ``"features"``."""
    rng = np.random.default_rng(seed)
    n = n_frames * proposals
    frame = np.repeat(np.arange(n_frames), proposals)
    proposal = np.tile(np.arange(proposals), n_frames)
    has_person = (frame % 4 != 3)
    label = (has_person & (proposal == 0)).astype(np.int64)
    lux_norm = np.repeat(rng.uniform(0, 1, n_frames), proposals)
    keys = pd.DataFrame({
        "scenario": 1, "instance": 1 + frame % 2, "frame": frame, "proposal": proposal,
        "timestamp_s": frame / 30.0, "x": rng.uniform(0, 40, n), "y": rng.uniform(0, 20, n),
        "w": rng.uniform(8, 20, n), "h": rng.uniform(16, 30, n),
        "iou": np.where(label == 1, 0.8, 0.1), "label": label, "has_person": has_person,
        "lux": 10 ** (lux_norm * 4.6 - 1), "lux_norm": lux_norm,
        **{c: rng.uniform(0, 1, n).astype(np.float32) for c in CONTEXT_COLUMNS},
    })
    layout = [(m, SENSOR_OF.get(m, "color"), width) for m in modalities]
    d = width * len(layout)
    direction = np.random.default_rng(7).normal(0, 1.5, d)
    X = (rng.normal(size=(n, d)) + label[:, None] * direction).astype(np.float32)
    features = FeatureSet(X=X, y=label, E=lux_norm[:, None].astype(np.float64), keys=keys,
                          modalities=layout, config_hash=config_hash, meta={"dataset_source": "synthetic", "dataset_root": ""})
    return MethodData(features)


def feature_split() -> tuple[MethodData, MethodData]:
    """A train and a test set of ``feature_data`` (seeds 0 and 1)."""
    return feature_data(seed=0), feature_data(seed=1)


def _case(cls: type[Method], params=None, train: MethodData | None = None, test: MethodData | None = None,
          folder=None, expected_failed_checks=None) -> MethodCase:
    """``MethodCase`` with ``feature_split`` for a method that consumes features and is given no data."""
    name = getattr(cls, "name", getattr(cls, "__qualname__", repr(cls)))
    if train is None or test is None:
        if getattr(cls, "consumes", None) != "features":
            raise TypeError(f"check_method({name}): a method that consumes {getattr(cls, 'consumes', None)!r} needs train "
                            "and test MethodData with the dataset root and index")
        train_test = feature_split
    else:
        train_test = (train, test)
    return MethodCase(cls, params, data=train_test, folder=folder, expected_failed_checks=expected_failed_checks)


# --- running them ----------------------------------------------------------------------------
@dataclass(frozen=True)
class CheckResult:
    check: str
    status: str  # "passed", "failed", "expected failure", "unexpected pass"
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status in ("passed", "expected failure")


def run_checks(case: MethodCase) -> list[CheckResult]:
    """Every check of ``case``, each reported whatever the others did."""
    results = []
    for check in method_checks(case.cls):
        reason = case.expected_failures.get(check.name)
        try:
            check.run(case)
        except AssertionError as exc:
            results.append(CheckResult(check.name, "expected failure", f"{exc} (expected: {reason})") if reason
                           else CheckResult(check.name, "failed", str(exc)))
        except Exception as exc:  # a crash is a failure of that check, never expected
            results.append(CheckResult(check.name, "failed", f"{type(exc).__name__}: {exc}"))
        else:
            results.append(CheckResult(check.name, "unexpected pass", f"declared an expected failure ({reason}), but passes")
                           if reason else CheckResult(check.name, "passed"))
    return results


def check_method(cls: type[Method], train: MethodData | None = None, test: MethodData | None = None,
                 params: dict[str, Any] | None = None, folder: str | Path | None = None,
                 expected_failed_checks: dict[str, str] | None = None) -> list[CheckResult]:
    """Run every check of the method contract on ``cls``; one ``AssertionError`` lists every failing check.

    ``train``/``test`` default to ``feature_data`` (two seeds) for methods that consume features;
    ``params`` override ``cls.defaults``; ``folder`` (default: a temporary one) receives the saved
    models; ``expected_failed_checks`` adds to ``cls.expected_failed_checks``. Returns each check's result.
    """
    case = _case(cls, params, train, test, folder, expected_failed_checks)
    try:
        reason = case.unavailable()
        if reason:
            raise RuntimeError(f"check_method({case.name}): not available ({reason})")
        results = run_checks(case)
    finally:
        case.release()
    bad = [r for r in results if not r.ok]
    if bad:
        lines = "".join(f"\n  {r.check}: {r.message}" for r in bad)
        raise AssertionError(f"check_method({case.name}): {len(bad)} of {len(results)} checks fail:{lines}")
    return results


def check_registered(cls: type[Method], params: dict[str, Any] | None = None) -> list[CheckResult]:
    """``peac methods --check NAME``: every check of a method that consumes features, on ``feature_data``.

    A method that reads crops or frames, or cannot run, is a PeacError saying so (it needs a
    dataset root: ``peac.baselines.contract.MethodCase(cls, data=...)`` under pytest).
    """
    name = getattr(cls, "name", cls.__qualname__)
    if cls.consumes != "features":
        raise PeacError(f"{name} consumes {cls.consumes}: check it on a dataset root with "
                        "peac.baselines.contract.MethodCase(cls, data=(train, test)) (docs/adding-a-method.md)")
    case = _case(cls, params)
    try:
        reason = case.unavailable()
        if reason:
            raise PeacError(f"{name} is not available: {reason}")
        return run_checks(case)
    finally:
        case.release()


def parametrize_with_checks(cases: Iterable[MethodCase | type[Method]], marks: dict[str, Any] | None = None):
    """A pytest decorator: one test per (case, check), with the id ``NAME-check_name``.

    The test takes ``case`` and ``check`` and calls ``check(case)``. A class that consumes
    features stands for ``MethodCase(cls, data=feature_split)``. An expected failure is marked
    ``xfail`` with its reason (strict: a pass fails); ``marks`` adds marks to every check of a
    method, by its name (e.g. ``slow``).
    """
    import pytest  # a test-time dependency, needed only here

    params = []
    for case in cases:
        case = case if isinstance(case, MethodCase) else _case(case)
        extra = (marks or {}).get(case.name, ())
        extra = list(extra) if isinstance(extra, (list, tuple)) else [extra]
        for check in method_checks(case.cls):
            case.pending.add(check.name)
            reason = case.expected_failures.get(check.name)
            xfail = [pytest.mark.xfail(reason=reason, raises=AssertionError, strict=True)] if reason else []
            params.append(pytest.param(case, check, id=f"{case.name}-{check.name}", marks=extra + xfail))
    return pytest.mark.parametrize(("case", "check"), params)


__all__ = ["CheckResult", "check_method", "check_registered", "feature_data", "feature_split", "parametrize_with_checks",
           "run_checks"]
