"""The cache file's schema and its writer: one parquet file per instance.

``CACHE/<hash>/scenario{S}/instance_{NN}.parquet`` holds one row per proposal: the key
columns below, the context columns (``peac.context``: what the sensors say about their own
conditions) and one ``fixed_size_list<float32>`` column per modality. The schema metadata
(key ``peac``, JSON) records the feature config, the modality layout, the extractor
version and the source files' fingerprints, so a later stage can say what data it ran on.

Files are written deterministically (fixed row-group size, no timestamps), so the same
inputs give the same bytes, whether written in one go, after a resume, or on a cluster.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from peac.cache.digest import write_digest
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError

# 2: a sha256 file beside each parquet; no dataset path inside it.
# 3: the context columns (depth_valid, grey_mean, grey_std, saturated) beside the keys.
SCHEMA_VERSION = "3"
METADATA_KEY = b"peac"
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


class FeatureFileWriter:
    """Streams one instance's feature rows into its cache file, in fixed-size row groups.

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

    def __enter__(self) -> "FeatureFileWriter":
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


def read_meta(path: str | Path) -> dict[str, Any]:
    """The ``peac`` schema metadata of one cache file (raises PeacError if it is not one)."""
    try:
        schema = pq.read_schema(str(path))
    except (OSError, pa.ArrowException, MemoryError) as exc:
        if isinstance(exc, MemoryError):
            raise damaged(path, exc) from None
        raise PeacError(f"not a readable feature cache file ({exc})", path=path) from None
    blob = (schema.metadata or {}).get(METADATA_KEY)
    if blob is None:
        raise PeacError("parquet file without peac feature metadata", path=path)
    try:
        meta = json.loads(blob)
    except ValueError as exc:
        raise damaged(path, exc) from None
    if not isinstance(meta, dict):
        raise damaged(path, ValueError("its peac metadata is not a JSON object"))
    return meta


def damaged(path: str | Path, exc: Exception) -> PeacError:
    """The error for a cache file that cannot be decoded (or, under a memory limit, read)."""
    if isinstance(exc, MemoryError):  # pyarrow's ArrowMemoryError under `ulimit -v`: the file may well be sound
        return PeacError(f"out of memory reading {path}; free some or raise the limit (`ulimit -v`) and rerun")
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return PeacError(f"damaged feature cache file ({reason}); rerun `peac extract` to rebuild it", path=path)
