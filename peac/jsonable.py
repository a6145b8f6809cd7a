"""Plain JSON values from what the toolkit holds (numpy scalars and arrays, tuples, paths):
the one cleaning step before a ``write_json`` or a comparison with a file read back."""

from __future__ import annotations

import math
from pathlib import PurePath

import numpy as np


def jsonable(obj, digits: int | None = None):
    """``obj`` as JSON reads it back: dicts with str keys, lists for tuples and arrays, Python
    numbers for numpy's, paths as text.

    With ``digits``, floats are rounded to that many decimals and NaN and inf become null, so a
    report is stable across platforms; without, they pass unchanged (``write_json`` refuses NaN).
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v, digits) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, digits) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), digits)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, PurePath):
        return str(obj)
    if digits is not None and isinstance(obj, float):
        return round(obj, digits) if math.isfinite(obj) else None
    return obj
