"""What an experiment config may hold: the shipped file's tables and keys, registered methods.

``load_experiment_config`` checks each layer (the user's file, then each ``--set`` item)
on its own, so an error names the layer it came from, not the shipped file.
"""

from __future__ import annotations

from typing import Any

from peac.baselines.registry import load_methods
from peac.errors import PeacError

FREE_TABLES = ("paper",)  # reference figures: any method name may appear


def check_layer(layer: dict[str, Any], shipped: dict[str, Any], source: str) -> None:
    """Refuse a table or key the shipped config does not have, and a table given as a value."""
    known = ", ".join(sorted(shipped))
    for table, value in layer.items():
        if table not in shipped:
            raise PeacError(f"unknown table [{table}] (known: {known})", path=source)
        if isinstance(shipped[table], dict) and not isinstance(value, dict):
            raise PeacError(f"[{table}] must be a table, not {value!r}", path=source)
        if table in FREE_TABLES or table == "methods":
            continue
        for key in value:
            if key not in shipped[table]:
                keys = ", ".join(sorted(shipped[table]))
                raise PeacError(f"unknown key {key} in [{table}] (known: {keys})", path=source)


def check_methods(layer: dict[str, Any], cfg: dict[str, Any], source: str) -> None:
    """Every [methods.NAME] the layer touches names a registered method, with parameters it takes."""
    touched = layer.get("methods", {})
    if not touched:
        return
    methods = load_methods()
    for name in touched:
        table = cfg["methods"][name]
        if name not in methods:
            raise PeacError(f"[methods.{name}]: no method of that name (see `peac methods`)", path=source)
        if not isinstance(table, dict):
            raise PeacError(f"[methods.{name}] must be a table, not {table!r}", path=source)
        try:
            methods[name].check_params(table)
        except PeacError as exc:
            raise PeacError(str(exc), path=source) from None


def check_report(cfg: dict[str, Any], source: str) -> None:
    name = cfg.get("report", {}).get("weights_method", "ROPA")
    if not isinstance(name, str):
        raise PeacError(f"report.weights_method must be a string, not {name!r}", path=source)


def check_claims(cfg: dict[str, Any], source: str) -> None:
    """[claims] names registered methods (a plug-in may take a part) and gives numbers where due."""
    claims = cfg.get("claims", {})
    methods = load_methods()
    for key in ("color_rows", "depth_rows", "fusion_rows", "rivals"):
        names = claims.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise PeacError(f"claims.{key} must be a list of method names, not {names!r}", path=source)
        unknown = [n for n in names if n not in methods]
        if unknown:
            raise PeacError(f"claims.{key}: no method named {', '.join(unknown)} (see `peac methods`)", path=source)
    if claims.get("method", "ROPA") not in methods:
        raise PeacError(f"claims.method: no method named {claims.get('method')!r} (see `peac methods`)", path=source)
    shift = claims.get("shift", 0.2)
    if isinstance(shift, bool) or not isinstance(shift, (int, float)) or not 0 <= shift <= 1:
        raise PeacError(f"claims.shift must be a number in [0, 1], not {shift!r}", path=source)
    scen = claims.get("scenarios_ab", [1, 2])
    if not isinstance(scen, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in scen) \
            or not isinstance(claims.get("scenario_c", 3), int):
        raise PeacError("claims.scenarios_ab must be a list of scenario numbers and claims.scenario_c a number",
                        path=source)
