"""The layout config: where one instance's files live under a dataset root."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from peac.config import load_config
from peac.errors import PeacError

BOX_FORMATS = ("xywh", "xyxy")
LUX_MAPPINGS = ("log", "linear")


@dataclass(frozen=True)
class Layout:
    """Folder and file patterns of a dataset root (``configs/layout.toml``)."""

    scenario_pattern: str = "scenario{scenario}"
    instance_pattern: str = "instance_{instance:02d}"
    color_pattern: str = "color/{frame:06d}.png"
    depth_pattern: str = "depth/{frame:06d}.png"
    lux_file: str = "lux.csv"
    lux_frame_column: str = "frame"
    lux_time_column: str = "timestamp_s"
    lux_column: str = "lux"
    boxes_file: str = "boxes.csv"
    boxes_frame_column: str = "frame"
    box_format: str = "xywh"
    box_columns: tuple[str, str, str, str] = ("x", "y", "w", "h")
    meta_file: str = "meta.json"
    lux_mapping: str = "log"
    min_lux: float = 0.1
    max_lux: float = 40000.0
    scenario_names: dict[int, str] = field(default_factory=dict)
    source: str = "<defaults>"

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Layout":
        """The shipped layout, or the user's layout file at ``path``."""
        cfg = load_config("layout", path)
        origin = str(path) if path is not None else "configs/layout.toml"
        return cls.from_dict(cfg, source=origin)

    @classmethod
    def from_dict(cls, cfg: dict[str, Any], source: str = "<dict>") -> "Layout":
        def get(table: str, key: str, default):
            return cfg.get(table, {}).get(key, default)

        d = cls()
        try:
            layout = cls(
                scenario_pattern=get("scenarios", "pattern", d.scenario_pattern),
                instance_pattern=get("instances", "pattern", d.instance_pattern),
                color_pattern=get("frames", "color", d.color_pattern),
                depth_pattern=get("frames", "depth", d.depth_pattern),
                lux_file=get("lux", "file", d.lux_file),
                lux_frame_column=get("lux", "frame_column", d.lux_frame_column),
                lux_time_column=get("lux", "time_column", d.lux_time_column),
                lux_column=get("lux", "lux_column", d.lux_column),
                boxes_file=get("boxes", "file", d.boxes_file),
                boxes_frame_column=get("boxes", "frame_column", d.boxes_frame_column),
                box_format=get("boxes", "format", d.box_format),
                box_columns=tuple(get("boxes", "columns", d.box_columns)),
                meta_file=get("meta", "file", d.meta_file),
                lux_mapping=get("lux_normalization", "mapping", d.lux_mapping),
                min_lux=float(get("lux_normalization", "min_lux", d.min_lux)),
                max_lux=float(get("lux_normalization", "max_lux", d.max_lux)),
                scenario_names={int(k): str(v) for k, v in get("scenarios", "names", {}).items()},
                source=source,
            )
        except (TypeError, ValueError) as exc:
            raise PeacError(f"bad value in layout config ({exc})", path=source) from None
        layout._validate()
        return layout

    def _validate(self) -> None:
        if self.box_format not in BOX_FORMATS:
            raise PeacError(f"boxes.format must be one of {BOX_FORMATS}, not {self.box_format!r}", path=self.source)
        if len(self.box_columns) != 4:
            raise PeacError("boxes.columns must name exactly four columns", path=self.source)
        if self.lux_mapping not in LUX_MAPPINGS:
            raise PeacError(f"lux_normalization.mapping must be one of {LUX_MAPPINGS}", path=self.source)
        if not 0 < self.min_lux < self.max_lux:
            raise PeacError("lux_normalization needs 0 < min_lux < max_lux", path=self.source)
        for name, pattern, keys in (
            ("scenarios.pattern", self.scenario_pattern, ("scenario",)),
            ("instances.pattern", self.instance_pattern, ("instance",)),
            ("frames.color", self.color_pattern, ("frame",)),
            ("frames.depth", self.depth_pattern, ("frame",)),
        ):
            try:
                pattern.format(**{k: 1 for k in keys})
            except (KeyError, IndexError, ValueError) as exc:
                raise PeacError(f"{name} = {pattern!r} is not a valid pattern ({exc})", path=self.source) from None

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
