"""Reading the TOML configs shipped in ``configs/`` (or a user's own file)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from peac.errors import PeacError


def default_config_path(name: str) -> Path:
    """The path of a shipped config, e.g. ``default_config_path("layout")``."""
    return Path(str(resources.files("peac.configs").joinpath(f"{name}.toml")))


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file is a one-line PeacError."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise PeacError("config file not found", path=p) from None
    except tomllib.TOMLDecodeError as exc:
        raise PeacError(f"not valid TOML ({exc})", path=p) from None
    except UnicodeDecodeError as exc:
        raise PeacError(f"not valid UTF-8 (byte {exc.start}: {exc.reason})", path=p) from None
    except OSError as exc:
        raise PeacError(f"cannot read ({exc.strerror})", path=p) from None


def load_config(name: str, path: str | Path | None = None) -> dict[str, Any]:
    """The shipped config ``name``, or the user's file at ``path`` instead."""
    return load_toml(path if path is not None else default_config_path(name))


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``override`` into a copy of ``base`` (tables merge, values replace)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def config_hash(cfg: Any, length: int = 12) -> str:
    """A stable short hash of a JSON-able config (key order does not matter)."""
    blob = json.dumps(cfg, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:length]


# --- config tables into dataclasses -------------------------------------------------------
def value_type_problem(value: Any, default: Any) -> str | None:
    """Why ``value`` cannot stand where ``default`` does (a TOML value, so no quiet casts), or None.

    An integer stands for a float; an integral float is not an integer; a tuple default
    takes a list whose items fit its first item.
    """
    if isinstance(default, bool):
        return None if isinstance(value, bool) else f"must be true or false, not {value!r}"
    if isinstance(default, int):
        return None if isinstance(value, int) and not isinstance(value, bool) else f"must be an integer, not {value!r}"
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"must be a number, not {value!r}"
        return None if math.isfinite(value) else f"must be a finite number, not {value!r}"
    if isinstance(default, str):
        return None if isinstance(value, str) else f"must be a string, not {value!r}"
    if isinstance(default, tuple) and default:
        if not isinstance(value, (list, tuple)):
            return f"must be a list, not {value!r}"
        for item in value:
            problem = value_type_problem(item, default[0])
            if problem is not None:
                return f"must be a list whose items each {problem.replace('must be', 'are', 1)}"
        return None
    if isinstance(default, dict):
        return None if isinstance(value, dict) else f"must be a table, not {value!r}"
    return None


def _read_value(value: Any, default: Any) -> Any:
    """A checked TOML value as the field holds it (a float for a float field, a tuple for a tuple)."""
    if isinstance(default, float) and not isinstance(default, bool):
        return float(value)
    if isinstance(default, tuple) and default:
        return tuple(_read_value(v, default[0]) for v in value)
    return value


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"config field {f.name} has no default")


def table_keys(cls: type) -> dict[str, dataclasses.Field]:
    """The dotted key each field of ``cls`` is read from: ``metadata["key"]``, else its name
    (``metadata["key"] = None``: a field no table sets)."""
    out = {}
    for f in dataclasses.fields(cls):
        key = f.metadata.get("key", f.name)
        if key is not None:
            out[key] = f
    return out


def from_table(cls: type, table: Any, origin: object, where: str = "", whole_floats: bool = False, **given: Any) -> Any:
    """An instance of the dataclass ``cls`` read from the config ``table`` of the file ``origin``.

    Each field is read from the key ``table_keys`` names (a dotted key walks nested tables,
    ``"frames.color"``); absent keys keep their defaults, ``given`` fills fields no table
    sets. A key the class does not read, a value where a table belongs (or the reverse),
    and a value of another type than the field's default are one-line PeacErrors naming
    ``origin`` and the key as ``where.key``; a field's ``metadata["read"]`` then converts
    its value (a ``ValueError`` or ``TypeError`` there is a bad value too). Last, the
    class's ``problems()`` (cross-field and range checks, each naming its keys) are joined
    into one PeacError. With ``whole_floats``, a float with no fraction stands for an
    integer (``4.0`` is ``4``: the same setting).
    """
    keys = table_keys(cls)
    values = dict(given)
    _walk(table, (), keys, values, origin, where, whole_floats)
    try:
        out = cls(**values)
    except (TypeError, ValueError) as exc:
        raise PeacError(f"bad {_label(where) or 'config'} ({exc})", path=origin) from None
    problems = out.problems() if hasattr(out, "problems") else []
    if problems:
        raise PeacError("; ".join(problems), path=origin)
    return out


def _label(where: str, *parts: str) -> str:
    return ".".join(p for p in (where, *parts) if p)


def _whole(value: Any, default: Any) -> Any:
    """``value`` with each float that has no fraction, where ``default`` holds an integer, as that integer."""
    if isinstance(default, int) and not isinstance(default, bool) and isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(default, tuple) and default and isinstance(value, list):
        return [_whole(v, default[0]) for v in value]
    return value


def _walk(table: Any, prefix: tuple[str, ...], keys: dict[str, dataclasses.Field], values: dict, origin, where,
          whole_floats: bool = False) -> None:
    here = _label(where, *prefix)
    if table is None:
        table = {}
    if not isinstance(table, dict):
        raise PeacError(f"[{here}] must be a table, not {table!r}", path=origin)
    below = {tuple(k.split(".")): f for k, f in keys.items()}
    depth = len(prefix)
    leaves = {path[depth]: f for path, f in below.items() if path[:depth] == prefix and len(path) == depth + 1}
    tables = sorted({path[depth] for path in below if path[:depth] == prefix and len(path) > depth + 1})
    unknown = sorted(str(k) for k in table if k not in leaves and k not in tables)
    if unknown:
        known = ", ".join(sorted([*leaves, *tables]))
        what = f"table{'s' if len(unknown) > 1 else ''}" if not here else f"key{'s' if len(unknown) > 1 else ''}"
        place = f" in [{here}]" if here else ""
        raise PeacError(f"unknown {what} {', '.join(unknown)}{place} (known: {known})", path=origin)
    for name, value in table.items():
        if name in tables:
            _walk(value, (*prefix, name), keys, values, origin, where, whole_floats)
            continue
        f = leaves[name]
        default = _field_default(f)
        if whole_floats:
            value = _whole(value, default)
        problem = value_type_problem(value, default)
        if problem is not None:
            raise PeacError(f"{_label(here, name)} {problem}", path=origin)
        read = f.metadata.get("read")
        try:
            values[f.name] = read(value) if read is not None else _read_value(value, default)
        except (TypeError, ValueError) as exc:
            raise PeacError(f"{_label(here, name)} has a bad value ({exc})", path=origin) from None
