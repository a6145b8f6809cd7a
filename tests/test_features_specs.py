"""The descriptor table: one contract every entry of ``peac.features.specs.DESCRIPTORS`` keeps.

Each check runs on every descriptor of the table, so a new entry is held to the rules the
extractor and the cache rely on without a test of its own being edited.
"""

from dataclasses import asdict

import numpy as np
import pytest

from peac.errors import PeacError
from peac.features import MODALITIES, FeatureExtractor, describe
from peac.features.specs import DESCRIPTORS, IMAGE_SECTIONS, SENSOR_SUFFIX, SOURCES, config_sections, find_modality

SPECS = pytest.mark.parametrize("spec", DESCRIPTORS, ids=[s.name for s in DESCRIPTORS])


def patches_for(spec, params, n, seed=0, bgr=False):
    w, h = spec.patch_size(params)
    shape = (n, h, w, 3) if bgr else (n, h, w)
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def test_names_and_sections_are_unique():
    names = [s.name for s in DESCRIPTORS]
    sections = [s.section for s in DESCRIPTORS]
    assert len(set(names)) == len(names) and len(set(sections)) == len(sections)
    assert not set(sections) & set(IMAGE_SECTIONS)
    assert len({s.params for s in DESCRIPTORS}) == len(DESCRIPTORS)
    modalities = [name for name, _ in MODALITIES]
    assert len(set(modalities)) == len(modalities)
    assert all(find_modality(name) is not None for name in modalities) and find_modality("SIFT") is None


@SPECS
def test_spec_fields_are_usable(spec):
    assert spec.source in SOURCES and spec.sensors and set(spec.sensors) <= set(SENSOR_SUFFIX)
    params = spec.params()
    assert params.problems() == [], "the defaults are the shipped values and must be usable"
    assert hash(params) == hash(spec.params())  # kept per thread, keyed by the parameter set
    w, h = spec.patch_size(params)
    assert isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0
    assert isinstance(params.width, int) and params.width > 0


@SPECS
def test_rows_have_the_width_dtype_and_no_nan(spec):
    params = spec.params()
    for sensor in spec.sensors:
        name = spec.modality(sensor)
        rows = describe(name, patches_for(spec, params, 5))
        assert rows.shape == (5, params.width) and rows.dtype == np.float32 and np.isfinite(rows).all(), name
        empty = describe(name, patches_for(spec, params, 0))
        assert empty.shape == (0, params.width) and empty.dtype == np.float32
    if spec.source == "bgr":
        rows = describe(spec.name, patches_for(spec, params, 3, bgr=True))
        assert rows.shape == (3, params.width) and np.isfinite(rows).all()


@SPECS
def test_a_row_depends_on_its_own_patch_only(spec):
    # what stacking the sensors (stack_sensors) and batching the boxes of a frame rely on
    params = spec.params()
    crops = patches_for(spec, params, 7, seed=1)
    together = describe(spec.name, crops)
    alone = np.concatenate([describe(spec.name, crops[i:i + 1]) for i in range(len(crops))])
    reversed_ = describe(spec.name, crops[::-1])[::-1]
    assert together.tobytes() == alone.tobytes() == reversed_.tobytes()


@SPECS
def test_a_flat_patch_is_the_zero_row(spec):
    # a failed sensor (all black colour, all-zero depth) must give zero vectors, not noise or NaN
    params = spec.params()
    w, h = spec.patch_size(params)
    flat = np.stack([np.full((h, w), v, np.uint8) for v in (0, 1, 128, 255)])
    assert not describe(spec.name, flat).any()


@SPECS
def test_a_section_left_out_takes_the_spec_defaults(spec):
    params = spec.params()
    recorded = FeatureExtractor({}).config[spec.section]
    assert recorded == {key: list(v) if isinstance(v, tuple) else v for key, v in asdict(params).items()}
    with pytest.raises(PeacError, match=rf"unknown key nonsense in \[descriptors\.{spec.section}\]"):
        FeatureExtractor({spec.section: {"nonsense": 1}})


@SPECS
def test_wrong_parameters_or_patches_are_one_line_errors(spec):
    other = next((s for s in DESCRIPTORS if s is not spec), None)
    params = spec.params()
    if other is not None:
        with pytest.raises(PeacError, match=f"{spec.name} takes {spec.params.__name__}, not {other.params.__name__}"):
            describe(spec.name, patches_for(spec, params, 1), other.params())
    w, h = spec.patch_size(params)
    with pytest.raises(PeacError, match=f"{spec.name} patches must be \\(n, {h}, {w}\\) uint8"):
        describe(spec.name, np.zeros((1, h + 1, w), np.uint8))
    with pytest.raises(PeacError, match=f"{spec.name} patches must be"):
        describe(spec.name, np.zeros((1, h, w), np.float32))


def test_the_config_knows_every_section_and_names_them_when_one_is_unknown():
    assert set(config_sections()) == {s.section for s in DESCRIPTORS} | set(IMAGE_SECTIONS)
    with pytest.raises(PeacError, match=r"unknown table\(s\) lbp in \[descriptors\] \(known: .*\bldb\b"):
        FeatureExtractor({"lbp": {}})
