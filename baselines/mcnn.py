"""mCNN (Eitel et al. 2015): a two-stream CNN on color crops and jet-rendered depth crops.

As the paper describes: each stream (color; depth rendered as a jet colormap image) is
trained first on its own, with its own classifier head; then the heads are dropped and
a fully connected fusion layer and a softmax are trained on the two streams' features
(the streams are kept fixed in that stage). The original streams start from ImageNet
weights, which cannot be downloaded here: this one trains from scratch, and its
display name says so.

The crops are cut by the descriptors' crop rule (``peac.features.crops``): the color
stream sees the color frame's pixels as HOG does, the depth stream the depth image every
depth descriptor reads (the feature config's fixed metric range, holes filled), each crop
then stretched to the jet colormap. Sized for a CPU: 32 x 64 crops (width x height), three conv blocks (conv, batch norm,
ReLU, max-pool) of 8, 16 and 32 channels per stream; each stream standardizes its input
with per-channel means and deviations of the training crops (kept with the weights).
The proposal rows are heavily unbalanced (one person among ~10-30 proposals): training
keeps every person row and a seeded sample of ``neg_per_pos`` other rows per person
row, at most ``max_train_rows`` rows in all (on the ``small`` preset about 1 in 8 of
the ~30,000 training rows), and weighs the loss by inverse class frequency, so the
classifier's prior is even and a score of 0 is the balanced decision. A seeded
``val_fraction`` of the training frames is held out: each stage keeps the epoch with
the lowest held-out loss (early stopping, on training data only). Seeded and
deterministic (``torch.use_deterministic_algorithms``). The score is the log-odds of
the softmax, log p(person) - log p(other), > 0 when p(person) > 0.5. PyTorch is the
optional extra ``peac[deep]``.
"""

from __future__ import annotations

import importlib.util
import os
from contextlib import contextmanager

import cv2
import numpy as np

from peac.baselines.base import ARRAYS_FILE, Method, MethodData, check_arrays
from peac.baselines.registry import register
from peac.errors import PeacError
from peac.features.crops import read_crops
from peac.features.depth_image import DepthParams
from peac.keys import FRAME_KEYS
from peac.progress import track

SCORE_CHUNK = 4096  # rows whose crops are held in memory at once when scoring
#: rows per forward pass when scoring: a batch's activations stay in the CPU's cache (at 4,096
#: rows the first block's alone are 268 MB), 5x faster on one core, and each row's values are
#: the same (a row's convolutions do not depend on the others in the batch)
FORWARD_BATCH = 64


def render_depth_jet(depth: np.ndarray) -> np.ndarray:
    """(n, h, w) depth crops (any unsigned integers, 0 = no reading) -> (n, h, w, 3) uint8 BGR jet images.

    Each crop's valid readings are stretched to 1..255 (the paper normalizes each depth
    image before the colormap); missing readings (0) map to the colormap's lowest colour.
    """
    d = depth.astype(np.float32)
    valid = d > 0
    big = np.where(valid, d, np.inf).reshape(len(d), -1).min(axis=1)
    small = np.where(valid, d, -np.inf).reshape(len(d), -1).max(axis=1)
    lo = np.where(np.isfinite(big), big, 0)[:, None, None]
    hi = np.where(np.isfinite(small), small, 1)[:, None, None]
    scaled = np.where(valid, (d - lo) / np.maximum(hi - lo, 1.0) * 254 + 1, 0)
    gray = np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
    n, h, w = gray.shape
    jet = cv2.applyColorMap(gray.reshape(n * h, w), cv2.COLORMAP_JET)  # one call for all crops
    return jet.reshape(n, h, w, 3)


def to_tensor_input(bgr: np.ndarray) -> np.ndarray:
    """(n, h, w, 3) uint8 BGR -> (n, 3, h, w) float32 RGB centred on 0."""
    return np.ascontiguousarray(bgr[..., ::-1].transpose(0, 3, 1, 2), dtype=np.float32) / 255.0 - 0.5


def _build(size: tuple[int, int], width: int):
    import torch
    import torch.nn as nn

    w, h = size

    class Pool(nn.MaxPool2d):
        """2 x 2 max-pooling by ``_max_pool_2x2``: PyTorch's values and gradients, faster when scoring."""

        def __init__(self):
            super().__init__(2)

        def forward(self, x):
            return _max_pool_2x2(x)

    class Stream(nn.Module):
        def __init__(self):
            super().__init__()
            layers, cin = [], 3
            for cout in (width, 2 * width, 4 * width):
                # batch norm: from scratch, without it the small stream learns too slowly
                # on these few rows and settles on the majority class
                layers += [nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(), Pool()]
                cin = cout
            self.conv = nn.Sequential(*layers)
            self.fc = nn.Sequential(nn.Flatten(), nn.Linear(cin * (h // 8) * (w // 8), 128), nn.ReLU())
            self.head = nn.Linear(128, 2)  # used only while the stream is trained alone
            # input standardization, set from the training crops and saved with the weights
            self.register_buffer("mean", torch.zeros(1, 3, 1, 1))
            self.register_buffer("std", torch.ones(1, 3, 1, 1))

        def features(self, x):
            return self.fc(self.conv((x - self.mean) / self.std))

        def forward(self, x):
            return self.head(self.features(x))

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.color = Stream()
            self.depth = Stream()
            self.fusion = nn.Sequential(nn.Linear(256, 64), nn.ReLU(), nn.Linear(64, 2))

        def forward(self, c, d):
            return self.fusion(torch.cat([self.color.features(c), self.depth.features(d)], dim=1))

    return Net()


def _max_pool_2x2(x):
    """``F.max_pool2d(x, 2)``; without gradients the maximum of the four strided views of each
    window, which is the same maximum 8x faster than PyTorch's CPU kernel (that also records
    each maximum's index). With gradients PyTorch's own: its backward sends a tie's gradient
    to the first maximum."""
    import torch
    import torch.nn.functional as F

    if torch.is_grad_enabled():
        return F.max_pool2d(x, 2)
    h2, w2 = x.shape[2] // 2 * 2, x.shape[3] // 2 * 2
    top = torch.maximum(x[:, :, 0:h2:2, 0:w2:2], x[:, :, 0:h2:2, 1:w2:2])
    return torch.maximum(top, torch.maximum(x[:, :, 1:h2:2, 0:w2:2], x[:, :, 1:h2:2, 1:w2:2]))


def stream_features(stream, x, flip: bool, batch: int = 512):
    """A stream's 128 features of every image (mirrored when ``flip``), in batches."""
    import torch

    return torch.cat([stream.features(x[s : s + batch].flip(3) if flip else x[s : s + batch]) for s in range(0, len(x), batch)])


def _cpus() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


@contextmanager
def _deterministic(threads: int):
    import torch

    was_det, was_threads = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(threads)
    # tiny gradients late in training turn denormal, which the CPU computes many times slower
    torch.set_flush_denormal(True)
    try:
        yield torch
    finally:
        torch.set_flush_denormal(False)
        torch.use_deterministic_algorithms(was_det)
        torch.set_num_threads(was_threads)


def depth_image_setting(data: MethodData) -> tuple[float, DepthParams]:
    """The camera's depth unit (the frames' reader knows it) and the depth-image parameters
    the cache's descriptors used (their defaults where the features record no table)."""
    meta = data.features.meta if isinstance(data.features.meta, dict) else {}
    table = meta.get("feature_config", {}).get("descriptors", {}).get("depth", {})
    if data.frames is None:
        raise PeacError("this method reads images: it needs the frames (a dataset root and its frame index)")
    return data.frames.depth_unit_m, DepthParams(**table)


@register
class MCNNMethod(Method):
    name = "mCNN"
    score_cost = 50  # about 5 s an instance of small on one core, reading the crops most of it
    train_cost = 3.0  # about 55-60 s on small on one core, a linear fit about 18 s
    consumes = "crops"
    defaults = {
        "crop_width": 32, "crop_height": 64, "width": 8,
        "stream_epochs": 12, "fusion_epochs": 30, "batch_size": 64, "lr": 2e-3, "weight_decay": 1e-4,
        "neg_per_pos": 3, "max_train_rows": 4000, "val_fraction": 0.2, "seed": 0, "threads": 1,
    }
    summary = "two-stream CNN (color, jet depth) + fusion layer, PyTorch, from scratch"

    @classmethod
    def availability(cls, params: dict | None = None) -> str | None:
        if importlib.util.find_spec("torch") is None:
            return "PyTorch is not installed (pip install 'peac[deep]')"
        return None

    @property
    def display_name(self) -> str:
        return "mCNN (from scratch)"

    @property
    def _size(self) -> tuple[int, int]:
        return int(self.params["crop_width"]), int(self.params["crop_height"])

    def _threads(self) -> int:
        """Training threads. The weights depend on them in the last bits (the gradients' sums
        are split between threads), so the default, 1, trains the same model on every
        machine and under ``peac train --jobs``; 0 takes every CPU of the process."""
        return int(self.params["threads"]) or _cpus()

    def training_rows(self, y: np.ndarray) -> np.ndarray:
        """Every person row and a seeded sample of the others (see the module docstring)."""
        p = self.params
        rng = np.random.default_rng(int(p["seed"]))
        pos, neg = np.flatnonzero(y == 1), np.flatnonzero(y != 1)
        cap = int(p["max_train_rows"])
        if len(pos) > cap // 2:
            pos = np.sort(rng.choice(pos, cap // 2, replace=False))
        n_neg = min(len(neg), max(int(p["neg_per_pos"]) * max(len(pos), 1), 1), cap - len(pos))
        neg = np.sort(rng.choice(neg, n_neg, replace=False))
        return np.sort(np.concatenate([pos, neg]))

    def _inputs(self, data: MethodData, rows: np.ndarray | None, progress: bool = True):
        unit, params = depth_image_setting(data)
        color, depth = read_crops(data.features.keys, data.frames, self._size, unit, params, rows=rows, progress=progress)
        return to_tensor_input(color), to_tensor_input(render_depth_jet(depth))

    def validation_mask(self, keys, rows: np.ndarray) -> np.ndarray:
        """Which of ``rows`` are held out: a seeded ``val_fraction`` of their frames (all
        proposals of a frame on the same side, so a frame never teaches its own check)."""
        frac = float(self.params["val_fraction"])
        frame = keys.iloc[rows][FRAME_KEYS].to_numpy()
        uniq, inv = np.unique(frame, axis=0, return_inverse=True)
        n_val = int(round(frac * len(uniq)))
        if n_val == 0 or n_val == len(uniq):
            return np.zeros(len(rows), bool)
        rng = np.random.default_rng(int(self.params["seed"]) + 1)
        held = np.zeros(len(uniq), bool)
        held[rng.choice(len(uniq), n_val, replace=False)] = True
        return held[inv.reshape(-1)]

    def _fit(self, data: MethodData) -> None:
        p = self.params
        rows = self.training_rows(np.asarray(data.features.y))
        c_np, d_np = self._inputs(data, rows)
        y_np = (np.asarray(data.features.y)[rows] == 1).astype(np.int64)
        val_np = self.validation_mask(data.features.keys, rows)
        if y_np[~val_np].min(initial=1) == y_np[~val_np].max(initial=0):  # one class left to learn from
            val_np[:] = False
        self.log_.update({"fit_rows": int(len(rows)), "fit_person_rows": int(y_np.sum()),
                          "val_rows": int(val_np.sum()), "epoch_loss": {}, "val_loss": {}, "best_epoch": {}})
        with _deterministic(self._threads()) as torch:
            torch.manual_seed(int(p["seed"]))
            gen = torch.Generator().manual_seed(int(p["seed"]))
            net = _build(self._size, int(p["width"]))
            tr = torch.from_numpy(np.flatnonzero(~val_np))
            va = torch.from_numpy(np.flatnonzero(val_np))
            c, d, y = torch.from_numpy(c_np), torch.from_numpy(d_np), torch.from_numpy(y_np)
            for stream, x in ((net.color, c), (net.depth, d)):
                stream.mean.copy_(x[tr].mean(dim=(0, 2, 3), keepdim=True))
                stream.std.copy_(x[tr].std(dim=(0, 2, 3), keepdim=True).clamp_min(1e-3))
            # inverse class frequency: an even prior, so a log-odds of 0 is the balanced decision
            counts = torch.bincount(y[tr], minlength=2).double().clamp_min(1)
            loss_fn = torch.nn.CrossEntropyLoss(weight=(counts.sum() / (2 * counts)).float())
            bs = int(p["batch_size"])

            def train(module, forward, inputs, epochs, stage):
                opt = torch.optim.Adam(module.parameters(), lr=float(p["lr"]), weight_decay=float(p["weight_decay"]))
                losses, val_losses, best = [], [], (float("inf"), -1, None)
                for epoch in track(range(int(epochs)), f"mCNN {stage}", unit="epochs"):
                    module.train()
                    order = tr[torch.randperm(len(tr), generator=gen)]
                    total = 0.0
                    for s in range(0, len(order), bs):
                        idx = order[s : s + bs]
                        if len(idx) < 2:  # batch norm needs two samples
                            continue
                        flip = torch.rand(len(idx), generator=gen) < 0.5  # mirrored images, as in the paper
                        opt.zero_grad()
                        loss = loss_fn(forward(inputs, idx, flip), y[idx])
                        loss.backward()
                        opt.step()
                        total += float(loss.detach()) * len(idx)
                    losses.append(total / max(len(tr), 1))
                    if len(va):
                        module.eval()
                        with torch.no_grad():
                            no_flip = torch.zeros(len(va), dtype=torch.bool)
                            val_losses.append(float(loss_fn(forward(inputs, va, no_flip), y[va])))
                        if val_losses[-1] < best[0]:
                            best = (val_losses[-1], epoch, {k: v.clone() for k, v in module.state_dict().items()})
                if best[2] is not None:  # early stopping: the epoch that did best on held-out frames
                    module.load_state_dict(best[2])
                self.log_["epoch_loss"][stage] = losses
                self.log_["val_loss"][stage] = val_losses
                self.log_["best_epoch"][stage] = best[1] if best[2] is not None else len(losses) - 1

            def images(x, idx, flip):
                batch = x[idx]
                return torch.where(flip[:, None, None, None], batch.flip(3), batch)

            train(net.color, lambda x, i, f: net.color(images(x, i, f)), c, p["stream_epochs"], "color stream")
            train(net.depth, lambda x, i, f: net.depth(images(x, i, f)), d, p["stream_epochs"], "depth stream")
            # the streams stay fixed while the fusion layer learns: their features (of each
            # image and of its mirror) are computed once instead of every epoch
            net.eval()
            with torch.no_grad():
                feats = torch.stack([
                    torch.cat([stream_features(net.color, c, flip), stream_features(net.depth, d, flip)], dim=1)
                    for flip in (False, True)
                ])
            train(net.fusion, lambda x, i, f: net.fusion(torch.where(f[:, None], x[1, i], x[0, i])),
                  feats, p["fusion_epochs"], "fusion")
            net.eval()
        self.net_ = net
        self.log_["threads"] = self._threads()

    def _score(self, data: MethodData) -> np.ndarray:
        n = len(data.features.y)
        out = np.empty(n)
        # scores do not depend on the thread count (measured: one and two threads give the same bytes)
        with _deterministic(_cpus()) as torch, torch.no_grad():
            for s in track(range(0, n, SCORE_CHUNK), "mCNN scoring", unit="chunks"):
                rows = np.arange(s, min(s + SCORE_CHUNK, n))
                c, d = (torch.from_numpy(x) for x in self._inputs(data, rows, progress=False))
                logits = torch.cat([self.net_(c[b : b + FORWARD_BATCH], d[b : b + FORWARD_BATCH])
                                    for b in range(0, len(rows), FORWARD_BATCH)])
                logp = torch.log_softmax(logits, dim=1)
                out[rows] = (logp[:, 1] - logp[:, 0]).double().numpy()
        return out

    def _state(self):
        return {k: v.detach().cpu().numpy() for k, v in self.net_.state_dict().items()}, {}

    def _set_state(self, arrays, state, folder) -> None:
        import torch

        net = _build(self._size, int(self.params["width"]))
        # write_npz stores a 0-d tensor (a BatchNorm counter) as shape (1,)
        expected = {k: tuple(v.shape) or (1,) for k, v in net.state_dict().items()}
        extra = sorted(set(arrays) - set(expected))
        if extra:
            raise PeacError(f"arrays {', '.join(extra)} are not weights of this network", path=folder / ARRAYS_FILE)
        check_arrays(arrays, expected, folder / ARRAYS_FILE)
        net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()})
        net.eval()
        self.net_ = net
