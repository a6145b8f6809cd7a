"""``FeatureExtractor``: every modality of the descriptor table for the k proposal boxes of one frame.

Per frame the shared work is done once (grey image, the depth image, one lazily built
pyramid per image); each descriptor then resamples the k boxes to its patch size and
computes all k descriptors in one batch. Each modality block is finally L2-normalized
per row (see ``normalize_rows``), so all share one value range without any
training-set statistics. Which descriptors there are, and what each reads, is
``peac.features.specs.DESCRIPTORS``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable

import cv2
import numpy as np
from threadpoolctl import ThreadpoolController

from peac.config import default_config_path, from_table, load_config
from peac.dataset import Camera
from peac.errors import PeacError
from peac.features.crops import Pyramid, sample_patches
from peac.features.depth_image import depth_to_image
from peac.features.describe import describe
from peac.features.specs import DESCRIPTORS, config_sections, find_modality, modality_layout

# Bump whenever any descriptor's output values change.
# 2: GIST as LMgist.m, LDB as OpenABLE's Ldb.cpp (tests/data/golden).
# 3: GIST's products stacked per crop (a crop's GIST no longer depends on its batch; up to 3e-8).
EXTRACTOR_VERSION = "3"

#: (modality, sensor) in column order: Table 1's HOG, LBP, GIST, HOG-D, LBP-D, GIST-D
MODALITIES: list[tuple[str, str]] = [(name, sensor) for name, sensor, _ in modality_layout()]
#: the modality names in column order, and the sensors in the order their blocks come
MODALITY_NAMES: tuple[str, ...] = tuple(name for name, _ in MODALITIES)
SENSORS: tuple[str, ...] = tuple(dict.fromkeys(sensor for _, sensor in MODALITIES))

# Rows whose norm is below this are treated as the zero vector (and stay zero).
MIN_NORM = 1e-12


class DescriptorParams:
    """The parameter set of every section of a ``[descriptors]`` table (``specs.config_sections``):
    ``params["ldb"]``, or ``params.ldb``."""

    def __init__(self, sections: dict[str, Any]):
        self.sections = dict(sections)

    def __getitem__(self, section: str) -> Any:
        return self.sections[section]

    def __getattr__(self, name: str) -> Any:
        sections = self.__dict__.get("sections", {})
        if name in sections:
            return sections[name]
        raise AttributeError(f"no [descriptors.{name}] section")

    @classmethod
    def from_config(cls, config: dict[str, Any], source: object | None = None) -> "DescriptorParams":
        """Parse a ``[descriptors]`` table, a section left out taking its defaults; anything
        unknown or unusable is a one-line PeacError."""
        if not isinstance(config, dict):
            raise PeacError("[descriptors] must be a table", path=source)
        known = config_sections()
        unknown = sorted(set(config) - set(known))
        if unknown:
            raise PeacError(f"unknown table(s) {', '.join(unknown)} in [descriptors] (known: {', '.join(sorted(known))})",
                            path=source)
        return cls({name: from_table(kind, config.get(name, {}), source, f"descriptors.{name}", whole_floats=True)
                    for name, kind in known.items()})

    def to_config(self) -> dict[str, Any]:
        """The complete table, defaults filled in: what the cache records and hashes."""
        return {name: {f.name: _plain(getattr(section, f.name)) for f in fields(section)}
                for name, section in self.sections.items()}


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def normalize_rows(block: np.ndarray) -> np.ndarray:
    """Each row divided by its L2 norm; a zero row stays zero. Returns float32."""
    block = np.asarray(block)
    wide = block.astype(np.float64)  # norms summed in double precision
    norms = np.sqrt(np.einsum("ij,ij->i", wide, wide))
    scale = np.where(norms > MIN_NORM, 1.0 / np.maximum(norms, MIN_NORM), 0.0)
    return np.asarray(block, np.float32) * scale.astype(np.float32)[:, None]


@dataclass
class Frame:
    """The per-frame images every descriptor reads: BGR and grey color, and the depth image."""

    color: Pyramid
    grey: Pyramid
    depth: Pyramid

    def image(self, sensor: str, source: str) -> Pyramid:
        """What a descriptor whose spec reads ``source`` of the color frame reads on ``sensor``."""
        if sensor == "depth":
            return self.depth
        return self.color if source == "bgr" else self.grey


class FeatureExtractor:
    """Every descriptor of the table with the parameters of one ``[descriptors]`` table.

    ``compute`` is the one call a caller needs; ``prepare`` and ``modality`` are its two
    steps, public so that a benchmark can time each descriptor on its own.
    """

    def __init__(self, config: dict[str, Any] | None = None, *, source: object | None = None):
        self.params = DescriptorParams.from_config(config or {}, source)
        self.config = self.params.to_config()
        self.version = EXTRACTOR_VERSION
        self.modalities: list[tuple[str, str, int]] = [
            (name, sensor, self.params[spec.section].width) for name, sensor, spec in modality_layout()
        ]

    def __reduce__(self):
        # OpenCV's HOG object does not pickle; rebuild from the table (process pools, Dask).
        return (type(self), (self.config,))

    @classmethod
    def from_config_file(cls, path: str | Path | None = None) -> "FeatureExtractor":
        """From the ``[descriptors]`` table of ``configs/features.toml``, or of the file at ``path``."""
        source = Path(path) if path is not None else default_config_path("features")
        config = load_config("features", path)
        if "descriptors" not in config:
            raise PeacError("no [descriptors] table", path=source)
        return cls(config["descriptors"], source=source)

    # -- per-frame shared work ------------------------------------------------------------
    def prepare(self, color: np.ndarray, depth: np.ndarray, camera: Camera) -> Frame:
        """Check the two images and build what every descriptor of this frame reads."""
        if not (isinstance(color, np.ndarray) and color.dtype == np.uint8 and color.ndim == 3 and color.shape[2] == 3):
            raise PeacError(f"color image must be (H, W, 3) uint8, not {_shape_text(color)}")
        if not (isinstance(depth, np.ndarray) and depth.dtype == np.uint16 and depth.ndim == 2):
            raise PeacError(f"depth image must be (H, W) uint16, not {_shape_text(depth)}")
        if color.shape[:2] != depth.shape:
            raise PeacError(f"color is {color.shape[1]}x{color.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}")
        if not camera.depth_unit_m > 0:
            raise PeacError(f"camera depth_unit_m must be positive, not {camera.depth_unit_m!r}")
        grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
        depth8 = depth_to_image(depth, camera.depth_unit_m, self.params.depth)
        return Frame(Pyramid(color), Pyramid(grey), Pyramid(depth8))

    # -- one modality, all boxes ----------------------------------------------------------
    def modality(self, name: str, frame: Frame, boxes: np.ndarray) -> np.ndarray:
        """The raw (not yet normalized) ``(k, width)`` block of modality ``name``."""
        found = find_modality(name)
        if found is None:
            raise KeyError(f"unknown modality {name!r}")
        spec, sensor = found
        params = self.params[spec.section]
        return describe(name, sample_patches(frame.image(sensor, spec.source), boxes, spec.patch_size(params)), params)

    def compute(self, color: np.ndarray, depth: np.ndarray, boxes: np.ndarray, camera: Camera,
                modalities: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """Every modality (or those named in ``modalities``, in this extractor's order) for
        ``boxes`` ``(k, 4)`` x, y, w, h: ``{name: (k, width) float32}``, L2-normalized rows.

        A modality's values do not depend on which others are computed beside it."""
        boxes = check_boxes(boxes)
        wanted = [name for name, _, _ in self.modalities if modalities is None or name in set(modalities)]
        with one_blas_thread():
            frame = self.prepare(color, depth, camera)
            raw = self._stacked_sensors(frame, boxes, wanted)
            return {name: normalize_rows(raw[name] if name in raw else self.modality(name, frame, boxes))
                    for name in wanted}

    def _stacked_sensors(self, frame: Frame, boxes: np.ndarray, wanted: list[str]) -> dict[str, np.ndarray]:
        """The modalities of a ``stack_sensors`` descriptor (GIST and GIST-D) as one batch: one
        call of each vectorized step for all its sensors (a row depends on its own patch only)."""
        out: dict[str, np.ndarray] = {}
        k = len(boxes)
        for spec in DESCRIPTORS:
            names = [spec.modality(sensor) for sensor in spec.sensors]
            if not spec.stack_sensors or len(names) < 2 or not set(names) <= set(wanted):
                continue
            params = self.params[spec.section]
            size = spec.patch_size(params)
            rows = describe(names[0], np.concatenate([sample_patches(frame.image(sensor, spec.source), boxes, size)
                                                      for sensor in spec.sensors]), params)
            out.update((name, rows[i * k:(i + 1) * k]) for i, name in enumerate(names))
        return out


@lru_cache(maxsize=1)
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread():
    """A context with BLAS on one thread: the GIST products are small, and OpenBLAS threads
    on small products cost far more than they save (extraction is parallel across processes)."""
    return _controller().limit(limits=1, user_api="blas")


def check_boxes(boxes: Any) -> np.ndarray:
    """``(k, 4)`` finite x, y, w, h as float64 (the crop rule reads a side below one pixel as one)."""
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 4), np.float64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise PeacError(f"boxes must be (k, 4) x, y, w, h, not shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise PeacError("boxes hold a NaN or infinite value")
    return arr


def _shape_text(a: Any) -> str:
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__
