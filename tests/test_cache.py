"""The feature cache: schema, deterministic writing, selective loading, clear refusals."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import peac.cache as cache_mod
import peac.cache.load as cache_load
from peac.cache import (
    CONTEXT_VARIABLES,
    KEY_COLUMNS,
    ROW_GROUP_ROWS,
    FeatureFileWriter,
    cache_hash,
    cache_instances,
    feature_cache_dir,
    load_feature_config,
    load_features,
    resolve_feature_config,
)
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError
from peac.layout import Layout
from tests.test_extract import TinyExtractor, file_bytes, run, write_config
from tests.fakedata import write_fake_dataset
from peac.features import FeatureExtractor
from peac.cli.main import app

MODS = [("HOG", "color", 3), ("LBP-D", "depth", 2)]


def rows(frame: int, k: int = 32) -> tuple[dict, dict]:
    rng = np.random.default_rng(frame)
    keys = {
        "scenario": np.full(k, 1), "instance": np.full(k, 2), "frame": np.full(k, frame), "proposal": np.arange(k),
        "timestamp_s": np.full(k, frame / 30), "x": rng.random(k), "y": rng.random(k), "w": rng.random(k) + 1,
        "h": rng.random(k) + 1, "iou": rng.random(k), "label": np.zeros(k, np.int8), "has_person": np.ones(k, bool),
        "lux": np.full(k, 10.0), "lux_norm": np.full(k, 0.5),
    }
    return keys, {"HOG": rng.random((k, 3), dtype=np.float32), "LBP-D": rng.random((k, 2), dtype=np.float32)}


def write(path, batches, frames=70):
    with FeatureFileWriter(path, MODS, {"frames": frames}) as w:
        pending = [rows(f) for f in range(frames)]
        i = 0
        for size in batches:
            part = pending[i : i + size]
            i += size
            keys = {c: np.concatenate([p[0][c] for p in part]) for c in KEY_COLUMNS}
            feats = {m: np.concatenate([p[1][m] for p in part]) for m, _, _ in MODS}
            w.write(keys, feats)
    return path.read_bytes()


def test_schema_row_groups_and_bytes_do_not_depend_on_batching(tmp_path):
    one = write(tmp_path / "a.parquet", [70])
    many = write(tmp_path / "b.parquet", [1, 3, 33, 2, 31])
    assert one == many
    f = pq.ParquetFile(tmp_path / "a.parquet")
    assert [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)] == [ROW_GROUP_ROWS, ROW_GROUP_ROWS, 70 * 32 - 2 * ROW_GROUP_ROWS]
    schema = f.schema_arrow
    assert schema.names == KEY_COLUMNS + list(CONTEXT_COLUMNS) + ["HOG", "LBP-D"]
    assert schema.field("depth_valid").type == pa.float32()
    assert schema.field("HOG").type == pa.list_(pa.float32(), 3)
    assert schema.field("frame").type == pa.int64() and schema.field("iou").type == pa.float32()
    assert json.loads(schema.metadata[b"peac"]) == {"frames": 70}
    assert b"pandas" not in schema.metadata


def test_load_selects_instances_and_modalities_reading_only_their_columns(tmp_path, monkeypatch):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2, 2: 1}, n_frames=3, size=(64, 48))
    summary = run(root, tmp_path / "cache", write_config(tmp_path / "f.toml", variant=0))
    asked = []
    real = pq.read_table
    monkeypatch.setattr(cache_load.pq, "read_table", lambda path, columns=None, **kw: asked.append(columns) or real(path, columns=columns, **kw))
    fs = load_features(summary.cache_dir, instances=[(1, 2), (2, 1)], modalities=["GIST-D", "HOG"])
    assert asked == [KEY_COLUMNS + list(CONTEXT_COLUMNS) + ["GIST-D", "HOG"]] * 2
    assert fs.X.shape == (2 * 3 * 32, 4 + 12) and fs.X.dtype == np.float32
    assert fs.modalities == [("GIST-D", "depth", 4), ("HOG", "color", 12)]
    assert fs.y.dtype == np.int64 and fs.E.shape == (fs.X.shape[0], 1) and fs.E.dtype == np.float64
    assert fs.keys[["scenario", "instance"]].drop_duplicates().values.tolist() == [[1, 2], [2, 1]]
    assert list(fs.keys.columns) == KEY_COLUMNS + list(CONTEXT_COLUMNS)
    C = fs.context()
    assert C.shape == (len(fs.y), len(CONTEXT_VARIABLES)) and C.dtype == np.float64
    np.testing.assert_array_equal(C[:, 0], fs.keys["lux_norm"])
    assert ((C >= 0) & (C <= 1)).all()
    assert fs.config_hash == summary.cache_dir.name
    assert fs.meta["dataset_source"] == "recorded" and len(fs.meta["instances"]) == 2
    # the blocks are the stored columns, in the order asked for
    raw = pq.read_table(summary.cache_dir / "scenario2" / "instance_01.parquet", columns=["HOG", "GIST-D"])
    np.testing.assert_array_equal(fs.X[96:, 4:], np.asarray(raw.column("HOG").to_pylist(), np.float32))
    np.testing.assert_array_equal(fs.X[96:, :4], np.asarray(raw.column("GIST-D").to_pylist(), np.float32))
    assert fs.columns("HOG") == slice(4, 16)
    assert len(load_features(summary.cache_dir, scenarios=[1]).keys) == 2 * 3 * 32
    table = cache_instances(summary.cache_dir)
    assert table[["scenario", "instance", "rows", "frames"]].values.tolist() == [[1, 1, 96, 3], [1, 2, 96, 3], [2, 1, 96, 3]]


def test_refusals_are_one_line_errors(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 1}, n_frames=2, size=(64, 48))
    cache = tmp_path / "cache"
    summary = run(root, cache, write_config(tmp_path / "f.toml", variant=0))
    with pytest.raises(PeacError, match="no feature cache here"):
        load_features(cache / "0123456789ab")
    with pytest.raises(PeacError, match=r"cache lacks modality HOG-X \(it holds HOG, LBP, GIST, HOG-D, LBP-D, GIST-D\)"):
        load_features(summary.cache_dir, modalities=["HOG", "HOG-X"])
    with pytest.raises(PeacError, match="not cached: scenario 3 instance 1"):
        load_features(summary.cache_dir, instances=[(3, 1)])
    other = run(root, cache, write_config(tmp_path / "g.toml", variant=1))
    stray = summary.cache_dir / "scenario1" / "instance_02.parquet"
    stray.write_bytes((other.cache_dir / "scenario1" / "instance_01.parquet").read_bytes())
    with pytest.raises(PeacError, match="another feature config") as err:
        load_features(summary.cache_dir)
    assert "\n" not in str(err.value) and str(stray) in str(err.value)


def test_hash_ignores_spelled_out_defaults_but_not_changes(tmp_path):
    shipped = load_feature_config()
    fx = TinyExtractor({})
    base = cache_hash(resolve_feature_config(shipped, fx), fx.version)
    # the shipped tables spell out the defaults: leaving them away names the same cache
    assert cache_hash(resolve_feature_config(dict(shipped, proposals={}, labels={}), fx), fx.version) == base
    changed = dict(shipped, labels={"iou_threshold": 0.6})
    assert cache_hash(resolve_feature_config(changed, fx), fx.version) != base
    assert cache_hash(resolve_feature_config(shipped, fx), "other-version") != base
    with pytest.raises(PeacError, match=r"unknown key per_frames in \[proposals\] \(known: aspects, "):
        resolve_feature_config(dict(shipped, proposals={"per_frames": 3}), fx)


def test_feature_cache_dir_names_the_folder_extract_writes(tmp_path):
    pytest.importorskip("peac.features")

    cfg = load_feature_config()
    fx = FeatureExtractor(cfg["descriptors"])
    expected = tmp_path / cache_hash(resolve_feature_config(cfg, fx), fx.version)
    assert feature_cache_dir(tmp_path, cfg) == expected
    assert feature_cache_dir(tmp_path) == expected


def _flip(path, pos: int) -> None:
    data = bytearray(path.read_bytes())
    data[pos] ^= 0x5A
    path.write_bytes(bytes(data))


@pytest.mark.slow
def test_damaged_file_is_refused_on_load_naming_it_and_rebuilt_on_resume(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2}, n_frames=3, size=(64, 48))
    cfg = write_config(tmp_path / "f.toml", variant=0)
    first = run(root, tmp_path / "cache", cfg)
    reference = file_bytes(first.cache_dir)
    target = first.cache_dir / "scenario1" / "instance_02.parquet"
    good = target.read_bytes()
    step = max(1, len(good) // 60)
    for pos in range(0, len(good), step):  # data pages, page headers, footer, metadata, magic
        _flip(target, pos)
        with pytest.raises(PeacError) as err:
            load_features(first.cache_dir)
        assert str(err.value).startswith(f"{target}: ") and "\n" not in str(err.value)
        target.write_bytes(good)
    for pos in (len(good) // 3, len(good) - 100):  # a data page; the footer's metadata
        _flip(target, pos)
        resumed = run(root, tmp_path / "cache", cfg)
        assert [r.status for r in resumed.instances] == ["skipped", "written"]
        assert file_bytes(first.cache_dir) == reference


def test_file_copied_from_another_instance_is_refused_and_rebuilt(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 2}, n_frames=3, size=(64, 48))
    cfg = write_config(tmp_path / "f.toml", variant=0)
    first = run(root, tmp_path / "cache", cfg)
    reference = file_bytes(first.cache_dir)
    sdir = first.cache_dir / "scenario1"
    for suffix in (".parquet", ".sha256"):  # the digest copied along: the bytes are self-consistent
        (sdir / f"instance_02{suffix}").write_bytes((sdir / f"instance_01{suffix}").read_bytes())
    with pytest.raises(PeacError, match="holds scenario 1 instance 1, not scenario 1 instance 2") as err:
        load_features(first.cache_dir)
    assert str(err.value).startswith(str(sdir / "instance_02.parquet"))
    resumed = run(root, tmp_path / "cache", cfg)
    assert [r.status for r in resumed.instances] == ["skipped", "written"]
    assert file_bytes(first.cache_dir) == reference


def test_train_on_a_damaged_file_is_one_line_naming_it(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 3}, n_frames=3, size=(64, 48))
    summary = run(root, tmp_path / "cache", write_config(tmp_path / "f.toml", variant=0))
    target = summary.cache_dir / "scenario1" / "instance_01.parquet"  # a training instance
    _flip(target, target.stat().st_size // 2)
    result = CliRunner().invoke(app, ["train", "--cache", str(summary.cache_dir), "--out", str(tmp_path / "run"), "--methods", "ROPA"])
    assert result.exit_code == 2, result.output
    assert f"error: {target}: damaged feature cache file" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_context_columns_not_given_are_nan_and_context_refuses_them(tmp_path):
    path = tmp_path / "scenario1" / "instance_02.parquet"
    path.parent.mkdir()
    write(path, [70])  # rows() gives the key columns only
    table = pq.read_table(path, columns=list(CONTEXT_COLUMNS))
    assert all(np.isnan(table.column(c).to_numpy()).all() for c in CONTEXT_COLUMNS)
    keys = pq.read_table(path, columns=KEY_COLUMNS + list(CONTEXT_COLUMNS)).to_pandas()
    fs = cache_mod.FeatureSet(X=np.zeros((len(keys), 1), np.float32), y=keys["label"].to_numpy(np.int64),
                              E=keys[["lux_norm"]].to_numpy(), keys=keys, modalities=[("HOG", "color", 1)], config_hash="x")
    with pytest.raises(PeacError, match="no context column"):
        fs.context()


def test_rows_keeps_the_chosen_rows_reading_each_file_once(tmp_path, monkeypatch):
    """``load_features(rows=...)``: the rows a mask of the whole selection's keys keeps, bit for
    bit those of loading everything and selecting them; each file's digest checked once."""
    root = write_fake_dataset(tmp_path / "data", instances={1: 3}, n_frames=4, size=(64, 48))
    cache_dir = run(root, tmp_path / "cache", write_config(tmp_path / "f.toml", variant=0)).cache_dir
    every = load_features(cache_dir)

    def choose(keys):  # depends on every file's keys at once, as the training frames do
        return ((keys["frame"] + keys["instance"]) % 3 == 0).to_numpy() & (keys.index < len(keys) - 5)

    verified = []
    real = cache_load.verify_digest
    monkeypatch.setattr(cache_load, "verify_digest", lambda path: verified.append(path) or real(path))
    kept = load_features(cache_dir, rows=choose)
    assert sorted(verified) == sorted(set(verified)) and len(verified) == 3
    expected = every.select_rows(choose(every.keys))
    assert 0 < len(kept.y) < len(every.y)
    np.testing.assert_array_equal(kept.X, expected.X)
    np.testing.assert_array_equal(kept.y, expected.y)
    np.testing.assert_array_equal(kept.E, expected.E)
    pd.testing.assert_frame_equal(kept.keys, expected.keys)
    assert kept.meta == every.meta and kept.modalities == every.modalities
    keys_only = load_features(cache_dir, rows=choose, modalities=["HOG"])
    np.testing.assert_array_equal(keys_only.X, kept.X[:, kept.columns("HOG")])
    assert load_features(cache_dir, rows=choose, modalities=[]).X.shape == (len(kept.y), 0)
    with pytest.raises(ValueError, match="mask of shape"):
        load_features(cache_dir, rows=lambda keys: np.ones(3, bool))


def test_provenance_is_what_the_cache_records_in_one_spelling(tmp_path):
    root = write_fake_dataset(tmp_path / "data", instances={1: 1}, n_frames=2, size=(64, 48))
    cache_dir = run(root, tmp_path / "cache", write_config(tmp_path / "f.toml", variant=0)).cache_dir
    fs = load_features(cache_dir, modalities=["LBP-D"])
    origin = fs.provenance
    assert origin.cache_dir == cache_dir and origin.dataset_root == root.resolve()
    assert origin.dataset_source == "recorded"
    # every modality the cache holds, whatever was loaded
    assert [m[0] for m in origin.modalities] == ["HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D"]
    assert origin.layout.scenario_dir(root, 1) == Layout.load().scenario_dir(root, 1)
    # the keys of the metadata, and no other spelling of them
    old = cache_mod.FeatureSet(X=fs.X, y=fs.y, E=fs.E, keys=fs.keys, modalities=fs.modalities, config_hash=fs.config_hash,
                               meta={"root": str(root), "source": "recorded"})
    assert (old.provenance.dataset_root, old.provenance.dataset_source) == (None, "unknown")
    assert old.provenance.modalities == fs.modalities


def test_feature_set_selects_its_modalities_in_the_order_asked(tmp_path):
    layout = [("HOG", "color", 2), ("LBP", "color", 3), ("HOG-D", "depth", 1)]
    X = np.arange(4 * 6, dtype=np.float32).reshape(4, 6)
    keys = pd.DataFrame({"label": [0, 1, 0, 1]})
    fs = cache_mod.FeatureSet(X=X, y=keys["label"].to_numpy(np.int64), E=np.zeros((4, 1)), keys=keys,
                              modalities=layout, config_hash="c0ffee", meta={"cache_dir": str(tmp_path)})
    block, got = fs.select_modalities(["HOG", "LBP"])
    assert got == layout[:2] and np.shares_memory(block, X)  # a prefix: a view, no copy
    block, got = fs.select_modalities(["HOG-D", "HOG"])
    assert got == [layout[2], layout[0]]
    np.testing.assert_array_equal(block, X[:, [5, 0, 1]])
    with pytest.raises(PeacError, match="feature cache c0ffee holds modalities HOG, LBP, HOG-D; missing GIST") as err:
        fs.select_modalities(["GIST"])
    assert str(tmp_path) in str(err.value)
    picked = fs.select_rows(np.array([False, True, False, True]))
    np.testing.assert_array_equal(picked.X, X[[1, 3]])
    assert picked.keys.index.tolist() == [0, 1] and picked.y.tolist() == [1, 1]
