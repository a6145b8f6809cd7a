"""`peac import bag` keeps what is already written: another recording of the same name and
size, two imports of one instance at once, an interruption, a camera_info that is no
camera, a hand-edited dataset.toml, a compressed image claiming gigapixels."""

from __future__ import annotations

import fcntl
import math
import os
import struct
import subprocess
import zlib

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("rosbags")

import peac.cli.main  # noqa: E402,F401  (registers every command)
from peac.check import check_dataset  # noqa: E402
from peac.cli.app import app  # noqa: E402
from peac.dataset import read_dataset_info  # noqa: E402
from peac.errors import PeacError  # noqa: E402
from peac.importers import bag as bagmod  # noqa: E402
from peac.importers import images  # noqa: E402
from peac.importers.bag import import_bag  # noqa: E402
from tests import rosbagfakes as rf  # noqa: E402


def _inst(root, i=1):
    return root / "scenario1" / f"instance_{i:02d}"


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def _held(folder):
    """An open descriptor holding ``folder`` as a live writer does (peac.atomic.staged_folder)."""
    fd = os.open(folder, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def test_another_recording_of_the_same_name_and_size_is_not_skipped(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = rf.write_recording(tmp_path / "a" / "run.bag", frames=6)
    b = rf.write_recording(tmp_path / "b" / "run.bag", frames=6, first_frame=40)  # other frames, same layout
    assert a.path.stat().st_size == b.path.stat().st_size
    root = tmp_path / "root"
    import_bag([a.path], root, 1, 1)
    assert import_bag([a.path], root, 1, 1).skipped  # the same recording: skipped
    with pytest.raises(PeacError, match=r"same name and size but other content\); choose another --instance, or --force"):
        import_bag([b.path], root, 1, 1)
    assert import_bag([b.path], root, 1, 1, force=True).frames == 6


def test_a_second_import_of_the_same_instance_is_refused_while_the_first_runs(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", frames=6)
    root = tmp_path / "root"
    scen = root / "scenario1"
    scen.mkdir(parents=True)
    # the first import, mid-way: it holds the instance's lock and the folder it builds the instance in
    # (its pid seen from another PID namespace, a container's, looks dead)
    partial = scen / f".instance_01.new-{_dead_pid()}.abcd1234"
    partial.mkdir()
    held = _held(partial)
    fd = os.open(scen / ".instance_01.lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.write(fd, b"4242")
    try:
        with pytest.raises(PeacError, match=r"another `peac import bag` is writing this instance \(pid 4242\)"):
            import_bag([rec.path], root, 1, 1)
        assert partial.is_dir()  # the running import's work is left alone
        assert import_bag([rec.path], root, 1, 2).frames == 6  # another instance is not blocked
        assert partial.is_dir()
    finally:
        os.close(fd)
        os.close(held)
    # once it has gone, its folder is a dead import's and the next import clears it
    assert import_bag([rec.path], root, 1, 1).frames == 6
    assert not partial.exists() and not list(scen.glob(".instance_01.*"))


def test_an_interrupted_import_leaves_no_partial_folder_and_no_lock(tmp_path, monkeypatch):
    rec = rf.write_recording(tmp_path / "r.bag", frames=12)
    root = tmp_path / "root"
    import_bag([rec.path], root, 1, 1)
    calls = []
    real_add = bagmod._PairDecoder.add

    def add(self, pair):
        calls.append(1)
        if len(calls) % 5 == 0:
            raise KeyboardInterrupt  # what Ctrl-C (and SIGTERM, turned into the same interruption) raises
        return real_add(self, pair)

    monkeypatch.setattr(bagmod._PairDecoder, "add", add)
    with pytest.raises(KeyboardInterrupt):
        import_bag([rec.path], root, 1, 2)
    assert sorted(p.name for p in (root / "scenario1").iterdir()) == ["instance_01"]
    with pytest.raises(KeyboardInterrupt):
        import_bag([rec.path], tmp_path / "fresh", 1, 1)
    assert not (tmp_path / "fresh").exists()


def test_camera_info_with_k_zero_uses_defaults_and_k_nan_is_refused(tmp_path):
    zero = rf.write_recording(tmp_path / "zero.bag", frames=6, k=[0.0] * 9)
    r = import_bag([zero.path], tmp_path / "z", 1, 1)
    cam = read_dataset_info(tmp_path / "z").camera
    assert cam.fx == pytest.approx(570.3 * 160 / 640) and cam.fy > 0  # the Xtion's, scaled: extract can divide by it
    assert any("K = 0" in n for n in r.notes) and r.check.ok
    for j, bad in enumerate(([math.nan, 0, 80, 0, math.nan, 60, 0, 0, 1], [-82.0, 0, 80, 0, 82.0, 60, 0, 0, 1])):
        rec = rf.write_recording(tmp_path / f"bad{j}.bag", frames=6, k=bad)
        out = CliRunner().invoke(app, ["import", "bag", str(rec.path), "--out", str(tmp_path / "n"), "--scenario", "1",
                                       "--instance", "1"])
        text = out.output.strip()
        assert out.exit_code == 2 and len(text.splitlines()) == 1 and "K is not a pinhole camera's" in text, text
        assert "camera_info /camera/rgb/camera_info" in text and not (tmp_path / "n").exists()


@pytest.mark.parametrize("key, value, says", [
    ("fy", "0", "camera.fy must be a positive finite number, not 0"),
    ("fy", "nan", "camera.fy must be a positive finite number, not nan"),
    ("fx", "inf", "camera.fx must be a positive finite number, not inf"),
    ("fy", "-570.3", "camera.fy must be a positive finite number, not -570.3"),
    ("width", "-5", "camera.width must be a positive whole number of pixels, not -5"),
    ("width", "0", "camera.width must be a positive whole number of pixels, not 0"),
    ("width", "640.5", "camera.width must be a positive whole number of pixels, not 640.5"),
    ("cx", "nan", "camera.cx must be a finite number of pixels, not nan"),
    ("depth_unit_m", "0", "camera.depth_unit_m must be a positive finite number"),
])
def test_a_hand_edited_camera_is_checked(tmp_path, key, value, says):
    rec = rf.write_recording(tmp_path / "r.bag", frames=4)
    root = tmp_path / "root"
    import_bag([rec.path], root, 1, 1)
    toml = root / "dataset.toml"
    lines = [f"{key} = {value}" if line.startswith(f"{key} = ") else line for line in toml.read_text().splitlines()]
    toml.write_text("\n".join(lines) + "\n")
    with pytest.raises(PeacError, match=f"^{toml}: {says}"):
        read_dataset_info(root)
    report = check_dataset(root, scenarios=[1])
    assert not report.ok and any(str(p) == f"{toml}: {says}" or str(p).startswith(f"{toml}: {says}") for p in report.problems)
    out = CliRunner().invoke(app, ["check", str(root)])
    assert out.exit_code == 2 and says in out.output and "Traceback" not in out.output


def _png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims width x height, with one row of pixel data."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return images.PNG_SIGNATURE + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


def test_a_compressed_image_claiming_gigapixels_is_refused_before_decoding(tmp_path, monkeypatch):
    class Msg:
        format = "bgr8; png compressed bgr8"
        data = np.frombuffer(_png_header(20000, 20000), np.uint8)

    decoded = []
    monkeypatch.setattr(images.cv2, "imdecode", lambda *a: decoded.append(a))
    with pytest.raises(images.ImageError, match="claims 20000x20000 pixels"):
        images.color_from_compressed(Msg())
    assert not decoded  # 1.2 GB never allocated
    monkeypatch.undo()
    jpeg = images.cv2.imencode(".jpg", np.zeros((48, 64, 3), np.uint8))[1].tobytes()
    assert images.compressed_size(jpeg) == (64, 48) and images.compressed_size(_png_header(7, 5)) == (7, 5)
    # in a bag: one line naming the bag and the topic
    rec = rf.write_recording(tmp_path / "r.bag", frames=4, color="png", color_bytes={2: _png_header(20000, 20000)})
    out = CliRunner().invoke(app, ["import", "bag", str(rec.path), "--out", str(tmp_path / "root"), "--scenario", "1",
                                   "--instance", "1"])
    assert out.exit_code == 2 and "color topic /camera/rgb/image_raw: the compressed color image claims 20000x20000" in out.output


def test_a_forced_reimport_keeps_the_labels_of_the_same_frames(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", frames=6)
    root = tmp_path / "root"
    import_bag([rec.path], root, 1, 1)
    boxes = _inst(root) / "boxes.csv"
    boxes.write_text("frame,x,y,w,h\n0,10.00,20.00,30.00,40.00\n3,11.00,21.00,31.00,41.00\n")
    labelled = boxes.read_text()
    r = import_bag([rec.path], root, 1, 1, force=True)  # the same frames: the labels stay
    assert boxes.read_text() == labelled and any("(2 boxes) is kept" in n for n in r.notes)
    r = import_bag([rec.path], root, 1, 1, every=2, force=True)  # other frames: said, not silent
    assert boxes.read_text() == "frame,x,y,w,h\n" and any("does not fit the new frames" in n for n in r.notes)


def test_an_import_clears_the_partial_folders_of_dead_imports_of_other_instances(tmp_path):
    rec = rf.write_recording(tmp_path / "r.bag", frames=4)
    root = tmp_path / "root"
    scen = root / "scenario1"
    scen.mkdir(parents=True)
    dead_pid = _dead_pid()
    dead = scen / f".instance_05.new-{dead_pid}.abcd1234"  # killed with kill -9: nothing removed it
    (dead / "color").mkdir(parents=True)
    older = scen / f".instance_07.partial-{dead_pid}"  # the staging name of earlier versions
    older.mkdir()
    alive = scen / f".instance_06.new-{dead_pid}.efgh5678"  # running, in another PID namespace: it holds its folder
    alive.mkdir()
    fd = _held(alive)
    try:
        import_bag([rec.path], root, 1, 1)
        assert not dead.exists() and not older.exists() and alive.is_dir()
    finally:
        os.close(fd)
