from __future__ import annotations

import shutil
import struct
import zlib

import cv2
import numpy as np
import pandas as pd
import pytest
from rich.console import Console
from typer.testing import CliRunner

from peac.check import Problem, check_dataset, png_info, summary_table
from peac.cli.main import app
from peac.dataset import Camera, DatasetInfo, write_dataset_info
from peac.index import build_index
from peac.layout import Layout
from tests.fakedata import write_fake_dataset, write_fake_instance

INST = "scenario1/instance_01"


def _drop_csv_row(path, frame):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(l for l in lines if not l.startswith(f"{frame},")) + "\n")


def _set_csv_cell(path, line, column, value):
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[cols.index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


# (what is broken, how, the file it is reported on, the exact message)
BREAKS = [
    ("no dataset.toml", lambda r: (r / "dataset.toml").unlink(),
     "dataset.toml", "missing dataset.toml (is this a PEAC dataset root?)"),
    ("empty scenario", lambda r: shutil.rmtree(r / "scenario2/instance_01"),
     "scenario2", "empty scenario: no instance folders (looking for 'instance_{instance:02d}')"),
    ("empty instance", lambda r: [shutil.rmtree(r / "scenario2/instance_01"), (r / "scenario2/instance_01").mkdir()],
     "scenario2/instance_01", "empty instance: the folder holds no files"),
    ("instance without frames", lambda r: [(r / "scenario2/instance_01" / n).write_text(h) for n, h in
                                          (("lux.csv", "frame,timestamp_s,lux\n"), ("boxes.csv", "frame,x,y,w,h\n"))]
                                          + [shutil.rmtree(r / "scenario2/instance_01" / d) for d in ("color", "depth")],
     "scenario2/instance_01", "empty instance: no lux rows and no images"),
    ("truncated color", lambda r: _truncate(r / INST / "color/000002.png"),
     f"{INST}/color/000002.png", "truncated PNG (file does not end with an IEND chunk)"),
    ("color is text", lambda r: (r / INST / "color/000002.png").write_text("hello"),
     f"{INST}/color/000002.png", "not a PNG image"),
    ("empty depth file", lambda r: (r / INST / "depth/000001.png").write_bytes(b""),
     f"{INST}/depth/000001.png", "empty file"),
    ("sizes differ", lambda r: cv2.imwrite(str(r / INST / "depth/000004.png"), np.ones((24, 32), np.uint16)),
     f"{INST}/depth/000004.png", "depth is 32x24 but its color image is 64x48"),
    ("depth 8-bit", lambda r: cv2.imwrite(str(r / INST / "depth/000000.png"), np.ones((48, 64), np.uint8)),
     f"{INST}/depth/000000.png", "depth must be single-channel 16-bit, found 8-bit grayscale"),
    ("depth RGB 16-bit", lambda r: cv2.imwrite(str(r / INST / "depth/000000.png"), np.ones((48, 64, 3), np.uint16)),
     f"{INST}/depth/000000.png", "depth must be single-channel 16-bit, found 16-bit RGB"),
    ("lux not a number", lambda r: _set_csv_cell(r / INST / "lux.csv", 3, "lux", "bright"),
     f"{INST}/lux.csv", "line 3: lux is missing or not a number"),
    ("lux missing", lambda r: _set_csv_cell(r / INST / "lux.csv", 4, "lux", ""),
     f"{INST}/lux.csv", "line 4: lux is missing or not a number (a recording without lux leaves every lux cell empty)"),
    ("lux negative", lambda r: _set_csv_cell(r / INST / "lux.csv", 2, "lux", "-3.5"),
     f"{INST}/lux.csv", "line 2: lux is negative"),
    ("no lux file", lambda r: (r / INST / "lux.csv").unlink(),
     f"{INST}/lux.csv", "missing lux file"),
    ("no box file", lambda r: (r / INST / "boxes.csv").unlink(),
     f"{INST}/boxes.csv", "missing box file"),
    ("box outside", lambda r: _set_csv_cell(r / INST / "boxes.csv", 2, "x", "60"),
     f"{INST}/boxes.csv", "frame 0: box (x=60, y=9.6, w=16, h=28.8) reaches outside the 64x48 image"),
    ("box non-positive", lambda r: _set_csv_cell(r / INST / "boxes.csv", 3, "w", "0"),
     f"{INST}/boxes.csv", "frame 1: box has non-positive size (x=19.2, y=9.6, w=0, h=28.8)"),
    ("frame gap", lambda r: [(r / INST / "color/000003.png").unlink(), (r / INST / "depth/000003.png").unlink(),
                             _drop_csv_row(r / INST / "lux.csv", 3)],
     INST, "frame numbers have a gap: frame 3 is missing"),
    ("lux row without image", lambda r: (r / INST / "color/000001.png").unlink(),
     f"{INST}/color/000001.png", "missing color image of frame 1"),
    ("no depth folder", lambda r: shutil.rmtree(r / INST / "depth"),
     f"{INST}/depth", "missing depth folder (5 frames in lux.csv have no depth image)"),
]


@pytest.mark.parametrize("name,damage,where,message", BREAKS, ids=[b[0] for b in BREAKS])
def test_each_broken_case_is_one_problem_with_its_file(fake_root, name, damage, where, message):
    damage(fake_root)
    report = check_dataset(fake_root)
    assert report.problems == [Problem(fake_root / where, message)]
    assert not report.ok


@pytest.mark.parametrize("name,damage,where,message", BREAKS[:8:2], ids=[b[0] for b in BREAKS[:8:2]])
def test_cli_prints_problem_and_exits_2(fake_root, name, damage, where, message):
    damage(fake_root)
    result = CliRunner().invoke(app, ["check", str(fake_root)])
    assert result.exit_code == 2
    assert f"{fake_root / where}: {message}" in result.stdout.splitlines()
    assert result.stderr.strip() == f"error: {fake_root}: 1 problem(s), the dataset is not usable"
    assert "Traceback" not in result.output + result.stderr


def test_images_without_lux_rows(fake_root):
    _drop_csv_row(fake_root / INST / "lux.csv", 3)
    report = check_dataset(fake_root)
    inst = fake_root / INST
    assert [str(p) for p in report.problems] == [
        f"{inst}/color/000003.png: image of frame 3 has no row in lux.csv",
        f"{inst}/depth/000003.png: image of frame 3 has no row in lux.csv",
    ]


def test_box_of_a_frame_without_lux_row(fake_root):
    _drop_csv_row(fake_root / INST / "lux.csv", 4)
    for which in ("color", "depth"):
        (fake_root / INST / which / "000004.png").unlink()
    report = check_dataset(fake_root)
    assert report.problems == [Problem(fake_root / INST / "boxes.csv", "frame 4 has a box but no row in the lux file")]


def test_good_dataset_summary_matches_the_files(fake_root):
    report = check_dataset(fake_root)
    assert report.ok and report.problems == []
    assert report.images_checked == 4 * 5 * 2
    index = build_index(fake_root)
    by = index.groupby("scenario")
    expected = pd.DataFrame({
        "scenario": [1, 2, 3],
        "name": ["entering-exiting a mine", "traveling indoor-outdoor", "following all day"],
        "instances": by["instance"].nunique().to_numpy(),
        "frames": by.size().to_numpy(),
        "labelled_frames": by["has_box"].sum().to_numpy(),
        "lux_min": by["lux"].min().to_numpy(),
        "lux_max": by["lux"].max().to_numpy(),
        "missing_files": [0, 0, 0],
        "unreadable_files": [0, 0, 0],
        "problems": [0, 0, 0],
    })
    pd.testing.assert_frame_equal(report.summary, expected, check_dtype=False)
    assert report.summary["frames"].tolist() == [10, 5, 5]
    assert report.summary["labelled_frames"].tolist() == [8, 4, 4]


def test_cli_good_dataset_exits_0_with_table(fake_root):
    result = CliRunner().invoke(app, ["check", str(fake_root), "--full"], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.stderr
    assert "entering-exiting a mine" in result.stdout
    assert "(full decode)" in result.stdout
    assert "ok: 40 images checked, the dataset is usable" in result.stdout


def test_summary_counts_missing_and_unreadable(fake_root):
    (fake_root / INST / "color/000001.png").unlink()
    _truncate(fake_root / INST / "depth/000002.png")
    (fake_root / "scenario2/instance_01/boxes.csv").write_text("frame,x,y\n0,1,2\n")
    report = check_dataset(fake_root)
    s = report.summary.set_index("scenario")
    assert s.loc[1, "missing_files"] == 1 and s.loc[1, "unreadable_files"] == 1 and s.loc[1, "problems"] == 2
    assert s.loc[2, "unreadable_files"] == 1 and s.loc[2, "labelled_frames"] == 0
    assert Problem(fake_root / "scenario2/instance_01/boxes.csv", "missing column(s) w, h") in report.problems
    assert len(report.problems) == 3


def test_full_mode_catches_damage_inside_an_intact_file(fake_root):
    path = fake_root / INST / "color/000002.png"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside IDAT: header and IEND stay intact
    path.write_bytes(bytes(data))
    assert check_dataset(fake_root).ok
    report = check_dataset(fake_root, full=True)
    assert len(report.problems) == 1
    assert report.problems[0].path == path
    assert report.problems[0].message.startswith("damaged PNG (IDAT chunk CRC mismatch")


def test_full_mode_catches_short_image_data(tmp_path):
    # A well-formed PNG whose zlib stream holds fewer rows than the header promises.
    ok, buf = cv2.imencode(".png", np.zeros((8, 8), np.uint8))
    good = bytes(buf)

    ihdr_end = 8 + 25
    raw = zlib.compress(b"\x00" + b"\x00" * 8)  # one row of eight
    idat = struct.pack(">I", len(raw)) + b"IDAT" + raw + struct.pack(">I", zlib.crc32(b"IDAT" + raw))
    png = good[:ihdr_end] + idat + good[-12:]
    path = tmp_path / "short.png"
    path.write_bytes(png)
    assert png_info(path).width == 8
    with pytest.raises(Exception, match=r"9 bytes where the header implies 72"):
        png_info(path, full=True)


def test_full_and_quick_agree_on_real_encodings(tmp_path):
    rng = np.random.default_rng(1)
    cases = {
        "rgb.png": rng.integers(0, 255, (31, 17, 3), dtype=np.uint8),
        "rgba.png": rng.integers(0, 255, (5, 9, 4), dtype=np.uint8),
        "d16.png": rng.integers(0, 65535, (13, 7), dtype=np.uint16),
    }
    for name, img in cases.items():
        cv2.imwrite(str(tmp_path / name), img)
        quick, full = png_info(tmp_path / name), png_info(tmp_path / name, full=True)
        assert quick == full
        assert (quick.height, quick.width) == img.shape[:2]
        assert quick.bit_depth == img.dtype.itemsize * 8
    # interlaced PNG (Adam7), written by hand: 3x2 grayscale 8-bit
    w, h = 3, 2
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 1)
    passes = [(1, 1), (0, 0), (0, 0), (1, 1), (0, 0), (1, 1), (3, 1)]  # Adam7 sub-image sizes of 3x2
    raw = b"".join(b"\x00" + b"\x07" * pw for pw, ph in passes if pw and ph for _ in range(ph))
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    (tmp_path / "adam7.png").write_bytes(png)
    assert png_info(tmp_path / "adam7.png", full=True).width == 3
    assert cv2.imread(str(tmp_path / "adam7.png"), cv2.IMREAD_UNCHANGED).shape == (2, 3)


def test_custom_layout_and_xyxy_boxes(tmp_path):
    layout = Layout.from_dict({
        "scenarios": {"pattern": "S{scenario}"},
        "instances": {"pattern": "run{instance}"},
        "frames": {"color": "rgb_{frame:04d}.png", "depth": "d/{frame}.png"},
        "boxes": {"format": "xyxy", "columns": ["x1", "y1", "x2", "y2"]},
    })

    write_dataset_info(tmp_path, DatasetInfo(camera=Camera(width=64, height=48)))
    inst = write_fake_instance(tmp_path, 2, 7, n_frames=3, layout=layout)
    (inst / "boxes.csv").write_text("frame,x1,y1,x2,y2\n0,10,5,30,45\n1,10,5,70,45\n")
    report = check_dataset(tmp_path, layout)
    assert report.problems == [Problem(inst / "boxes.csv", "frame 1: box (x=10, y=5, w=60, h=40) reaches outside the 64x48 image")]
    assert report.summary["scenario"].tolist() == [2]
    assert report.summary["labelled_frames"].tolist() == [2]


def test_required_scenarios_and_missing_root(tmp_path):
    root = write_fake_dataset(tmp_path / "r", instances={1: 1})
    assert check_dataset(root, Layout(), scenarios=[1]).ok  # a layout naming no scenario expects none
    report = check_dataset(root, scenarios=[1, 2, 3])  # required, as for a downloaded release
    assert [str(p) for p in report.problems] == [f"{root}/scenario2: missing scenario folder", f"{root}/scenario3: missing scenario folder"]
    assert report.summary["missing_files"].tolist() == [0, 1, 1]
    missing = check_dataset(tmp_path / "nowhere")
    assert [str(p) for p in missing.problems] == [f"{tmp_path / 'nowhere'}: dataset root is not a folder"]
    result = CliRunner().invoke(app, ["check", str(tmp_path / "nowhere")])
    assert result.exit_code == 2 and "Traceback" not in result.stderr


def test_report_is_deterministic_and_table_renders(fake_root):
    (fake_root / INST / "color/000001.png").unlink()
    _truncate(fake_root / "scenario3/instance_01/depth/000000.png")
    a = check_dataset(fake_root, workers=1)
    b = check_dataset(fake_root, workers=4)
    assert a.problems == b.problems
    pd.testing.assert_frame_equal(a.summary, b.summary)

    console = Console(width=160, record=True)
    console.print(summary_table(a))
    text = " ".join(console.export_text().split())
    assert "following all day" in text and "(quick: headers and file ends)" in text


def test_a_root_with_some_scenarios_is_usable_for_the_stages_they_feed(tmp_path):
    # one rule for `peac check` and `peac import`: absent scenarios are no problem; the report says what the root feeds
    one = write_fake_dataset(tmp_path / "one", instances={1: 1})
    report = check_dataset(one)
    assert report.ok and report.absent == [2, 3]
    assert report.stages == "Scenario I only: extract only (training needs at least 2 Scenario I instances, this root has 1)"
    two = write_fake_dataset(tmp_path / "two", instances={1: 2})
    assert check_dataset(two).stages == "Scenario I only: extract, train on I and evaluate on I"
    out = CliRunner().invoke(app, ["check", str(two)])
    assert out.exit_code == 0 and "usable for Scenario I only: extract, train on I and evaluate on I" in out.stdout
    full = write_fake_dataset(tmp_path / "full", instances={1: 2, 2: 1, 3: 1})
    assert check_dataset(full).stages == "all stages: extract, train on Scenario I and evaluate on I, II, III"
    shutil.rmtree(full / "scenario1")
    assert check_dataset(full).stages.startswith("Scenario II, III only: extract only")
