"""The scikit-learn parameter contract shared by the ROPA estimators.

A model's parameters are exactly the arguments of its ``__init__``, each stored under its
own name; ``get_params`` reads them back, ``set_params`` refuses a name that is not one.
"""

from __future__ import annotations

import inspect


class ParamsMixin:
    """``get_params``, ``set_params`` and ``__repr__`` from the signature of ``__init__``."""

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
