"""The extraction driver: cache files, resume, rebuilds, bad input, processes and Dask."""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import peac.extract
from peac.cache import load_features, read_meta
from peac.cli.main import app
from peac.extract import extract_dataset
from peac.workers import pin_to_own_cpu
from tests.fakedata import write_fake_dataset

WIDTHS = {"HOG": 12, "LBP": 6, "GIST": 4}


class TinyExtractor:
    """A stand-in with the FeatureExtractor contract: cheap, deterministic crop statistics.

    ``PEAC_TEST_FRAME_DELAY_S`` in the environment slows every frame, so a test can kill a run mid-way.
    """

    def __init__(self, config: dict):
        self.config = dict(config)
        self.version = f"tiny-{self.config.get('variant', 0)}"
        self.modalities = [(n, "color", w) for n, w in WIDTHS.items()] + [(f"{n}-D", "depth", w) for n, w in WIDTHS.items()]

    def compute(self, color, depth, boxes, camera):
        time.sleep(float(os.environ.get("PEAC_TEST_FRAME_DELAY_S", 0.0)))
        gray = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0
        dep = depth.astype(np.float32) / 8000.0
        out = {}
        for name, sensor, width in self.modalities:
            img = gray if sensor == "color" else dep
            rows = []
            for x, y, w, h in np.asarray(boxes):
                x0, y0 = int(x), int(y)
                crop = img[y0 : max(y0 + 1, int(y + h)), x0 : max(x0 + 1, int(x + w))]
                rows.append(cv2.resize(crop, (width, 1), interpolation=cv2.INTER_AREA).ravel())
            out[name] = np.asarray(rows, np.float32)
        return out


def write_config(path: Path, **descriptors) -> Path:
    shipped = (Path(__file__).parents[1] / "configs" / "features.toml").read_text()
    start = shipped.index("[proposals]")
    table = "\n".join(f"{k} = {v!r}" for k, v in descriptors.items())
    path.write_text(f"[descriptors]\n{table}\n\n" + shipped[start:])
    return path


@pytest.fixture
def setup(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2, 2: 1}, n_frames=4, size=(64, 48))
    cfg = write_config(tmp_path / "features.toml", variant=0)
    return root, tmp_path / "cache", cfg


def run(root, cache, cfg, **kw):
    kw.setdefault("progress", False)
    return extract_dataset(root, cache, feature_config_path=cfg, extractor_factory=TinyExtractor, **kw)


def file_bytes(cache_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(cache_dir)): p.read_bytes() for p in sorted(cache_dir.rglob("*.parquet"))}


def test_one_file_per_instance_with_32_rows_per_frame(setup):
    root, cache, cfg = setup
    summary = run(root, cache, cfg)
    assert [(r.scenario, r.instance, r.status) for r in summary.instances] == [(1, 1, "written"), (1, 2, "written"), (2, 1, "written")]
    files = sorted(p.relative_to(summary.cache_dir).as_posix() for p in summary.cache_dir.rglob("*.parquet"))
    assert files == ["scenario1/instance_01.parquet", "scenario1/instance_02.parquet", "scenario2/instance_01.parquet"]
    table = pq.read_table(summary.cache_dir / files[0])
    assert table.num_rows == 4 * 32
    df = table.select(["frame", "proposal", "iou", "label", "has_person"]).to_pandas()
    assert df.groupby("frame").size().tolist() == [32] * 4
    assert df["proposal"].tolist() == list(range(32)) * 4
    assert ((df["iou"] >= 0.5) == (df["label"] == 1)).all()
    assert not df.loc[df.frame == 3, "has_person"].any() and (df.loc[df.frame == 3, "iou"] == 0).all()
    meta = read_meta(summary.cache_dir / files[0])
    assert "dataset_root" not in meta and meta["dataset_source"] == "recorded"
    assert meta["dims"] == {"HOG": 12, "LBP": 6, "GIST": 4, "HOG-D": 12, "LBP-D": 6, "GIST-D": 4}
    assert meta["extractor_version"] == "tiny-0" and meta["frames"] == 4
    assert set(meta["feature_config"]) == {"descriptors", "proposals", "labels"}
    assert set(meta["sources"]) == {"dataset.toml", "lux.csv", "boxes.csv", "color", "depth"}
    assert [r.rows for r in summary.instances] == [128, 128, 128]


@pytest.mark.slow
def test_rerun_skips_and_rebuilds_only_what_changed(setup):
    root, cache, cfg = setup
    first = run(root, cache, cfg)
    before = file_bytes(first.cache_dir)
    again = run(root, cache, cfg)
    assert [r.status for r in again.instances] == ["skipped"] * 3
    assert [r.rows for r in again.instances] == [128] * 3
    # a changed source file rebuilds its instance only
    lux = root / "scenario1" / "instance_02" / "lux.csv"
    lux.write_text(lux.read_text().replace("\n1,", "\n1,", 1))
    os.utime(lux, ns=(time.time_ns(), time.time_ns() + 10**9))
    changed = run(root, cache, cfg)
    assert [r.status for r in changed.instances] == ["skipped", "written", "skipped"]
    assert file_bytes(changed.cache_dir)["scenario1/instance_01.parquet"] == before["scenario1/instance_01.parquet"]
    # --force rebuilds everything; a changed config writes a new cache beside the old one
    forced = run(root, cache, cfg, force=True)
    assert [r.status for r in forced.instances] == ["written"] * 3
    other = run(root, cache, write_config(cfg.parent / "other.toml", variant=1))
    assert other.cache_dir != first.cache_dir and [r.status for r in other.instances] == ["written"] * 3
    assert file_bytes(first.cache_dir).keys() == before.keys()


@pytest.mark.slow
def test_rebuild_gives_identical_bytes(setup):
    root, cache, cfg = setup
    first = file_bytes(run(root, cache, cfg).cache_dir)
    second = file_bytes(run(root, cache, cfg, force=True).cache_dir)
    assert first == second


def test_bad_input_fails_its_instance_only_and_keeps_the_cache(setup):
    root, cache, cfg = setup
    good = run(root, cache, cfg)
    kept = good.cache_dir / "scenario1" / "instance_01.parquet"
    kept_bytes, kept_mtime = kept.read_bytes(), kept.stat().st_mtime_ns
    truncated = root / "scenario1" / "instance_01" / "color" / "000002.png"
    truncated.write_bytes(truncated.read_bytes()[:40])
    eight_bit = root / "scenario1" / "instance_02" / "depth" / "000001.png"
    cv2.imwrite(str(eight_bit), np.zeros((48, 64), np.uint8))
    small = root / "scenario2" / "instance_01" / "depth" / "000000.png"
    cv2.imwrite(str(small), np.ones((24, 32), np.uint16))
    summary = run(root, cache, cfg)
    by = {(r.scenario, r.instance): r for r in summary.instances}
    assert [r.status for r in summary.instances] == ["failed"] * 3
    # the messages of `peac check`, which refuses the same files
    assert by[1, 1].reason == f"{truncated}: truncated PNG (file does not end with an IEND chunk)"
    assert str(eight_bit) in by[1, 2].reason and "16-bit" in by[1, 2].reason
    assert str(small) in by[2, 1].reason and "32x24" in by[2, 1].reason and "64x48" in by[2, 1].reason
    assert all("\n" not in r.reason for r in summary.instances)
    assert kept.read_bytes() == kept_bytes and kept.stat().st_mtime_ns == kept_mtime
    assert not list(summary.cache_dir.rglob("*.tmp"))


@pytest.mark.slow
def test_broken_table_fails_one_instance_and_the_rest_finish(setup):
    root, cache, cfg = setup
    (root / "scenario1" / "instance_02" / "lux.csv").write_text("frame,timestamp_s,lux\n0,0.0,abc\n")
    summary = run(root, cache, cfg, jobs=2)
    assert [r.status for r in summary.instances] == ["written", "failed", "written"]
    assert "lux.csv" in summary.failed[0].reason and "line 2" in summary.failed[0].reason


@pytest.mark.slow
def test_processes_write_the_same_bytes(setup):
    root, cache, cfg = setup
    serial = file_bytes(run(root, cache / "a", cfg).cache_dir)
    parallel = file_bytes(run(root, cache / "b", cfg, jobs=2).cache_dir)
    assert serial == parallel and len(serial) == 3


@pytest.mark.slow
def test_dask_cluster_writes_the_same_bytes(setup):
    distributed = pytest.importorskip("distributed")
    root, cache, cfg = setup
    local = file_bytes(run(root, cache / "local", cfg).cache_dir)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1", scheduler_port=0,
                                  dashboard_address=None) as cluster:
        summary = run(root, cache / "dask", cfg, scheduler=cluster.scheduler_address)
    assert [r.status for r in summary.instances] == ["written"] * 3
    assert file_bytes(summary.cache_dir) == local


KILL_SCRIPT = """
import sys
from peac.extract import extract_dataset
from tests.test_extract import TinyExtractor
extract_dataset(sys.argv[1], sys.argv[2], feature_config_path=sys.argv[3], extractor_factory=TinyExtractor, progress=False)
"""


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_bytes(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 3}, n_frames=6, size=(64, 48))
    cfg = write_config(tmp_path / "features.toml", variant=0)
    reference = file_bytes(run(root, tmp_path / "ref", cfg).cache_dir)
    cache = tmp_path / "cache"
    repo = Path(__file__).parents[1]
    env = dict(os.environ, PEAC_TEST_FRAME_DELAY_S="0.15")
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(root), str(cache), str(cfg)], cwd=repo, env=env)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not list(cache.rglob("instance_01.parquet")):
        time.sleep(0.05)
    time.sleep(0.3)  # now in the middle of instance 2
    proc.kill()
    proc.wait()
    finished = sorted(cache.rglob("*.parquet"))
    assert 1 <= len(finished) < 3, "the run should have been killed part way"
    for path in finished:  # every file with its final name is complete
        assert pq.read_table(path).num_rows == 6 * 32
    assert list(cache.rglob(".*.tmp")), "the killed write leaves only a temporary file"
    summary = run(root, cache, cfg)
    assert [r.status for r in summary.instances][: len(finished)] == ["skipped"] * len(finished)
    assert file_bytes(summary.cache_dir) == reference
    assert not list(cache.rglob("*.tmp"))


def test_cli_reports_recall_and_fails_with_one_line(setup, monkeypatch):
    root, cache, cfg = setup
    monkeypatch.setattr(peac.extract, "_default_factory", TinyExtractor)
    runner = CliRunner()
    ok = runner.invoke(app, ["extract", str(root), "--cache", str(cache), "--features", str(cfg)])
    assert ok.exit_code == 0, ok.output
    assert "3 written, 0 up to date, 0 failed" in ok.output and "recall" in ok.output
    bad = root / "scenario2" / "instance_01" / "color" / "000001.png"
    bad.write_bytes(b"not a png")
    os.utime(bad, ns=(time.time_ns(), time.time_ns() + 10**9))
    failed = runner.invoke(app, ["extract", str(root), "--cache", str(cache), "--features", str(cfg)])
    assert failed.exit_code == 2
    assert f"error: {bad}: not a PNG image" in failed.output
    assert "0 written, 2 up to date, 1 failed" in failed.output
    assert "Traceback" not in failed.output
    missing = runner.invoke(app, ["extract", str(root / "nope"), "--cache", str(cache), "--features", str(cfg)])
    assert missing.exit_code == 2 and "dataset root is not a folder" in missing.output


def _affinity_after_pinning(slots, out) -> None:
    pin_to_own_cpu(slots)
    out.put(sorted(os.sched_getaffinity(0)))


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity on this platform")
@pytest.mark.slow
def test_workers_are_pinned_to_successive_cpus():
    ctx = mp.get_context("spawn")
    cpus = sorted(os.sched_getaffinity(0))
    slots, out = ctx.Value("i", 0), ctx.Queue()
    got = []
    for _ in range(len(cpus) + 1):  # one more worker than CPUs wraps around
        p = ctx.Process(target=_affinity_after_pinning, args=(slots, out))
        p.start()
        got.append(out.get(timeout=60))
        p.join()
    assert got == [[c] for c in cpus] + [[cpus[0]]]


def test_moving_the_dataset_changes_no_byte_and_rebuilds_nothing(setup):
    root, cache, cfg = setup
    first = run(root, cache, cfg)
    before = file_bytes(first.cache_dir)
    assert load_features(first.cache_dir).meta["dataset_root"] == str(root.resolve())
    moved = root.parent / "elsewhere" / "renamed"
    moved.parent.mkdir()
    root.rename(moved)
    again = run(moved, cache, cfg)
    assert [r.status for r in again.instances] == ["skipped"] * 3
    assert file_bytes(again.cache_dir) == before
    assert load_features(again.cache_dir).meta["dataset_root"] == str(moved.resolve())
    # the cache moved together with the dataset still finds it (recorded relative to the cache)
    project = root.parent
    project.rename(project.parent / "project-moved")
    cache_dir = project.parent / "project-moved" / "cache" / first.cache_dir.name
    assert load_features(cache_dir).meta["dataset_root"] == str((project.parent / "project-moved" / "elsewhere" / "renamed").resolve())
