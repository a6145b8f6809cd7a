"""The descriptor table: what peac knows about each descriptor, in one entry per descriptor.

The extractor, ``describe``, the ``[descriptors]`` config, the modality list (and through
it the cache's columns and the single-modality methods of the registry) and the
descriptor tests all read ``DESCRIPTORS``. Adding a descriptor is its module plus one
entry here (docs/adding-a-descriptor.md).

A spec's ``name`` is the modality's name in Table 1 and everywhere after it (cache
columns, methods, report rows); its ``section`` names its table under ``[descriptors]``
and its parameters in the cache's record, after the algorithm the module computes. The
two differ once: Table 1 says "LBP" for what is LDB (Arroyo et al. 2015), so the entry
``LDB`` pairs the name ``"LBP"`` with the section ``ldb``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from peac.features.depth_image import DepthParams
from peac.features.gist import GistBank, GistParams, gist_batch
from peac.features.hog import HogParams, hog_batch
from peac.features.ldb import LdbLayout, LdbParams, ldb_batch

#: the sensors in the order their modality blocks come, and what each adds to a descriptor's name
SENSOR_SUFFIX: dict[str, str] = {"color": "", "depth": "-D"}
#: the sections of [descriptors] that are no descriptor: the depth image every depth modality reads
IMAGE_SECTIONS: dict[str, type] = {"depth": DepthParams}
#: what a descriptor may read of the color frame (on the depth sensor it reads the depth image)
SOURCES = ("bgr", "grey")


@dataclass(frozen=True)
class DescriptorSpec:
    """One descriptor: its names, its parameters, and how a batch of patches becomes rows.

    ``params`` is a frozen dataclass whose defaults are the shipped values (a section the
    config leaves out takes them); it has ``width`` (values a row) and ``problems()`` (what
    makes a parameter set unusable, each naming its ``section.key``). ``patch_size(params)``
    is ``(width, height)`` of one patch; ``build(params)`` makes the tables ``batch`` reads
    (built once per parameter set and thread, so they may keep scratch arrays);
    ``batch(tables, patches, params)`` turns ``(n, h, w)`` uint8 patches (``(n, h, w, 3)``
    BGR too when ``source`` is ``"bgr"``) into ``(n, width)`` float32 raw rows, each row
    depending on its own patch only. ``stack_sensors`` computes the patches of all its
    sensors in one ``batch`` call (worth it where a call's fixed cost is large, as GIST's).
    """

    name: str
    section: str
    params: type
    patch_size: Callable[[Any], tuple[int, int]]
    build: Callable[[Any], Any]
    batch: Callable[[Any, np.ndarray, Any], np.ndarray]
    source: str = "grey"
    sensors: tuple[str, ...] = tuple(SENSOR_SUFFIX)
    stack_sensors: bool = False

    def modality(self, sensor: str) -> str:
        """The modality's name on ``sensor``: ``"LBP"``, ``"LBP-D"``."""
        return self.name + SENSOR_SUFFIX[sensor]


HOG = DescriptorSpec(
    name="HOG", section="hog", params=HogParams,
    patch_size=lambda p: p.window,
    build=HogParams.descriptor,
    batch=lambda hog, patches, p: hog_batch(hog, patches, p.width),
    source="bgr",
)
LDB = DescriptorSpec(
    name="LBP", section="ldb", params=LdbParams,
    patch_size=lambda p: (p.patch, p.patch),
    build=LdbLayout.build,
    batch=lambda layout, patches, p: ldb_batch(layout, patches),
)
GIST = DescriptorSpec(
    name="GIST", section="gist", params=GistParams,
    patch_size=lambda p: p.patch,
    build=GistBank.build,
    batch=lambda bank, patches, p: gist_batch(bank, patches),
    stack_sensors=True,
)

#: every descriptor, in the order of their blocks within a sensor (Table 1's)
DESCRIPTORS: tuple[DescriptorSpec, ...] = (HOG, LDB, GIST)


def modality_layout() -> list[tuple[str, str, DescriptorSpec]]:
    """``(modality, sensor, spec)`` in column order: sensor by sensor, descriptors in table order."""
    return [(spec.modality(sensor), sensor, spec) for sensor in SENSOR_SUFFIX for spec in DESCRIPTORS if sensor in spec.sensors]


def find_modality(name: str) -> tuple[DescriptorSpec, str] | None:
    """The spec and sensor of modality ``name``, or None when no descriptor makes it."""
    return _by_modality().get(name)


@lru_cache(maxsize=1)
def _by_modality() -> dict[str, tuple[DescriptorSpec, str]]:
    # built on first use: the extractor asks twice per modality and frame
    return {modality: (spec, sensor) for modality, sensor, spec in modality_layout()}


def config_sections() -> dict[str, type]:
    """The tables ``[descriptors]`` may hold, section -> parameters class."""
    return {**{spec.section: spec.params for spec in DESCRIPTORS}, **IMAGE_SECTIONS}
