"""GIST: the batched path matches the line-by-line LMgist.m reference, and responds to contrast, place, orientation and scale as LMgist does."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from peac.features.extractor import normalize_rows
from peac.features.gist import CHUNK, GistBank, GistParams, _pad_symmetric, gist_batch, prefilter_circulant, prefilter_factor
from tests.reference_descriptors import reference_gist, reference_normalize

GOLDEN = Path(__file__).parent / "data" / "golden"
TOLERANCE = 1e-4  # on L2-normalized vectors (float32 and the dropped filter tails)


def grating(size, period, vertical_stripes=True):
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w]
    t = xx if vertical_stripes else yy
    return np.round(127.5 + 100 * np.sin(2 * np.pi * t / period)).astype(np.uint8)


@pytest.mark.parametrize(
    "params",
    [
        GistParams(),
        GistParams(boundary=32),  # LMgist.m's own boundary extension
        GistParams(patch=(32, 48), boundary=8),
        GistParams(patch=(30, 26), boundary=3, grid=3),
        GistParams(patch=(25, 25), boundary=4, grid=3),  # odd sides: createGabor's half-integer frequencies
    ],
)
def test_batched_matches_reference(params):
    rng = np.random.default_rng(5)
    w, h = params.patch
    patches = np.stack([cv2.GaussianBlur(x, (3, 3), 1.0) for x in rng.integers(0, 256, (5, h, w), dtype=np.uint8)])
    fast = gist_batch(GistBank.build(params), patches)
    ref = np.stack([reference_gist(p, params) for p in patches])
    assert fast.shape == (5, params.width) and fast.dtype == np.float32
    np.testing.assert_allclose(fast, ref, rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(normalize_rows(fast), np.stack([reference_normalize(r) for r in ref]), atol=TOLERANCE)


def test_default_width_is_that_of_lmgist():
    # LMgist.m's output for the paper's settings (tests/data/golden: 20 crops x 512 values)
    golden = np.load(GOLDEN / "reference.npz")["gist_b4"]
    params = GistParams()
    patches = np.load(GOLDEN / "crops.npz")["gist"][:2]
    assert params.width == golden.shape[1] == gist_batch(GistBank.build(params), patches).shape[1]


def energy_by_orientation(values, params):
    return values.reshape(params.scales, params.orientations, -1).sum(axis=(0, 2))


def test_orientation_selectivity_on_gratings():
    params = GistParams()
    bank = GistBank.build(params)
    vertical = gist_batch(bank, grating(params.patch, 4.0, vertical_stripes=True)[None])[0]
    horizontal = gist_batch(bank, grating(params.patch, 4.0, vertical_stripes=False)[None])[0]
    # stripes varying along x excite orientation 0, along y orientation n/2 (90 degrees)
    assert np.argmax(energy_by_orientation(vertical, params)) == 0
    assert np.argmax(energy_by_orientation(horizontal, params)) == params.orientations // 2
    e = energy_by_orientation(vertical, params)
    assert e[0] > 5 * e[params.orientations // 2]


def test_scale_selectivity_on_gratings():
    # coarser gratings move the energy to coarser scales (the centres of scales 0-3 are
    # periods of 3.3, 6.2, 11.4 and 21.1 pixels); the finest excites scale 0 most
    params = GistParams()
    bank = GistBank.build(params)
    mean_scale = []
    for period in (1 / 0.3, 1 / 0.162, 1 / 0.088, 1 / 0.0475):
        energy = gist_batch(bank, grating(params.patch, period)[None])[0].reshape(params.scales, -1).sum(axis=1)
        mean_scale.append(float(np.arange(params.scales) @ energy / energy.sum()))
        if period < 4:
            assert np.argmax(energy) == 0
    assert np.all(np.diff(mean_scale) > 0.2), mean_scale


def test_flat_patch_is_zero_where_lmgist_gives_nan():
    params = GistParams()
    flat = np.full((1, 24, 24), 90, np.uint8)
    assert not gist_batch(GistBank.build(params), flat).any()
    assert np.isnan(reference_gist(flat[0], params)).all()  # LMgist.m: 255 * 0 / 0


def test_contrast_is_rescaled_to_the_full_range_first():
    # LMgist.m stretches every crop to [0, 255] before log(1 + I): a low-contrast crop and
    # its exact stretch give the same GIST
    rng = np.random.default_rng(2)
    low = cv2.GaussianBlur(rng.integers(0, 6, (24, 24), dtype=np.uint8), (3, 3), 1.0)
    low[0, 0], low[1, 1] = 0, 5
    stretched = (low.astype(np.int64) * 51).astype(np.uint8)  # 0..5 -> 0..255 exactly
    bank = GistBank.build(GistParams())
    a, b = gist_batch(bank, np.stack([low + 100, stretched]))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert np.abs(b).max() > 0.01


def test_each_filter_lists_its_block_means_column_by_column():
    # structure in the top-right block only (grid row 0, column 3): LMgist's column-major
    # reshape puts it at 3 * grid + 0 of each filter's 16 values
    params = GistParams()
    patch = np.full((24, 24), 128, np.uint8)
    patch[:6, 18:] = grating((6, 6), 3.0)
    values = gist_batch(GistBank.build(params), patch[None])[0].reshape(-1, params.grid**2)
    assert np.argmax(values.sum(axis=0)) == 3 * params.grid + 0


def test_many_crops_are_processed_in_bounded_chunks():
    params = GistParams()
    bank = GistBank.build(params)
    rng = np.random.default_rng(9)
    patches = rng.integers(0, 256, (CHUNK + 6, 24, 24), dtype=np.uint8)
    patches[3] = 40  # a flat crop among them
    whole = gist_batch(bank, patches)
    assert not whole[3].any()
    np.testing.assert_array_equal(whole[-6:], gist_batch(bank, patches[-6:]))  # see the test below
    np.testing.assert_allclose(whole[:2], np.stack([reference_gist(p, params) for p in patches[:2]]), rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("params", [GistParams(), GistParams(patch=(30, 26), boundary=3, grid=3)])
def test_a_crops_gist_is_the_same_bits_whatever_the_rest_of_its_batch(params):
    """Bit equality is what the code guarantees here: every product is stacked per crop, so a
    crop's arithmetic has one shape whatever its neighbours (one product over the rows of all
    crops gave a crop 1.5e-8 apart at another position on an AMD EPYC)."""
    bank = GistBank.build(params)
    w, h = params.patch
    rng = np.random.default_rng(4)
    patches = cv2.GaussianBlur(rng.integers(0, 256, (CHUNK + 9, h, w), dtype=np.uint8).transpose(1, 2, 0), (3, 3), 1.0)
    patches = np.ascontiguousarray(patches.transpose(2, 0, 1))
    patches[5] = 17  # a flat crop shifts the positions of the crops after it
    whole = gist_batch(bank, patches)
    alone = np.concatenate([gist_batch(bank, patches[i : i + 1]) for i in range(len(patches))])
    order = rng.permutation(len(patches))
    for other in (alone, gist_batch(bank, patches[::-1])[::-1], gist_batch(bank, patches[order])[np.argsort(order)],
                  np.concatenate([gist_batch(bank, patches[:7]), gist_batch(bank, patches[7:])])):
        assert other.tobytes() == whole.tobytes()


def test_the_prefilter_circulant_is_prefilts_frequency_domain_lowpass():
    # prefilt.m's fc is the half-amplitude frequency of a Gaussian in the radius: gain 1 at DC,
    # 1/2 at fc cycles along one axis, 1/4 at (fc, fc) and 1/16 at 2 fc; FFT order (0, 1, ..., -1)
    n, fc = 34, 4.0
    x = np.random.default_rng(1).random((n, n))
    g = prefilter_factor(n, fc)
    gain = np.outer(g, g)
    np.testing.assert_allclose([gain[0, 0], gain[4, 0], gain[0, -4], gain[4, 4], gain[8, 0]],
                               [1.0, 0.5, 0.5, 0.25, 1 / 16], rtol=1e-12)
    np.testing.assert_array_equal(g[1:], g[1:][::-1])  # f and -f alike
    by_fft = np.real(np.fft.ifft2(np.fft.fft2(x) * np.outer(g, g)))
    c = prefilter_circulant(n, fc)
    np.testing.assert_allclose(c @ x @ c, by_fft, rtol=0, atol=1e-12)


@pytest.mark.parametrize("shape", [(3, 24, 24), (2, 7, 9), (1, 1, 1)])
@pytest.mark.parametrize("pad", [0, 1, 4, 5, 9, 30])
def test_symmetric_pad_is_numpys(shape, pad):
    x = np.random.default_rng(pad).random(shape).astype(np.float32)
    got = _pad_symmetric(x, pad)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, np.pad(x, [(0, 0), (pad, pad), (pad, pad)], mode="symmetric"))
