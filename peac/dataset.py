"""``dataset.toml``: what a dataset root is (name, version, recorded or synthetic, camera)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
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
    try:
        camera = Camera(**{k: type(getattr(Camera, k))(v) for k, v in cam_cfg.items() if hasattr(Camera, k)})
        fps = float(cfg.get("fps", 30.0))
    except (TypeError, ValueError) as exc:
        raise PeacError(f"bad camera or fps value ({exc})", path=path) from None
    known = {"name", "version", "source", "fps", "camera"}
    return DatasetInfo(
        name=str(cfg.get("name", "PEAC")),
        version=str(cfg.get("version", "1.0")),
        source=source,
        fps=fps,
        camera=camera,
        extra={k: v for k, v in cfg.items() if k not in known},
    )


def write_dataset_info(root: str | Path, info: DatasetInfo) -> None:
    """Write ``ROOT/dataset.toml`` (atomically)."""
    cam = asdict(info.camera)
    lines = [
        f"name = {_toml_value(info.name)}",
        f"version = {_toml_value(info.version)}",
        f"source = {_toml_value(info.source)}",
        f"fps = {float(info.fps)!r}",
    ]
    for key, value in sorted(info.extra.items()):
        lines.append(f"{key} = {_toml_value(value)}")
    lines.append("")
    lines.append("[camera]")
    for key, value in cam.items():
        lines.append(f"{key} = {_toml_value(value)}")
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
