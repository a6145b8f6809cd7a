"""The contract every method keeps, as one reusable check (scikit-learn's ``check_estimator``).

``check_method(cls, train, test)`` fits, scores, saves and loads a method class and fails with
an ``AssertionError`` naming the broken rule:

- the parameters: ``defaults`` pass ``check_params``; ``cls(**params).params`` holds them all;
- nothing learned before ``fit``: no attribute ending in ``_`` beyond the base class's
  bookkeeping, and ``score`` refuses with a PeacError;
- ``fit`` returns ``self``; whatever it adds to the instance ends in ``_`` (learned) or starts
  with ``_`` (private); it does not modify the data it is given;
- ``score``: shape ``(n,)``, float64, finite;
- determinism: a second instance fitted on the same data gives the same score bytes and the
  same saved arrays;
- save/load: the loaded method (``peac.baselines.registry.load_method``) gives the same score
  bytes and has the same learned attributes;
- a foreign feature config is refused: loading with another feature hash, and scoring features
  of another hash, raise PeacError (methods that learn from the cache, ``pretrained = False``);
- ``get_params`` / ``set_params``, where a method has them, round-trip;
- ``sensor_parts``, where a method returns it, sums (parts plus rest) to its score row by row;
- ``modality_weights`` and ``sensor_weights``, where a method returns them, name its blocks and
  sensors, and sensor weights are shares (rows sum to one).

A method that consumes ``"features"`` can be checked on data made here (``feature_data``); one
that reads crops or frames needs ``MethodData`` with a dataset root and index. docs/adding-a-method.md
shows both.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from peac.baselines.base import METHOD_FILE, Method, MethodData, read_method_json
from peac.baselines.registry import load_method
from peac.cache import FeatureSet
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError
from peac.features import MODALITIES, MODALITY_NAMES

#: attributes the base class sets in ``__init__`` (bookkeeping, not learned from data)
BASE_ATTRIBUTES = frozenset({"params", "config_hash_", "modalities_", "log_", "fitted_"})
#: the sensor of each modality of the descriptor table (a made-up modality is a color one)
SENSOR_OF = dict(MODALITIES)
FOREIGN_HASH = "0000foreign0000"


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


def check_method(cls: type[Method], train: MethodData | None = None, test: MethodData | None = None,
                 params: dict[str, Any] | None = None, folder: str | Path | None = None) -> None:
    """Run every check of the method contract on ``cls`` (see the module docstring).

    ``train``/``test`` default to ``feature_data`` (two seeds) for methods that consume features;
    ``params`` override ``cls.defaults``; ``folder`` (default: a temporary one) receives the saved models.
    """
    name = getattr(cls, "name", cls.__qualname__)
    if train is None or test is None:
        if cls.consumes != "features":
            raise TypeError(f"check_method({name}): a method that consumes {cls.consumes!r} needs train and test "
                            "MethodData with the dataset root and index")
        train, test = feature_data(seed=0), feature_data(seed=1)
    params = dict(params or {})
    reason = cls.availability({**cls.defaults, **params})
    if reason:
        raise RuntimeError(f"check_method({name}): not available ({reason})")
    if folder is None:
        with tempfile.TemporaryDirectory(prefix="peac-check-") as tmp:
            _check(cls, name, train, test, params, Path(tmp))
    else:
        _check(cls, name, train, test, params, Path(folder))


def _check(cls, name: str, train: MethodData, test: MethodData, params: dict, folder: Path) -> None:
    def expect(ok: bool, what: str) -> None:
        if not ok:
            raise AssertionError(f"check_method({name}): {what}")

    # parameters
    try:
        cls.check_params(params)
    except PeacError as exc:
        raise AssertionError(f"check_method({name}): check_params refuses {params!r} ({exc})") from None
    method = cls(**params)
    expect(method.params == {**cls.defaults, **params}, f"params {method.params!r} are not defaults + {params!r}")
    expect(cls(**method.params).params == method.params, "cls(**method.params) does not rebuild the same params")
    expect(isinstance(repr(method), str), "repr fails")
    _check_get_set_params(method, expect)

    # nothing learned before fit
    before = set(vars(method))
    learned_early = sorted(a for a in before - BASE_ATTRIBUTES if a.endswith("_") and not a.startswith("_"))
    expect(not learned_early, f"learned attributes {learned_early} exist before fit")
    try:
        method.score(test)
    except PeacError:
        pass
    else:
        raise AssertionError(f"check_method({name}): score before fit does not raise PeacError")

    # fit
    digests = _digest(train), _digest(test)
    fitted = method.fit(train)
    expect(fitted is method, f"fit returned {type(fitted).__name__}, not self")
    added = sorted(set(vars(method)) - before)
    public = [a for a in added if not a.startswith("_")]
    expect(all(a.endswith("_") for a in public), f"fit added attributes that do not end in '_': {[a for a in public if not a.endswith('_')]}")
    learned = sorted(a for a in set(vars(method)) - BASE_ATTRIBUTES if a.endswith("_") and not a.startswith("_"))
    expect(method.fitted_ is True, "fitted_ is not True after fit")

    # score
    scores = method.score(test)
    n = len(test.features.y)
    expect(isinstance(scores, np.ndarray) and scores.shape == (n,), f"score shape {np.shape(scores)}, expected ({n},)")
    expect(scores.dtype == np.float64, f"score dtype {scores.dtype}, expected float64")
    expect(bool(np.isfinite(scores).all()), f"{int((~np.isfinite(scores)).sum())} scores are not finite")
    expect((_digest(train), _digest(test)) == digests, "fit or score modified the data it was given")
    _check_weights(method, test, expect)

    # determinism
    again = cls(**params).fit(train)
    expect(again.score(test).tobytes() == scores.tobytes(), "a second fit on the same data gives other scores")
    method.save(folder / "a")
    again.save(folder / "b")
    for path in sorted((folder / "a").rglob("*")):
        other = folder / "b" / path.relative_to(folder / "a")
        if path.is_file() and path.name != METHOD_FILE:
            expect(other.is_file() and other.read_bytes() == path.read_bytes(),
                   f"{path.relative_to(folder / 'a')} differs between two fits on the same data")
    expect(_stable_meta(folder / "a") == _stable_meta(folder / "b"), "method.json (beyond the training log) differs between two fits")

    # save / load
    loaded = load_method(folder / "a", expected_hash=None if cls.pretrained else train.features.config_hash)
    expect(type(loaded) is cls, f"load_method gives a {type(loaded).__name__}")
    expect(loaded.score(test).tobytes() == scores.tobytes(), "the loaded method scores otherwise than the saved one")
    missing = sorted(a for a in learned if not hasattr(loaded, a))
    expect(not missing, f"the loaded method lacks learned attributes {missing}")
    expect(loaded.params == method.params, "the loaded method has other params")

    # a foreign feature config
    if not cls.pretrained:
        expect(train.features.config_hash != FOREIGN_HASH, "the training features use the check's foreign hash")
        try:
            load_method(folder / "a", expected_hash=FOREIGN_HASH)
        except PeacError:
            pass
        else:
            raise AssertionError(f"check_method({name}): a model trained on another feature config loads without error")
        foreign = replace(test, features=_with_hash(test.features, FOREIGN_HASH))
        try:
            loaded.score(foreign)
        except PeacError:
            pass
        else:
            raise AssertionError(f"check_method({name}): features of another feature config are scored without error")


def _check_get_set_params(method: Method, expect) -> None:
    if not (hasattr(method, "get_params") and hasattr(method, "set_params")):
        return
    got = method.get_params()
    expect(method.set_params(**got) is method, "set_params does not return self")
    expect(method.get_params() == got, "set_params(**get_params()) changes the parameters")


def _check_weights(method: Method, test: MethodData, expect) -> None:
    weights = method.modality_weights()
    if weights is not None:
        expect(list(weights) == [m[0] for m in method.modalities_] or list(weights) == list(method.modalities),
               f"modality_weights names {list(weights)}, not the method's blocks")
        expect(all(np.isfinite(v) for v in weights.values()), "modality_weights are not finite")
    sw = method.sensor_weights(test)
    if sw is not None:
        n = len(test.features.y)
        w = np.asarray(sw.weights)
        expect(w.shape == (n, len(sw.sensors)), f"sensor_weights shape {w.shape}, expected ({n}, {len(sw.sensors)})")
        expect(bool(np.isfinite(w).all()) and bool((w >= 0).all()), "sensor weights are not finite shares")
        expect(bool(np.allclose(w.sum(axis=1), 1.0)), "sensor weights of a row do not sum to one")
        if sw.calibration is not None:
            expect(np.shape(sw.calibration) == (n,), f"calibration shape {np.shape(sw.calibration)}, expected ({n},)")
    sp = method.sensor_parts(test)
    if sp is not None:
        n = len(test.features.y)
        parts, rest = np.asarray(sp.parts, dtype=np.float64), np.asarray(sp.rest, dtype=np.float64)
        expect(parts.shape == (n, len(sp.sensors)), f"sensor_parts shape {parts.shape}, expected ({n}, {len(sp.sensors)})")
        expect(rest.shape == (n,), f"sensor_parts rest shape {rest.shape}, expected ({n},)")
        if parts.shape == (n, len(sp.sensors)) and rest.shape == (n,):
            score = method.score(test)
            # the parts are computed apart from the score (float32 scoring rounds): a relative tolerance
            scale = max(1.0, float(np.abs(score).max(initial=0.0)))
            expect(bool(np.isfinite(parts).all() and np.isfinite(rest).all()), "sensor parts are not finite")
            expect(bool(np.allclose(parts.sum(axis=1) + rest, score, rtol=1e-4, atol=1e-4 * scale)),
                   "sensor parts plus rest do not sum to the score")


def _digest(data: MethodData) -> str:
    fs = data.features
    h = hashlib.sha256()
    for arr in (fs.X, fs.y, fs.E):
        h.update(np.ascontiguousarray(arr).tobytes())
    h.update(pd.util.hash_pandas_object(fs.keys, index=True).to_numpy().tobytes())
    h.update(repr((fs.modalities, fs.config_hash)).encode())
    return h.hexdigest()


def _stable_meta(folder: Path) -> dict:
    meta = read_method_json(folder)
    meta.pop("training_log", None)  # holds the fit's wall-clock time
    return meta


def _with_hash(features: FeatureSet, config_hash: str) -> FeatureSet:
    return FeatureSet(X=features.X, y=features.y, E=features.E, keys=features.keys, modalities=features.modalities,
                      config_hash=config_hash, meta=features.meta)


__all__ = ["check_method", "feature_data"]
