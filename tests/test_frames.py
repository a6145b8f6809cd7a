"""The frame readers: a root's files and frames in memory hand methods the same pixels."""

from __future__ import annotations

import numpy as np
import pytest

from peac.baselines.base import Method, MethodData
from peac.errors import PeacError
from peac.features.crops import read_crops
from peac.features.depth_image import DepthParams
from peac.frames import ArrayFrames, FileFrames, frames_of, iter_frames
from peac.index import build_index, read_color, read_depth
from tests.fakedata import write_fake_dataset
from tests.methodfakes import features_for, rows_for_index


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_fake_dataset(tmp_path_factory.mktemp("frames") / "peac", instances={1: 1, 2: 1}, n_frames=3)


def in_memory(index) -> ArrayFrames:
    return ArrayFrames({(r.scenario, r.instance, r.frame): (read_color(r.color_path), read_depth(r.depth_path))
                        for r in index.itertuples()}, 0.001)


class BoxBrightness(Method):
    """Scores each proposal row by the mean color of its box, read through ``iter_frames`` as the
    frame detectors read their frames: its scores change with any pixel."""

    name = "box-brightness"
    consumes = "frames"
    pretrained = True

    def _fit(self, data):
        pass

    def _score(self, data):
        out = np.empty(len(data.features.y))
        for fr, image in iter_frames(data.features.keys, data.frames, progress=False):
            for row, (x, y, w, h) in zip(fr.rows, np.round(fr.boxes).astype(int)):
                out[row] = image[max(y, 0):y + max(h, 1), max(x, 0):x + max(w, 1)].mean()
        return out


def test_files_and_memory_give_the_same_frames_crops_and_scores(root):
    index = build_index(root)
    files, memory = FileFrames(root, index), in_memory(index)
    for r in index.itertuples():
        key = (r.scenario, r.instance, r.frame)
        assert key in files and key in memory
        np.testing.assert_array_equal(files.color(key), memory.color(key))
        np.testing.assert_array_equal(files.depth(key), memory.depth(key))
    assert files.depth_unit_m == memory.depth_unit_m == 0.001  # the root's dataset.toml
    keys = rows_for_index(index)
    crops = [read_crops(keys, reader, (8, 16), reader.depth_unit_m, DepthParams(), progress=False) for reader in (files, memory)]
    np.testing.assert_array_equal(crops[0][0], crops[1][0])
    np.testing.assert_array_equal(crops[0][1], crops[1][1])
    features = features_for(keys, root=root)
    method = BoxBrightness().fit(MethodData(features, frames=files))
    scores = method.score(MethodData(features, frames=files))
    np.testing.assert_array_equal(scores, method.score(MethodData(features, frames=memory)))
    assert len(np.unique(scores)) > 2  # the scores do depend on the pixels


def test_frames_are_grouped_in_key_order_with_their_rows_in_table_order(root):
    index = build_index(root)
    keys = rows_for_index(index).iloc[::-1].reset_index(drop=True)  # last frame first
    groups = frames_of(keys, FileFrames(root, index))
    assert [g.key for g in groups] == sorted(g.key for g in groups)
    for g in groups:
        assert np.all(np.diff(g.rows) > 0)
        np.testing.assert_array_equal(g.boxes, keys.loc[g.rows, ["x", "y", "w", "h"]].to_numpy(np.float64))
    assert sum(len(g.rows) for g in groups) == len(keys)


def test_a_frame_the_reader_lacks_is_one_error_naming_it(root):
    index = build_index(root)
    keys = rows_for_index(index)
    with pytest.raises(PeacError, match=r"scenario 2 instance 1 frame 0 is not in the dataset index \(\d+ rows\)"):
        frames_of(keys, FileFrames(root, index[index["scenario"] == 1]))
    with pytest.raises(PeacError, match="needs the frames"):
        list(iter_frames(keys, None))


def test_frames_in_memory_are_read_as_fresh_copies():
    color, depth = np.zeros((4, 6, 3), np.uint8), np.ones((4, 6), np.uint16)
    frames = ArrayFrames({(1, 1, 0): (color, depth)}, 0.001)
    frames.color((1, 1, 0))[:] = 255  # a method working on its image in place
    frames.depth((1, 1, 0))[:] = 7
    assert frames.color((1, 1, 0)).max() == 0 and frames.depth((1, 1, 0)).max() == 1
