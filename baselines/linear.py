"""The methods decided by rule (5) of the paper: ROPA, the single-modality baselines
(one per modality: Table 1's six), and Fusion (all blocks, no calibration; the ablation
the paper lacks).

All wrap ``ropa.ROPA`` and expose the fitted model as ``model_`` so reports can draw
its sensor and modality weights. The score of a row is the margin of rule (5):
score_person - score_other.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from peac.atomic import atomic_open
from peac.baselines.base import Method, MethodData, SensorParts, SensorWeights
from peac.baselines.registry import register
from peac.errors import PeacError
from peac.features import MODALITY_NAMES
from ropa import ROPA
from ropa.cv import cv_margins

PERSON = 1
MODEL_STEM = "ropa"
PARTS_CHUNK_ROWS = 2048    # rows per float64 block when splitting scores into sensor parts


class RuleFiveMethod(Method):
    """A ``ropa.ROPA`` model on some modality blocks, with or without calibration."""

    consumes = "features"
    calibrate: ClassVar[bool] = False
    defaults = {"alpha": 0.1, "beta": 0.1, "tol": 1e-8, "max_iter": 500}

    def _model(self):
        p = self.params
        return ROPA(alpha=float(p["alpha"]), beta=float(p["beta"]), tol=float(p["tol"]),
                    max_iter=int(p["max_iter"]), calibrate=self.calibrate,
                    feature_scale=float(p.get("feature_scale", 1.0)))

    @classmethod
    def _param_problem(cls, params) -> str | None:
        p = params
        try:  # ROPA's own rule, so the two never disagree
            ROPA(alpha=float(p["alpha"]), beta=float(p["beta"]), tol=float(p["tol"]), max_iter=int(p["max_iter"])).check_params()
        except ValueError as exc:
            return str(exc)
        return None

    def _fit(self, data: MethodData) -> None:
        X, layout = data.features.select_modalities(self.modalities)
        fs = data.features
        shared = data.statistics if self.shares_gram else None
        # without calibration the context is never read (only its width is kept): rows recorded
        # without lux (NaN) train these methods as any other
        E = fs.E if self.calibrate else np.nan_to_num(fs.E, nan=0.0)
        self.model_ = self._model().fit(X, fs.y, E, modalities=[tuple(m) for m in layout], statistics=shared)
        self.log_["n_iter"] = int(self.model_.n_iter_)
        self.log_["objective"] = [float(v) for v in np.asarray(self.model_.objective_, dtype=np.float64)]
        weights = self.modality_weights()
        if weights is not None:
            self.log_["modality_weights"] = weights

    def _score(self, data: MethodData) -> np.ndarray:
        X, _ = data.features.select_modalities(self.modalities)
        S = np.asarray(self.model_.decision_function(X, data.features.E), dtype=np.float64)
        others = np.delete(S, PERSON, axis=1)
        return S[:, PERSON] - others.max(axis=1)

    def sensor_parts(self, data: MethodData) -> SensorParts | None:
        """The margin of rule (5) split by sensor (docs/metrics.md, "Sensor parts"): with
        dw = w_person - w_other and c(e) = 1 + V^T e, sensor k's part is
        x_k^T (c(e)_k * dw_k) and the rest is b_person - b_other. None for one sensor."""
        self._require_fitted()
        model = self.model_
        layout = model.layout_
        if layout.n_sensors < 2 or model.n_classes_ != 2:
            return None
        X, _ = data.features.select_modalities(self.modalities)
        dw = model.W_[:, PERSON] - model.W_[:, 1 - PERSON]
        columns, coef = [dw], [np.ones(len(X))]
        if model.calibrate and model.n_context_ > 0:
            E = np.asarray(data.features.E, dtype=np.float64).reshape(len(X), -1)
            for p in range(model.V_.shape[0]):      # x^T (V_p * dw) times e_p: the calibration's share
                columns.append(model.V_[p] * dw)
                coef.append(E[:, p])
        products = modality_products(X, layout, np.column_stack(columns))      # (n, m, q)
        contrib = np.einsum("nmq,nq->nm", products, np.column_stack(coef))
        rest = np.full(len(X), float(model.b_[PERSON] - model.b_[1 - PERSON]))
        return SensorParts(sensors=list(model.sensors_), parts=contrib @ layout.membership.T, rest=rest)

    def modality_weights(self) -> dict[str, float] | None:
        if len(self.modalities) < 2 or not hasattr(self, "model_"):
            return None
        return named(self.model_.modality_importance(), self.modalities)

    # ROPA writes its own npz + JSON; the method folder holds it beside method.json
    def _save_extra(self, folder: Path) -> None:
        save_model_file(self.model_, folder, self.name)

    def _set_state(self, arrays, state, folder: Path) -> None:
        self.model_ = load_model_file(ROPA, folder)


def save_model_file(model, folder: Path, method: str) -> None:
    """``model.save`` (ROPA's or ROPA+'s) into ``folder``, through a temporary file renamed into place."""
    with atomic_open(Path(folder) / f"{MODEL_STEM}.npz", "wb") as fh:
        model.save(fh, extra_meta={"method": method})


def load_model_file(cls, folder: Path):
    """``cls.load`` of the model ``save_model_file`` wrote; a bad file is the one-line PeacError."""
    try:
        return cls.load(Path(folder) / MODEL_STEM)
    except (ValueError, OSError) as exc:  # ropa's errors name the file
        raise PeacError(str(exc)) from None


def modality_products(X: np.ndarray, layout, M: np.ndarray) -> np.ndarray:
    """(n, m, q): x_j^T M[block j, :] for every row and modality block j, in float64 (X read
    in blocks of rows, so float32 features are never copied whole)."""
    M = np.asarray(M, dtype=np.float64)
    out = np.empty((X.shape[0], layout.n_modalities, M.shape[1]))
    for a in range(0, X.shape[0], PARTS_CHUNK_ROWS):
        block = np.asarray(X[a:a + PARTS_CHUNK_ROWS], dtype=np.float64)
        for j, sl in enumerate(layout.slices()):
            out[a:a + len(block), j] = block[:, sl] @ M[sl]
    return out


def named(values, names: tuple[str, ...]) -> dict[str, float]:
    """A modality -> weight dict from whatever the model returns (a dict or an array in block order)."""
    if isinstance(values, dict):
        return {str(k): float(v) for k, v in values.items()}
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    return {n: float(v) for n, v in zip(names, arr)}


@register
class ROPAMethod(RuleFiveMethod):
    name = "ROPA"
    modalities = MODALITY_NAMES
    calibrate = True
    needs_lux = True
    shares_gram = True
    defaults = {**RuleFiveMethod.defaults, "feature_scale": 1.0}
    summary = "objective (4), Algorithm 1, rule (5) with the lux calibration V"

    def modality_calibration(self) -> dict[str, float]:
        return named(self.model_.modality_calibration(), self.modalities)

    def sensor_weights(self, data: MethodData) -> SensorWeights:
        """Fig. 3-5's calibrated sensor weights and the median calibration factor, per row.

        Both depend on the row's context only, so they are computed once per distinct context.
        """
        self._require_fitted()
        E = np.asarray(data.features.E, dtype=np.float64)
        contexts, which = np.unique(E, axis=0, return_inverse=True)
        which = np.asarray(which).reshape(-1)
        weights = self.model_.sensor_importance(contexts)[which]
        calibration = np.median(self.model_.calibration_factors(contexts), axis=1)[which]
        return SensorWeights(sensors=list(self.model_.sensors_), weights=weights, calibration=calibration)

    def _fit(self, data: MethodData) -> None:
        super()._fit(data)
        self.log_["modality_calibration"] = self.modality_calibration()

    @classmethod
    def cross_validation_scores(cls, params, features, fold_of_row, grid):
        """The margins of rule (5) from the statistics every grid point of a fold shares
        (``ropa.cv.cv_margins``: one W solve per alpha and one V solve per (beta, feature_scale)
        per fold), each equal to a fit on the other folds."""
        X, layout = features.select_modalities(cls.modalities)
        return cv_margins(X, features.y, features.E, fold_of_row, [tuple(m) for m in layout], grid["alpha"],
                          grid["beta"], tol=float(params["tol"]), max_iter=int(params["max_iter"]),
                          scales=grid["feature_scale"])


@register
class ROPACVMethod(ROPAMethod):
    """ROPA with the alpha, beta and feature_scale that ``peac sweep`` chose by cross-validation
    over the Scenario I training instances (``peac train --sweep``); the paper's row stays ``ROPA``."""

    name = "ROPA (CV)"
    summary = "ROPA with alpha, beta, feature_scale chosen by `peac sweep` (Scenario I folds by instance)"
    #: ``chosen_by`` names the sweep the values come from; without one the row is not run
    defaults = {**ROPAMethod.defaults, "chosen_by": ""}

    @classmethod
    def availability(cls, params: dict | None = None) -> str | None:
        if not (params or {}).get("chosen_by"):
            return "needs the choice of `peac sweep`: pass `peac train --sweep SWEEP_DIR` (`peac reproduce` does)"
        return None


def _single(modality: str) -> type[RuleFiveMethod]:
    cls = type(
        f"Single{modality.replace('-', '')}",
        (RuleFiveMethod,),
        {
            "name": modality,
            "modalities": (modality,),
            "summary": f"{modality} block only, rule (5) without calibration",
            "__module__": __name__,
            "__doc__": f"The paper's single-modality baseline on the {modality} block.",
        },
    )
    cls.__qualname__ = cls.__name__
    globals()[cls.__name__] = cls  # importable by its name (pickle finds SingleHOG here)
    return register(cls)


#: one baseline per modality of the descriptor table (SingleHOG, SingleLBP, ..., SingleGISTD)
SINGLE_MODALITY_METHODS: tuple[type[RuleFiveMethod], ...] = tuple(_single(m) for m in MODALITY_NAMES)


@register
class FusionMethod(RuleFiveMethod):
    """All six blocks by objective (4) without the calibration term."""

    name = "Fusion"
    modalities = MODALITY_NAMES
    shares_gram = True
    summary = "all six blocks, objective (4) and rule (5) without calibration"
