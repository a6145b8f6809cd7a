"""The method registry: Table-1 name -> method class, built-ins first, then plug-ins.

A user's own method is a ``peac.baselines.base.Method`` subclass decorated with ``@register``
in any importable module. Two ways make ``peac`` import it (docs/adding-a-method.md):

- the environment variable ``PEAC_METHODS=module:Class,other.module:Other``;
- an entry point in the group ``peac.methods`` of an installed package
  (``[project.entry-points."peac.methods"] mine = "mypkg.methods:Mine"``).

Loading a saved model looks its class up here by the name in ``method.json``; the
file never chooses which code to import.
"""

from __future__ import annotations

import importlib
import os
from importlib import metadata
from pathlib import Path

from peac.baselines.base import CONSUMES, METHOD_FILE, Method, read_method_json
from peac.cache import check_feature_config
from peac.errors import PeacError
from peac.features import MODALITY_NAMES

#: The order of the rows of Table 1 (and of ``peac methods``); the single-modality rows in column order.
TABLE1_ORDER = ("ROPA", "ROPA (CV)", "ROPA+", *MODALITY_NAMES, "Fusion", "SRAL", "mCNN", "YOLO", "SSDLite", "HOG-SVM")
BUILTIN_MODULES = ("peac.baselines.linear", "peac.baselines.ropa_plus", "peac.baselines.sral", "peac.baselines.mcnn", "peac.baselines.yolo", "peac.baselines.ssdlite", "peac.baselines.hog_svm")
ENV_VAR = "PEAC_METHODS"
ENTRY_POINT_GROUP = "peac.methods"

METHODS: dict[str, type[Method]] = {}
_loaded = False


def register(cls: type[Method]) -> type[Method]:
    """Class decorator: add a method under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"{cls!r} is not a peac.baselines.base.Method subclass")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__qualname__} needs a class attribute name = '...'")
    if getattr(cls, "consumes", None) not in CONSUMES:
        raise TypeError(f"{cls.__qualname__}.consumes must be one of {CONSUMES}")
    old = METHODS.get(name)
    if old is not None and old is not cls and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
        raise PeacError(f"two methods are registered as {name!r}: {old.__module__}.{old.__qualname__} and {cls.__module__}.{cls.__qualname__}")
    METHODS[name] = cls
    if _loaded:
        _reorder()
    return cls


def _reorder() -> None:
    order = {n: i for i, n in enumerate(TABLE1_ORDER)}
    items = sorted(METHODS.items(), key=lambda kv: order.get(kv[0], len(order)))
    METHODS.clear()
    METHODS.update(items)


def load_methods() -> dict[str, type[Method]]:
    """Import the built-in methods and the user's plug-ins (once); the registry, in Table-1 order."""
    global _loaded
    if not _loaded:
        for module in BUILTIN_MODULES:
            importlib.import_module(module)
        _loaded = True
        _reorder()
    load_plugins()
    return METHODS


def load_plugins(spec: str | None = None) -> list[type[Method]]:
    """Import the plug-ins named by ``PEAC_METHODS`` (or ``spec``) and the ``peac.methods`` entry points."""
    found: list[type[Method]] = []
    spec = os.environ.get(ENV_VAR, "") if spec is None else spec
    for item in (s.strip() for s in spec.split(",")):
        if item:
            found.append(_import_plugin(item, ENV_VAR))
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.append(_import_plugin(ep.value, f"entry point {ep.name} ({ENTRY_POINT_GROUP})"))
    for cls in found:
        if METHODS.get(cls.name) is not cls:
            register(cls)
    return found


def _import_plugin(item: str, origin: str) -> type[Method]:
    module_name, sep, attr = item.partition(":")
    if not sep or not module_name or not attr:
        raise PeacError(f"{origin}: {item!r} is not of the form module:Class")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise PeacError(f"{origin}: cannot import {module_name} for {item!r} ({exc})") from None
    obj = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise PeacError(f"{origin}: {module_name} has no {attr} (from {item!r})")
    if not (isinstance(obj, type) and issubclass(obj, Method)):
        raise PeacError(f"{origin}: {item!r} is not a peac.baselines.base.Method subclass")
    return obj


def get_method(name: str) -> type[Method]:
    """The class registered as ``name``; an unknown name is a PeacError listing the known ones."""
    methods = load_methods()
    if name not in methods:
        raise PeacError(f"unknown method {name!r}; known: {', '.join(methods)}")
    return methods[name]


def load_method(folder: str | Path, expected_hash: str | None = None) -> Method:
    """A saved method from ``folder``; with ``expected_hash``, refuse a model trained on another feature config."""
    folder = Path(folder)
    meta = read_method_json(folder)
    name = meta["name"]
    methods = load_methods()
    if name not in methods:
        raise PeacError(f"method {name!r} is not registered (a plug-in? set {ENV_VAR}=module:Class)", path=folder / METHOD_FILE)
    check_feature_config(meta.get("config_hash"), expected_hash, name, "retrain with `peac train`", path=folder / METHOD_FILE)
    return methods[name].load(folder)


def method_table(params: dict[str, dict] | None = None) -> list[dict]:
    """One row per registered method: name, display name, consumes, modalities, availability."""
    params = params or {}
    rows = []
    for name, cls in load_methods().items():
        p = {**cls.defaults, **params.get(name, {})}
        reason = cls.availability(p)
        try:
            display = cls(**params.get(name, {})).display_name
        except PeacError:
            display = name
        rows.append({
            "name": name,
            "display_name": display,
            "consumes": cls.consumes,
            "modalities": list(cls.modalities),
            "available": reason is None,
            "reason": reason or "",
            "summary": cls.summary,
            "module": cls.__module__,
        })
    return rows
