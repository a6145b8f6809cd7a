"""Stage stamps: what a stage's output was made from, so a rerun can skip it.

A stage is up to date when its stamp records the same input fingerprint as now and the
same output fingerprint as what is on disk. The stamp is written only after the stage
finished, so an interrupted stage has no stamp and runs again (the stages themselves
resume where they can: extraction skips finished instances).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

from peac.atomic import write_json
from peac.config import config_hash


def stat_fingerprint(paths: Iterable[Path], base: Path | None = None) -> str:
    """Hash of (relative path, size, mtime) of files: cheap, for large outputs such as a cache."""
    h = hashlib.sha256()
    for p in sorted(Path(p) for p in paths):
        st = os.stat(p)
        rel = p.relative_to(base) if base is not None else p
        h.update(f"{rel}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def content_fingerprint(paths: Iterable[Path], base: Path | None = None) -> str:
    """Hash of (relative path, bytes) of files: for small outputs that must match exactly."""
    h = hashlib.sha256()
    for p in sorted(Path(p) for p in paths):
        rel = p.relative_to(base) if base is not None else p
        h.update(f"{rel}\n".encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()[:16]


def files_under(folder: Path, pattern: str = "**/*") -> list[Path]:
    return sorted(p for p in Path(folder).glob(pattern) if p.is_file() and not p.name.endswith(".tmp"))


@dataclass
class Stage:
    name: str
    inputs: Callable[[], dict[str, Any]]  # JSON-able description of everything the output depends on
    outputs: Callable[[], str | None]     # fingerprint of the output on disk; None when it is missing
    run: Callable[[], Any]


def stamp_path(stamp_dir: Path, name: str) -> Path:
    return Path(stamp_dir) / f"{name}.json"


def up_to_date(stage: Stage, stamp_dir: Path, inputs_key: str) -> bool:
    path = stamp_path(stamp_dir, stage.name)
    try:
        stamp = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    if stamp.get("inputs") != inputs_key:
        return False
    current = stage.outputs()
    return current is not None and stamp.get("outputs") == current


def run_stage(stage: Stage, stamp_dir: Path) -> bool:
    """Run ``stage`` unless it is up to date; True when it ran."""
    inputs = stage.inputs()
    key = config_hash(inputs, 16)
    if up_to_date(stage, stamp_dir, key):
        return False
    stamp_path(stamp_dir, stage.name).unlink(missing_ok=True)
    stage.run()
    write_json(stamp_path(stamp_dir, stage.name), {"stage": stage.name, "inputs": key, "outputs": stage.outputs(),
                                                   "input_detail": inputs})
    return True
