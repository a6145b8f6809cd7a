"""The feature modalities: Table 1's HOG, LDB ("LBP") and GIST on the color and the depth image.

```python
fx = FeatureExtractor.from_config_file()          # the [descriptors] table of configs/features.toml
feats = fx.compute(color, depth, boxes, camera)   # {name: (k, width) float32}, in MODALITIES order
rows = describe("GIST", patches)                  # one descriptor on patches cut to its input size
```

Every descriptor is one entry of ``peac.features.specs.DESCRIPTORS``; the modality list,
the extractor and ``describe`` are read from it.
"""

from peac.features.describe import describe
from peac.features.extractor import EXTRACTOR_VERSION, MODALITIES, MODALITY_NAMES, SENSORS, FeatureExtractor, normalize_rows

__all__ = ["EXTRACTOR_VERSION", "MODALITIES", "MODALITY_NAMES", "SENSORS", "FeatureExtractor", "describe", "normalize_rows"]
