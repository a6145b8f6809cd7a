"""One contract for every producer of a dataset root (``peac.instance_writer``).

As torchvision's dataset tests run each dataset through the same checks, each producer
here (``peac synth``, ``peac import bag`` with and without a lux sensor, ``peac import
labels``, ``peac fetch``, the recorder of ``peac follow``) makes a small root, which must

- pass ``peac check`` (full decode),
- index to what the producer says it wrote (frames, lux, boxes),
- be left byte for byte as it was by a rerun of the same command, and be made again with
  the same bytes into a fresh folder.
"""

from __future__ import annotations

import hashlib
import io
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pytest

from peac.check import check_dataset
from peac.index import build_index
from peac.synth import PRESETS, Preset, synthesize
from peac.synth.writer import plan
from tests.fakedata import write_fake_dataset
from tests.test_fetch import http_server, server  # noqa: F401  (the local HTTP server fixtures)

TINY = Preset("tinyproducer", 48, 36, 4.0, {1: 2, 2: 1, 3: 1}, (4, 6))


@dataclass
class Made:
    """A root a producer made, and the index rows it says the root must have."""

    root: Path
    expected: pd.DataFrame  # scenario, instance, frame, lux (NaN: no lux), has_box
    notes: int = 0  # `peac check` notes expected (instances without lux)
    lux_atol: float = 0.0  # how far the producer's own record of lux may be from lux.csv (its rounding)


def tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` (hidden ones too) by its path, as a hash of its bytes."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _frames(scenario: int, instance: int, n: int, lux, boxes: set[int]) -> pd.DataFrame:
    return pd.DataFrame({"scenario": scenario, "instance": instance, "frame": np.arange(n),
                         "lux": np.asarray(lux, dtype=np.float64) if lux is not None else np.full(n, np.nan),
                         "has_box": [f in boxes for f in range(n)]})


# --- the producers: each makes ROOT under a given folder (the same call again is the rerun) ----
def make_synth(base: Path) -> Made:
    root = synthesize(base / "synth", preset=TINY.name, seed=0, progress=False)
    parts = []
    for job in plan(TINY, 0):
        inst = root / f"scenario{job.scenario}" / f"instance_{job.instance:02d}"
        truth = pd.read_csv(inst / "truth.csv")
        lux = pd.read_csv(inst / "lux.csv")["lux"]
        parts.append(_frames(job.scenario, job.instance, job.n_frames, lux,
                             set(truth.loc[truth["visible_fraction"] > 0, "frame"])))
    return Made(root, pd.concat(parts, ignore_index=True))


def _recording(base: Path, lux: bool):
    from tests import rosbagfakes as rf

    path = base.parent / f"rec-{'lux' if lux else 'dark'}.bag"  # outside the root, made once
    if not path.exists():
        rf.write_recording(path, frames=8, size=(64, 48), lux=lux)
    return path


def make_bag(base: Path, lux: bool = True) -> Made:
    pytest.importorskip("rosbags")
    from peac.importers.bag import import_bag

    bag = _recording(base, lux)
    root = base / "imported"
    r = import_bag([bag], root, 1, 1)
    readings = pd.read_csv(root / "scenario1" / "instance_01" / "lux.csv")["lux"] if lux else None
    assert r.frames == 8 and (r.lux_readings > 0) == lux
    return Made(root, _frames(1, 1, r.frames, readings, set()), notes=0 if lux else 1)


def make_labels(base: Path) -> Made:
    from peac.importers.labels import import_labels

    made = make_bag(base)
    gt = base.parent / "gt.txt"  # MOT ground truth: frame (from 1), id, left, top, width, height, conf, class, visibility
    gt.write_text("".join(f"{f + 1},1,{4 + f},{6},{20},{30},1,1,1.0\n" for f in (0, 2, 3, 7)))
    r = import_labels(gt, made.root, 1, 1, "mot")
    assert r.labelled == 4
    made.expected["has_box"] = made.expected["frame"].isin([0, 2, 3, 7])
    return made


def make_fetch(base: Path, server) -> Made:  # noqa: F811
    from peac.fetch import fetch_release, single_archive_catalog

    source = base.parent / "release" / "peac-fake"
    if not source.exists():
        write_fake_dataset(source, instances={1: 2, 2: 1, 3: 1}, n_frames=3, size=(32, 24))
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        tf.add(source, arcname="peac-fake")
    data = buf.getvalue()
    url = server.add("/peac-fake.tar.gz", data)
    result = fetch_release(single_archive_catalog(url, hashlib.sha256(data).hexdigest()), base / "fetched", check=False)
    index = build_index(source)
    return Made(result.root, index[["scenario", "instance", "frame", "lux", "has_box"]].copy())


PRODUCERS: dict[str, Callable[..., Made]] = {
    "synth": make_synth,
    "import bag": make_bag,
    "import bag without lux": lambda base: make_bag(base, lux=False),
    "import labels": make_labels,
}


@pytest.fixture
def tiny_preset(monkeypatch):
    monkeypatch.setitem(PRESETS, TINY.name, TINY)


def _contract(make: Callable[[Path], Made], tmp_path: Path) -> None:
    made = make(tmp_path / "a")
    report = check_dataset(made.root, full=True)
    assert report.ok, report.problems
    assert len(report.notes) == made.notes, report.notes
    index = build_index(made.root)
    got = index[["scenario", "instance", "frame", "lux", "has_box"]].reset_index(drop=True)
    want = made.expected.reset_index(drop=True)
    assert got[["scenario", "instance", "frame", "has_box"]].astype(object).equals(
        want[["scenario", "instance", "frame", "has_box"]].astype(object)), (got, want)
    np.testing.assert_allclose(got["lux"].to_numpy(), want["lux"].to_numpy(), rtol=1e-12, atol=made.lux_atol)  # NaN in both where no lux
    before = tree(made.root)
    again = make(tmp_path / "a")  # the same command again: nothing changes
    assert again.root == made.root and tree(made.root) == before
    fresh = make(tmp_path / "b")  # into a fresh folder: the same bytes
    assert tree(fresh.root) == before


@pytest.mark.parametrize("name", list(PRODUCERS))
def test_every_producer_makes_a_root_check_passes_indexes_as_made_and_reruns_leave_unchanged(name, tmp_path, tiny_preset):
    _contract(PRODUCERS[name], tmp_path)


def test_fetch_makes_a_root_check_passes_indexes_as_made_and_reruns_leave_unchanged(server, tmp_path):  # noqa: F811
    _contract(lambda base: make_fetch(base, server), tmp_path)


@pytest.mark.slow
def test_the_follow_recorder_makes_a_root_check_passes_indexes_as_made_and_reruns_leave_unchanged(tmp_path, tiny_preset):
    from peac.experiment.protocol import load_experiment_config
    from peac.experiment.train import train
    from peac.extract import extract_dataset
    from peac.follow import follow
    from peac.follow.runner import TRAJ_DIR

    data = synthesize(tmp_path / "data", preset=TINY.name, seed=0, progress=False)
    summary = extract_dataset(data, tmp_path / "cache", progress=False)
    train(summary.cache_dir, tmp_path / "run", load_experiment_config(), methods=["HOG"], progress=False)

    def make(base: Path) -> Made:
        follow(tmp_path / "run", base / "follow", methods=["Oracle"], record=base / "record", progress=False)
        parts = []
        for path in sorted((base / "follow" / TRAJ_DIR / "Oracle").glob("*.csv")):
            s, i = (int(x) for x in path.stem.removeprefix("scenario").split("_instance"))
            traj = pd.read_csv(path)
            parts.append(_frames(s, i, len(traj), traj["lux"], set(traj.loc[traj["person_visible"] == 1, "step"])))
        expected = pd.concat(parts, ignore_index=True).sort_values(["scenario", "instance", "frame"])
        return Made(base / "record" / "Oracle", expected, lux_atol=1e-3)  # lux.csv keeps 3 decimals, the trajectory 4

    _contract(make, tmp_path)


def test_the_importer_of_docs_adding_an_importer_runs_as_written(tmp_path, monkeypatch):
    import re
    import sys
    import types

    import cv2
    from typer.testing import CliRunner

    import peac.cli.main  # noqa: F401  (registers every command)
    from peac.cli.app import app
    from peac.cli.commands import import_ as commands

    doc = (Path(__file__).parents[1] / "docs" / "adding-an-importer.md").read_text(encoding="utf-8")
    module_code, command_code = re.findall(r"```python\n(.*?)```", doc, flags=re.S)
    module = types.ModuleType("peac.importers.folders")
    exec(compile(module_code, "peac/importers/folders.py", "exec"), module.__dict__)
    monkeypatch.setitem(sys.modules, "peac.importers.folders", module)
    monkeypatch.setattr(commands.import_app, "registered_commands", list(commands.import_app.registered_commands))
    exec(compile(command_code, "cli/commands/import_.py", "exec"), dict(vars(commands)))

    rng = np.random.default_rng(0)
    for k in range(4):
        for sub, img in (("color", rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)),
                         ("depth", rng.integers(0, 5000, (24, 32), dtype=np.uint16))):
            (tmp_path / sub).mkdir(exist_ok=True)
            assert cv2.imwrite(str(tmp_path / sub / f"{k:06d}.png"), img)

    def run(root: Path):
        return CliRunner().invoke(app, ["import", "folders", str(tmp_path / "color"), str(tmp_path / "depth"),
                                        "--out", str(root), "--scenario", "1", "--instance", "1"])

    out = run(tmp_path / "root")
    assert out.exit_code == 0, out.output
    report = check_dataset(tmp_path / "root", full=True)
    assert report.ok and len(report.notes) == 1, (report.problems, report.notes)  # noted: recorded without lux
    index = build_index(tmp_path / "root")
    assert index["frame"].tolist() == [0, 1, 2, 3] and index["lux"].isna().all() and not index["has_box"].any()
    before = tree(tmp_path / "root")
    assert run(tmp_path / "root").exit_code == 0 and tree(tmp_path / "root") == before
    (tmp_path / "depth" / "000003.png").unlink()
    bad = run(tmp_path / "root")
    assert bad.exit_code == 2 and "4 color and 3 depth images" in bad.output and len(bad.output.strip().splitlines()) == 1
    assert tree(tmp_path / "root") == before


@pytest.mark.slow  # a command line in a new interpreter, signalled mid-way
def test_sigterm_while_synth_writes_an_instance_leaves_no_half_written_one(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "root"
    proc = subprocess.Popen([sys.executable, "-m", "peac.cli.main", "synth", str(out), "--preset", "mini", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 60
    while not list(out.glob("scenario*/.instance_*.new-*")):  # an instance being built
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGTERM)
    output = proc.communicate(timeout=60)[0]
    assert proc.returncode == 143 and output.strip().splitlines() == ["error: terminated; rerun the same command to resume"], output
    assert not [p for p in out.rglob(".*") if p.name != ".peac-synth.json"]  # nothing half-written is left
    for inst in out.glob("scenario*/instance_*"):  # what is there is whole
        assert len(pd.read_csv(inst / "lux.csv")) == len(list((inst / "color").iterdir())) > 0
    synthesize(out, preset="mini", progress=False)  # the rerun resumes
    assert check_dataset(out).ok
