"""``dataset.toml``: what a dataset root is (name, version, recorded or synthetic, camera)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from peac.atomic import write_text
from peac.config import load_toml
from peac.errors import PeacError

SOURCES = ("recorded", "synthetic")


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics of the color-depth camera (depth registered to color)."""

    width: int = 640
    height: int = 480
    fx: float = 570.3
    fy: float = 570.3
    cx: float = 319.5
    cy: float = 239.5
    depth_unit_m: float = 0.001  # one depth PNG unit in metres


@dataclass(frozen=True)
class DatasetInfo:
    name: str = "PEAC"
    version: str = "1.0"
    source: str = "recorded"
    fps: float = 30.0
    camera: Camera = field(default_factory=Camera)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def synthetic(self) -> bool:
        return self.source == "synthetic"


def dataset_toml(root: str | Path) -> Path:
    return Path(root) / "dataset.toml"


def read_dataset_info(root: str | Path) -> DatasetInfo:
    """Parse ``ROOT/dataset.toml``; a missing or malformed file is a one-line error."""
    path = dataset_toml(root)
    if not path.is_file():
        raise PeacError("missing dataset.toml (is this a PEAC dataset root?)", path=path)
    try:
        cfg = load_toml(path)
    except UnicodeDecodeError as exc:  # tomllib decodes before it parses
        raise PeacError(f"not valid TOML (not UTF-8 text: {exc.reason} at byte {exc.start})", path=path) from None
    source = cfg.get("source", "recorded")
    if source not in SOURCES:
        raise PeacError(f"source must be one of {SOURCES}, not {source!r}", path=path)
    cam_cfg = cfg.get("camera", {})
    if not isinstance(cam_cfg, dict):
        raise PeacError("camera must be a [camera] table", path=path)
    camera = Camera(**{f.name: _camera_value(f.name, cam_cfg[f.name], f.type, path)
                       for f in fields(Camera) if f.name in cam_cfg})
    fps = _positive("fps", cfg.get("fps", 30.0), path)
    known = {"name", "version", "source", "fps", "camera"}
    return DatasetInfo(
        name=str(cfg.get("name", "PEAC")),
        version=str(cfg.get("version", "1.0")),
        source=source,
        fps=fps,
        camera=camera,
        extra={k: v for k, v in cfg.items() if k not in known},
    )


def _positive(key: str, value, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise PeacError(f"{key} must be a positive finite number, not {value!r}", path=path)
    return float(value)


def _camera_value(key: str, value, kind, path: Path):
    """One ``[camera]`` value, checked: sizes are positive whole numbers, focal lengths and the
    depth unit positive and finite, the principal point finite. A zero or negative focal length
    would put every 3-D point behind the camera (no box ever matches), so it is refused here."""
    name = f"camera.{key}"
    if kind in (int, "int"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) or value < 1 \
                or (isinstance(value, float) and not math.isfinite(value)):
            raise PeacError(f"{name} must be a positive whole number of pixels, not {value!r}", path=path)
        return int(value)
    if key in ("cx", "cy"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise PeacError(f"{name} must be a finite number of pixels, not {value!r}", path=path)
        return float(value)
    return _positive(name, value, path)


def write_dataset_info(root: str | Path, info: DatasetInfo) -> None:
    """Write ``ROOT/dataset.toml`` (atomically)."""
    cam = asdict(info.camera)
    lines = [
        f"name = {_toml_value(info.name)}",
        f"version = {_toml_value(info.version)}",
        f"source = {_toml_value(info.source)}",
        f"fps = {float(info.fps)!r}",
    ]
    tables = {k: v for k, v in info.extra.items() if isinstance(v, dict)}
    for key, value in sorted(info.extra.items()):
        if key not in tables:
            lines.append(f"{key} = {_toml_value(value)}")
    lines.append("")
    lines.append("[camera]")
    for key, value in cam.items():
        lines.append(f"{key} = {_toml_value(value)}")
    for name, table in sorted(tables.items()):  # e.g. the depth camera's own camera_info
        lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    write_text(dataset_toml(root), "\n".join(lines) + "\n")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return toml_string(str(value))


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and every control character escaped."""
    out = []
    for c in text:
        if c in ('"', "\\"):
            out.append("\\" + c)
        elif c in _SHORT_ESCAPES:
            out.append(_SHORT_ESCAPES[c])
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        elif 0xD800 <= ord(c) <= 0xDFFF:  # a lone surrogate (an undecodable byte of a file name) is no Unicode text
            raise PeacError(f"cannot be written to dataset.toml: {text.encode('utf-8', 'backslashreplace').decode()!r} "
                            "is not valid UTF-8; rename it")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


_SHORT_ESCAPES = {"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}
