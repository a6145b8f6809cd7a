"""``describe(modality, patches)``: one descriptor for a batch of patches already cut to its input size.

```python
from peac.features import describe
hog = describe("HOG", bgr)     # (n, 64, 32, 3) uint8 BGR (or (n, 64, 32) grey)  -> (n, 756)
ldb = describe("LBP", grey)    # (n, 64, 64) uint8 grey                          -> (n, 1386) of 0/1
gist = describe("GIST", grey)  # (n, 24, 24) uint8 grey                          -> (n, 512)
```

The rows are the raw descriptors (before the per-modality L2 normalization), float32.
The depth modalities (``"HOG-D"``, ``"LBP-D"``, ``"GIST-D"``) are the same functions on
patches of the depth image. ``params`` is the descriptor's own parameter set
(``HogParams``, ``LdbParams``, ``GistParams``), its defaults when omitted; the tables each
set needs (OpenCV's HOG object, the LDB index arrays, the GIST filter bank) are built on
first use and kept per thread. ``FeatureExtractor`` computes every modality through this.
"""

from __future__ import annotations

import threading
from typing import Union

import numpy as np

from peac.errors import PeacError
from peac.features.gist import GistBank, GistParams, gist_batch
from peac.features.hog import HogParams, hog_batch
from peac.features.ldb import LdbLayout, LdbParams, ldb_batch

DescriptorParamsT = Union[HogParams, LdbParams, GistParams]
KINDS: dict[str, type] = {"HOG": HogParams, "LBP": LdbParams, "GIST": GistParams}
_KEPT_PER_THREAD = 16  # parameter sets whose tables one thread keeps (a process uses one or two)
_local = threading.local()


def describe(modality: str, patches: np.ndarray, params: DescriptorParamsT | None = None) -> np.ndarray:
    """``(n, width)`` float32 raw descriptor rows of ``modality`` for ``patches`` at its input size."""
    kind = modality.removesuffix("-D")
    if kind not in KINDS:
        raise PeacError(f"unknown modality {modality!r}; known: HOG, LBP, GIST (and -D)")
    if params is None:
        params = KINDS[kind]()
    elif not isinstance(params, KINDS[kind]):
        raise PeacError(f"{modality} takes {KINDS[kind].__name__}, not {type(params).__name__}")
    patches = np.asarray(patches)
    _check(kind, patches, params)
    built = _built(params)
    if kind == "HOG":
        return hog_batch(built, patches, params.width)
    if kind == "LBP":
        return ldb_batch(built, patches)
    return gist_batch(built, patches)


def input_shape(kind: str, params: DescriptorParamsT) -> tuple[int, int]:
    """``(height, width)`` of one patch of descriptor ``kind``."""
    if kind == "HOG":
        return params.window[1], params.window[0]
    if kind == "LBP":
        return params.patch, params.patch
    return params.patch[1], params.patch[0]


def _check(kind: str, patches: np.ndarray, params: DescriptorParamsT) -> None:
    h, w = input_shape(kind, params)
    colour = kind == "HOG" and patches.ndim == 4 and patches.shape[3] == 3
    if patches.dtype != np.uint8 or not (patches.ndim == 3 or colour) or patches.shape[1:3] != (h, w):
        want = f"(n, {h}, {w}) uint8" + (f" or (n, {h}, {w}, 3) uint8 BGR" if kind == "HOG" else " grey")
        raise PeacError(f"{kind} patches must be {want}, not {patches.dtype} array of shape {patches.shape}")


def _built(params: DescriptorParamsT):
    """The tables for ``params``, built once per thread (the GIST bank keeps scratch arrays)."""
    kept = getattr(_local, "kept", None)
    if kept is None:
        kept = _local.kept = {}
    table = kept.get(params)
    if table is None:
        problems = params.problems()
        if problems:
            raise PeacError(f"bad descriptor parameters: {'; '.join(problems)}")
        if len(kept) >= _KEPT_PER_THREAD:
            kept.clear()
        table = kept[params] = _build(params)
    return table


def _build(params: DescriptorParamsT):
    if isinstance(params, HogParams):
        return params.descriptor()
    if isinstance(params, LdbParams):
        return LdbLayout.build(params)
    return GistBank.build(params)


