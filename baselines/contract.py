"""The method contract: one named check per rule, and the case the checks look at.

Built as scikit-learn's ``estimator_checks``: each rule is a ``MethodCheck``, a function of a
``MethodCase`` (a method class with its parameters and data) that raises an ``AssertionError``
saying what is broken; ``method_checks(cls)`` yields those that apply to a class (``CHECKS``,
in order). The checks of one case share what they look at (the two fits, the saved folders,
the loaded model), computed once on first use, so all of them together cost two fits.

The rules (docs/adding-a-method.md): parameters (``defaults`` pass ``check_params``,
``cls(**params).params`` holds them, ``get_params``/``set_params`` round-trip); nothing learned
before ``fit`` and ``score`` refusing; ``fit`` returns ``self`` and adds only learned (``_``
suffix) or private attributes; the data given is not modified; ``score`` is one finite float64
per row; two fits give the same scores and the same saved files; save/load keeps scores,
params and learned attributes; a foreign feature config is refused (methods that learn from
the cache); ``modality_weights``, ``sensor_weights`` and ``sensor_parts`` are consistent.

A method declares the checks it is known to fail, each with its reason, in
``expected_failed_checks`` (``peac.baselines.base.Method``). ``peac.baselines.testing`` runs
the checks: all at once (``check_method``) or one pytest test each (``parametrize_with_checks``).
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import unittest
import weakref
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pandas as pd

from peac.baselines.base import Method, MethodData
from peac.baselines.registry import load_method
from peac.cache import FeatureSet
from peac.errors import PeacError

#: attributes the base class sets in ``__init__`` (bookkeeping, not learned from data)
BASE_ATTRIBUTES = frozenset({"params", "config_hash_", "modalities_", "log_", "fitted_"})
FOREIGN_HASH = "0000foreign0000"


# --- the case under check -------------------------------------------------------------------
@dataclass(frozen=True)
class FitRecord:
    """What ``fit`` did to a fresh instance: the instance, what it returned, its attributes before."""

    method: Method
    returned: Any
    before: frozenset[str]
    digests: tuple[str, str]  # of the train and test data, taken before the fit


class MethodCase:
    """A method class with its parameters and data, as the checks see it.

    ``params``: overrides of ``cls.defaults``, or a function of the case's scratch folder that
    returns them (a parameter that is a file the test writes, such as weights). ``data``:
    ``(train, test)`` ``MethodData``, or a function returning them, called once on first use
    (``peac.baselines.testing.feature_split`` for methods that consume features; a dataset root
    and index for those that read crops or frames). ``folder``: where the saved models go
    (default: the scratch folder, removed by ``release``). ``expected_failed_checks`` adds to
    the class's own ``expected_failed_checks``.

    What the checks look at (the data, the fits, the saved folders, the loaded model) is
    computed on first use and kept, an exception included, so every check of the case sees
    one fit and a broken ``fit`` is reported by each check that needs it.
    """

    def __init__(self, cls: type[Method], params: dict | Callable[[Path], dict] | None = None, *,
                 data: tuple[MethodData, MethodData] | Callable[[], tuple[MethodData, MethodData]],
                 folder: str | Path | None = None, expected_failed_checks: dict[str, str] | None = None):
        if not (isinstance(cls, type) and issubclass(cls, Method)):
            raise TypeError(f"{cls!r} is not a peac.baselines.base.Method subclass")
        self.cls = cls
        self.name: str = getattr(cls, "name", cls.__qualname__)
        self._params, self._data, self._folder = params, data, folder
        self.expected_failures: dict[str, str] = {**cls.expected_failed_checks, **(expected_failed_checks or {})}
        names = [check.name for check in method_checks(cls)]
        unknown = sorted(set(self.expected_failures) - set(names))
        if unknown:
            raise ValueError(f"{self.name}: expected failures name checks that do not apply to it: {', '.join(unknown)} "
                             f"(its checks: {', '.join(names)})")
        self.pending: set[str] = set()  # checks still to run (parametrize_with_checks); the last one releases
        self._memo: dict[str, tuple[bool, Any]] = {}
        self._scratch: tuple[Path, weakref.finalize] | None = None

    def __repr__(self) -> str:
        return f"MethodCase({self.name})"

    def _once(self, key: str, compute: Callable[[], Any]) -> Any:
        if key not in self._memo:
            try:
                self._memo[key] = (True, compute())
            except Exception as exc:  # kept: every check that needs it reports the same failure
                self._memo[key] = (False, exc)
        ok, value = self._memo[key]
        if not ok:
            raise value
        return value

    @property
    def scratch(self) -> Path:
        """A temporary folder of the case's own, removed by ``release`` (or when the case goes)."""
        if self._scratch is None:
            path = Path(tempfile.mkdtemp(prefix="peac-check-"))
            self._scratch = (path, weakref.finalize(self, shutil.rmtree, path, True))
        return self._scratch[0]

    @property
    def params(self) -> dict[str, Any]:
        given = self._params
        return self._once("params", lambda: dict((given(self.scratch) if callable(given) else given) or {}))

    def unavailable(self) -> str | None:
        """Why the method cannot run with these parameters (a missing extra, weights), or None."""
        return self.cls.availability({**self.cls.defaults, **self.params})

    def _split(self) -> tuple[MethodData, MethodData]:
        def make():
            train, test = self._data() if callable(self._data) else self._data
            return train, test
        return self._once("data", make)

    @property
    def train(self) -> MethodData:
        return self._split()[0]

    @property
    def test(self) -> MethodData:
        return self._split()[1]

    def new(self) -> Method:
        """A fresh, unfitted instance."""
        return self.cls(**self.params)

    @property
    def fitted(self) -> FitRecord:
        def make():
            method = self.new()
            before = frozenset(vars(method))
            digests = data_digest(self.train), data_digest(self.test)
            return FitRecord(method, method.fit(self.train), before, digests)
        return self._once("fit", make)

    @property
    def method(self) -> Method:
        """The fitted instance."""
        return self.fitted.method

    @property
    def scores(self) -> np.ndarray:
        return self._once("scores", lambda: self.method.score(self.test))

    @property
    def again(self) -> Method:
        """A second instance fitted on the same data."""
        return self._once("again", lambda: self.new().fit(self.train))

    @property
    def saved(self) -> tuple[Path, Path]:
        """The fitted instance saved, and the second one beside it."""
        def make():
            folder = Path(self._folder) if self._folder is not None else self.scratch / "models"
            self.method.save(folder / "a")
            self.again.save(folder / "b")
            return folder / "a", folder / "b"
        return self._once("saved", make)

    @property
    def loaded(self) -> Method:
        """The saved model, loaded by ``load_method`` as eval loads it."""
        expected = None if self.cls.pretrained else self.train.features.config_hash
        return self._once("loaded", lambda: load_method(self.saved[0], expected_hash=expected))

    def done(self, check: str) -> None:
        if check in self.pending:
            self.pending.discard(check)
            if not self.pending:
                self.release()

    def release(self) -> None:
        """Forget the fits and remove the scratch folder (recomputed if a check runs again)."""
        self._memo.clear()
        if self._scratch is not None:
            self._scratch[1]()
            self._scratch = None


# --- the checks --------------------------------------------------------------------------------
@dataclass(frozen=True)
class MethodCheck:
    """One named rule of the contract; ``check(case)`` runs it (a skip when the method cannot run)."""

    name: str
    run: Callable[[MethodCase], None]
    applies: Callable[[type[Method]], bool]

    @property
    def rule(self) -> str:
        return " ".join((self.run.__doc__ or "").split())

    def __call__(self, case: MethodCase) -> None:
        try:
            reason = case.unavailable()
            if reason:
                raise unittest.SkipTest(f"{case.name}: not available ({reason})")
            self.run(case)
        finally:
            case.done(self.name)

    def __repr__(self) -> str:
        return self.name


#: every check, in the order they run
CHECKS: list[MethodCheck] = []


def _rule(applies: Callable[[type[Method]], bool] = lambda cls: True):
    def add(fn: Callable[[MethodCase], None]):
        CHECKS.append(MethodCheck(fn.__name__, fn, applies))
        return fn
    return add


def method_checks(cls: type[Method]) -> Iterator[MethodCheck]:
    """The checks that apply to ``cls``, in order."""
    return (check for check in CHECKS if check.applies(cls))


def _expect(ok: bool, what: str) -> None:
    if not ok:
        raise AssertionError(what)


def _is_learned(attribute: str) -> bool:
    return attribute.endswith("_") and not attribute.startswith("_") and attribute not in BASE_ATTRIBUTES


def _learns_from_the_cache(cls: type[Method]) -> bool:
    return not cls.pretrained


def _overrides(hook: str) -> Callable[[type[Method]], bool]:
    return lambda cls: getattr(cls, hook) is not getattr(Method, hook)


@_rule()
def check_params_accepted(case: MethodCase) -> None:
    """``check_params`` accepts the parameters; ``cls(**params).params`` is the defaults with them
    and rebuilds the same; ``repr`` works."""
    cls, params = case.cls, case.params
    try:
        cls.check_params(params)
    except PeacError as exc:
        raise AssertionError(f"check_params refuses {params!r} ({exc})") from None
    method = cls(**params)
    _expect(method.params == {**cls.defaults, **params}, f"params {method.params!r} are not defaults + {params!r}")
    _expect(cls(**method.params).params == method.params, "cls(**method.params) does not rebuild the same params")
    _expect(isinstance(repr(method), str), "repr fails")


@_rule(applies=lambda cls: hasattr(cls, "get_params") and hasattr(cls, "set_params"))
def check_get_set_params(case: MethodCase) -> None:
    """``set_params(**get_params())`` returns ``self`` and changes nothing."""
    method = case.new()
    got = method.get_params()
    _expect(method.set_params(**got) is method, "set_params does not return self")
    _expect(method.get_params() == got, "set_params(**get_params()) changes the parameters")


@_rule()
def check_nothing_learned_before_fit(case: MethodCase) -> None:
    """Before ``fit`` no attribute ends in ``_`` beyond the base class's bookkeeping."""
    early = sorted(a for a in vars(case.new()) if _is_learned(a))
    _expect(not early, f"learned attributes {early} exist before fit")


@_rule()
def check_score_before_fit_raises(case: MethodCase) -> None:
    """``score`` before ``fit`` raises a PeacError."""
    try:
        case.new().score(case.test)
    except PeacError:
        return
    raise AssertionError("score before fit does not raise PeacError")


@_rule()
def check_fit_returns_self(case: MethodCase) -> None:
    """``fit`` returns ``self``."""
    fit = case.fitted
    _expect(fit.returned is fit.method, f"fit returned {type(fit.returned).__name__}, not self")


@_rule()
def check_fit_adds_learned_or_private_attributes(case: MethodCase) -> None:
    """Every attribute ``fit`` adds ends in ``_`` (learned) or starts with ``_`` (private); ``fitted_`` is True."""
    fit = case.fitted
    added = sorted(set(vars(fit.method)) - fit.before)
    bad = [a for a in added if not a.startswith("_") and not a.endswith("_")]
    _expect(not bad, f"fit added attributes that do not end in '_': {bad}")
    _expect(fit.method.fitted_ is True, "fitted_ is not True after fit")


@_rule()
def check_data_not_modified(case: MethodCase) -> None:
    """Neither ``fit`` nor ``score`` modifies the data it is given."""
    before = case.fitted.digests
    case.scores
    _expect((data_digest(case.train), data_digest(case.test)) == before, "fit or score modified the data it was given")


@_rule()
def check_score_is_a_finite_float_per_row(case: MethodCase) -> None:
    """``score`` returns a float64 array of shape ``(n,)``, all finite."""
    scores, n = case.scores, len(case.test.features.y)
    _expect(isinstance(scores, np.ndarray) and scores.shape == (n,), f"score shape {np.shape(scores)}, expected ({n},)")
    _expect(scores.dtype == np.float64, f"score dtype {scores.dtype}, expected float64")
    _expect(bool(np.isfinite(scores).all()), f"{int((~np.isfinite(scores)).sum())} scores are not finite")


@_rule()
def check_fit_is_deterministic(case: MethodCase) -> None:
    """A second fit on the same data gives the same score bytes."""
    _expect(case.again.score(case.test).tobytes() == case.scores.tobytes(), "a second fit on the same data gives other scores")


@_rule()
def check_saved_files_are_deterministic(case: MethodCase) -> None:
    """Two fits on the same data save the same bytes, ``method.json`` and its training log included
    (the fit's wall time is not saved), so a model's fingerprint names what it learned."""
    a, b = case.saved
    for path in sorted(a.rglob("*")):
        other = b / path.relative_to(a)
        if path.is_file():
            _expect(other.is_file() and other.read_bytes() == path.read_bytes(),
                    f"{path.relative_to(a)} differs between two fits on the same data")


@_rule()
def check_save_load_round_trip(case: MethodCase) -> None:
    """``load_method`` on the saved folder gives the same class, params, feature config, learned
    attributes and score bytes."""
    loaded, method = case.loaded, case.method
    _expect(type(loaded) is case.cls, f"load_method gives a {type(loaded).__name__}")
    _expect(loaded.score(case.test).tobytes() == case.scores.tobytes(), "the loaded method scores otherwise than the saved one")
    missing = sorted(a for a in vars(method) if _is_learned(a) and not hasattr(loaded, a))
    _expect(not missing, f"the loaded method lacks learned attributes {missing}")
    _expect(loaded.params == method.params, "the loaded method has other params")
    _expect(loaded.config_hash_ == method.config_hash_, "the loaded method names another feature config")


@_rule(applies=_learns_from_the_cache)
def check_refuses_a_model_of_another_feature_config(case: MethodCase) -> None:
    """Loading the saved model against another feature hash raises a PeacError."""
    _expect(case.train.features.config_hash != FOREIGN_HASH, "the training features use the check's foreign hash")
    try:
        load_method(case.saved[0], expected_hash=FOREIGN_HASH)
    except PeacError:
        return
    raise AssertionError("a model trained on another feature config loads without error")


@_rule(applies=_learns_from_the_cache)
def check_refuses_features_of_another_feature_config(case: MethodCase) -> None:
    """Scoring features of another feature hash raises a PeacError."""
    test = case.test
    foreign = replace(test, features=_with_hash(test.features, FOREIGN_HASH))
    try:
        case.method.score(foreign)
    except PeacError:
        return
    raise AssertionError("features of another feature config are scored without error")


@_rule(applies=_overrides("modality_weights"))
def check_modality_weights(case: MethodCase) -> None:
    """``modality_weights()``, where returned, names the method's blocks and is finite."""
    method = case.method
    weights = method.modality_weights()
    if weights is None:
        return
    _expect(list(weights) == [m[0] for m in method.modalities_] or list(weights) == list(method.modalities),
            f"modality_weights names {list(weights)}, not the method's blocks")
    _expect(all(np.isfinite(v) for v in weights.values()), "modality_weights are not finite")


@_rule(applies=_overrides("sensor_weights"))
def check_sensor_weights(case: MethodCase) -> None:
    """``sensor_weights(data)``, where returned, has one finite share per sensor and row, each row
    summing to one, and a calibration per row if any."""
    sw = case.method.sensor_weights(case.test)
    if sw is None:
        return
    n = len(case.test.features.y)
    w = np.asarray(sw.weights)
    _expect(w.shape == (n, len(sw.sensors)), f"sensor_weights shape {w.shape}, expected ({n}, {len(sw.sensors)})")
    _expect(bool(np.isfinite(w).all()) and bool((w >= 0).all()), "sensor weights are not finite shares")
    _expect(bool(np.allclose(w.sum(axis=1), 1.0)), "sensor weights of a row do not sum to one")
    if sw.calibration is not None:
        _expect(np.shape(sw.calibration) == (n,), f"calibration shape {np.shape(sw.calibration)}, expected ({n},)")


@_rule(applies=_overrides("sensor_parts"))
def check_sensor_parts(case: MethodCase) -> None:
    """``sensor_parts(data)``, where returned, has one part per sensor and a rest per row, summing
    to the row's score (to 1e-4 relative: the parts are computed apart from the score)."""
    sp = case.method.sensor_parts(case.test)
    if sp is None:
        return
    n = len(case.test.features.y)
    parts, rest = np.asarray(sp.parts, dtype=np.float64), np.asarray(sp.rest, dtype=np.float64)
    _expect(parts.shape == (n, len(sp.sensors)), f"sensor_parts shape {parts.shape}, expected ({n}, {len(sp.sensors)})")
    _expect(rest.shape == (n,), f"sensor_parts rest shape {rest.shape}, expected ({n},)")
    _expect(bool(np.isfinite(parts).all() and np.isfinite(rest).all()), "sensor parts are not finite")
    # float32 scoring rounds: a relative tolerance
    score = case.scores
    scale = max(1.0, float(np.abs(score).max(initial=0.0)))
    _expect(bool(np.allclose(parts.sum(axis=1) + rest, score, rtol=1e-4, atol=1e-4 * scale)),
            "sensor parts plus rest do not sum to the score")


def data_digest(data: MethodData) -> str:
    """A digest of every array, key and the layout of ``data.features``."""
    fs = data.features
    h = hashlib.sha256()
    for arr in (fs.X, fs.y, fs.E):
        h.update(np.ascontiguousarray(arr).tobytes())
    h.update(pd.util.hash_pandas_object(fs.keys, index=True).to_numpy().tobytes())
    h.update(repr((fs.modalities, fs.config_hash)).encode())
    return h.hexdigest()


def _with_hash(features: FeatureSet, config_hash: str) -> FeatureSet:
    return FeatureSet(X=features.X, y=features.y, E=features.E, keys=features.keys, modalities=features.modalities,
                      config_hash=config_hash, meta=features.meta)


__all__ = ["BASE_ATTRIBUTES", "CHECKS", "FitRecord", "MethodCase", "MethodCheck", "data_digest", "method_checks"]
