"""GIST (Oliva-Torralba) as ``LMgist.m`` of the LabelMe toolbox computes it, on small grey patches, batched.

Per ``patch = (w, h)`` grey crop (values 0-255), step for step as ``LMgist.m`` with
``prefilt.m``, ``createGabor.m`` and ``gistGabor.m``:

1. Rescale the intensities to [0, 255]: ``I - min(I)``, then ``255 * I / max(I)``.
2. Prefilter: ``log(I + 1)``, padded by 5 pixels (symmetric), then at the end of each axis
   (symmetric again) to the even square ``n = max(h, w) + 10`` rounded up to even (34 for a
   24-pixel patch); whitened by subtracting its Gaussian low-pass
   ``exp(-(fx^2 + fy^2) / s^2)``, ``s = fc / sqrt(ln 2)`` (fx, fy in cycles per padded
   side, ``fc = 4``); divided by ``0.2 +`` the local standard deviation (the same low-pass
   of the squared result); cropped back.
3. Gabor bank in the frequency domain, on the prefiltered patch padded by ``boundary``
   pixels (symmetric): filter ``(s, o)`` (0-based) is
   ``exp(-3.5 (r / f_s - 1)^2 - 2 pi (16 n_o^2 / 32^2) dtheta^2)``, ``f_s = 0.3 / 1.85**s``,
   ``r`` the frequency in cycles per grid column count (``createGabor``'s ``fr / n(2)``),
   ``dtheta`` the angle plus ``pi * o / orientations``, wrapped to [-pi, pi].
4. Energy ``|ifft(F G)|`` over the patch (the boundary cut away), averaged over a
   ``grid x grid`` grid (edges ``fix(linspace(0, side, grid + 1))``): ``scales x orientations
   x grid^2`` values (512 by default), ordered ``(scale, orientation, grid column, grid
   row)``: LMgist's column-major ``reshape`` of each filter's block means.

Two choices differ from ``LMgist.m``, each a parameter or a documented rule:

- ``boundary`` (default 4): the LabelMe ``LMgist.m`` hard-wires ``boundaryExtension = 32``
  (a 24-pixel patch in an 88x88 grid); 4 keeps the Gabor stage on a 32x32 grid.
  ``GistParams(boundary=32)`` is the published value.
- A crop of a single grey value has no structure to describe: its GIST is zero, where
  ``LMgist.m`` divides 0 by 0 in step 1 and returns NaN.

The batched path transforms all crops of a frame with one FFT call, then, per filter, takes
the inverse transform as two matrix products restricted to the frequencies where the
filter exceeds ``SUPPORT_FLOOR`` and to the patch pixels (the boundary is never formed),
in single precision (as ``LMgist.m``), stacked over the crops: each crop's products have
one shape whatever the batch, so its GIST does not depend on the other crops. It matches ``LMgist.m`` run
in Octave to within 1e-4 on L2-normalized rows (``tests/data/golden``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.fft

PREFILTER_PAD = 5  # pixels of symmetric padding before whitening (prefilt.m's w)
MAX_BOUNDARY = 256  # gist.boundary upper bound: far beyond any use, and it bounds the FFT size
# Transfer-function values below this are dropped by the batched path: it shrinks the
# frequency boxes of the products by an eighth and moves normalized GIST by under 1e-5
# (measured on synthetic crops; 1e-3 would move it by 4e-5, 1e-2 by 6e-4).
SUPPORT_FLOOR = 1e-4
CHUNK = 64  # crops per batch (one frame's color and depth crops): bounds the scratch arrays (5 MB with the defaults)


@dataclass(frozen=True)
class GistParams:
    patch: tuple[int, int] = (24, 24)  # width, height
    boundary: int = 4  # LMgist.m hard-wires 32 (docs/features.md)
    scales: int = 4
    orientations: int = 8
    grid: int = 4
    prefilter_fc: float = 4.0

    @property
    def width(self) -> int:
        return self.scales * self.orientations * self.grid * self.grid

    def problems(self) -> list[str]:
        out = []
        if len(self.patch) != 2 or min(self.patch) < self.grid or min(self.patch) < 2:
            out.append("gist.patch must be two integers no smaller than gist.grid")
        if not 0 <= self.boundary <= MAX_BOUNDARY:
            out.append(f"gist.boundary must be between 0 and {MAX_BOUNDARY}")
        if self.scales < 1 or self.orientations < 1 or self.grid < 1:
            out.append("gist.scales, gist.orientations and gist.grid must be positive")
        if self.prefilter_fc <= 0:
            out.append("gist.prefilter_fc must be positive")
        return out


def prefilter_size(patch: tuple[int, int]) -> int:
    """``prefilt.m``'s square whitening grid: the patch padded by 5 pixels a side, rounded up to even."""
    n = max(patch) + 2 * PREFILTER_PAD
    return n + n % 2


def prefilter_factor(n: int, fc: float) -> np.ndarray:
    """The whitening low-pass along one axis, ``exp(-f^2 / s^2)`` in FFT order (f in cycles per
    ``n``): ``prefilt.m``'s ``exp(-(fx^2 + fy^2) / s^2)`` is its outer product with itself."""
    f = np.fft.fftfreq(n) * n
    s1 = fc / math.sqrt(math.log(2.0))
    return np.exp(-(f**2) / s1**2)


def prefilter_circulant(n: int, fc: float) -> np.ndarray:
    """``(n, n)``: the low-pass along one axis as a circular convolution matrix (real and symmetric).

    Filtering an ``n x n`` image with ``prefilt.m``'s transfer function in the frequency
    domain is ``C @ x @ C``.
    """
    kernel = np.real(np.fft.ifft(prefilter_factor(n, fc)))
    i = np.arange(n)
    return kernel[(i[:, None] - i[None, :]) % n]


def gabor_bank(params: GistParams) -> np.ndarray:
    """``(scales * orientations, h + 2b, w + 2b)`` transfer functions in FFT order, as ``createGabor.m``.

    Frequencies are ``-n/2 .. n/2 - 1`` cycles along each axis (half-integers for an odd
    side, as there), the radius is divided by the column count ``n(2)`` for both axes.
    """
    w, h = params.patch
    ny, nx = h + 2 * params.boundary, w + 2 * params.boundary
    fx = np.arange(nx) - nx / 2
    fy = np.arange(ny) - ny / 2
    radius = np.fft.fftshift(np.hypot(fx[None, :], fy[:, None]))
    angle = np.fft.fftshift(np.arctan2(np.broadcast_to(fy[:, None], (ny, nx)), np.broadcast_to(fx[None, :], (ny, nx))))
    n_o = params.orientations
    sharp = 16.0 * n_o**2 / 32.0**2
    bank = []
    for s in range(params.scales):
        centre = 0.3 / 1.85**s
        for o in range(n_o):
            dtheta = angle + math.pi * o / n_o
            dtheta = dtheta + 2 * math.pi * (dtheta < -math.pi) - 2 * math.pi * (dtheta > math.pi)
            bank.append(np.exp(-10.0 * 0.35 * (radius / nx / centre - 1.0) ** 2 - 2.0 * sharp * math.pi * dtheta**2))
    return np.stack(bank)


def grid_edges(size: int, n: int) -> np.ndarray:
    """Block edges ``fix(linspace(0, size, n + 1))``, as ``gistGabor.m``'s ``downN``."""
    return np.floor(np.linspace(0, size, n + 1)).astype(np.int64)


def averaging_matrix(size: int, n: int) -> np.ndarray:
    """``(size, n)``: column j averages the pixels of block j along one axis."""
    edges = grid_edges(size, n)
    m = np.zeros((size, n))
    for j in range(n):
        m[edges[j] : edges[j + 1], j] = 1.0 / (edges[j + 1] - edges[j])
    return m


def inverse_dft_rows(n: int, offset: int, size: int, freqs: np.ndarray) -> np.ndarray:
    """``(len(freqs), size)``: the inverse DFT of length ``n`` from ``freqs`` to samples ``offset..offset+size-1``."""
    samples = np.arange(offset, offset + size)
    return np.exp(2j * np.pi * np.outer(freqs, samples) / n) / n


@dataclass(frozen=True)
class GaborTerm:
    """One filter, restricted to the box of frequencies where its transfer function is not negligible.

    Indices refer to the centred spectrum (``fftshift``), where that box is contiguous.
    """

    rows: slice
    cols: slice
    transfer: np.ndarray  # (r, c) float32
    to_x: np.ndarray  # (c, w) complex64: inverse DFT along x onto the patch columns
    to_y: np.ndarray  # (r, h) complex64: inverse DFT along y onto the patch rows


@dataclass(frozen=True)
class GistBank:
    params: GistParams
    prefilter: np.ndarray = field(repr=False)  # (n, n) float32 circulant, see prefilter_circulant
    terms: tuple[GaborTerm, ...] = field(repr=False)
    average_x: np.ndarray = field(repr=False)  # (w, grid) float32
    average_y: np.ndarray = field(repr=False)  # (h, grid) float32
    # Scratch arrays for CHUNK crops, made on first use and reused by every filter and frame:
    # fresh arrays every frame cost page faults that rival the arithmetic, and one filter
    # at a time keeps its intermediate results in cache.
    _scratch: dict = field(default_factory=dict, repr=False, compare=False)

    def scratch(self) -> dict[str, np.ndarray]:
        if not self._scratch:
            w, h = self.params.patch
            support = max(t.transfer.size for t in self.terms)
            rows = max(t.transfer.shape[0] for t in self.terms)
            self._scratch.update(
                z=np.empty(CHUNK * support, np.complex64),
                along_x=np.empty(CHUNK * rows * w, np.complex64),
                response=np.empty(CHUNK * w * h, np.complex64),
                # every filter's energy, averaged over the grid for all filters at once
                energy=np.empty(CHUNK * len(self.terms) * w * h, np.float32),
            )
        return self._scratch

    @classmethod
    def build(cls, params: GistParams) -> "GistBank":
        w, h = params.patch
        b = params.boundary
        gabor = gabor_bank(params)
        ny, nx = gabor.shape[1:]
        terms = []
        for g in gabor:
            centred = np.fft.fftshift(g)
            keep = centred > SUPPORT_FLOOR
            r = np.flatnonzero(keep.any(axis=1))
            c = np.flatnonzero(keep.any(axis=0))
            rows, cols = slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)
            fy = np.arange(rows.start, rows.stop) - ny // 2
            fx = np.arange(cols.start, cols.stop) - nx // 2
            terms.append(
                GaborTerm(
                    rows,
                    cols,
                    centred[rows, cols].astype(np.float32),
                    inverse_dft_rows(nx, b, w, fx).astype(np.complex64),
                    inverse_dft_rows(ny, b, h, fy).astype(np.complex64),
                )
            )
        pre = prefilter_circulant(prefilter_size(params.patch), params.prefilter_fc)
        return cls(
            params,
            pre.astype(np.float32),
            tuple(terms),
            averaging_matrix(w, params.grid).astype(np.float32),
            averaging_matrix(h, params.grid).astype(np.float32),
        )


def _prefilter(images: np.ndarray, circulant: np.ndarray, patch: tuple[int, int]) -> np.ndarray:
    """Whitening and local contrast normalization of ``(k, h, w)`` float32 log images.

    ``prefilt.m`` filters in the frequency domain; the separable low-pass is the same
    circular convolution as two products with its circulant ``C`` (``C x C``), cheaper on
    a 34-pixel grid than FFTs of that length, and the local deviation is needed on the
    crop only (``C[crop rows] (x^2) C[:, crop columns]``).
    """
    w, h = patch
    n, p = circulant.shape[0], PREFILTER_PAD
    x = _pad_symmetric(images, p)
    if (h, w) != (n - 2 * p, n - 2 * p):  # then to the square, mirroring the padded image
        x = np.pad(x, [(0, 0), (0, n - h - 2 * p), (0, n - w - 2 * p)], mode="symmetric")
    x -= np.matmul(circulant, x @ circulant)  # whitened
    local = np.matmul(circulant[p : p + h], (x * x) @ circulant[:, p : p + w])
    return x[:, p : p + h, p : p + w] / (np.float32(0.2) + np.sqrt(np.abs(local)))


def _pad_symmetric(x: np.ndarray, p: int) -> np.ndarray:
    """``np.pad(x, [(0, 0), (p, p), (p, p)], mode="symmetric")`` (the edge pixel repeated), by
    slice copies where the pad is no wider than the image: the same array at a third of the cost."""
    k, h, w = x.shape
    if p > min(h, w):  # the reflection wraps more than once: numpy's general rule
        return np.pad(x, [(0, 0), (p, p), (p, p)], mode="symmetric")
    out = np.empty((k, h + 2 * p, w + 2 * p), x.dtype)
    out[:, p : p + h, p : p + w] = x
    out[:, :p, p : p + w] = x[:, :p][:, ::-1]
    out[:, p + h :, p : p + w] = x[:, h - p :][:, ::-1]
    out[:, :, :p] = out[:, :, p : 2 * p][:, :, ::-1]
    out[:, :, p + w :] = out[:, :, w : p + w][:, :, ::-1]
    return out


def gist_batch(bank: GistBank, patches: np.ndarray) -> np.ndarray:
    """``(k, h, w)`` uint8 grey patches -> ``(k, width)`` float32 GIST."""
    prm = bank.params
    k = len(patches)
    out = np.zeros((k, len(bank.terms), prm.grid, prm.grid), np.float32)
    if k == 0:
        return out.reshape(0, prm.width)
    flat = patches.reshape(k, prm.patch[0] * prm.patch[1])
    live = np.flatnonzero(flat.max(axis=1) != flat.min(axis=1))  # crops with some contrast
    if len(live) == 0:
        return out.reshape(k, prm.width)
    for start in range(0, len(live), CHUNK):
        rows = live[start : start + CHUNK]
        # LMgist's column-major reshape: each filter's block means column by column
        out[rows] = _gabor_energy(bank, patches[rows]).transpose(0, 1, 3, 2)
    return out.reshape(k, prm.width)


def _rescale_log(patches: np.ndarray) -> np.ndarray:
    """``log(I + 1)`` of each crop rescaled to [0, 255], in single precision as ``LMgist.m``."""
    x = patches.astype(np.float32)
    x -= x.min(axis=(1, 2), keepdims=True)
    top = x.max(axis=(1, 2), keepdims=True)  # crops with contrast only: never 0
    x *= np.float32(255.0)
    x /= top
    return np.log1p(x, out=x)


def _gabor_energy(bank: GistBank, patches: np.ndarray) -> np.ndarray:
    """``(n, h, w)`` uint8 patches with contrast -> ``(n, filters, grid rows, grid columns)`` mean energies.

    Every matrix product is stacked over the crops (``np.matmul`` on ``(n, ., .)`` operands
    makes one BLAS call per crop, all of one shape), never one product over the rows of all
    crops: BLAS kernels treat the rows at the end of a product (its remainder after the
    register blocking) with other instruction sequences, so a crop's result would depend on
    its position in the batch (1.5e-8 on an AMD EPYC). The FFT and the element-wise steps
    combine no values of two crops. A crop's GIST is thus the same bits whatever the other
    crops of the batch are.
    """
    prm = bank.params
    n, (w, h), b = len(patches), prm.patch, prm.boundary
    x = _prefilter(_rescale_log(patches), bank.prefilter, prm.patch)
    spectrum = np.fft.fftshift(scipy.fft.fft2(_pad_symmetric(x, b)), axes=(1, 2))
    # The inverse FFT of each filter as two small matrix products over the filter's support
    # only, evaluated on the patch pixels only (the boundary is never formed).
    work = bank.scratch()
    filters = len(bank.terms)
    response = work["response"][: n * w * h].reshape(n, w, h)  # x-major, reused by every filter
    energy = work["energy"][: n * filters * w * h].reshape(n, filters, w, h)
    for f, term in enumerate(bank.terms):
        r, c = term.transfer.shape
        z = work["z"][: n * r * c].reshape(n, r, c)
        along_x = work["along_x"][: n * r * w].reshape(n, r, w)
        np.multiply(spectrum[:, term.rows, term.cols], term.transfer, out=z)  # (n, r, c)
        np.matmul(z, term.to_x, out=along_x)  # (n, r, w)
        np.matmul(along_x.transpose(0, 2, 1), term.to_y, out=response)  # (n, w, h)
        np.abs(response, out=energy[:, f])
    # grid means of every filter's energy: two products per crop
    cells = np.matmul(energy.reshape(n, filters * w, h), bank.average_y).reshape(n, filters, w, prm.grid)
    cells = np.ascontiguousarray(cells.transpose(0, 1, 3, 2)).reshape(n, filters * prm.grid, w)  # grid rows, w
    return np.matmul(cells, bank.average_x).reshape(n, filters, prm.grid, prm.grid)
