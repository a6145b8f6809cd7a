"""The layout config: where one instance's files live under a dataset root."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from peac.config import from_table, load_config
from peac.errors import PeacError

BOX_FORMATS = ("xywh", "xyxy")
LUX_MAPPINGS = ("log", "linear")


def _at(key: str | None, read=None) -> dict:
    return {"key": key} if read is None else {"key": key, "read": read}


def _scenario_names(table: dict) -> dict[int, str]:
    """``scenarios.names``: TOML keys are strings; scenarios are numbered."""
    return {int(k): str(v) for k, v in table.items()}


@dataclass(frozen=True)
class Layout:
    """Folder and file patterns of a dataset root (``configs/layout.toml``)."""

    scenario_pattern: str = field(default="scenario{scenario}", metadata=_at("scenarios.pattern"))
    instance_pattern: str = field(default="instance_{instance:02d}", metadata=_at("instances.pattern"))
    color_pattern: str = field(default="color/{frame:06d}.png", metadata=_at("frames.color"))
    depth_pattern: str = field(default="depth/{frame:06d}.png", metadata=_at("frames.depth"))
    lux_file: str = field(default="lux.csv", metadata=_at("lux.file"))
    lux_frame_column: str = field(default="frame", metadata=_at("lux.frame_column"))
    lux_time_column: str = field(default="timestamp_s", metadata=_at("lux.time_column"))
    lux_column: str = field(default="lux", metadata=_at("lux.lux_column"))
    boxes_file: str = field(default="boxes.csv", metadata=_at("boxes.file"))
    boxes_frame_column: str = field(default="frame", metadata=_at("boxes.frame_column"))
    box_format: str = field(default="xywh", metadata=_at("boxes.format"))
    box_columns: tuple[str, ...] = field(default=("x", "y", "w", "h"), metadata=_at("boxes.columns"))
    meta_file: str = field(default="meta.json", metadata=_at("meta.file"))
    lux_mapping: str = field(default="log", metadata=_at("lux_normalization.mapping"))
    min_lux: float = field(default=0.1, metadata=_at("lux_normalization.min_lux"))
    max_lux: float = field(default=40000.0, metadata=_at("lux_normalization.max_lux"))
    scenario_names: dict[int, str] = field(default_factory=dict, metadata=_at("scenarios.names", _scenario_names))
    source: str = field(default="<defaults>", metadata=_at(None))

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Layout":
        """The shipped layout, or the user's layout file at ``path``."""
        cfg = load_config("layout", path)
        origin = str(path) if path is not None else "configs/layout.toml"
        return cls.from_dict(cfg, source=origin)

    @classmethod
    def from_dict(cls, cfg: dict[str, Any], source: str = "<dict>") -> "Layout":
        return from_table(cls, cfg, source, source=source)

    def problems(self) -> list[str]:
        out = []
        if self.box_format not in BOX_FORMATS:
            out.append(f"boxes.format must be one of {BOX_FORMATS}, not {self.box_format!r}")
        if len(self.box_columns) != 4:
            out.append("boxes.columns must name exactly four columns")
        if self.lux_mapping not in LUX_MAPPINGS:
            out.append(f"lux_normalization.mapping must be one of {LUX_MAPPINGS}")
        if not 0 < self.min_lux < self.max_lux:
            out.append("lux_normalization needs 0 < min_lux < max_lux")
        for name, pattern, keys in (
            ("scenarios.pattern", self.scenario_pattern, ("scenario",)),
            ("instances.pattern", self.instance_pattern, ("instance",)),
            ("frames.color", self.color_pattern, ("frame",)),
            ("frames.depth", self.depth_pattern, ("frame",)),
        ):
            try:
                pattern.format(**{k: 1 for k in keys})
            except (KeyError, IndexError, ValueError) as exc:
                out.append(f"{name} = {pattern!r} is not a valid pattern ({exc})")
        return out

    # --- paths --------------------------------------------------------------------
    def scenario_dir(self, root: Path, scenario: int) -> Path:
        return Path(root) / self.scenario_pattern.format(scenario=scenario)

    def instance_dir(self, root: Path, scenario: int, instance: int) -> Path:
        return self.scenario_dir(root, scenario) / self.instance_pattern.format(instance=instance)

    def color_path(self, instance_dir: Path, frame: int) -> Path:
        return Path(instance_dir) / self.color_pattern.format(frame=frame)

    def depth_path(self, instance_dir: Path, frame: int) -> Path:
        return Path(instance_dir) / self.depth_pattern.format(frame=frame)

    def scenarios(self, root: Path) -> list[int]:
        """Scenario numbers present under ``root``, sorted."""
        return _numbers_matching(Path(root), self.scenario_pattern, "scenario")

    def instances(self, root: Path, scenario: int) -> list[int]:
        """Instance numbers present in one scenario, sorted."""
        return _numbers_matching(self.scenario_dir(root, scenario), self.instance_pattern, "instance")

    def frame_files(self, instance_dir: Path, which: str) -> dict[int, Path]:
        """Frame number -> file, for the images that exist (``which`` = color | depth)."""
        pattern = self.color_pattern if which == "color" else self.depth_pattern
        sub, _, name = pattern.rpartition("/")
        folder = Path(instance_dir) / sub if sub else Path(instance_dir)
        regex = pattern_regex(name, "frame")
        out: dict[int, Path] = {}
        if folder.is_dir():
            for entry in folder.iterdir():
                m = regex.fullmatch(entry.name)
                if m:
                    out[int(m.group("frame"))] = entry
        return dict(sorted(out.items()))


_FIELD = re.compile(r"\{(\w+)(?::[^}]*)?\}")


def pattern_regex(pattern: str, key: str) -> re.Pattern:
    """A regex for a format pattern whose field ``key`` is an integer."""
    parts, pos = [], 0
    for m in _FIELD.finditer(pattern):
        parts.append(re.escape(pattern[pos : m.start()]))
        name = m.group(1)
        parts.append(rf"(?P<{name}>\d+)" if name == key else r"[^/]*")
        pos = m.end()
    parts.append(re.escape(pattern[pos:]))
    return re.compile("".join(parts))


def _numbers_matching(folder: Path, pattern: str, key: str) -> list[int]:
    if not folder.is_dir():
        return []
    regex = pattern_regex(pattern, key)
    found = []
    for entry in folder.iterdir():
        m = regex.fullmatch(entry.name)
        if m and entry.is_dir() and pattern.format(**{key: int(m.group(key))}) == entry.name:
            found.append(int(m.group(key)))
    return sorted(found)
