"""mCNN: jet rendering, training on crops of a tiny root, determinism, save/load, availability."""

from __future__ import annotations

import importlib.util
import io

import cv2
import numpy as np
import pandas as pd
import pytest

from peac.baselines.mcnn import render_depth_jet
from peac.baselines.registry import get_method, load_method
from peac.features.crops import read_crops
from peac.features.depth_image import NEAR_VALUE, DepthParams, depth_to_image
from peac.errors import PeacError
from peac.index import build_index
from tests.fakedata import write_fake_dataset
from tests.methodfakes import method_data

pytestmark = pytest.mark.deep
torch = pytest.importorskip("torch")

TINY = {"stream_epochs": 6, "fusion_epochs": 6, "width": 4, "batch_size": 16, "lr": 3e-3, "threads": 1}


def paint_people(root):
    """Make the labelled person visible: a bright, near block in color and depth."""
    index = build_index(root)
    for _, fr in index[index["has_box"]].iterrows():
        x, y, w, h = (int(round(v)) for v in (fr.box_x, fr.box_y, fr.box_w, fr.box_h))
        color = cv2.imread(fr.color_path)
        color[y : y + h, x : x + w] = (230, 230, 230)
        cv2.imwrite(fr.color_path, color)
        depth = cv2.imread(fr.depth_path, cv2.IMREAD_UNCHANGED)
        depth[y : y + h, x : x + w] = 300
        cv2.imwrite(fr.depth_path, depth)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = write_fake_dataset(tmp_path_factory.mktemp("mcnn") / "peac", instances={1: 3, 2: 1}, n_frames=8)
    paint_people(root)
    return method_data(root, scenarios=[1]), method_data(root, seed=1, scenarios=[2])


def test_render_depth_jet():
    depth = np.array([[[0, 1000], [2000, 3000]]], np.uint16)
    jet = render_depth_jet(depth)
    assert jet.shape == (1, 2, 2, 3) and jet.dtype == np.uint8
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[None], cv2.COLORMAP_JET)[0]
    np.testing.assert_array_equal(jet[0, 0, 0], lut[0])      # no reading
    np.testing.assert_array_equal(jet[0, 0, 1], lut[1])      # nearest valid
    np.testing.assert_array_equal(jet[0, 1, 1], lut[255])    # farthest valid


def test_read_crops_in_row_order(tiny):
    train, _ = tiny
    keys = train.features.keys
    color, depth = read_crops(keys, train.frames, (8, 16), 0.001, DepthParams(), progress=False)
    assert color.shape == (len(keys), 16, 8, 3) and depth.shape == (len(keys), 16, 8)
    assert color.dtype == np.uint8 and depth.dtype == np.uint8
    person = (keys["proposal"] == 0).to_numpy() & keys["has_person"].to_numpy()
    # the painted person is 0.3 m away, nearer than near_m: the depth image's brightest value
    assert color[person].mean() > 200 and np.median(depth[person]) == NEAR_VALUE
    rows = np.array([5, 1])
    c2, d2 = read_crops(keys, train.frames, (8, 16), 0.001, DepthParams(), rows=rows, progress=False)
    np.testing.assert_array_equal(c2, color[rows])
    np.testing.assert_array_equal(d2, depth[rows])


def test_read_crops_are_the_descriptors_pixels(tiny):
    """A box of exactly the crop size on whole pixels is the image's own pixels: the color
    frame, and the depth image the depth descriptors read (metric range, holes filled)."""
    train, _ = tiny
    fr = train.frames.index.iloc[0]
    keys = pd.DataFrame({"scenario": [fr.scenario], "instance": [fr.instance], "frame": [fr.frame],
                         "x": [5.0], "y": [3.0], "w": [8.0], "h": [16.0]})
    params = DepthParams(near_m=0.2, far_m=4.0, fill_radius=2)
    color, depth = read_crops(keys, train.frames, (8, 16), 0.001, params, progress=False)
    np.testing.assert_array_equal(color[0], cv2.imread(fr.color_path)[3:19, 5:13])
    image = depth_to_image(cv2.imread(fr.depth_path, cv2.IMREAD_UNCHANGED), 0.001, params)
    np.testing.assert_array_equal(depth[0], image[3:19, 5:13])


@pytest.mark.slow
def test_fit_score_deterministic_and_round_trip(tiny, tmp_path):
    train, test = tiny
    method = get_method("mCNN")(**TINY).fit(train)
    assert method.display_name == "mCNN (from scratch)"
    log = method.training_log()
    losses = log["epoch_loss"]
    assert list(losses) == ["color stream", "depth stream", "fusion"]
    assert losses["color stream"][-1] < losses["color stream"][0]
    # early stopping on held-out training frames: each stage keeps its best held-out epoch
    assert 0 < log["val_rows"] < log["fit_rows"]
    for stage, val in log["val_loss"].items():
        assert len(val) == len(losses[stage]) and log["best_epoch"][stage] == int(np.argmin(val))
    # each stream standardizes its input by the training crops' channel statistics
    color_std = method.net_.color.std.flatten().numpy()
    assert np.all(color_std > 0.01) and not np.allclose(color_std, 1.0)
    scores = method.score(test)
    y = test.features.y
    assert scores.shape == (len(y),)
    assert scores[y == 1].min() > scores[y == 0].max()  # the painted person is learned
    again = get_method("mCNN")(**TINY).fit(train)
    np.testing.assert_array_equal(again.score(test), scores)  # seeded and deterministic
    method.save(tmp_path / "m")
    loaded = load_method(tmp_path / "m", expected_hash=train.features.config_hash)
    np.testing.assert_array_equal(loaded.score(test), scores)



@pytest.mark.slow
def test_tampered_weights_are_one_line(tiny, tmp_path):
    train, _ = tiny
    get_method("mCNN")(**TINY).fit(train).save(tmp_path / "m")
    path = tmp_path / "m" / "arrays.npz"
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    name = sorted(k for k in arrays if arrays[k].ndim == 4)[0]  # a convolution kernel
    for change, message in [
        (lambda a: {**a, name: a[name][:1]}, rf"array {name} has shape \(1,"),
        (lambda a: {**a, name: np.full(a[name].shape, np.nan, np.float32)}, rf"array {name} holds NaN"),
        (lambda a: {**a, "extra.weight": np.zeros(3)}, r"arrays extra.weight are not weights of this network"),
        (lambda a: {k: v for k, v in a.items() if k != name}, rf"missing array {name}"),
    ]:
        buf = io.BytesIO()
        np.savez(buf, **change(arrays))
        path.write_bytes(buf.getvalue())
        with pytest.raises(PeacError, match=message) as err:
            load_method(tmp_path / "m")
        assert str(err.value).startswith(str(path))

def test_negatives_are_subsampled():
    method = get_method("mCNN")(neg_per_pos=3, max_train_rows=100)
    y = np.zeros(1000, np.int64)
    y[::50] = 1
    rows = method.training_rows(y)
    assert (y[rows] == 1).sum() == 20 and (y[rows] == 0).sum() == 60
    np.testing.assert_array_equal(rows, method.training_rows(y))


def test_validation_holds_out_whole_frames():
    method = get_method("mCNN")(val_fraction=0.2, seed=3)
    keys = pd.DataFrame({"scenario": 1, "instance": np.repeat([1, 2], 50), "frame": np.tile(np.repeat(np.arange(10), 5), 2)})
    rows = np.arange(0, 100, 2)
    held = method.validation_mask(keys, rows)
    frames = keys.iloc[rows].assign(held=held).groupby(["instance", "frame"])["held"]
    assert (frames.nunique() == 1).all()          # a frame is never split
    assert frames.first().sum() == 4              # 20% of the 20 frames
    np.testing.assert_array_equal(held, method.validation_mask(keys, rows))
    assert not get_method("mCNN")(val_fraction=0.0).validation_mask(keys, rows).any()


def test_unavailable_without_torch(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else real(name, *a))
    assert "pip install 'peac[deep]'" in get_method("mCNN").availability({})


@pytest.mark.parametrize("shape", [(3, 4, 16, 8), (2, 3, 7, 9)])
def test_max_pool_is_pytorchs(shape):
    """Scoring's pooling (four strided maxima) gives PyTorch's values, ties, odd sizes and NaN
    included (a maximum is exact: the same bits on any CPU); with gradients it is PyTorch's own."""
    from peac.baselines.mcnn import _max_pool_2x2

    x = torch.relu(torch.from_numpy(np.random.default_rng(0).standard_normal(shape, dtype=np.float32)))
    x[0, 0, :2, :2] = 0.0
    x[1, 1, 2:4, 2:4] = 1.5
    x[0, 1, 0, 0] = float("nan")
    want = torch.nn.functional.max_pool2d(x, 2)
    with torch.no_grad():
        got = _max_pool_2x2(x)
    assert got.shape == want.shape
    assert np.array_equal(got.numpy(), want.numpy(), equal_nan=True)
    grad_fn = _max_pool_2x2(x.clone().requires_grad_()).grad_fn
    assert "MaxPool2DWithIndices" in type(grad_fn).__name__  # training keeps PyTorch's tie rule


def test_scores_do_not_depend_on_the_forward_batch(tiny, monkeypatch):
    """Scoring in forward passes of FORWARD_BATCH rows gives each row's score of one pass over
    all rows (to float32 rounding: the convolution's kernels may block a batch otherwise)."""
    from peac.baselines import mcnn

    train, test = tiny
    method = get_method("mCNN")(**TINY).fit(train)
    monkeypatch.setattr(mcnn, "FORWARD_BATCH", 3)
    small = method.score(test)
    monkeypatch.setattr(mcnn, "FORWARD_BATCH", 1 << 20)
    np.testing.assert_allclose(small, method.score(test), rtol=1e-5, atol=1e-5)
