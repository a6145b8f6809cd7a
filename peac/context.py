"""What the sensors say about their own conditions, per proposal: the context columns.

A robot has these for free, beside the lux sensor, and they say *why* a sensor fails:
sunlight erases the structured-light depth image (few valid readings), darkness leaves the
color crop dim and flat (low mean and contrast), glare saturates the color frame.
``peac extract`` stores them beside the features (``peac.cache``), one value per proposal:

- ``depth_valid``: the fraction of pixels of the box with a depth reading (depth > 0);
- ``grey_mean``: the mean grey level of the box in the color image, in [0, 1];
- ``grey_std``: the standard deviation of that grey level (the crop's contrast), in [0, 0.5];
- ``saturated``: the fraction of the *frame's* color pixels with a channel at or above
  ``SATURATED`` (of 255), the same for every proposal of a frame.

A box is measured on whole pixels (``box_bounds``): its bounds are rounded outwards and
clipped to the image, so a box that reaches outside the frame is measured on the part
inside, and a box wholly outside on the nearest edge pixel. Sums over boxes come from
integral images of exact integers, so the values do not depend on how many
boxes a frame has or in which order they come.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

#: the context columns of the cache, in this order
CONTEXT_COLUMNS = ("depth_valid", "grey_mean", "grey_std", "saturated")
#: a color pixel is saturated when one of its channels reaches this value
SATURATED = 250
# up to this many pixels a frame's grey sum fits an int32 integral image
_INT32_PIXELS = (2**31 - 1) // 255
# integral images reused from frame to frame, one set per thread: allocating three
# frame-sized arrays anew costs more (page faults) than filling them
_SCRATCH = threading.local()


def box_bounds(boxes: np.ndarray, width: int, height: int) -> tuple[np.ndarray, ...]:
    """Integer pixel bounds [x0, x1) x [y0, y1) of each box, clipped to the image, never empty."""
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    x0 = np.clip(np.floor(b[:, 0]), 0, width - 1).astype(np.int64)
    y0 = np.clip(np.floor(b[:, 1]), 0, height - 1).astype(np.int64)
    x1 = np.clip(np.ceil(b[:, 0] + b[:, 2]), x0 + 1, width).astype(np.int64)
    y1 = np.clip(np.ceil(b[:, 1] + b[:, 3]), y0 + 1, height).astype(np.int64)
    return x0, y0, x1, y1


def _box_sums(integral: np.ndarray, x0, y0, x1, y1) -> np.ndarray:
    # exact integers either way: int32 sums (< 2**31 for any frame up to 8 megapixels of
    # 255s) or float64 ones (< 2**53), so the float64 result is the exact box sum
    s = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
    return s.astype(np.float64)


_CV_DEPTH = {np.int32: cv2.CV_32S, np.float64: cv2.CV_64F}


def _integral_buffers(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """This thread's (valid count, grey sum, grey square sum) integral images of an h x w frame."""
    bufs = getattr(_SCRATCH, "buffers", None)
    if bufs is None or bufs[0].shape != (h + 1, w + 1):
        plain = np.int32 if h * w <= _INT32_PIXELS else np.float64
        bufs = (np.empty((h + 1, w + 1), np.int32), np.empty((h + 1, w + 1), plain), np.empty((h + 1, w + 1), np.float64))
        _SCRATCH.buffers = bufs
    return bufs


def proposal_context(color: np.ndarray, depth: np.ndarray, boxes: np.ndarray) -> dict[str, np.ndarray]:
    """The four context columns of one frame's ``boxes`` (k, 4) x, y, w, h: ``{name: (k,) float32}``.

    ``color`` is the (H, W, 3) uint8 BGR frame, ``depth`` the (H, W) uint16 depth image
    (0 = no reading).
    """
    h, w = depth.shape
    k = len(np.asarray(boxes).reshape(-1, 4))
    if k == 0:
        return {name: np.zeros(0, np.float32) for name in CONTEXT_COLUMNS}
    x0, y0, x1, y1 = box_bounds(boxes, w, h)
    area = ((x1 - x0) * (y1 - y0)).astype(np.float64)
    # OpenCV's integral images in the narrowest exact type: a float64 plain sum takes
    # ten times as long as an int32 one, and numpy's max over the channel axis forty
    # times as long as inRange
    valid_buf, s1_buf, s2_buf = _integral_buffers(h, w)
    valid = cv2.integral((depth > 0).view(np.uint8), valid_buf, sdepth=cv2.CV_32S)
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    s1, s2 = cv2.integral2(grey, s1_buf, s2_buf, sdepth=_CV_DEPTH[s1_buf.dtype.type], sqdepth=cv2.CV_64F)
    mean = _box_sums(s1, x0, y0, x1, y1) / area
    var = np.maximum(_box_sums(s2, x0, y0, x1, y1) / area - mean ** 2, 0.0)
    # a pixel is saturated unless every channel is below SATURATED
    below = cv2.countNonZero(cv2.inRange(color, (0, 0, 0), (SATURATED - 1,) * 3))
    saturated = float(h * w - below) / (h * w)
    return {
        "depth_valid": (_box_sums(valid, x0, y0, x1, y1) / area).astype(np.float32),
        "grey_mean": (mean / 255.0).astype(np.float32),
        "grey_std": (np.sqrt(var) / 255.0).astype(np.float32),
        "saturated": np.full(k, saturated, np.float32),
    }
