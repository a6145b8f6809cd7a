"""Reading the TOML configs shipped in ``configs/`` (or a user's own file)."""

from __future__ import annotations

import copy
import hashlib
import json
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
