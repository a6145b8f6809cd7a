"""The scikit-learn parameter contract shared by the ROPA estimators.

A model's parameters are exactly the arguments of its ``__init__``, each stored under its
own name; ``get_params`` reads them back, ``set_params`` refuses a name that is not one.
Each model declares the rule of each checked parameter (``param_rules``) and ``check_params``
applies them in that order, so the estimators (and a caller that validates a configuration
before fitting, as peac's methods do) share one wording of every rule.
"""

from __future__ import annotations

import inspect
from typing import ClassVar

import numpy as np

NONNEGATIVE = "a finite number >= 0"
POSITIVE = "a finite number > 0"
COUNT = "an iteration count >= 0"


class ParamsMixin:
    """``get_params``, ``set_params`` and ``__repr__`` from the signature of ``__init__``;
    ``check_params`` by ``param_rules`` (name -> NONNEGATIVE, POSITIVE, COUNT or a tuple of
    the allowed values)."""

    param_rules: ClassVar[dict] = {}

    def check_params(self) -> None:
        """A ValueError naming the first parameter that breaks its rule."""
        for name, rule in self.param_rules.items():
            v = getattr(self, name)
            if isinstance(rule, tuple):
                if v not in rule:
                    allowed = ", ".join(repr(r) for r in rule[:-1]) + f" or {rule[-1]!r}"
                    raise ValueError(f"{name} must be {allowed}, got {v!r}")
            elif rule == COUNT:
                if int(v) < 0:
                    raise ValueError(f"{name} must be >= 0, got {v!r}")
            elif rule == POSITIVE:
                if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                        or not np.isfinite(v) or v <= 0:
                    raise ValueError(f"{name} must be {POSITIVE}, got {v!r}")
            elif not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be {NONNEGATIVE}, got {v!r}")

    @classmethod
    def _param_names(cls) -> list[str]:
        return [p for p in inspect.signature(cls.__init__).parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict:
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params):
        valid = self._param_names()
        for name, value in params.items():
            if name not in valid:
                raise ValueError(f"{type(self).__name__} has no parameter {name!r}; valid: {', '.join(valid)}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"
