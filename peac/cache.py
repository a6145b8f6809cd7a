"""The feature cache: one parquet file per instance, and selective loading into a FeatureSet.

``CACHE/<hash>/scenario{S}/instance_{NN}.parquet`` holds one row per proposal: the key
columns below, the context columns (``peac.context``: what the sensors say about their own
conditions) and one ``fixed_size_list<float32>`` column per modality. The schema
metadata (key ``peac``, JSON) records the feature config, the modality layout, the
extractor version, the source files' fingerprints and the dataset root, so a later stage
can find the frames and say what data it ran on. ``<hash>`` is ``config_hash`` of the
feature config and the versions of the code that computes it.

Files are written deterministically (fixed row-group size, no timestamps), so the same
inputs give the same bytes, whether written in one go, after a resume, or on a cluster.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from peac import proposals
from peac.atomic import write_json, write_text
from peac.config import config_hash, load_config
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError
from peac.features import FeatureExtractor
from peac.hashing import file_sha256

# 2: a sha256 file beside each parquet; no dataset path inside it.
# 3: the context columns (depth_valid, grey_mean, grey_std, saturated) beside the keys.
SCHEMA_VERSION = "3"
METADATA_KEY = b"peac"
FEATURE_TABLES = ("descriptors", "proposals", "labels")
# Rows per parquet row group: fixed, so the bytes never depend on how frames were batched,
# and small enough that a writer holds a bounded buffer (1,024 rows = 32 frames of 32).
ROW_GROUP_ROWS = 1024

KEY_SCHEMA = pa.schema(
    [
        ("scenario", pa.int64()),
        ("instance", pa.int64()),
        ("frame", pa.int64()),
        ("proposal", pa.int64()),
        ("timestamp_s", pa.float64()),
        ("x", pa.float32()),
        ("y", pa.float32()),
        ("w", pa.float32()),
        ("h", pa.float32()),
        ("iou", pa.float32()),
        ("label", pa.int8()),
        ("has_person", pa.bool_()),
        ("lux", pa.float64()),
        ("lux_norm", pa.float64()),
    ]
)
KEY_COLUMNS = KEY_SCHEMA.names
CONTEXT_SCHEMA = pa.schema([(name, pa.float32()) for name in CONTEXT_COLUMNS])
#: the context e of a proposal, as ``FeatureSet.context`` gives it (lux first)
CONTEXT_VARIABLES = ("lux_norm",) + CONTEXT_COLUMNS
_FILE = re.compile(r"instance_(\d+)\.parquet")
_SCENARIO = re.compile(r"scenario(\d+)")


@dataclass
class FeatureSet:
    """Cached features of a selection of instances, ready for a method."""

    X: np.ndarray  # (n, d) float32, modality blocks in `modalities` order
    y: np.ndarray  # (n,) int64, 1 = person
    E: np.ndarray  # (n, 1) float64, normalized lux (the context e)
    keys: pd.DataFrame  # n rows: every non-feature column
    modalities: list[tuple[str, str, int]]
    config_hash: str
    meta: dict = field(default_factory=dict)

    def context(self) -> np.ndarray:
        """(n, 5) float64, the context of every row: ``CONTEXT_VARIABLES`` (normalized lux,
        then the cached context columns). A cache written without them is a PeacError."""
        lacking = [c for c in CONTEXT_COLUMNS if c not in self.keys.columns or self.keys[c].isna().any()]
        if lacking:
            raise PeacError(f"feature cache {self.config_hash} holds no context column(s) {', '.join(lacking)}; "
                            "extract again with this peac (`peac extract ... --force`)", path=self.meta.get("cache_dir"))
        return self.keys[list(CONTEXT_VARIABLES)].to_numpy(np.float64)

    def columns(self, name: str) -> slice:
        """The columns of X that hold modality ``name``."""
        start = 0
        for mod, _, width in self.modalities:
            if mod == name:
                return slice(start, start + width)
            start += width
        raise KeyError(name)


# --- config and naming ------------------------------------------------------------------
def load_feature_config(path: str | Path | None = None) -> dict[str, Any]:
    """The feature config (``descriptors``, ``proposals``, ``labels`` tables) of a features.toml."""
    cfg = load_config("features", path)
    origin = str(path) if path is not None else "configs/features.toml"
    missing = [t for t in FEATURE_TABLES if t not in cfg]
    if missing:
        raise PeacError(f"missing table(s) {', '.join(f'[{t}]' for t in missing)}", path=origin)
    return {t: cfg[t] for t in FEATURE_TABLES}


def iou_threshold(feature_config: dict[str, Any]) -> float:
    try:
        value = float(feature_config.get("labels", {}).get("iou_threshold", 0.5))
    except (TypeError, ValueError):
        raise PeacError("[labels] iou_threshold must be a number", path="features.toml") from None
    if not 0 < value <= 1:
        raise PeacError(f"[labels] iou_threshold must be in (0, 1], not {value}", path="features.toml")
    return value


def resolve_feature_config(feature_config: dict[str, Any], extractor: Any, source: str = "features.toml") -> dict[str, Any]:
    """The three tables with every default filled in, as the cache records and hashes them.

    Spelling a default out or leaving it away gives the same features, so the same cache.
    """
    cfg = proposals.ProposalConfig.from_dict(feature_config.get("proposals"), source=source)
    resolved = {
        "descriptors": getattr(extractor, "config", feature_config.get("descriptors", {})),
        "proposals": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()},
        "labels": {"iou_threshold": iou_threshold({"labels": feature_config.get("labels", {})})},
    }
    return json.loads(json.dumps(resolved, sort_keys=True, allow_nan=False))


def cache_hash(feature_config: dict[str, Any], extractor_version: str) -> str:
    """The name of the cache folder: the resolved config and every version that shapes the rows."""
    tables = {t: feature_config.get(t, {}) for t in FEATURE_TABLES}
    return config_hash(
        {
            "features": tables,
            "extractor": str(extractor_version),
            "proposals": proposals.VERSION,
            "cache": SCHEMA_VERSION,
        }
    )


def check_feature_config(
    recorded: str | None,
    current: str | None,
    what: str,
    fix: str,
    verb: str = "was trained on",
    against: str = "the cache is",
    path: str | Path | None = None,
) -> None:
    """Refuse ``what``, made on feature config ``recorded``, for features of config ``current``.

    The one rule every stage applies to a model, run or sweep and the cache it meets; a
    hash not recorded (a pretrained model) or not asked for (None) is not compared.
    """
    if recorded is not None and current is not None and str(recorded) != str(current):
        raise PeacError(f"{what} {verb} feature config {recorded}, {against} {current}; {fix}", path=path)


def feature_cache_dir(cache_root: str | Path, feature_config: dict[str, Any] | str | Path | None = None) -> Path:
    """``CACHE/<hash>`` for a feature config (a dict, a features.toml path, or None for the shipped one)."""
    if feature_config is None or isinstance(feature_config, (str, Path)):
        feature_config = load_feature_config(feature_config)
    # the descriptors' code version names the cache too
    fx = FeatureExtractor(feature_config["descriptors"])
    return Path(cache_root) / cache_hash(resolve_feature_config(feature_config, fx), fx.version)


def instance_path(cache_dir: str | Path, scenario: int, instance: int) -> Path:
    return Path(cache_dir) / f"scenario{int(scenario)}" / f"instance_{int(instance):02d}.parquet"


# --- writing ------------------------------------------------------------------------------
def cache_schema(modalities: list[tuple[str, str, int]], meta: dict[str, Any]) -> pa.Schema:
    feats = [pa.field(name, pa.list_(pa.float32(), int(width))) for name, _, width in modalities]
    blob = json.dumps(meta, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    return pa.schema(list(KEY_SCHEMA) + list(CONTEXT_SCHEMA) + feats, metadata={METADATA_KEY: blob})


def _compression(modalities: list[tuple[str, str, int]]) -> dict[str, str]:
    """Codec per parquet column. LDB's 0/1 bits shrink 12-19x under zstd; real-valued
    descriptors only 1.1-2x, which lz4 keeps for a third of zstd's time (the writer is a
    tenth of extraction)."""
    codecs = {c: "zstd" for c in KEY_COLUMNS + CONTEXT_SCHEMA.names}
    for name, _, _ in modalities:
        codecs[f"{name}.list.element"] = "zstd" if name.split("-")[0] == "LBP" else "lz4"
    return codecs


class InstanceWriter:
    """Streams one instance's rows into a parquet file in fixed-size row groups.

    Rows are copied into one preallocated row group per column and flushed every
    ``ROW_GROUP_ROWS`` rows, so memory stays bounded however long the instance is, and
    the file's layout never depends on how the caller batched its rows. Context columns
    the caller does not give are written as NaN (not measured).
    """

    def __init__(self, path: str | Path, modalities: list[tuple[str, str, int]], meta: dict[str, Any], target: str | Path | None = None):
        # the file's sha256 is recorded on close as ``target``'s (the final name when ``path`` is a temporary one)
        self.path, self.target = Path(path), Path(target if target is not None else path)
        self.modalities = [(str(n), str(s), int(w)) for n, s, w in modalities]
        self.schema = cache_schema(self.modalities, meta)
        self._writer = pq.ParquetWriter(
            str(path),
            self.schema,
            compression=_compression(self.modalities),
            use_dictionary=False,
            use_compliant_nested_type=True,  # feature values live at "<modality>.list.element"
            write_statistics=["scenario", "instance", "frame", "label", "has_person"],
            store_schema=True,
        )
        self._keys = {c: np.empty(ROW_GROUP_ROWS, KEY_SCHEMA.field(c).type.to_pandas_dtype()) for c in KEY_COLUMNS}
        self._keys.update({c: np.full(ROW_GROUP_ROWS, np.nan, np.float32) for c in CONTEXT_COLUMNS})
        self._feats = {name: np.empty((ROW_GROUP_ROWS, width), np.float32) for name, _, width in self.modalities}
        self._buffered = 0
        self.rows = 0

    def write(self, keys: dict[str, np.ndarray], feats: dict[str, np.ndarray]) -> None:
        n = len(keys["frame"])
        for name, _, width in self.modalities:
            block = feats[name]
            if block.shape != (n, width):
                raise ValueError(f"modality {name}: expected shape {(n, width)}, got {block.shape}")
        done = 0
        while done < n:
            take = min(n - done, ROW_GROUP_ROWS - self._buffered)
            at = slice(self._buffered, self._buffered + take)
            for c in KEY_COLUMNS:
                self._keys[c][at] = keys[c][done:done + take]
            for c in CONTEXT_COLUMNS:
                self._keys[c][at] = keys[c][done:done + take] if c in keys else np.nan
            for name, _, _ in self.modalities:
                self._feats[name][at] = feats[name][done:done + take]
            self._buffered += take
            done += take
            if self._buffered == ROW_GROUP_ROWS:
                self._flush()

    def close(self) -> None:
        if self._buffered:
            self._flush()
        self._writer.close()
        write_digest(self.target, self.path)

    def __enter__(self) -> "InstanceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._writer.close()

    def _flush(self) -> None:
        rows = self._buffered
        arrays = [pa.array(self._keys[c][:rows], type=KEY_SCHEMA.field(c).type) for c in KEY_COLUMNS]
        arrays += [pa.array(self._keys[c][:rows], type=pa.float32()) for c in CONTEXT_COLUMNS]
        for name, _, width in self.modalities:
            flat = pa.array(self._feats[name][:rows].reshape(-1), type=pa.float32())  # no copy
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, width))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema), row_group_size=rows)
        self.rows += rows
        self._buffered = 0


# --- reading ------------------------------------------------------------------------------
def read_meta(path: str | Path) -> dict[str, Any]:
    """The ``peac`` schema metadata of one cache file (raises PeacError if it is not one)."""
    try:
        schema = pq.read_schema(str(path))
    except (OSError, pa.ArrowException, MemoryError) as exc:
        if isinstance(exc, MemoryError):
            raise _damaged(path, exc) from None
        raise PeacError(f"not a readable feature cache file ({exc})", path=path) from None
    blob = (schema.metadata or {}).get(METADATA_KEY)
    if blob is None:
        raise PeacError("parquet file without peac feature metadata", path=path)
    try:
        meta = json.loads(blob)
    except ValueError as exc:
        raise _damaged(path, exc) from None
    if not isinstance(meta, dict):
        raise _damaged(path, ValueError("its peac metadata is not a JSON object"))
    return meta


def _damaged(path: str | Path, exc: Exception) -> PeacError:
    if isinstance(exc, MemoryError):  # pyarrow's ArrowMemoryError under `ulimit -v`: the file may well be sound
        return PeacError(f"out of memory reading {path}; free some or raise the limit (`ulimit -v`) and rerun")
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return PeacError(f"damaged feature cache file ({reason}); rerun `peac extract` to rebuild it", path=path)


def read_instance_table(path: str | Path, columns: list[str] | None = None) -> pa.Table:
    """Columns of one cache file (a file that cannot be decoded: a PeacError naming it)."""
    try:
        return pq.read_table(str(path), columns=columns)
    except (OSError, pa.ArrowException, ValueError, MemoryError) as exc:
        raise _damaged(path, exc) from None


# --- where the dataset is --------------------------------------------------------------
SOURCE_FILE = "source.json"


def record_dataset_root(cache_dir: str | Path, root: str | Path) -> None:
    """Name the dataset root a cache was extracted from, relative to the cache folder.

    Kept out of the parquet files, so moving a dataset (or the cache with it) changes no
    byte of them and rebuilds nothing: the next ``peac extract`` only rewrites this file.
    """
    cache_dir, root = Path(cache_dir), Path(root)
    try:
        where = os.path.relpath(root, cache_dir)
    except ValueError:  # another drive: no relative path
        where = str(root)
    write_json(cache_dir / SOURCE_FILE, {"dataset_root": Path(where).as_posix()})


def recorded_dataset_root(cache_dir: str | Path) -> str:
    """The absolute dataset root ``record_dataset_root`` named ("" when none is recorded)."""
    cache_dir = Path(cache_dir)
    try:
        where = json.loads((cache_dir / SOURCE_FILE).read_text(encoding="utf-8"))["dataset_root"]
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    return os.path.normpath(cache_dir.resolve() / where)


# --- content digests: each file's sha256 beside it --------------------------------------
def digest_path(path: str | Path) -> Path:
    """``instance_NN.sha256`` beside ``instance_NN.parquet``, in ``sha256sum`` format."""
    return Path(path).with_suffix(".sha256")


def write_digest(target: str | Path, written: str | Path) -> None:
    """Record the sha256 of ``written`` (the finished temporary file) as ``target``'s.

    Written before ``written`` is renamed to ``target``: a run killed in between leaves a
    digest that does not match, so the instance is rebuilt, never trusted."""
    write_text(digest_path(target), f"{file_sha256(written)}  {Path(target).name}\n")


def verify_digest(path: str | Path) -> None:
    """Refuse a cache file whose bytes are not the ones its writer recorded (a flipped
    byte, a truncation, a file copied over it)."""
    recorded = digest_path(path)
    try:
        expected = recorded.read_text(encoding="utf-8").split()[0]
    except (OSError, UnicodeDecodeError, IndexError):
        raise PeacError(f"no readable checksum file {recorded.name} beside it; rerun `peac extract` to rebuild it", path=path) from None
    try:
        actual = file_sha256(path)
    except OSError as exc:
        raise PeacError(f"cannot be read ({exc.strerror or exc})", path=path) from None
    if actual != expected:
        raise PeacError(f"damaged feature cache file (its sha256 does not match {recorded.name}); rerun `peac extract` to rebuild it", path=path)


def verify_instance_file(path: str | Path, scenario: int, instance: int) -> dict[str, Any]:
    """The metadata of a cache file whose bytes match its digest and which holds
    ``scenario``/``instance`` (not another instance's file copied over it)."""
    verify_digest(path)
    meta = read_meta(path)
    check_instance_key(meta, path, scenario, instance)
    return meta


def check_instance_key(meta: dict[str, Any], path: str | Path, scenario: int, instance: int) -> None:
    held = (meta.get("scenario"), meta.get("instance"))
    if held != (scenario, instance):
        raise PeacError(
            f"holds scenario {held[0]} instance {held[1]}, not scenario {scenario} instance {instance} "
            "(copied from another file?); rerun `peac extract` to rebuild it",
            path=path,
        )


def _cached_files(cache_dir: Path) -> list[tuple[int, int, Path]]:
    if not cache_dir.is_dir():
        raise PeacError("no feature cache here (run `peac extract` first)", path=cache_dir)
    found = []
    for sdir in cache_dir.iterdir():
        ms = _SCENARIO.fullmatch(sdir.name)
        if not ms or not sdir.is_dir():
            continue
        for f in sdir.iterdir():
            mi = _FILE.fullmatch(f.name)
            if mi:
                found.append((int(ms.group(1)), int(mi.group(1)), f))
    return sorted(found)


def cache_instances(cache_dir: str | Path) -> pd.DataFrame:
    """What is cached: one row per instance file (scenario, instance, rows, frames, path)."""
    cache_dir = Path(cache_dir)
    rows = []
    for s, i, path in _cached_files(cache_dir):
        meta = read_meta(path)
        try:
            frames, n_rows = int(meta["frames"]), pq.ParquetFile(str(path)).metadata.num_rows
        except (KeyError, TypeError, ValueError, OSError, pa.ArrowException, MemoryError) as exc:
            raise _damaged(path, exc) from None
        rows.append({"scenario": s, "instance": i, "rows": n_rows, "frames": frames, "path": str(path)})
    return pd.DataFrame(rows, columns=["scenario", "instance", "rows", "frames", "path"]).astype(
        {"scenario": np.int64, "instance": np.int64, "rows": np.int64, "frames": np.int64}
    )


def load_features(
    cache_dir: str | Path,
    scenarios: Iterable[int] | None = None,
    instances: Iterable[tuple[int, int]] | None = None,
    modalities: Iterable[str] | None = None,
) -> FeatureSet:
    """Load a selection of the cache into arrays, reading only the columns asked for.

    ``scenarios`` and ``instances`` (a list of (scenario, instance)) both narrow the
    selection; ``modalities`` picks and orders the feature blocks (default: all, in the
    cache's order). A missing cache, files from another feature config, or a modality the
    cache lacks is a PeacError.
    """
    cache_dir = Path(cache_dir)
    files = _cached_files(cache_dir)
    if not files:
        raise PeacError("feature cache is empty (run `peac extract` first)", path=cache_dir)
    if scenarios is not None:
        wanted_s = {int(s) for s in scenarios}
        missing = sorted(wanted_s - {s for s, _, _ in files})
        if missing:
            raise PeacError(f"no cached instances of scenario(s) {', '.join(map(str, missing))}", path=cache_dir)
        files = [f for f in files if f[0] in wanted_s]
    if instances is not None:
        wanted_i = {(int(s), int(i)) for s, i in instances}
        missing_i = sorted(wanted_i - {(s, i) for s, i, _ in files})
        if missing_i:
            listed = ", ".join(f"scenario {s} instance {i}" for s, i in missing_i)
            raise PeacError(f"not cached: {listed}", path=cache_dir)
        files = [f for f in files if (f[0], f[1]) in wanted_i]
    if not files:
        raise PeacError("the selection holds no cached instance", path=cache_dir)

    metas = [read_meta(p) for _, _, p in files]
    first = metas[0]
    for (_, _, path), meta in zip(files, metas):
        if meta.get("config_hash") != first.get("config_hash"):
            raise PeacError(
                f"cache file from another feature config ({meta.get('config_hash')} != {first.get('config_hash')})", path=path
            )
    if _looks_like_hash(cache_dir.name) and first.get("config_hash") != cache_dir.name:
        raise PeacError(f"cache files were made by feature config {first.get('config_hash')}, not {cache_dir.name}", path=files[0][2])
    for s, i, path in files:
        verify_instance_file(path, s, i)
    available = [tuple(m) for m in first["modalities"]]
    names = [m[0] for m in available]
    chosen = list(names) if modalities is None else [str(m) for m in modalities]
    lacking = [m for m in chosen if m not in names]
    if lacking:
        raise PeacError(f"cache lacks modality {', '.join(lacking)} (it holds {', '.join(names)})", path=cache_dir)
    if len(set(chosen)) != len(chosen):
        raise PeacError("a modality is asked for twice", path=cache_dir)
    layout = [available[names.index(m)] for m in chosen]
    widths = [int(w) for _, _, w in layout]

    counts = [pq.ParquetFile(str(p)).metadata.num_rows for _, _, p in files]
    n, d = int(sum(counts)), int(sum(widths))
    X = np.empty((n, d), dtype=np.float32)
    key_parts = []
    start = 0
    for (_, _, path), count in zip(files, counts):
        # a file of an older schema lacks the context columns: they read as NaN (not measured)
        ctx = [c for c in CONTEXT_COLUMNS if c in pq.read_schema(str(path)).names]
        table = read_instance_table(path, KEY_COLUMNS + ctx + chosen)
        if table.num_rows != count:
            raise PeacError(f"holds {table.num_rows} rows where its footer says {count}", path=path)
        col = 0
        for name, width in zip(chosen, widths):
            values = table.column(name).combine_chunks().flatten().to_numpy()
            X[start : start + count, col : col + width] = values.reshape(count, width)
            col += width
        part = table.select(KEY_COLUMNS + ctx).to_pandas()
        for c in CONTEXT_COLUMNS:
            if c not in part.columns:
                part[c] = np.float32(np.nan)
        key_parts.append(part)
        start += count
    keys = pd.concat(key_parts, ignore_index=True)
    meta = {k: v for k, v in first.items() if k not in ("sources", "scenario", "instance", "frames")}
    meta["dataset_root"] = recorded_dataset_root(cache_dir) or meta.get("dataset_root", "")
    meta["instances"] = [
        {"scenario": m["scenario"], "instance": m["instance"], "frames": m["frames"], "sources": m["sources"]} for m in metas
    ]
    return FeatureSet(
        X=X,
        y=keys["label"].to_numpy(np.int64),
        E=keys["lux_norm"].to_numpy(np.float64).reshape(-1, 1),
        keys=keys,
        modalities=[(str(a), str(b), int(c)) for a, b, c in layout],
        config_hash=str(first["config_hash"]),
        meta=meta,
    )


def _looks_like_hash(name: str) -> bool:
    return re.fullmatch(r"[0-9a-f]{12}", name) is not None
