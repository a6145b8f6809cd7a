"""``ROPA+``: context-dependent fusion weights learned from labels (``ropa.ROPAPlus``).

The context of a proposal is ``FeatureSet.context()``: normalized lux, the fraction of
valid depth readings in the box, the box's grey mean and contrast, the frame's saturated
fraction. alpha and gamma are chosen inside ``fit`` by cross-validation over whole
training instances, dealt from both ends of their lux ranking inwards so that one fold
holds out the darkest and the brightest instance (``extrapolation_folds``), scored by frame
accuracy averaged per instance, then over instances; the model is then refitted on every
training row. The training log gives, per fold, how far its held-out rows lie outside the
fold's training range, and the context range the refitted model clips to. ``fit`` only ever sees
the training rows ``peac train`` gives it (Scenario I), so nothing of Scenarios II and III
enters the choice. The grid's solves stop at ``cv_tol`` (looser than ``tol``: only their
ranking matters). The per-fold data work is shared across the grid: X^T X once per
instance, one context-free fit and one pass for the context terms per fold and alpha, one
solve per (fold, alpha, gamma). The refit takes the X^T X of all six blocks from
``MethodData.statistics`` when ``peac train`` shares it (ROPA's and Fusion's, the same bits
as its own pass), not from the instances' blocks, whose sum differs in the last bits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from peac.baselines.base import Method, MethodData, SensorParts, SensorWeights
from peac.baselines.linear import PERSON, load_model_file, named, save_model_file
from peac.baselines.registry import register
from peac.baselines.ropa_plus_cv import cross_validate_plus
from peac.cache import CONTEXT_VARIABLES
from peac.errors import PeacError
from peac.features import MODALITY_NAMES
from ropa import ROPAPlus


@register
class ROPAPlusMethod(Method):
    name = "ROPA+"
    needs_lux = True  # the context's first column is normalized lux
    train_cost = 6.0  # its own cross-validation: about 110 s on small on one core, a linear fit about 18 s
    consumes = "features"
    modalities = MODALITY_NAMES
    summary = "all six blocks, weights that move with the sensors' context, learned from labels (cross-validated)"
    defaults = {"alphas": [0.1], "gammas": [10.0, 100.0, 1000.0], "folds": 3, "tol": 1e-8, "cv_tol": 1e-6,
                "max_iter": 500}

    def _grid(self) -> tuple[list[float], list[float], int]:
        p = self.params
        try:
            alphas = [float(a) for a in np.atleast_1d(p["alphas"])]
            gammas = [float(g) for g in np.atleast_1d(p["gammas"])]
            folds = int(p["folds"])
        except (TypeError, ValueError) as exc:
            raise PeacError(f"[methods.ROPA+]: bad grid ({exc})") from None
        if not alphas or not gammas or min(alphas) <= 0 or min(gammas) <= 0:
            raise PeacError("[methods.ROPA+]: alphas and gammas must be non-empty lists of positive numbers")
        if folds < 2:
            raise PeacError("[methods.ROPA+]: folds must be at least 2")
        if not 0 < float(p["cv_tol"]) < 1:
            raise PeacError("[methods.ROPA+]: cv_tol must be between 0 and 1")
        return alphas, gammas, folds

    def _fit(self, data: MethodData) -> None:
        fs = data.features
        X, layout = fs.select_modalities(self.modalities)
        E = fs.context()
        alphas, gammas, folds = self._grid()
        tol, max_iter = float(self.params["tol"]), int(self.params["max_iter"])
        instances = list(zip(fs.keys["scenario"].to_numpy(), fs.keys["instance"].to_numpy()))
        if len(alphas) * len(gammas) > 1:
            # the grid's solves stop at cv_tol: on small's folds 1e-6 ranks the grid as 1e-8 does
            # (the same held-out accuracies to 1e-4) in 60 % of the time; the chosen pair is refitted at tol
            fold_log: list = []
            grid = cross_validate_plus(X, fs.y, E, [tuple(m) for m in layout], list(CONTEXT_VARIABLES), fs.keys,
                                       instances, alphas, gammas, folds, float(self.params["cv_tol"]), max_iter,
                                       fold_log=fold_log)
            best = max(grid, key=lambda r: (r["frame_accuracy"], -r["alpha"], -r["gamma"]))
            self.log_["cv"] = grid
            # the chosen pair's accuracy on each fold beside how far that fold's held-out rows
            # lie outside the fold's training range: fold 0 is the extrapolating one
            self.log_["cv_folds"] = [dict(f, frame_accuracy=a) for f, a in zip(fold_log, best["fold_accuracy"])]
            alpha, gamma = best["alpha"], best["gamma"]
        else:
            alpha, gamma = alphas[0], gammas[0]
        self.model_ = ROPAPlus(alpha=alpha, gamma=gamma, tol=tol, max_iter=max_iter).fit(
            X, fs.y, E, [tuple(m) for m in layout], list(CONTEXT_VARIABLES), statistics=data.statistics)
        self.log_["alpha"], self.log_["gamma"] = alpha, gamma
        self.log_["n_iter"] = int(self.model_.n_iter_)
        self.log_["objective"] = [float(v) for v in self.model_.objective_]
        self.log_["modality_weights"] = self.modality_weights()
        self.log_["modality_calibration"] = self.modality_calibration()
        ranges = self.model_.basis_.ranges
        self.log_["context_range"] = {v: [float(ranges[i, 0]), float(ranges[i, 1])] for i, v in enumerate(CONTEXT_VARIABLES)}
        self.log_["floored_share"] = float(self.model_.floored_share_)

    def _score(self, data: MethodData) -> np.ndarray:
        X, _ = data.features.select_modalities(self.modalities)
        S = np.asarray(self.model_.decision_function(X, data.features.context()), dtype=np.float64)
        return S[:, PERSON] - np.delete(S, PERSON, axis=1).max(axis=1)

    def extrapolation(self, features) -> dict[str, dict[str, float]]:
        """How far the context of ``features`` lies outside the training range the model clips to."""
        self._require_fitted()
        return self.model_.extrapolation(self.context(features))

    def context(self, features) -> np.ndarray:
        """The context rows the model reads (for sensor weights along a run)."""
        return features.context()

    def sensor_weights(self, data: MethodData) -> SensorWeights:
        """Each sensor's share of w(e) for the person class at every row's own context (the
        report's adaptation section). ROPA+ has no multiplicative calibration factor, so none."""
        self._require_fitted()
        weights = self.model_.sensor_importance(self.context(data.features))
        return SensorWeights(sensors=list(self.model_.sensors_), weights=weights, calibration=None)

    def sensor_parts(self, data: MethodData) -> SensorParts | None:
        """The margin split by sensor at each row's own context (docs/metrics.md, "Sensor parts"):
        modality j contributes its block's part of the person score minus the other class's
        (``ROPAPlus.modality_scores``, x_j^T w(e)_j); the rest is the context's intercept
        b(e)_person - b(e)_other (``ROPAPlus.bias_at``)."""
        self._require_fitted()
        model = self.model_
        if model.layout_.n_sensors < 2 or model.n_classes_ != 2:
            return None
        X, _ = data.features.select_modalities(self.modalities)
        E = self.context(data.features)
        other = 1 - PERSON
        contrib = model.modality_scores(X, E, PERSON) - model.modality_scores(X, E, other)   # (n, m)
        rest = model.bias_at(E, PERSON) - model.bias_at(E, other)
        return SensorParts(sensors=list(model.sensors_), parts=contrib @ model.layout_.membership.T, rest=rest)

    def modality_weights(self) -> dict[str, float]:
        return named(self.model_.modality_importance(), self.modalities)

    def modality_calibration(self) -> dict[str, float]:
        return named(self.model_.modality_calibration(), self.modalities)

    def _save_extra(self, folder: Path) -> None:
        save_model_file(self.model_, folder, self.name)

    def _set_state(self, arrays, state, folder: Path) -> None:
        self.model_ = load_model_file(ROPAPlus, folder)
