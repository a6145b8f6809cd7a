"""An independent darknet YOLO in plain numpy and loops, written from darknet's C code
(``parse_network_cfg``, ``forward_convolutional_layer``, ``forward_maxpool_layer``,
``upsample``, ``route``, ``get_yolo_box``, ``letterbox_image``, ``resize_image``,
``correct_yolo_boxes``), to check the YOLO adapter without using it: no OpenCV, none of
``peac.baselines.yolo``. Also writes small random darknet models into a folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_cfg(text: str) -> list[tuple[str, dict[str, str]]]:
    sections = []
    for line in text.splitlines():
        line = line.split("#")[0].strip()
        if line.startswith("["):
            sections.append((line.strip("[]"), {}))
        elif "=" in line:
            k, v = line.split("=", 1)
            sections[-1][1][k.strip()] = v.strip()
    return sections


# --- darknet's image code, a pixel at a time ------------------------------------------
def resize_image(im: np.ndarray, w: int, h: int) -> np.ndarray:
    """``resize_image`` of image.c on a (C, H, W) float32 image, loop for loop."""
    c, ih, iw = im.shape
    part = np.zeros((c, ih, w), np.float32)
    w_scale = np.float32(iw - 1) / np.float32(w - 1)
    h_scale = np.float32(ih - 1) / np.float32(h - 1)
    for k in range(c):
        for r in range(ih):
            for col in range(w):
                if col == w - 1 or iw == 1:
                    val = im[k, r, iw - 1]
                else:
                    sx = np.float32(col) * w_scale
                    ix = int(sx)
                    dx = np.float32(sx - np.float32(ix))
                    val = (np.float32(1) - dx) * im[k, r, ix] + dx * im[k, r, ix + 1]
                part[k, r, col] = val
    out = np.zeros((c, h, w), np.float32)
    for k in range(c):
        for r in range(h):
            sy = np.float32(r) * h_scale
            iy = int(sy)
            dy = np.float32(sy - np.float32(iy))
            for col in range(w):
                out[k, r, col] = (np.float32(1) - dy) * part[k, iy, col]
            if r == h - 1 or ih == 1:
                continue
            for col in range(w):
                out[k, r, col] += dy * part[k, iy + 1, col]
    return out


def new_size(w: int, h: int, netw: int, neth: int) -> tuple[int, int]:
    if netw / w < neth / h:
        return netw, (h * netw) // w
    return (w * neth) // h, neth


def letterbox_image(bgr: np.ndarray, netw: int, neth: int) -> np.ndarray:
    """(3, neth, netw) RGB float32: the frame as stb_image loads it (RGB / 255), resized, on 0.5 grey."""
    im = (bgr[:, :, ::-1].astype(np.float32) / np.float32(255)).transpose(2, 0, 1)
    h, w = bgr.shape[:2]
    nw, nh = new_size(w, h, netw, neth)
    boxed = np.full((3, neth, netw), 0.5, np.float32)
    dx, dy = (netw - nw) // 2, (neth - nh) // 2
    boxed[:, dy : dy + nh, dx : dx + nw] = resize_image(im, nw, nh)
    return boxed


# --- the network ----------------------------------------------------------------------
def _conv(x: np.ndarray, kernels: np.ndarray, stride: int, pad: int) -> np.ndarray:
    c, h, w = x.shape
    f, _, k, _ = kernels.shape
    xp = np.zeros((c, h + 2 * pad, w + 2 * pad), np.float64)
    xp[:, pad : pad + h, pad : pad + w] = x
    oh, ow = (h + 2 * pad - k) // stride + 1, (w + 2 * pad - k) // stride + 1
    out = np.zeros((f, oh, ow))
    for i in range(k):
        for j in range(k):
            patch = xp[:, i : i + stride * oh : stride, j : j + stride * ow : stride]  # (c, oh, ow)
            out += np.tensordot(kernels[:, :, i, j], patch, axes=(1, 0))
    return out


def _maxpool(x: np.ndarray, size: int, stride: int, padding: int) -> np.ndarray:
    """The max over each window; cells outside the input (the padding) never win."""
    c, h, w = x.shape
    oh, ow = (h + padding - size) // stride + 1, (w + padding - size) // stride + 1
    off = -(padding // 2)  # C's -padding / 2 truncates toward zero
    out = np.full((c, oh, ow), -np.inf)
    for n in range(size):
        for m in range(size):
            for i in range(oh):
                y = off + i * stride + n
                if not 0 <= y < h:
                    continue
                for j in range(ow):
                    xx = off + j * stride + m
                    if 0 <= xx < w:
                        out[:, i, j] = np.maximum(out[:, i, j], x[:, y, xx])
    return out


def forward(cfg_text: str, weights: bytes, image: np.ndarray) -> list[dict]:
    """The YOLO heads of the network on a (3, H, W) input: for each [yolo] layer, its input
    (A (5 + C), h, w), its anchors (w, h) in input pixels, classes, and the input's size."""
    sections = read_cfg(cfg_text)
    major, minor, _ = np.frombuffer(weights[:12], np.int32)
    header = 20 if (major * 10 + minor) >= 2 and major < 1000 and minor < 1000 else 16
    params = np.frombuffer(weights[header:], np.float32).astype(np.float64)
    at = 0

    def take(n):
        nonlocal at
        out = params[at : at + n]
        at += n
        return out

    x = image.astype(np.float64)
    outputs, heads = [], []
    for kind, o in sections[1:]:
        if kind == "convolutional":
            f, k, s = int(o["filters"]), int(o.get("size", 1)), int(o.get("stride", 1))
            pad = k // 2 if int(o.get("pad", 0)) else int(o.get("padding", 0))
            bn = int(o.get("batch_normalize", 0))
            biases = take(f)
            if bn:
                scales, mean, var = take(f), take(f), take(f)
            kernels = take(f * x.shape[0] * k * k).reshape(f, x.shape[0], k, k)
            x = _conv(x, kernels, s, pad)
            if bn:
                x = (x - mean[:, None, None]) / (np.sqrt(var[:, None, None]) + 0.000001) * scales[:, None, None]
            x = x + biases[:, None, None]
            if o.get("activation") == "leaky":
                x = np.where(x > 0, x, 0.1 * x)
        elif kind == "maxpool":
            size, stride = int(o.get("size", 1)), int(o.get("stride", 1))
            x = _maxpool(x, size, stride, int(o.get("padding", size - 1)))
        elif kind == "upsample":
            s = int(o.get("stride", 2))
            x = x.repeat(s, axis=1).repeat(s, axis=2)
        elif kind == "route":
            idx = [int(v) for v in o["layers"].split(",")]
            x = np.concatenate([outputs[v if v >= 0 else len(outputs) + v] for v in idx], axis=0)
        elif kind == "yolo":
            anchors = np.array([float(v) for v in o["anchors"].split(",")]).reshape(-1, 2)
            mask = [int(v) for v in o["mask"].split(",")]
            heads.append({"input": x, "anchors": anchors[mask], "classes": int(o["classes"]),
                          "net": (image.shape[2], image.shape[1])})
        else:
            raise ValueError(kind)
        outputs.append(x)
    assert at == len(params), "the weights file holds more than the cfg reads"
    return heads


def yolo_boxes(heads: list[dict], person: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``get_yolo_box`` and the person probability (objectness x class) of every cell and
    anchor of every head: (N, 4) cx, cy, w, h relative to the input, (N,) probabilities."""
    boxes, probs = [], []
    sig = lambda v: 1 / (1 + np.exp(-v))  # noqa: E731
    for head in heads:
        x, (netw, neth), nc = head["input"], head["net"], head["classes"]
        _, lh, lw = x.shape
        i, j = np.meshgrid(np.arange(lh), np.arange(lw), indexing="ij")
        for n, (aw, ah) in enumerate(head["anchors"]):
            t = x[n * (5 + nc) : (n + 1) * (5 + nc)]
            boxes.append(np.stack([(j + sig(t[0])) / lw, (i + sig(t[1])) / lh,
                                   np.exp(t[2]) * aw / netw, np.exp(t[3]) * ah / neth], axis=-1).reshape(-1, 4))
            probs.append((sig(t[4]) * sig(t[5 + person])).reshape(-1))
    return np.concatenate(boxes), np.concatenate(probs)


def correct_yolo_boxes(boxes: np.ndarray, w: int, h: int, netw: int, neth: int) -> np.ndarray:
    """Relative cx, cy, w, h in the letterboxed input -> x0, y0, w, h in frame pixels."""
    nw, nh = new_size(w, h, netw, neth)
    out = []
    for bx, by, bw, bh in boxes:
        bx = (bx - (netw - nw) / 2.0 / netw) / (nw / netw)
        by = (by - (neth - nh) / 2.0 / neth) / (nh / neth)
        bw, bh = bw * netw / nw, bh * neth / nh
        out.append([(bx - bw / 2) * w, (by - bh / 2) * h, bw * w, bh * h])
    return np.array(out).reshape(-1, 4)


def nms(boxes: np.ndarray, probs: np.ndarray, thresh: float, iou_max: float) -> list[int]:
    """``do_nms_sort`` for one class: by probability, drop a box overlapping a kept one by > iou_max."""
    order = [i for i in np.argsort(-probs, kind="stable") if probs[i] > thresh]
    kept = []
    for i in order:
        x0, y0, w0, h0 = boxes[i]
        ok = True
        for j in kept:
            x1, y1, w1, h1 = boxes[j]
            iw = max(0.0, min(x0 + w0, x1 + w1) - max(x0, x1))
            ih = max(0.0, min(y0 + h0, y1 + h1) - max(y0, y1))
            inter = iw * ih
            if inter / (w0 * h0 + w1 * h1 - inter) > iou_max:
                ok = False
                break
        if ok:
            kept.append(i)
    return kept


# --- small random models --------------------------------------------------------------
TINY_CFG = """[net]
width=64
height=64
channels=3

[convolutional]
batch_normalize=1
filters=8
size=3
stride=1
pad=1
activation=leaky

[maxpool]
size=2
stride=2

[convolutional]
batch_normalize=1
filters=8
size=3
stride=1
pad=1
activation=leaky

[maxpool]
size=2
stride=2

[convolutional]
batch_normalize=1
filters=16
size=3
stride=1
pad=1
activation=leaky

[maxpool]
size=2
stride=1

[convolutional]
size=1
stride=1
pad=1
filters=21
activation=linear

[yolo]
mask = 3,4,5
anchors = 6,8, 10,14, 14,20, 20,30, 28,40, 40,52
classes=2
num=6

[route]
layers = -3

[convolutional]
batch_normalize=1
filters=4
size=1
stride=1
pad=1
activation=leaky

[upsample]
stride=2

[route]
layers = -1, 2

[convolutional]
size=1
stride=1
pad=1
filters=21
activation=linear

[yolo]
mask = 0,1,2
anchors = 6,8, 10,14, 14,20, 20,30, 28,40, 40,52
classes=2
num=6
"""


def write_tiny_model(folder: Path, seed: int = 0, stem: str = "tiny") -> tuple[Path, Path]:
    """A two-head YOLO of 2 classes as darknet writes it: ``stem.cfg`` and ``stem.weights``
    (header 0.2.0, 64-bit images seen; then each convolution's biases, batch-norm scales,
    means, variances, kernels), random weights, positive variances."""
    rng = np.random.default_rng(seed)
    parts = [np.array([0, 2, 0], np.int32).tobytes(), np.array([0], np.uint64).tobytes()]
    c = [3]  # channels after each layer, c[k + 1] for layer k
    for kind, o in read_cfg(TINY_CFG)[1:]:
        ch = c[-1]
        if kind == "convolutional":
            f, k = int(o["filters"]), int(o["size"])
            vals = [rng.normal(0, 0.5, f)]
            if int(o.get("batch_normalize", 0)):
                vals += [rng.uniform(0.5, 1.5, f), rng.normal(0, 0.2, f), rng.uniform(0.2, 1.0, f)]
            vals.append(rng.normal(0, 1.0 / np.sqrt(ch * k * k), f * ch * k * k))
            parts.append(np.concatenate(vals).astype(np.float32).tobytes())
            ch = f
        elif kind == "route":
            ids = [int(v) for v in o["layers"].split(",")]
            ch = sum(c[(v if v >= 0 else len(c) - 1 + v) + 1] for v in ids)
        c.append(ch)
    folder.mkdir(parents=True, exist_ok=True)
    cfg, weights = folder / f"{stem}.cfg", folder / f"{stem}.weights"
    cfg.write_text(TINY_CFG)
    weights.write_bytes(b"".join(parts))
    return cfg, weights
