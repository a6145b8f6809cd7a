"""The interface every method of Table 1 implements, ROPA included.

A method is a small class registered under its Table-1 name (``peac.baselines.registry``).
It declares what it consumes:

- ``"features"``: cached descriptor blocks of a ``FeatureSet`` (``modalities`` names them);
- ``"crops"``: color and depth crops of the proposal rows, cut from their frames;
- ``"frames"``: whole color frames.

Both read the frames through ``MethodData.frames`` (``peac.frames.FrameReader``): a dataset
root's files, or frames held in memory (the closed loop's), the same pixels either way.

Whatever it consumes, it returns one score per proposal row of the ``FeatureSet`` it is
given (``score``: > 0 means "person"), so evaluation turns every method's scores into
frame decisions the same way and every method is judged by the same metric on the
same frames.

A trained method is saved as a folder: ``method.json`` (name, class, parameters, the
feature config hash it was trained on, modalities, training log) and the learned arrays
in ``.npz`` files written without pickle, so loading a model file cannot run code.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from peac.atomic import read_json, write_json
from peac.cache import FeatureSet, check_feature_config
from peac.config import value_type_problem
from peac.errors import PeacError
from peac.frames import FrameReader
from peac.jsonable import jsonable
from peac.npz import check_arrays, read_npz, write_npz  # noqa: F401  (also for methods' own files)
from ropa.statistics import GramCache

CONSUMES = ("features", "crops", "frames")
METHOD_FILE = "method.json"
ARRAYS_FILE = "arrays.npz"
FORMAT_VERSION = 1


@dataclass
class MethodData:
    """What a method learns from or scores.

    ``features`` has one row per proposal (``keys`` columns: scenario, instance, frame,
    proposal, x, y, w, h, iou, label, has_person, lux, lux_norm, timestamp_s). Methods that
    read crops or frames also get the ``frames`` of those rows (``peac.frames.FrameReader``:
    a root's files, ``FileFrames``, or frames in memory, ``ArrayFrames``).
    ``statistics``: when several methods are fitted on these rows, the X^T X they share
    (``ropa.statistics.GramCache``; a method with ``shares_gram`` reads it from there).
    """

    features: "FeatureSet"
    frames: FrameReader | None = None
    statistics: "GramCache | None" = None


@dataclass
class SensorWeights:
    """How much a method relies on each sensor, per proposal row (the report's adaptation section).

    ``weights`` (n, l): each sensor's share of the decision weights for that row, columns in
    ``sensors`` order, rows summing to one. ``calibration`` (n,): the median over the features
    of the factor the context multiplies each weight by (ROPA: 1 + V^T e), or None.
    """

    sensors: list[str]
    weights: np.ndarray
    calibration: np.ndarray | None = None


@dataclass
class SensorParts:
    """A score split into what each sensor's features contribute, per proposal row (the
    report's headroom section, docs/metrics.md "Sensor parts").

    ``parts`` (n, l): sensor k's part of the score, columns in ``sensors`` order; ``rest`` (n,):
    what belongs to no sensor (the intercept, context-dependent or not). For every row,
    score = parts.sum(axis=1) + rest, up to rounding.
    """

    sensors: list[str]
    parts: np.ndarray
    rest: np.ndarray


class Method:
    """Base class of every method. Subclasses set the class variables and implement
    ``fit``, ``score`` and the two state hooks ``_state`` / ``_set_state``."""

    name: ClassVar[str]
    consumes: ClassVar[str]
    modalities: ClassVar[tuple[str, ...]] = ()
    #: hyper-parameters and their defaults; ``__init__`` accepts exactly these keys.
    defaults: ClassVar[dict[str, Any]] = {}
    #: one line for ``peac methods``
    summary: ClassVar[str] = ""
    #: rough training time relative to a linear baseline on Scenario I; ``peac train --jobs``
    #: starts the costliest fits first, so the longest does not run alone at the end
    train_cost: ClassVar[float] = 1.0
    #: rough scoring time relative to a linear baseline (about 0.1 s for an instance of ``small``);
    #: ``peac eval --jobs`` starts the costliest parts first
    score_cost: ClassVar[float] = 1.0
    #: pretrained methods learn nothing from the cache, so their files carry no feature hash
    pretrained: ClassVar[bool] = False
    #: fits on the X^T X of all six blocks, which methods with this flag compute once between
    #: them (``MethodData.statistics``); ``peac train --jobs`` fits them in one worker
    shares_gram: ClassVar[bool] = False
    #: reads the light level (normalized lux) as its context (ROPA's calibration, ROPA+): not run
    #: where an instance was recorded without lux, which train and eval say in one line
    needs_lux: ClassVar[bool] = False
    #: checks of the method contract (``peac.baselines.contract``) this method is known to fail,
    #: each with the reason: ``{"check_...": "why"}``; they report as expected failures
    expected_failed_checks: ClassVar[dict[str, str]] = {}

    def __init__(self, **params):
        unknown = sorted(set(params) - set(self.defaults))
        if unknown:
            known = ", ".join(sorted(self.defaults)) or "none"
            raise PeacError(f"[methods.{self.name}]: unknown parameter(s) {', '.join(unknown)} (known: {known})")
        self.params: dict[str, Any] = {**self.defaults, **params}
        self.config_hash_: str | None = None
        self.modalities_: list[tuple[str, str, int]] = []
        self.log_: dict[str, Any] = {}
        self.fitted_ = False

    @classmethod
    def check_params(cls, params: dict[str, Any]) -> None:
        """Refuse unknown parameters, values of another type than the default's, and values
        the method cannot use (``_param_problem``): a one-line PeacError naming [methods.NAME]."""
        unknown = sorted(set(params) - set(cls.defaults))
        if unknown:
            known = ", ".join(sorted(cls.defaults)) or "none"
            raise PeacError(f"[methods.{cls.name}]: unknown parameter(s) {', '.join(unknown)} (known: {known})")
        for key, value in params.items():
            problem = value_type_problem(value, cls.defaults[key])
            if problem:
                raise PeacError(f"[methods.{cls.name}]: {key} {problem}")
        problem = cls._param_problem({**cls.defaults, **params})
        if problem:
            raise PeacError(f"[methods.{cls.name}]: {problem}")

    @classmethod
    def _param_problem(cls, params: dict[str, Any]) -> str | None:
        """What is wrong with a whole set of parameters of the right types, or None."""
        return None

    # --- description ----------------------------------------------------------------
    @classmethod
    def availability(cls, params: dict | None = None) -> str | None:
        """None if the method can run with ``params``; else why not (what to install or pass)."""
        return None

    @property
    def display_name(self) -> str:
        """The name in reports (e.g. "mCNN (from scratch)")."""
        return self.name

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in sorted(self.params.items()))
        return f"{type(self).__name__}({args})"

    # --- learning and scoring ---------------------------------------------------------
    def fit(self, data: MethodData) -> "Method":
        """Learn from ``data`` (the Scenario I training split); returns self."""
        reason = self.availability(self.params)
        if reason:
            raise PeacError(f"method {self.name} is not available: {reason}")
        # refuse a cache without the needed blocks before any work
        self.modalities_ = data.features.select_modalities(self.modalities)[1] if self.modalities else []
        start = time.perf_counter()
        try:
            self._fit(data)
        except ValueError as exc:  # a degenerate training set (one class, constant rows): the estimator's words
            where = data.features.meta.get("cache_dir") if isinstance(data.features.meta, dict) else None
            raise PeacError(f"method {self.name} cannot be trained on this training set ({exc})", path=where) from None
        # the wall time stays out of ``log_`` (saved in method.json), so the same fit saves the same bytes
        self.fit_seconds_ = time.perf_counter() - start
        self.log_["train_rows"] = int(len(data.features.y))
        self.config_hash_ = None if self.pretrained else data.features.config_hash
        self.fitted_ = True
        return self

    def _fit(self, data: MethodData) -> None:
        raise NotImplementedError

    def score(self, data: MethodData) -> np.ndarray:
        """(n_rows,) float64, one per proposal row; > 0 means classified as a person."""
        self._require_fitted()
        self._check_hash(data)
        scores = np.asarray(self._score(data), dtype=np.float64).reshape(-1)
        if scores.shape[0] != len(data.features.y):
            raise RuntimeError(f"{self.name} returned {scores.shape[0]} scores for {len(data.features.y)} rows")
        return scores

    def _score(self, data: MethodData) -> np.ndarray:
        raise NotImplementedError

    @classmethod
    def cross_validation_scores(cls, params: dict[str, Any], features: "FeatureSet", fold_of_row: np.ndarray,
                                grid: dict[str, list[float]]) -> dict[int, dict[tuple, np.ndarray]] | None:
        """``peac sweep``'s scores of every grid point on every fold, from work shared across the
        grid: fold -> {(alpha, beta, feature_scale): scores of that fold's rows, trained on the
        other folds}, ``grid`` naming each key's values. None (the default): the sweep fits the
        method once per fold and grid point instead."""
        return None

    def training_log(self) -> dict:
        """JSON-able figures of the fit: time (of a fit in this process), iterations, objective per iteration, ..."""
        seconds = getattr(self, "fit_seconds_", None)
        return dict(self.log_) if seconds is None else {"fit_seconds": seconds, **self.log_}

    def modality_weights(self) -> dict[str, float] | None:
        """Normalized weight per modality, for methods that learn one (ROPA, Fusion, SRAL)."""
        return None

    def sensor_weights(self, data: MethodData) -> SensorWeights | None:
        """Per row of ``data``: each sensor's share of the decision weights, for methods that adapt
        it to the context (ROPA); None for the others. A method returning one gets the report's
        adaptation section (``peac.report.adaptation``) with no change to the report code."""
        return None

    def sensor_parts(self, data: MethodData) -> SensorParts | None:
        """Per row of ``data``: the score split into one part per sensor and a rest, such that
        score = sum of the parts + rest (``SensorParts``), for methods whose score is a sum over
        the sensors' features (ROPA, Fusion, ROPA+ at each row's context); None for the others.
        A method returning one with a color and a depth part gets the report's headroom section
        (``peac.report.headroom``: what re-weighting the two sensors could gain) with no change to
        the report code."""
        return None

    # --- persistence ------------------------------------------------------------------
    def save(self, folder: str | Path) -> None:
        """Write ``method.json`` and the learned arrays into ``folder`` (no pickle)."""
        self._require_fitted()
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays, state = self._state()
        if arrays:
            write_npz(folder / ARRAYS_FILE, dict(sorted(arrays.items())))
        self._save_extra(folder)
        write_json(folder / METHOD_FILE, {
            "format": FORMAT_VERSION,
            "name": self.name,
            "class": f"{type(self).__module__}:{type(self).__qualname__}",
            "display_name": self.display_name,
            "consumes": self.consumes,
            "params": jsonable(self.params),
            "config_hash": self.config_hash_,
            "modalities": [list(m) for m in self.modalities_],
            "state": jsonable(state),
            "training_log": jsonable(self.log_),
        })

    @classmethod
    def load(cls, folder: str | Path) -> "Method":
        """Rebuild a saved method of this class from ``folder``."""
        folder = Path(folder)
        meta = read_method_json(folder)
        if meta.get("name") != cls.name:
            raise PeacError(f"holds method {meta.get('name')!r}, not {cls.name!r}", path=folder / METHOD_FILE)
        problem = _meta_problem(meta)
        if problem is None and not cls.pretrained and not isinstance(meta["config_hash"], str):
            problem = "'config_hash' is missing: nothing says which features the model was trained on"
        if problem:
            raise PeacError(f"not a method file peac wrote: {problem}", path=folder / METHOD_FILE)
        try:
            cls.check_params(meta.get("params", {}))
        except PeacError as exc:
            raise PeacError(f"saved parameters: {exc}", path=folder / METHOD_FILE) from None
        method = cls(**meta.get("params", {}))
        method.config_hash_ = meta.get("config_hash")
        method.modalities_ = [tuple(m) for m in meta.get("modalities", [])]
        method.log_ = dict(meta.get("training_log", {}))
        method.fit_seconds_ = None  # the fit's wall time is not saved (it would change the bytes of each save)
        arrays = read_npz(folder / ARRAYS_FILE) if (folder / ARRAYS_FILE).is_file() else {}
        try:
            method._set_state(arrays, meta.get("state", {}), folder)
        except (KeyError, TypeError, ValueError) as exc:  # what the method's own checks did not foresee
            raise PeacError(f"inconsistent saved method ({type(exc).__name__}: {exc})", path=folder / METHOD_FILE) from None
        method.fitted_ = True
        return method

    def _state(self) -> tuple[dict[str, np.ndarray], dict]:
        """The learned arrays and JSON-able extras to save."""
        return {}, {}

    def _save_extra(self, folder: Path) -> None:
        """Hook for methods whose model writes its own files (ROPA)."""

    def _set_state(self, arrays: dict[str, np.ndarray], state: dict, folder: Path) -> None:
        """Restore what ``_state`` (and ``_save_extra``) wrote."""

    # --- helpers for subclasses -------------------------------------------------------
    def _require_fitted(self) -> None:
        if not self.fitted_:
            raise PeacError(f"method {self.name} is not fitted yet; call fit() or load a saved model")

    def _check_hash(self, data: MethodData) -> None:
        check_feature_config(self.config_hash_, data.features.config_hash, f"method {self.name}",
                             "retrain it on this cache", against="these features are")


# --- files --------------------------------------------------------------------------------
def _meta_problem(meta: dict) -> str | None:
    """What is wrong with the types of a method.json's fields (None when each is what ``save`` writes)."""
    expected = {"params": dict, "state": dict, "training_log": dict, "modalities": list}
    missing = [key for key in (*expected, "config_hash") if key not in meta]  # save writes every one
    if missing:
        return f"missing {', '.join(map(repr, missing))}"
    for key, kind in expected.items():
        if not isinstance(meta[key], kind):
            return f"{key!r} must be a {'table' if kind is dict else 'list'}, not {meta[key]!r:.40}"
    if meta.get("config_hash") is not None and not isinstance(meta["config_hash"], str):
        return f"'config_hash' must be a string, not {meta['config_hash']!r:.40}"
    for m in meta["modalities"]:
        if not (isinstance(m, list) and len(m) == 3 and isinstance(m[0], str) and isinstance(m[1], str)
                and isinstance(m[2], int) and not isinstance(m[2], bool) and m[2] >= 1):
            return f"'modalities' must be [name, image, width] triples, not {m!r:.40}"
    return None


def read_method_json(folder: Path) -> dict:
    path = Path(folder) / METHOD_FILE
    meta = read_json(path, "no saved method here (method.json missing)", where=folder)
    if not isinstance(meta, dict) or not isinstance(meta.get("name"), str):
        raise PeacError("not a saved method (no 'name')", path=path)
    if meta.get("format") != FORMAT_VERSION:
        raise PeacError(f"method file format {meta.get('format')!r}, this peac reads {FORMAT_VERSION}", path=path)
    return meta
