"""``describe(modality, patches)``: one descriptor for a batch of patches already cut to its input size.

```python
from peac.features import describe
hog = describe("HOG", bgr)     # (n, 64, 32, 3) uint8 BGR (or (n, 64, 32) grey)  -> (n, 756)
ldb = describe("LBP", grey)    # (n, 64, 64) uint8 grey                          -> (n, 1386) of 0/1
gist = describe("GIST", grey)  # (n, 24, 24) uint8 grey                          -> (n, 512)
```

The rows are the raw descriptors (before the per-modality L2 normalization), float32.
The depth modalities (``"HOG-D"``, ``"LBP-D"``, ``"GIST-D"``) are the same functions on
patches of the depth image. ``params`` is the descriptor's own parameter set (its spec's
``params`` class: ``HogParams``, ``LdbParams``, ``GistParams``), its defaults when omitted;
the tables each set needs (OpenCV's HOG object, the LDB index arrays, the GIST filter
bank: the spec's ``build``) are built on first use and kept per thread.
``FeatureExtractor`` computes every modality through this.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from peac.errors import PeacError
from peac.features.specs import DescriptorSpec, find_modality, modality_layout

_KEPT_PER_THREAD = 16  # parameter sets whose tables one thread keeps (a process uses one or two)
_local = threading.local()


def describe(modality: str, patches: np.ndarray, params: Any | None = None) -> np.ndarray:
    """``(n, width)`` float32 raw descriptor rows of ``modality`` for ``patches`` at its input size."""
    found = find_modality(modality)
    if found is None:
        known = ", ".join(name for name, _, _ in modality_layout())
        raise PeacError(f"unknown modality {modality!r}; known: {known}")
    spec = found[0]
    if params is None:
        params = spec.params()
    elif not isinstance(params, spec.params):
        raise PeacError(f"{modality} takes {spec.params.__name__}, not {type(params).__name__}")
    patches = np.asarray(patches)
    _check(spec, patches, params)
    return spec.batch(_built(spec, params), patches, params)


def _check(spec: DescriptorSpec, patches: np.ndarray, params: Any) -> None:
    w, h = spec.patch_size(params)
    bgr = spec.source == "bgr"
    colour = bgr and patches.ndim == 4 and patches.shape[3] == 3
    if patches.dtype != np.uint8 or not (patches.ndim == 3 or colour) or patches.shape[1:3] != (h, w):
        want = f"(n, {h}, {w}) uint8" + (f" or (n, {h}, {w}, 3) uint8 BGR" if bgr else " grey")
        raise PeacError(f"{spec.name} patches must be {want}, not {patches.dtype} array of shape {patches.shape}")


def _built(spec: DescriptorSpec, params: Any):
    """The tables for ``params``, built once per thread (the GIST bank keeps scratch arrays)."""
    kept = getattr(_local, "kept", None)
    if kept is None:
        kept = _local.kept = {}
    key = (spec.section, params)
    table = kept.get(key)
    if table is None:
        problems = params.problems()
        if problems:
            raise PeacError(f"bad descriptor parameters: {'; '.join(problems)}")
        if len(kept) >= _KEPT_PER_THREAD:
            kept.clear()
        table = kept[key] = spec.build(params)
    return table
