"""ROPA (Siva & Zhang, IJRR): objective (4), Algorithm 1 and decision rule (5).

>>> from ropa import ROPA
>>> model = ROPA(alpha=0.1, beta=0.1).fit(X, y, E, modalities=[("HOG", "color", 756), ...])
>>> scores = model.decision_function(X_test, E_test)
"""

from ropa.checks import NotFittedError
from ropa.groups import GroupLayout
from ropa.model import ROPA
from ropa.plus import ROPAPlus

__all__ = ["ROPA", "ROPAPlus", "GroupLayout", "NotFittedError"]
