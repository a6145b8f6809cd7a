"""`peac import bag` on recordings that are not the Xtion's: other topic names, service
events, topics of two types, no lux sensor, a second camera_info, and the small refusals."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

pytest.importorskip("rosbags")

import peac.cli.main  # noqa: E402,F401  (registers every command)
from peac.cli.app import app  # noqa: E402
from peac.config import load_toml  # noqa: E402
from peac.errors import PeacError  # noqa: E402
from peac.importers.bag import import_bag, list_bag  # noqa: E402
from peac.importers.config import ImportConfig  # noqa: E402
from tests import rosbagfakes as rf  # noqa: E402

DATA = Path(__file__).parent / "data" / "rosbag2"


def _run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _one_line_error(out, *needles):
    text = out.output.strip()
    assert out.exit_code == 2, out.output
    assert text.startswith("error: ") and len(text.splitlines()) == 1 and "Traceback" not in text, text
    for needle in needles:
        assert needle in text, text
    return text


def _import(tmp_path, bag, *extra, instance=1):
    return _run("import", "bag", bag, "--out", tmp_path / "root", "--scenario", 1, "--instance", instance, "--no-progress", *extra)


# --- point 4: service events ------------------------------------------------------------
@pytest.mark.parametrize("bag", ["topics_and_services.mcap", "bag_with_topics_and_service_events"])
def test_ros2_bags_with_service_events_are_read_not_refused(tmp_path, bag):
    # real bags from ros2/rosbag2 (tests/data/rosbag2/README.md): service event types beside topics
    path = tmp_path / bag
    (shutil.copytree if (DATA / bag).is_dir() else shutil.copy)(DATA / bag, path)
    listing = list_bag([path])
    names = {row.topic for row in listing.rows}
    assert any(n.endswith("/_service_event") for n in names) and len(names) >= 3
    # the recording has no camera: the import says so, instead of "Could not parse" the service type
    text = _one_line_error(_import(tmp_path, path), str(path), "no color topic")
    assert "Could not parse" not in text


# --- point 5: topics of two types, a bag of many topics -----------------------------------
def test_the_topic_list_in_an_error_is_bounded_and_names_both_types(tmp_path):
    rec = rf.write_recording(tmp_path / "big.bag", frames=4, more_topics=1000)
    text = _one_line_error(_import(tmp_path, rec.path, "--color-topic", "/nope"), "no color topic /nope")
    assert rf.COLOR_TOPIC in text and "1003 other topic(s)" in text and len(text) < 1000

    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    two = tmp_path / "two.bag"
    with Writer(two) as w:  # one topic written under two message types
        a = w.add_connection("/tf", "std_msgs/msg/Float32", typestore=ts)
        b = w.add_connection("/tf", "std_msgs/msg/Float64", typestore=ts)
        w.write(a, 1, ts.serialize_ros1(ts.types["std_msgs/msg/Float32"](data=1.0), "std_msgs/msg/Float32"))
        w.write(b, 2, ts.serialize_ros1(ts.types["std_msgs/msg/Float64"](data=1.0), "std_msgs/msg/Float64"))
    row = next(r for r in list_bag([two]).rows if r.topic == "/tf")
    assert row.msgtype == "2 types: std_msgs/msg/Float32, std_msgs/msg/Float64"
    text = _one_line_error(_import(tmp_path, two, "--color-topic", "/tf"),
                           "color topic /tf carries 2 types: std_msgs/msg/Float32, std_msgs/msg/Float64")
    assert "None" not in text


# --- point 6: --list and auto-detection -------------------------------------------------
CAMERAS = {
    "tum": {"color": "/camera/rgb/image_color", "depth": "/camera/depth/image", "info": "/camera/rgb/camera_info"},
    "realsense": {"color": "/camera/color/image_raw/compressed", "depth": "/camera/aligned_depth_to_color/image_raw/compressedDepth",
                  "info": "/camera/color/camera_info"},
    "zed": {"color": "/zed/zed_node/rgb/image_rect_color", "depth": "/zed/zed_node/depth/depth_registered",
            "info": "/zed/zed_node/rgb/camera_info"},
    "kinect2": {"color": "/kinect2/qhd/image_color_rect", "depth": "/kinect2/qhd/image_depth_rect",
                "info": "/kinect2/qhd/camera_info"},
    "azure": {"color": "/rgb/image_raw", "depth": "/depth_to_rgb/image_raw", "info": "/rgb/camera_info"},
}


@pytest.mark.parametrize("camera", sorted(CAMERAS))
def test_other_cameras_topics_are_found_and_listed(tmp_path, camera):
    names = {**CAMERAS[camera], "lux": "/arduino/illuminance"}
    compressed = camera == "realsense"
    rec = rf.write_recording(tmp_path / f"{camera}.bag", frames=8, topics=names,
                             color="jpeg" if compressed else "bgr8", depth="compressedDepth16" if compressed else "16UC1")
    out = _run("import", "bag", rec.path, "--list")
    assert out.exit_code == 0, out.output
    for role in ("color", "depth", "lux", "camera_info"):
        topic = names["info" if role == "camera_info" else role]
        assert f"  {role:<12} {topic}  (" in out.output, out.output
    assert "bgr8" in out.output or "jpeg" in out.output  # the encoding of the color stream
    done = _import(tmp_path, rec.path)
    assert done.exit_code == 0, done.output
    assert "8 frames" in done.output and f"from camera_info ({names['info']})" in done.output


def test_list_shows_why_and_ambiguity_is_an_error_naming_the_candidates(tmp_path):
    names = {"color": "/left/image_raw", "depth": "/front/depth/image_raw", "lux": "/lux"}
    rec = rf.write_recording(tmp_path / "a.bag", frames=4, topics=names)
    listing = list_bag([rec.path])
    assert listing.choice["color"].topic == "/left/image_raw" and "found by type and name" in listing.choice["color"].why
    assert listing.choice["lux"].why == "listed in configs/import.toml"
    # two color candidates: nothing is guessed, the error names both and points at --list
    stereo = rf.write_recording(tmp_path / "d.bag", frames=4, lux=False, camera_info=False, depth="compressedDepth16",
                                topics={"color": "/left/image_raw", "depth": "/right/image_raw"})
    assert list_bag([stereo.path]).choice["color"].topic is None
    _one_line_error(_import(tmp_path, stereo.path), "2 candidates (/left/image_raw, /right/image_raw)", "--color-topic", "--list")


# --- point 7: no lux sensor -------------------------------------------------------------
def test_a_recording_without_lux_imports_without_it_or_with_a_constant_and_says_so(tmp_path):
    import json

    import pandas as pd

    from peac.check import check_dataset
    from peac.importers.bag import NO_LUX
    from peac.index import build_index

    rec = rf.write_recording(tmp_path / "dark.bag", frames=6, lux=False)
    out = _import(tmp_path, rec.path)  # no lux topic at all: imported without lux, said, recorded
    assert out.exit_code == 0, out.output
    assert "the bag has no lux topic" in out.output and "1 instance(s) recorded without lux" in out.output
    root = tmp_path / "root"
    inst = root / "scenario1" / "instance_01"
    lux = pd.read_csv(inst / "lux.csv")
    assert lux["frame"].tolist() == list(range(6)) and lux["lux"].isna().all()
    meta = json.loads((inst / "meta.json").read_text())["import"]
    assert meta["lux_source"] == NO_LUX and meta["topics"]["lux"] is None
    report = check_dataset(root)
    assert report.ok and len(report.notes) == 1 and "scenario1/instance_01" in report.notes[0]
    index = build_index(root)
    assert len(index) == 6 and index["lux"].isna().all() and index["lux_norm"].isna().all()
    done = _import(tmp_path, rec.path, "--lux-constant", 250, instance=2)
    assert done.exit_code == 0, done.output
    inst = root / "scenario1" / "instance_02"
    assert pd.read_csv(inst / "lux.csv")["lux"].tolist() == [250.0] * 6
    meta = json.loads((inst / "meta.json").read_text())["import"]
    assert meta["lux_source"] == "constant 250 lux (--lux-constant: no lux sensor)" and meta["topics"]["lux"] is None
    _one_line_error(_import(tmp_path, rec.path, "--lux-constant", -1, instance=3), "--lux-constant")
    # a lux topic the user names and the bag lacks is still an error: nothing is guessed
    _one_line_error(_import(tmp_path, rec.path, "--lux-topic", "/lux", instance=3), "no lux topic /lux")


# --- point 10: distortion, the depth camera, a later bag's camera --------------------------
def test_dataset_toml_keeps_distortion_and_the_depth_camera_and_differences_are_noted(tmp_path):
    depth_k = [60.0, 0, 40.0, 0, 60.0, 30.0, 0, 0, 1]  # an unregistered depth camera of its own
    rec = rf.write_recording(tmp_path / "a.bag", frames=6, depth_info_k=depth_k)
    out = _import(tmp_path, rec.path)
    assert out.exit_code == 0, out.output
    assert out.output.count("the depth camera's intrinsics") == 1 and "registered" in out.output
    toml = load_toml(tmp_path / "root" / "dataset.toml")
    assert toml["camera_distortion_model"] == "plumb_bob" and toml["camera_distortion"] == list(rf.DIST)
    assert toml["depth_camera"]["fx"] == 60.0 and toml["depth_camera"]["topic"] == "/camera/depth_registered/camera_info"
    other = rf.write_recording(tmp_path / "b.bag", frames=6, k=[90.0, 0, 80.0, 0, 90.0, 60.0, 0, 0, 1])
    later = _import(tmp_path, other.path, instance=2)
    assert later.exit_code == 0 and "this recording's camera differs from the root's dataset.toml" in later.output


# --- point 11: the small refusals ---------------------------------------------------------
def test_small_refusals_name_what_is_wrong(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", frames=4)
    _one_line_error(_import(tmp_path, rec.path, "--tolerance", -1), "error: --tolerance:")
    out = _run("import", "bag", rec.path, "--out", tmp_path / "root", "--scenario", 9, "--instance", 1)
    _one_line_error(out, "--scenario 9", "1 entering")
    _one_line_error(_import(tmp_path, rec.path, rec.path), "the same bag is given twice")
    lfs = tmp_path / "lfs.bag"
    lfs.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 123\n")
    _one_line_error(_import(tmp_path, lfs), "Git LFS pointer", "git lfs pull")
    folder = tmp_path / "ros2_run"
    folder.mkdir()
    (folder / "ros2_run_0.mcap").write_bytes(b"\x89MCAP0\r\n")
    _one_line_error(_import(tmp_path, folder), "without metadata.yaml", "ros2 bag reindex")
    assert not (tmp_path / "root").exists()


def test_import_bag_needs_out_scenario_and_instance_unless_listing(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", frames=4)
    _one_line_error(_run("import", "bag", rec.path), "give --out, --scenario, --instance")
    with pytest.raises(PeacError, match="give at least one bag"):
        list_bag([])
    with pytest.raises(PeacError, match="--tolerance: the pairing tolerance must be a positive"):
        ImportConfig().override(tolerance_s=0.0)
    with pytest.raises(PeacError, match="no lux topic /lux"):
        import_bag([rf.write_recording(tmp_path / "n.bag", frames=4, lux=False).path], tmp_path / "root", 1, 1,
                   ImportConfig.load().override(lux="/lux"))


# --- point 3: the import and `peac check` apply one rule -----------------------------------
def test_the_import_and_check_agree_on_a_root_with_scenario_one_only(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", frames=6)
    root = tmp_path / "root"
    for instance in (1, 2):
        out = _import(tmp_path, rec.path, instance=instance)
        assert out.exit_code == 0, out.output
    said = "usable for Scenario I only: extract, train on I and evaluate on I"
    assert said in out.output
    check = _run("check", root)
    assert check.exit_code == 0 and said in check.output, check.output
