"""Loading from a feature cache: what it holds, and a selection of it as a ``FeatureSet``.

The route from ``--cache`` to rows: ``naming.resolve_cache_dir`` finds the feature config's
folder, ``cached_instances`` lists what it holds, ``load_features`` reads a selection of
instances, modalities and rows, reading only the columns asked for and each file's bytes
checked against its digest once. The dataset root a cache was extracted from is recorded
in ``CACHE/<hash>/source.json`` (relative to that folder), not in the parquet files, so
moving a dataset changes no byte of them.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from peac.atomic import write_json
from peac.cache.digest import verify_digest
from peac.cache.feature_set import FeatureSet
from peac.cache.schema import KEY_COLUMNS, damaged, read_meta
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError

SOURCE_FILE = "source.json"
_FILE = re.compile(r"instance_(\d+)\.parquet")
_SCENARIO = re.compile(r"scenario(\d+)")


def read_instance_table(path: str | Path, columns: list[str] | None = None) -> pa.Table:
    """Columns of one cache file (a file that cannot be decoded: a PeacError naming it)."""
    try:
        return pq.read_table(str(path), columns=columns)
    except (OSError, pa.ArrowException, ValueError, MemoryError) as exc:
        raise damaged(path, exc) from None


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


# --- where the dataset is --------------------------------------------------------------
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


# --- what is cached -------------------------------------------------------------------------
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
            raise damaged(path, exc) from None
        rows.append({"scenario": s, "instance": i, "rows": n_rows, "frames": frames, "path": str(path)})
    return pd.DataFrame(rows, columns=["scenario", "instance", "rows", "frames", "path"]).astype(
        {"scenario": np.int64, "instance": np.int64, "rows": np.int64, "frames": np.int64}
    )


def cached_instances(cache_dir: str | Path) -> list[tuple[int, int]]:
    """(scenario, instance) of every cached instance, sorted (a file that is no cache file: a PeacError)."""
    table = cache_instances(cache_dir)
    return sorted(zip(table["scenario"].astype(int).tolist(), table["instance"].astype(int).tolist()))


# --- loading ----------------------------------------------------------------------------------
def load_features(
    cache_dir: str | Path,
    scenarios: Iterable[int] | None = None,
    instances: Iterable[tuple[int, int]] | None = None,
    modalities: Iterable[str] | None = None,
    rows: Callable[[pd.DataFrame], np.ndarray] | None = None,
) -> FeatureSet:
    """Load a selection of the cache into arrays, reading only the columns asked for.

    ``scenarios`` and ``instances`` (a list of (scenario, instance)) both narrow the
    selection; ``modalities`` picks and orders the feature blocks (default: all, in the
    cache's order; ``[]``: the key columns only). ``rows``, given the key columns of the
    whole selection, returns a boolean mask of the rows to keep: the keys are read first,
    then each file's features, keeping only those rows, so memory holds the kept rows and
    one file. A missing cache, files from another feature config, or a modality the cache
    lacks is a PeacError.
    """
    cache_dir = Path(cache_dir)
    files = _select_files(cache_dir, scenarios, instances)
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

    paths = [p for _, _, p in files]
    counts = [pq.ParquetFile(str(p)).metadata.num_rows for p in paths]
    if rows is None:  # one read per file, keys and features together
        keys, X = _read_keys_and_blocks(paths, counts, chosen, widths)
    else:
        keys, _ = _read_keys_and_blocks(paths, counts, [], [])
        mask = np.asarray(rows(keys), dtype=bool)
        if mask.shape != (len(keys),):
            raise ValueError(f"rows() gave a mask of shape {mask.shape} for {len(keys)} rows")
        X = _read_kept_blocks(paths, counts, chosen, widths, mask)
        keys = keys.loc[mask].reset_index(drop=True)
    meta = {k: v for k, v in first.items() if k not in ("sources", "scenario", "instance", "frames")}
    meta["cache_dir"] = str(cache_dir)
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


def _select_files(cache_dir: Path, scenarios, instances) -> list[tuple[int, int, Path]]:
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
    return files


def _read_keys_and_blocks(paths: list[Path], counts: list[int], chosen: list[str],
                          widths: list[int]) -> tuple[pd.DataFrame, np.ndarray]:
    """The key columns and the feature blocks ``chosen`` of every row, one read per file."""
    X = np.empty((int(sum(counts)), int(sum(widths))), dtype=np.float32)
    parts, start = [], 0
    for path, count in zip(paths, counts):
        # a file of an older schema lacks the context columns: they read as NaN (not measured)
        ctx = [c for c in CONTEXT_COLUMNS if c in pq.read_schema(str(path)).names]
        table = read_instance_table(path, KEY_COLUMNS + ctx + chosen)
        if table.num_rows != count:
            raise PeacError(f"holds {table.num_rows} rows where its footer says {count}", path=path)
        _put_blocks(X, start, table, chosen, widths)
        part = table.select(KEY_COLUMNS + ctx).to_pandas()
        for c in CONTEXT_COLUMNS:
            if c not in part.columns:
                part[c] = np.float32(np.nan)
        parts.append(part)
        start += count
    return pd.concat(parts, ignore_index=True), X


def _read_kept_blocks(paths: list[Path], counts: list[int], chosen: list[str], widths: list[int],
                      keep: np.ndarray) -> np.ndarray:
    """The feature blocks ``chosen`` of the rows ``keep`` marks (over every file's rows), read one
    row group at a time: memory holds the kept rows and one row group, never a whole file."""
    X = np.empty((int(keep.sum()), int(sum(widths))), dtype=np.float32)
    start, first = 0, 0
    for path, count in zip(paths, counts):
        mine, first = keep[first:first + count], first + count
        if not chosen or not mine.any():
            start += int(mine.sum())
            continue
        at = 0
        try:
            groups = pq.ParquetFile(str(path))
            for g in range(groups.num_row_groups):
                table = groups.read_row_group(g, columns=chosen)
                start += _put_blocks(X, start, table, chosen, widths, mine[at:at + table.num_rows])
                at += table.num_rows
        except (OSError, pa.ArrowException, ValueError, MemoryError) as exc:
            raise damaged(path, exc) from None
        if at != count:
            raise PeacError(f"holds {at} rows where its footer says {count}", path=path)
    return X


def _put_blocks(X: np.ndarray, start: int, table: pa.Table, chosen: list[str], widths: list[int],
                mine: np.ndarray | None = None) -> int:
    """Copy the blocks ``chosen`` of ``table``'s rows (those ``mine`` marks; all without it) into X
    from row ``start``, chunk by chunk, each a view of arrow's buffer; the number of rows put."""
    col, n = 0, table.num_rows if mine is None else int(mine.sum())
    for name, width in zip(chosen, widths):
        at, put = 0, start
        for chunk in table.column(name).chunks:
            block = chunk.flatten().to_numpy().reshape(len(chunk), width)
            if mine is not None:
                block = block[mine[at:at + len(chunk)]]
            X[put:put + len(block), col:col + width] = block
            at, put = at + len(chunk), put + len(block)
        col += width
    return n


def _looks_like_hash(name: str) -> bool:
    return re.fullmatch(r"[0-9a-f]{12}", name) is not None
