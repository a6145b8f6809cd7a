"""One validation for `peac check` and `peac extract`: what one refuses, the other refuses, in the same words."""

from __future__ import annotations

import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from peac.check import Problem, check_dataset
from peac.dataset import read_dataset_info
from peac.errors import PeacError
from peac.extract import run_job
from peac.index import read_color
from tests.fakedata import write_fake_dataset
from tests.test_extract import TinyExtractor, file_bytes, run, write_config

INST = "scenario1/instance_02"


def _set_cell(path: Path, line: int, column: str, value: str) -> None:
    lines = path.read_text().splitlines()
    cells = lines[line - 1].split(",")
    cells[lines[0].split(",").index(column)] = value
    lines[line - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


def huge_header(path: Path, width: int = 60000, height: int = 60000) -> None:
    """Rewrite a PNG's IHDR to claim ``width`` x ``height`` (CRC fixed, so the header looks valid)."""
    data = bytearray(path.read_bytes())
    data[16:24] = struct.pack(">II", width, height)
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(data[12:29])))
    path.write_bytes(bytes(data))


def flip_idat_byte(path: Path) -> None:
    """Damage the middle of the image data; header and IEND stay intact (a quick check passes)."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def jpeg_as_png(path: Path) -> None:
    ok, buf = cv2.imencode(".jpg", np.full((48, 64, 3), 128, np.uint8))
    path.write_bytes(bytes(buf))


# (case, damage of instance scenario1/instance_02, file reported, message)
SHARED = [
    ("box negative width", lambda i: _set_cell(i / "boxes.csv", 2, "w", "-5"),
     "boxes.csv", "frame 0: box has non-positive size (x=19.2, y=9.6, w=-5, h=28.8)"),
    ("box outside the image", lambda i: _set_cell(i / "boxes.csv", 3, "y", "40"),
     "boxes.csv", "frame 1: box (x=19.2, y=40, w=16, h=28.8) reaches outside the 64x48 image"),
    ("JPEG renamed .png", lambda i: jpeg_as_png(i / "color/000002.png"),
     "color/000002.png", "not a PNG image"),
    ("header-only lux.csv", lambda i: (i / "lux.csv").write_text("frame,timestamp_s,lux\n"),
     "color/000000.png", "image of frame 0 has no row in lux.csv"),
    ("box frame 1.7", lambda i: _set_cell(i / "boxes.csv", 3, "frame", "1.7"),
     "boxes.csv", "line 3: frame 1.7 is not a whole number"),
    ("inf lux", lambda i: _set_cell(i / "lux.csv", 4, "lux", "inf"),
     "lux.csv", "line 4: lux is not a finite number"),
    ("inf box", lambda i: _set_cell(i / "boxes.csv", 2, "h", "inf"),
     "boxes.csv", "line 2: h is not a finite number"),
    ("header claims 60000 x 60000", lambda i: huge_header(i / "color/000001.png"),
     "color/000001.png", "image is 60000x60000 but dataset.toml's camera is 64x48"),
    ("depth of another size", lambda i: cv2.imwrite(str(i / "depth/000003.png"), np.ones((24, 32), np.uint16)),
     "depth/000003.png", "depth is 32x24 but its color image is 64x48"),
]


@pytest.fixture
def setup(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2}, n_frames=4, size=(64, 48))
    return root, tmp_path / "cache", write_config(tmp_path / "features.toml", variant=0)


@pytest.mark.parametrize("name,damage,where,message", SHARED, ids=[c[0] for c in SHARED])
def test_check_and_extract_refuse_the_same_input_in_the_same_words(setup, name, damage, where, message):
    root, cache, cfg = setup
    damage(root / INST)
    report = check_dataset(root, scenarios=[1])
    problem = Problem(root / INST / where, message)
    assert problem in report.problems
    summary = run(root, cache, cfg)
    assert [r.status for r in summary.instances] == ["written", "failed"]
    assert summary.failed[0].reason.startswith(str(problem))
    assert "\n" not in summary.failed[0].reason


@pytest.mark.parametrize("how", ["jobs", "dask"])
def test_huge_png_header_fails_its_instance_only_with_workers_and_dask(setup, how):
    root, cache, cfg = setup
    huge_header(root / INST / "color/000001.png")
    if how == "jobs":
        summary = run(root, cache, cfg, jobs=2)
    else:
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                      scheduler_port=0, dashboard_address=None) as cluster:
            summary = run(root, cache, cfg, scheduler=cluster.scheduler_address)
    assert [r.status for r in summary.instances] == ["written", "failed"]
    assert summary.failed[0].reason.startswith(f"{root / INST / 'color/000001.png'}: image is 60000x60000 but dataset.toml's camera is 64x48")


def test_a_frame_refused_at_decoding_names_its_file(setup):
    """Damage a quick check cannot see fails the instance when the frame is read, before the decoder."""
    root, cache, cfg = setup
    bad = root / INST / "color/000002.png"
    flip_idat_byte(bad)
    summary = run(root, cache, cfg)
    assert [r.status for r in summary.instances] == ["written", "failed"]
    assert summary.failed[0].reason.startswith(f"{bad}: damaged PNG (IDAT chunk CRC mismatch")
    huge_header(bad, 64, 48000)  # a header of the wrong size on a frame that passed planning

    with pytest.raises(PeacError, match="image is 64x48000 but dataset.toml's camera is 64x48"):
        read_color(bad, read_dataset_info(root).camera)


CLI_SCRIPT = """
import sys
import peac.extract
from tests.test_extract import TinyExtractor
peac.extract._default_factory = TinyExtractor
from peac.cli.main import app
app(sys.argv[1:], prog_name="peac")
"""


@pytest.mark.slow
def test_corrupt_png_gives_one_line_on_stderr_and_no_libpng_line(setup):
    root, cache, cfg = setup
    bad = root / INST / "color/000002.png"
    flip_idat_byte(bad)
    repo = Path(__file__).parents[1]
    proc = subprocess.run([sys.executable, "-c", CLI_SCRIPT, "extract", str(root), "--cache", str(cache), "--features", str(cfg)],
                          cwd=repo, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(errors) == 1 and errors[0].startswith(f"error: {bad}: damaged PNG"), proc.stderr
    assert "libpng" not in proc.stderr + proc.stdout
