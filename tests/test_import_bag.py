"""`peac import bag` on real bags written by rosbags' own writers (ROS 1, ROS 2 sqlite3 and MCAP)."""

from __future__ import annotations

import json
import sys

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

pytest.importorskip("rosbags")

import peac.cli.main  # noqa: E402,F401  (registers every command)
from peac.cli.app import app  # noqa: E402
from peac.check import check_dataset, png_info  # noqa: E402
from peac.dataset import read_dataset_info  # noqa: E402
from peac.errors import PeacError  # noqa: E402
from peac.importers import images  # noqa: E402
from peac.importers.bag import import_bag  # noqa: E402
from peac.importers.config import ImportConfig  # noqa: E402
from peac.importers.sync import Pairer  # noqa: E402
from tests import rosbagfakes as rf  # noqa: E402

DROPPED = (4, 9, 10)


def _instance(root, s=1, i=1):
    return root / f"scenario{s}" / f"instance_{i:02d}"


def _frames(inst):
    return pd.read_csv(inst / "lux.csv")


@pytest.mark.parametrize(
    "kind, color, depth, name",
    [
        ("ros1", "rgb8", "16UC1", "rec.bag"),
        ("sqlite3", "bgr8", "32FC1", "rec_sqlite"),
        ("mcap", "jpeg", "compressedDepth32", "rec_mcap"),
        ("ros1", "png", "compressedDepth16", "rec.bag"),
        ("mcap", "mono8", "16UC1", "rec_mcap"),
    ],
)
def test_import_pairs_frames_converts_depth_and_interpolates_lux(tmp_path, kind, color, depth, name):
    rec = rf.write_recording(tmp_path / name, kind=kind, color=color, depth=depth, drop_depth=DROPPED)
    root = tmp_path / "root"
    r = import_bag([rec.path], root, 1, 1)
    inst = _instance(root)
    # frames without depth are dropped and counted; every other color frame keeps its depth partner
    assert r.frames == 30 - len(DROPPED) and r.unpaired_color == len(DROPPED) and r.unpaired_depth == 0
    lux = _frames(inst)
    assert lux["frame"].tolist() == list(range(r.frames))
    sources = rec.depth_frames
    stamps = np.array([rec.color_stamps[k] for k in sources])
    assert np.allclose(lux["timestamp_s"], (stamps - stamps[0]) / 1e9, atol=1e-6)
    expected_lux = [rec.lux_at(int(t)) for t in stamps]
    assert np.allclose(lux["lux"], expected_lux, atol=1e-3)
    for k in (0, 3, r.frames - 1):
        src = sources[k]
        got_c = cv2.imread(str(inst / "color" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        want_c = rec.color(src)
        if color == "mono8":
            assert got_c.ndim == 2 and np.array_equal(got_c, cv2.cvtColor(want_c, cv2.COLOR_BGR2GRAY))
        elif color == "jpeg":
            assert np.abs(got_c.astype(int) - want_c).mean() < 4
        else:
            assert np.array_equal(got_c, want_c)
        got_d = cv2.imread(str(inst / "depth" / f"{k:06d}.png"), cv2.IMREAD_UNCHANGED)
        want_d = rec.depth_mm(src)
        assert got_d.dtype == np.uint16
        assert np.array_equal(got_d == 0, want_d == 0)  # no reading stays no reading
        if depth == "compressedDepth32":  # quantized inverse depth: a few mm at 5 m
            assert np.abs(got_d.astype(int) - want_d).max() <= 4
        else:
            assert np.array_equal(got_d, want_d)
    info = read_dataset_info(root)
    assert info.source == "recorded" and info.fps == 30.0
    cam = info.camera
    assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (160, 120, rf.FX, rf.FY, rf.CX, rf.CY)
    assert r.check is not None and r.check.ok, r.check.problems
    assert (inst / "boxes.csv").read_text() == "frame,x,y,w,h\n"
    assert not list(inst.parent.glob(".*"))  # no temporary folder left


def test_lux_on_a_headerless_topic_is_interpolated_at_receive_time(tmp_path):
    rec = rf.write_recording(tmp_path / "f.bag", lux_type="Float32", lux_hz=3.0)
    r = import_bag([rec.path], tmp_path / "root", 2, 1)
    lux = _frames(_instance(tmp_path / "root", 2))
    # Float32 has no header: readings are at their receive time (stamp + 1 ms), frames too (stamp + 5 ms)
    recv_lux = np.array(rec.lux_times) + 1_000_000
    recv_frames = np.array(rec.color_stamps) + 5_000_000
    want = np.interp(recv_frames - recv_lux[0], recv_lux - recv_lux[0], rec.lux_values)
    assert r.frames == 30 and np.allclose(lux["lux"], want, atol=1e-3)


def test_every_k_and_frames_before_the_lux_sensor_started(tmp_path):
    # the lux sensor starts 0.4 s into the recording; frames more than 0.1 s before it are dropped
    rec = rf.write_recording(tmp_path / "late.bag", frames=40, lux_start_s=0.4)
    cfg = ImportConfig.load()
    cfg = type(cfg)(**{**cfg.__dict__, "lux_hold_s": 0.1})
    r = import_bag([rec.path], tmp_path / "root", 1, 1, cfg, every=2)
    lux = _frames(_instance(tmp_path / "root"))
    kept = [k for k in range(40) if k % 2 == 0 and k / 30 >= 0.3 - 1e-9]
    assert r.frames == len(kept) and r.every_dropped == 20 and r.lux_dropped == 20 - len(kept)
    assert lux["timestamp_s"].iloc[0] == 0.0
    assert np.allclose(np.diff(lux["timestamp_s"]), 2 / 30, atol=1e-6)
    first = cv2.imread(str(_instance(tmp_path / "root") / "color" / "000000.png"))
    assert np.array_equal(first, rec.color(kept[0]))  # renumbered from the first kept frame
    assert r.fps == 15.0 and r.check.ok, r.check.problems


def test_split_ros1_files_make_one_instance(tmp_path):
    a = rf.write_recording(tmp_path / "run_0.bag", frames=15)
    b = rf.write_recording(tmp_path / "run_1.bag", frames=15, first_frame=15)
    r = import_bag([a.path, b.path], tmp_path / "root", 1, 1)
    lux = _frames(_instance(tmp_path / "root"))
    assert r.frames == 30 and np.allclose(np.diff(lux["timestamp_s"]), 1 / 30, atol=1e-6)
    assert np.array_equal(cv2.imread(str(_instance(tmp_path / "root") / "color" / "000020.png")), b.color(20))


def test_rerun_skips_force_replaces_and_an_interrupted_import_leaves_nothing(tmp_path, monkeypatch):
    rec = rf.write_recording(tmp_path / "r.bag")
    root = tmp_path / "root"
    first = import_bag([rec.path], root, 1, 1)
    again = import_bag([rec.path], root, 1, 1)
    assert again.skipped and again.frames == first.frames and again.check.ok
    other = rf.write_recording(tmp_path / "other.bag", frames=12)
    with pytest.raises(PeacError, match="already exists .imported from r.bag"):
        import_bag([other.path], root, 1, 1)

    calls = {"n": 0}
    real = images.encode_png

    def dying(img):
        calls["n"] += 1
        if calls["n"] > 6:
            raise KeyboardInterrupt
        return real(img)

    monkeypatch.setattr(images, "encode_png", dying)
    with pytest.raises(KeyboardInterrupt):
        import_bag([other.path], root, 1, 1, force=True)
    assert len(_frames(_instance(root))) == first.frames  # the old instance is untouched
    with pytest.raises(KeyboardInterrupt):
        import_bag([other.path], root, 1, 2)
    assert not _instance(root, 1, 2).exists() and not list((root / "scenario1").glob(".*"))
    monkeypatch.setattr(images, "encode_png", real)
    replaced = import_bag([other.path], root, 1, 1, force=True)
    assert replaced.frames == 12 and len(_frames(_instance(root))) == 12
    meta = json.loads((_instance(root) / "meta.json").read_text())
    assert meta["import"]["identity"]["bags"][0]["path"] == "other.bag"


def _fails(tmp_path, args, *needles):
    out = CliRunner().invoke(app, args)
    assert out.exit_code == 2, out.output
    text = out.output.strip()
    assert text.startswith("error: ") and len(text.splitlines()) == 1 and "Traceback" not in text, text
    for needle in needles:
        assert needle in text, text
    assert not (tmp_path / "root").exists()  # a failed first import leaves no root behind
    return text


def _args(tmp_path, *bags, extra=()):
    return ["import", "bag", *map(str, bags), "--out", str(tmp_path / "root"), "--scenario", "1", "--instance", "1", *extra]


def test_bad_bags_are_one_line_errors_naming_the_file(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_text("not a bag at all\n")
    _fails(tmp_path, _args(tmp_path, junk), str(junk), "not a ROS bag")
    fake_mcap = tmp_path / "x.mcap"
    fake_mcap.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 40)
    _fails(tmp_path, _args(tmp_path, fake_mcap), str(fake_mcap), "cannot read the bag")

    rec = rf.write_recording(tmp_path / "r.bag", frames=6)
    text = _fails(tmp_path, _args(tmp_path, rec.path, extra=["--depth-topic", "/camera/depth/points"]), str(rec.path),
                  "no depth topic", "/camera/depth/points")
    for topic in (rf.COLOR_TOPIC, rf.DEPTH_TOPIC):
        assert topic in text  # the message lists the bag's image topics, then counts the others
    assert "and 3 other topic(s)" in text and "/battery" not in text

    yuv = rf.write_recording(tmp_path / "yuv.bag", frames=6, color="raw:yuv422")
    _fails(tmp_path, _args(tmp_path, yuv.path), str(yuv.path), "unsupported color encoding 'yuv422'")

    sizes = rf.write_recording(tmp_path / "sizes.bag", frames=6, depth_size=(80, 60))
    _fails(tmp_path, _args(tmp_path, sizes.path), str(sizes.path), "160x120", "80x60")

    dark = rf.write_recording(tmp_path / "nolux.bag", frames=6, lux_values=[float("nan")] * 100)
    _fails(tmp_path, _args(tmp_path, dark.path), str(dark.path), "lux topic /lux has no readings")

    wrong = rf.write_recording(tmp_path / "wrong.bag", frames=6, lux_type="Float32")
    _fails(tmp_path, _args(tmp_path, wrong.path, extra=["--lux-topic", "/camera/rgb/camera_info"]),
           "lux topic /camera/rgb/camera_info carries sensor_msgs/msg/CameraInfo")


def test_cli_prints_the_import_and_the_check(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", drop_depth=DROPPED, camera_info=False)
    out = CliRunner().invoke(app, _args(tmp_path, rec.path, extra=["--no-progress"]))
    assert out.exit_code == 0, out.output
    assert "27 frames" in out.output and "3 color without depth" in out.output
    assert "default (the bag has no camera_info topic)" in out.output
    assert "ok: 54 images checked, the dataset is usable" in out.output
    assert check_dataset(tmp_path / "root", scenarios=[1]).ok


def test_pairer_picks_the_nearest_depth_and_holds_only_the_window():
    ms = 1_000_000
    p = Pairer(tolerance_ns=16 * ms, window_ns=1000 * ms)
    pairs = []
    # depth jittered around the color times, one depth missing, and depth arriving 40 ms late
    for k in range(5000):
        t = k * 33 * ms
        pairs += p.add_color(t, t + 5 * ms, k)
        if k % 100 != 50:
            pairs += p.add_depth(t + (k % 7 - 3) * ms, t + 45 * ms, -k)
        assert p.pending() < 10
    pairs += p.finish()
    assert len(pairs) == 5000 - 50 and p.unpaired_color == 50
    assert all(pr.depth == -pr.color for pr in pairs)
    # a depth message is used once, even where it is within the tolerance of two color frames
    q = Pairer(tolerance_ns=20 * ms, window_ns=1000 * ms)
    got = q.add_color(0, 0, "a") + q.add_color(30 * ms, 1, "b") + q.add_depth(15 * ms, 2, "d") + q.finish()
    assert [(g.color, g.depth) for g in got] == [("a", "d")] and q.unpaired_color == 1


def test_image_decoding_edge_cases():
    class Msg:
        def __init__(self, **kw):
            self.__dict__.update(kw)

    big = np.array([[1000, 2], [65535, 0]], dtype=">u2")
    msg = Msg(height=2, width=2, step=4, encoding="16UC1", is_bigendian=1, data=big.tobytes())
    assert images.depth_from_image(msg).tolist() == [[1000, 2], [65535, 0]]
    metres = np.array([[1.5, np.nan], [-1.0, 70.0]], np.float32)
    msg = Msg(height=2, width=2, step=8, encoding="32FC1", is_bigendian=0, data=metres.tobytes())
    assert images.depth_from_image(msg).tolist() == [[1500, 0], [0, 0]]  # NaN, negative, out of range: none
    short = Msg(height=2, width=2, step=4, encoding="16UC1", is_bigendian=0, data=b"\0" * 5)
    with pytest.raises(images.ImageError, match="too short"):
        images.depth_from_image(short)
    rvl = Msg(format="16UC1; compressedDepth rvl", data=b"\0" * 20)
    with pytest.raises(images.ImageError, match="codec 'rvl'"):
        images.depth_from_compressed(rvl)


def test_png_writer_round_trips_and_passes_the_full_check(tmp_path):
    rng = np.random.default_rng(3)
    cases = {
        "rgb": rng.integers(0, 256, (37, 53, 3), dtype=np.uint8),
        "grey": rng.integers(0, 256, (20, 31), dtype=np.uint8),
        "depth": rng.integers(0, 65536, (29, 41), dtype=np.uint16),
    }
    for name, img in cases.items():
        path = tmp_path / f"{name}.png"
        path.write_bytes(images.encode_png(img))
        info = png_info(path, full=True)  # every CRC, the zlib stream and the row filters
        assert (info.width, info.height) == (img.shape[1], img.shape[0])
        back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        want = img[..., ::-1] if name == "rgb" else img  # PNG holds RGB, OpenCV reads BGR
        assert back.dtype == img.dtype and np.array_equal(back, want), name
    with pytest.raises(images.ImageError):
        images.encode_png(np.zeros((4, 4), np.float32))


def test_topics_file_for_another_robot(tmp_path):
    names = {"color": "/front/color/image", "depth": "/front/depth/image", "info": "/front/color/info", "lux": "/light"}
    rec = rf.write_recording(tmp_path / "jackal.bag", frames=8, topics=names, lux_type="Float64")
    cfg = tmp_path / "jackal.toml"
    cfg.write_text('[topics]\ncolor = ["/front/color/image"]\ndepth = ["/front/depth/image"]\n'
                   'camera_info = ["/front/color/info"]\nlux = ["/light"]\n[timing]\ntolerance_s = 0.01\n')
    out = CliRunner().invoke(app, _args(tmp_path, rec.path, extra=["--topics", str(cfg)]))
    assert out.exit_code == 0, out.output
    assert "8 frames" in out.output and "from camera_info (/front/color/info)" in out.output
    # the default topics do not match this robot: each role's one candidate is found by type and name
    other = CliRunner().invoke(app, ["import", "bag", str(rec.path), "--out", str(tmp_path / "r2"), "--scenario", "1",
                                     "--instance", "1"])
    assert other.exit_code == 0, other.output
    for role, topic in (("color", "/front/color/image"), ("depth", "/front/depth/image"), ("lux", "/light")):
        assert f"note: {role} topic {topic}: found by type and name" in other.output
    bad = tmp_path / "bad.toml"
    bad.write_text('[topics]\ncolour = ["/x"]\n')
    wrong = CliRunner().invoke(app, _args(tmp_path, rec.path, extra=["--topics", str(bad)]))
    assert wrong.exit_code == 2 and f"error: {bad}: unknown key colour in [topics] (known: camera_info, color, depth, lux)" in wrong.output


def test_a_root_has_one_camera_and_rosbags_missing_names_the_extra(tmp_path, monkeypatch):
    root = tmp_path / "root"
    import_bag([rf.write_recording(tmp_path / "a.bag", frames=6).path], root, 1, 1)
    small = rf.write_recording(tmp_path / "small.bag", frames=6, size=(80, 60))
    with pytest.raises(PeacError, match="images are 80x60 but the root's camera is 160x120"):
        import_bag([small.path], root, 1, 2)
    assert not _instance(root, 1, 2).exists()
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # as if rosbags were not installed
    with pytest.raises(PeacError, match=r"pip install 'peac\[ros\]'"):
        import_bag([small.path], tmp_path / "other", 1, 1)
