from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from peac.errors import PeacError
from peac.index import INDEX_COLUMNS, build_index, load_index, read_color, read_depth
from peac.layout import Layout
from peac.lux import normalize_lux
from tests.fakedata import write_fake_dataset, write_fake_instance


def test_index_has_one_row_per_frame(fake_root):
    df = build_index(fake_root)
    assert list(df.columns) == INDEX_COLUMNS
    assert len(df) == 4 * 5
    assert df.groupby(["scenario", "instance"]).size().to_dict() == {(1, 1): 5, (1, 2): 5, (2, 1): 5, (3, 1): 5}
    # frame 3 of each instance has no box: "no row = no person"
    assert not df.loc[df.frame == 3, "has_box"].any()
    assert df.loc[df.frame != 3, "has_box"].all()
    assert df.loc[~df.has_box, "box_w"].isna().all()
    assert df["lux_norm"].between(0, 1).all()


def test_frames_read_lazily_with_types(fake_root):
    row = build_index(fake_root).iloc[0]
    color, depth = read_color(row.color_path), read_depth(row.depth_path)
    assert color.shape == (48, 64, 3) and color.dtype == np.uint8
    assert depth.shape == (48, 64) and depth.dtype == np.uint16


def test_depth_that_is_not_16_bit_is_refused(fake_root):
    row = build_index(fake_root).iloc[0]

    cv2.imwrite(row.depth_path, np.zeros((48, 64), np.uint8))
    with pytest.raises(PeacError, match="16-bit") as err:
        read_depth(row.depth_path)
    assert row.depth_path in str(err.value)


def test_index_cache_is_reused_and_refreshed(fake_root, tmp_path):
    cache = tmp_path / "cache"
    first = load_index(fake_root, cache_dir=cache)
    files = list((cache / "index").glob("*.parquet"))
    assert len(files) == 1
    pd.testing.assert_frame_equal(first, load_index(fake_root, cache_dir=cache))
    lux = fake_root / "scenario1" / "instance_01" / "lux.csv"
    lux.write_text(lux.read_text().replace("\n0,", "\n0,", 1) + "")
    text = lux.read_text().splitlines()
    text[1] = "0,0.000000,123.0"
    lux.write_text("\n".join(text) + "\n")
    refreshed = load_index(fake_root, cache_dir=cache)
    assert refreshed.loc[0, "lux"] == pytest.approx(123.0)


def test_xyxy_boxes_are_converted(tmp_path):
    root = write_fake_dataset(tmp_path / "r", instances={1: 1})
    boxes = root / "scenario1" / "instance_01" / "boxes.csv"
    boxes.write_text("frame,x1,y1,x2,y2\n0,10,5,30,45\n")
    layout = Layout.from_dict({"boxes": {"format": "xyxy", "columns": ["x1", "y1", "x2", "y2"]}})
    df = build_index(root, layout)
    assert df.loc[0, ["box_x", "box_y", "box_w", "box_h"]].tolist() == [10, 5, 20, 40]


def test_custom_layout_patterns(tmp_path):
    layout = Layout.from_dict(
        {
            "scenarios": {"pattern": "S{scenario}"},
            "instances": {"pattern": "run{instance}"},
            "frames": {"color": "rgb_{frame:04d}.png", "depth": "d/{frame}.png"},
        }
    )

    write_fake_instance(tmp_path, 2, 7, n_frames=3, layout=layout)
    df = build_index(tmp_path, layout)
    assert set(df.scenario) == {2} and set(df.instance) == {7}
    assert df.color_path.iloc[1].endswith("S2/run7/rgb_0001.png")
    assert df.depth_path.iloc[2].endswith("S2/run7/d/2.png")


@pytest.mark.parametrize(
    "lux, expected",
    [(0.0, 0.0), (0.1, 0.0), (40000.0, 1.0), (1e6, 1.0), (np.sqrt(0.1 * 40000.0), 0.5)],
)
def test_log_lux_mapping(lux, expected):
    assert normalize_lux([lux])[0] == pytest.approx(expected)


def test_linear_lux_mapping_and_nan():
    layout = Layout.from_dict({"lux_normalization": {"mapping": "linear", "max_lux": 1000.0}})
    out = normalize_lux([0.0, 500.0, 2000.0, np.nan], layout)
    assert out[:3].tolist() == [0.0, 0.5, 1.0] and np.isnan(out[3])


def test_bad_layout_is_one_line_error(tmp_path):
    bad = tmp_path / "layout.toml"
    bad.write_text('[boxes]\nformat = "cxcywh"\n')
    with pytest.raises(PeacError, match="boxes.format") as err:
        Layout.load(bad)
    assert str(bad) in str(err.value)
