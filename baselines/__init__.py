"""Every method of Table 1 behind one interface (``peac.baselines.base``), in one registry.

>>> from peac.baselines import get_method, MethodData
>>> method = get_method("ROPA")(alpha=0.1, beta=0.1).fit(MethodData(train_features))
>>> scores = method.score(MethodData(test_features))   # > 0: person
"""

from peac.baselines.base import Method, MethodData
from peac.baselines.registry import METHODS, TABLE1_ORDER, get_method, load_method, load_methods, method_table, register

__all__ = [
    "METHODS", "TABLE1_ORDER", "Method", "MethodData", "get_method", "load_method", "load_methods",
    "method_table", "register",
]
