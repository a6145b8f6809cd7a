"""Per-crop reference implementations of the six descriptors, written from the published code.

Each function works on one crop, with loops where the published code loops, in double
precision unless said otherwise, and shares no code with the batched path in
``peac.features`` beyond the crop rule (``peac.features.crops``) and the parameter classes.
The tests pin the batched path against these, and both against the outputs of the
published programs themselves (``tests/data/golden``).

- GIST follows ``features/LMgist.m`` of the LabelMe toolbox
  (https://github.com/CSAILVision/LabelMeToolbox, commit
  b8eb2179723d8c15a4331c1ea6da5c6cd64e75e2) line by line, with the ``prefilt``,
  ``gistGabor`` and ``downN`` it holds as subfunctions and ``features/createGabor.m``.
  ``LMgist.m`` itself sets ``boundaryExtension = 32``; here it is ``params.boundary``.
  ``LMgist.m`` computes in single precision, this in double.
- LDB follows ``lib/ldb/Ldb.cpp`` of OpenABLE (https://github.com/roberto-arroyo/OpenABLE,
  commit ec0070ed05c912340e80b941f10bf882fd207429): ``LDB::compute`` for one keypoint at
  the patch centre with angle 0, that is ``rotatedIntegralImage``, ``computeCoordinates``
  and the ``kpt.angle != -1`` branch of ``computeLdbDescriptor``, with all 1,386 tests.
- HOG is OpenCV's ``cv2.HOGDescriptor``, the published implementation itself.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import scipy.ndimage

from peac.features.crops import Pyramid, sample_patch
from peac.features.depth_image import DepthParams
from peac.features.extractor import DescriptorParams
from peac.features.gist import GistParams
from peac.features.hog import HogParams
from peac.features.ldb import LdbParams


def reference_depth_image(depth: np.ndarray, unit_m: float, params: DepthParams) -> np.ndarray:
    """Per pixel: linear map of the metric range to 254..1; holes take the farthest reading within the radius, else 0."""
    metres = depth.astype(np.float64) * unit_m
    t = (params.far_m - np.clip(metres, params.near_m, params.far_m)) / (params.far_m - params.near_m)
    value = np.floor(1 + 253 * t + 0.5)
    valid = depth > 0
    out = np.where(valid, value, 0.0)
    if params.fill_radius > 0:
        marked = np.where(valid, value, 1000.0)  # holes never win a minimum
        farthest = scipy.ndimage.minimum_filter(marked, size=2 * params.fill_radius + 1, mode="constant", cval=1000.0)
        out = np.where(~valid & (farthest < 1000.0), farthest, out)
    return out.astype(np.uint8)


def reference_hog(patch: np.ndarray, params: HogParams) -> np.ndarray:
    """OpenCV's HOG of one window-sized patch."""
    hog = cv2.HOGDescriptor(params.window, params.block, params.block_stride, params.cell, params.bins)
    return hog.compute(patch).ravel().astype(np.float64)


# -- LDB: OpenABLE lib/ldb/Ldb.cpp ---------------------------------------------------------


def _fma32(a: np.ndarray, b: np.float32, c: np.ndarray) -> np.ndarray:
    """``a * b + c`` rounded once to float32 (the product is exact in float64)."""
    return (a.astype(np.float64) * np.float64(b) + c.astype(np.float64)).astype(np.float32)


def opencv_region_gaussian(image: np.ndarray, ksize: int = 7, sigma: float = 2.0) -> np.ndarray:
    """``GaussianBlur(workingMat, workingMat, Size(7, 7), 2, 2, BORDER_REFLECT_101)`` as OpenCV runs it
    on ``LDB::compute``'s ``workingMat``, a region of a copy of the image with a reflect-101 border.

    For an image region OpenCV skips its bit-exact 8-bit Gaussian (whole images only) and
    runs its general separable filter: the float32 kernel of ``getGaussianKernel``; along
    each row the taps in order, accumulated in float32; down each column the centre tap,
    then the pairs of taps at equal distance (their two rows added first); rounded to the
    nearest integer (ties to even), saturated to 0-255. Each multiply-add is fused (rounded
    once), as OpenCV's vector code does on a CPU with FMA.
    """
    x = np.arange(ksize) - (ksize - 1) * 0.5
    taps = np.exp(-0.5 / (sigma * sigma) * x * x)
    taps = (taps * (1.0 / taps.sum())).astype(np.float32)
    r = ksize // 2
    padded = np.pad(image.astype(np.float32), r, mode="reflect")  # reflect-101
    h, w = image.shape
    rows = np.zeros((h + 2 * r, w), np.float32)
    for t in range(ksize):
        rows = _fma32(padded[:, t : t + w], taps[t], rows)
    out = (rows[r : r + h] * taps[r]).astype(np.float32)
    for k in range(1, r + 1):
        out = _fma32(rows[r + k : r + k + h] + rows[r - k : r - k + h], taps[r + k], out)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def rotated_integral_image(angle_deg: float, kpt: tuple[float, float], img: np.ndarray, patch_size: int) -> np.ndarray:
    """``rotatedIntegralImage``: the ``patch_size`` window around ``kpt``, nearest pixels, its integral image."""
    descriptor_dir = np.float32(angle_deg * (math.pi / 180))
    sin_dir, cos_dir = np.float32(math.sin(descriptor_dir)), np.float32(math.cos(descriptor_dir))
    win_offset = np.float32(int(patch_size / 2))
    win = np.zeros((patch_size, patch_size), np.int64)
    start_x = np.float32(kpt[0] - win_offset * cos_dir + win_offset * sin_dir)
    start_y = np.float32(kpt[1] - win_offset * sin_dir - win_offset * cos_dir)
    for i in range(patch_size):
        pixel_x, pixel_y = start_x, start_y
        for j in range(patch_size):
            x, y = int(pixel_x + np.float32(0.5)), int(pixel_y + np.float32(0.5))
            win[i, j] = img[y, x]
            pixel_x, pixel_y = pixel_x + cos_dir, pixel_y + sin_dir
        start_x, start_y = start_x - sin_dir, start_y + cos_dir
    integral = np.zeros((patch_size + 1, patch_size + 1), np.int64)  # integral(win, ..., CV_32S)
    integral[1:, 1:] = win.cumsum(0).cumsum(1)
    return integral


def compute_coordinates(step: int, patch_size: int) -> list[list[int]]:
    """``computeCoordinates``: per cell x1, y1, ..., x9, y9 (corners, edge middles, centre), relative to the keypoint."""
    win_size = step - 1
    half = int(patch_size / 2)
    coordinates = []
    for i in range(-half + 1, half - 2, step):
        for j in range(-half + 1, half - 2, step):
            coordinates.append([
                j, i, j + win_size, i, j, i + win_size, j + win_size, i + win_size,  # 1-4: corners
                j + win_size // 2, i, j + win_size, i + win_size // 2,  # 5: top middle, 6: right middle
                j + win_size // 2, i + win_size, j, i + win_size // 2,  # 7: bottom middle, 8: left middle
                j + win_size // 2, i + win_size // 2,  # 9: centre
            ])
    return coordinates


def reference_ldb(patch: np.ndarray, params: LdbParams) -> np.ndarray:
    """LDB bits of one ``patch x patch`` grey patch, as ``LDB::compute`` for a keypoint at its centre, angle 0."""
    # LDB::compute: level 0 of the pyramid, blurred in place
    working = opencv_region_gaussian(patch)
    # computeLdbDescriptor, kpt.angle != -1: the window's own integral image
    kpt = (float(params.patch // 2), float(params.patch // 2))
    win = rotated_integral_image(0.0, kpt, working, params.window)
    offset = params.window // 2

    def at(c, k):  # win_integral_image.at<int>(coordinates[k + 1] + offset, coordinates[k] + offset)
        return int(win[c[k + 1] + offset, c[k] + offset])

    bits = []
    for n in params.grids:
        coordinates = compute_coordinates(int(params.window / n), params.window)
        assert len(coordinates) == n * n, (params.window, n)
        sums, dxs, dys = [], [], []
        for c in coordinates:
            s = at(c, 0) + at(c, 6) - at(c, 2) - at(c, 4)
            sums.append(s)
            dxs.append(s - 2 * (at(c, 0) + at(c, 12) - at(c, 8) - at(c, 4)))
            dys.append(s - 2 * (at(c, 0) + at(c, 10) - at(c, 2) - at(c, 14)))
        for i in range(n * n):
            for j in range(i + 1, n * n):
                bits.append(1.0 if sums[i] > sums[j] else 0.0)
                bits.append(1.0 if dxs[i] > dxs[j] else 0.0)
                bits.append(1.0 if dys[i] > dys[j] else 0.0)
    bits = np.array(bits)
    if params.selected_bits and params.selected_bits < len(bits):
        # peac's fixed stand-in for TRAINING's clock-seeded rand(): a sorted subset from the seed
        keep = np.random.default_rng(params.selection_seed).choice(len(bits), params.selected_bits, replace=False)
        bits = bits[np.sort(keep)]
    return bits


# -- GIST: LabelMe toolbox features/LMgist.m -----------------------------------------------


def create_gabor(orientations_per_scale: list[int], n: tuple[int, int]) -> np.ndarray:
    """``createGabor.m``: ``(n(1), n(2), Nfilters)`` transfer functions (FFT order)."""
    nscales = len(orientations_per_scale)
    nfilters = sum(orientations_per_scale)
    param = []
    for i in range(1, nscales + 1):
        o = orientations_per_scale[i - 1]
        for j in range(1, o + 1):
            param.append([0.35, 0.3 / (1.85 ** (i - 1)), 16 * o**2 / 32**2, math.pi / o * (j - 1)])
    # [fx, fy] = meshgrid(-n(2)/2:n(2)/2-1, -n(1)/2:n(1)/2-1)
    fx, fy = np.meshgrid(np.arange(-n[1] / 2, n[1] / 2), np.arange(-n[0] / 2, n[0] / 2))
    fr = np.fft.fftshift(np.sqrt(fx**2 + fy**2))
    t = np.fft.fftshift(np.angle(fx + 1j * fy))
    G = np.zeros((n[0], n[1], nfilters))
    for i in range(nfilters):
        tr = t + param[i][3]
        tr = tr + 2 * math.pi * (tr < -math.pi) - 2 * math.pi * (tr > math.pi)
        G[:, :, i] = np.exp(-10 * param[i][0] * (fr / n[1] / param[i][1] - 1) ** 2 - 2 * param[i][2] * math.pi * tr**2)
    return G


def prefilt(img: np.ndarray, fc: float = 4) -> np.ndarray:
    """``prefilt`` (in ``LMgist.m``): whitening and local contrast normalization of a [0, 255] image."""
    w = 5
    s1 = fc / math.sqrt(math.log(2))
    # Pad images to reduce boundary artifacts
    img = np.log(img + 1)
    img = np.pad(img, w, mode="symmetric")
    sn, sm = img.shape
    n = max(sn, sm)
    n = n + n % 2
    img = np.pad(img, [(0, n - sn), (0, n - sm)], mode="symmetric")  # padarray(..., 'symmetric', 'post')
    # Filter
    fx, fy = np.meshgrid(np.arange(-n / 2, n / 2), np.arange(-n / 2, n / 2))
    gf = np.fft.fftshift(np.exp(-(fx**2 + fy**2) / (s1**2)))
    # Whitening
    output = img - np.real(np.fft.ifft2(np.fft.fft2(img) * gf))
    # Local contrast normalization (mean(output, 3) of one grey image is itself)
    localstd = np.sqrt(np.abs(np.fft.ifft2(np.fft.fft2(output**2) * gf)))
    output = output / (0.2 + localstd)
    # Crop output to have same size than the input
    return output[w : sn - w, w : sm - w]


def down_n(x: np.ndarray, N: int) -> np.ndarray:
    """``downN``: means over ``N x N`` non-overlapping blocks, ``y(xx, yy)`` = rows block xx, columns block yy."""
    nx = np.fix(np.linspace(0, x.shape[0], N + 1)).astype(int)
    ny = np.fix(np.linspace(0, x.shape[1], N + 1)).astype(int)
    y = np.zeros((N, N))
    for xx in range(N):
        for yy in range(N):
            y[xx, yy] = x[nx[xx] : nx[xx + 1], ny[yy] : ny[yy + 1]].mean()
    return y


def gist_gabor(img: np.ndarray, number_blocks: int, G: np.ndarray, be: int) -> np.ndarray:
    """``gistGabor`` (in ``LMgist.m``): block means of the Gabor energies, each filter's block in column-major order."""
    w = number_blocks
    ny, nx, nfilters = G.shape
    W = w * w
    g = np.zeros(W * nfilters)
    # pad image
    img = np.pad(img, be, mode="symmetric")
    img = np.fft.fft2(img)
    k = 0
    for n in range(nfilters):
        ig = np.abs(np.fft.ifft2(img * G[:, :, n]))
        ig = ig[be : ny - be, be : nx - be]
        v = down_n(ig, w)
        g[k : k + W] = v.reshape(W, order="F")  # reshape(v, [W N]): Matlab is column-major
        k = k + W
    return g


def reference_gist(patch: np.ndarray, params: GistParams) -> np.ndarray:
    """GIST of one grey patch as ``LMgist.m`` (NaN for a patch of one grey value, as there: 0 / 0)."""
    # convert to gray scale: the patch is grey already; LMgist takes single(mean(img, 3))
    img = patch.astype(np.float64)
    # resize and crop image to make it square: the patch has the size already
    # scale intensities to be in the range [0 255]
    img = img - img.min()
    with np.errstate(invalid="ignore"):
        img = 255 * img / img.max()
    if not np.isfinite(img).all():
        return np.full(params.width, np.nan)
    # prefiltering: local contrast scaling
    output = prefilt(img, params.prefilter_fc)
    # get gist: LMgist builds G for a square image(imageSize(1) + 2 * boundaryExtension);
    # createGabor.m's [nrows ncols] form does the same for a square and also holds others
    w, h = params.patch
    be = params.boundary
    G = create_gabor([params.orientations] * params.scales, (h + 2 * be, w + 2 * be))
    return gist_gabor(output, params.grid, G, be)


def reference_normalize(v: np.ndarray) -> np.ndarray:
    norm = math.sqrt(float(np.dot(v, v)))
    return v / norm if norm > 1e-12 else np.zeros_like(v)


def reference_features(color, depth, boxes, camera, config: dict | None = None) -> dict[str, np.ndarray]:
    """The six modalities, one crop and one descriptor at a time."""
    prm = DescriptorParams.from_config(config or {})
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    depth8 = reference_depth_image(depth, camera.depth_unit_m, prm.depth)
    images = {"color": Pyramid(color), "grey": Pyramid(grey), "depth": Pyramid(depth8)}
    out: dict[str, list] = {m: [] for m in ("HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D")}
    for box in np.asarray(boxes, np.float64).reshape(-1, 4):
        for suffix, colour_source, grey_source in (("", "color", "grey"), ("-D", "depth", "depth")):
            hog = reference_hog(sample_patch(images[colour_source], box, prm.hog.window), prm.hog)
            ldb = reference_ldb(sample_patch(images[grey_source], box, (prm.ldb.patch,) * 2), prm.ldb)
            gist = reference_gist(sample_patch(images[grey_source], box, prm.gist.patch), prm.gist)
            if np.isnan(gist).all():  # peac's one rule of its own: a flat crop's GIST is zero
                gist = np.zeros_like(gist)
            out["HOG" + suffix].append(reference_normalize(hog))
            out["LBP" + suffix].append(reference_normalize(ldb))
            out["GIST" + suffix].append(reference_normalize(gist))
    return {name: np.array(rows).reshape(len(rows), -1) for name, rows in out.items()}
