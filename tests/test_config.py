"""``from_table``: a config table into a dataclass, every bad key or value one line naming file and key."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import pytest

from peac.config import from_table
from peac.errors import PeacError
from peac.importers.config import ImportConfig


@dataclass(frozen=True)
class Box:
    side: int = 4
    scale: float = 1.0
    name: str = "box"
    sizes: tuple[int, ...] = (1, 2)
    colour: str = field(default="red", metadata={"key": "paint.colour"})
    labels: dict = field(default_factory=dict, metadata={"key": "paint.labels",
                                                         "read": lambda t: {int(k): v for k, v in t.items()}})
    source: str = field(default="", metadata={"key": None})

    def problems(self) -> list[str]:
        out = []
        if self.side < 1:
            out.append("box.side must be at least 1")
        if self.scale > self.side:
            out.append("box.scale must not exceed box.side")
        return out


def test_reads_keys_nested_tables_and_given_fields():
    box = from_table(Box, {"side": 5, "scale": 2, "sizes": [3], "paint": {"colour": "blue", "labels": {"1": "a"}}},
                     "f.toml", "box", source="f.toml")
    assert box == Box(side=5, scale=2.0, sizes=(3,), colour="blue", labels={1: "a"}, source="f.toml")
    assert isinstance(box.scale, float) and from_table(Box, None, "f.toml") == Box()


@pytest.mark.parametrize("table, message", [
    ({"sidez": 3}, "f.toml: unknown key sidez in [box] (known: name, paint, scale, side, sizes)"),
    ({"paint": {"color": "x", "shade": 1}}, "f.toml: unknown keys color, shade in [box.paint] (known: colour, labels)"),
    ({"paint": 3}, "f.toml: [box.paint] must be a table, not 3"),
    ({"side": 2.5}, "f.toml: box.side must be an integer, not 2.5"),
    ({"side": 4.0}, "f.toml: box.side must be an integer, not 4.0"),
    ({"side": True}, "f.toml: box.side must be an integer, not True"),
    ({"scale": "big"}, "f.toml: box.scale must be a number, not 'big'"),
    ({"scale": float("inf")}, "f.toml: box.scale must be a finite number, not inf"),
    ({"name": 3}, "f.toml: box.name must be a string, not 3"),
    ({"sizes": 3}, "f.toml: box.sizes must be a list, not 3"),
    ({"sizes": [1, "2"]}, "f.toml: box.sizes must be a list whose items each are an integer, not '2'"),
    ({"paint": {"labels": {"one": "a"}}}, "f.toml: box.paint.labels has a bad value (invalid literal for int() with base 10: 'one')"),
    ({"side": 0, "scale": 2}, "f.toml: box.side must be at least 1; box.scale must not exceed box.side"),
])
def test_bad_tables_are_one_line_naming_file_and_key(table, message):
    with pytest.raises(PeacError) as err:
        from_table(Box, table, "f.toml", "box")
    assert str(err.value) == message


def test_unknown_top_level_tables_and_whole_floats():
    with pytest.raises(PeacError) as err:
        from_table(Box, {"pant": {}}, "f.toml")
    assert str(err.value) == "f.toml: unknown table pant (known: name, paint, scale, side, sizes)"
    # with whole_floats a float without a fraction is the integer, in lists too; 4.5 still is not
    assert from_table(Box, {"side": 4.0, "sizes": [2.0]}, "f.toml", whole_floats=True) == Box(side=4, sizes=(2,))
    with pytest.raises(PeacError, match="side must be an integer, not 4.5"):
        from_table(Box, {"side": 4.5}, "f.toml", whole_floats=True)


def test_import_config_reads_topics_and_timing_through_the_helper(tmp_path):
    good = tmp_path / "robot.toml"
    good.write_text('[topics]\ncolor = "/front/color"\nlux = ["/a", "/b"]\n[timing]\nwindow_s = 2\n')
    cfg = ImportConfig.load(good)
    assert cfg.color == ("/front/color",) and cfg.lux == ("/a", "/b") and cfg.window_s == 2.0
    assert cfg.source == str(good)
    for text, message in [
        ('[timing]\ntolerance_s = "fast"\n', "timing.tolerance_s must be a number, not 'fast'"),
        ("[timing]\ntolerance_s = 0\n", "timing.tolerance_s must be positive, not 0.0"),
        ('[topics]\ndepth = [""]\n', "topics.depth has a bad value (must be a list of topic names)"),
        ('topics = "x"\n', "[topics] must be a table"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(PeacError, match=re.escape(message)):
            ImportConfig.load(bad)
