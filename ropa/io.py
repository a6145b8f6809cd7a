"""Save and load a fitted ROPA model: one .npz of numpy arrays plus JSON metadata.

The JSON travels inside the archive as a uint8 array, so ``np.load(allow_pickle=False)``
reads everything and loading a file can never run code. Zip entries carry a fixed
timestamp, so the same model gives the same bytes.

This module is also the one home of the deterministic npz writer and the checked npz
reader that ``peac.npz`` wraps for every other model format. Like the rest of ``ropa`` it
needs numpy only: a bad file is a ``ValueError`` (a missing one ``FileNotFoundError``)
whose one-line message starts with the file's path; callers turn it into their own error
type. A model is written where it is told, in place: give ``save`` an open binary file to
choose how (peac gives it a temporary file that is renamed into place, ``peac.atomic``).
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ropa.groups import GroupLayout

FORMAT = "ropa-model/1"
ARRAYS = ("W", "b", "V", "objective", "objective_W", "objective_V")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)

Shape = tuple  # of int (a fixed size), str (a size every array naming it shares) or None (any size)


class BadFile(ValueError):
    """A model or array file that is damaged or not what it should be; the message names it."""

    def __init__(self, message: str, *, path: object):
        super().__init__(f"{path}: {message}")


def model_path(path) -> Path:
    """``path`` itself if it ends in .npz, else ``path.npz`` (the same rule for save and load)."""
    p = Path(path)
    return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")


def save_model(model, path, extra_meta: dict | None = None) -> Path | None:
    meta = {
        "format": FORMAT,
        "params": model.get_params(),
        "modalities": [list(m) for m in model.modalities_],
        "n_classes": int(model.n_classes_),
        "n_features": int(model.n_features_in_),
        "n_context": int(model.n_context_),
        "n_iter": int(model.n_iter_),
        "n_iter_W": int(model.n_iter_W_),
        "n_iter_V": int(model.n_iter_V_),
        "solver": {k: v for k, v in model.solver_info_.items()},
        "extra": dict(extra_meta or {}),
    }
    arrays = {
        "W": model.W_, "b": model.b_, "V": model.V_, "objective": model.objective_,
        "objective_W": model.objective_W_, "objective_V": model.objective_V_,
    }
    return save_arrays(path, arrays, meta)


def load_model(cls, path):
    target = model_path(path)
    if not target.exists():
        raise FileNotFoundError(f"{target}: no saved ROPA model here")
    z = read_npz(target)
    missing = [k for k in ARRAYS + ("meta",) if k not in z]
    if missing:
        raise BadFile(f"not a ROPA model (missing {', '.join(missing)})", path=target)
    arrays = {k: z[k] for k in ARRAYS}
    try:
        if z["meta"].dtype != np.uint8:
            raise ValueError(f"meta is {z['meta'].dtype}, not bytes")
        meta = json.loads(bytes(z["meta"]).decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise BadFile(f"not a readable ROPA model ({type(exc).__name__}: {exc})", path=target) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise BadFile(f"model format {meta.get('format') if isinstance(meta, dict) else None!r}, this peac reads {FORMAT}", path=target)
    try:
        layout = GroupLayout.from_modalities([tuple(m) for m in meta["modalities"]], int(meta["n_features"]))
        model = cls(**meta["params"])
    except (KeyError, TypeError, ValueError) as exc:
        raise BadFile(f"inconsistent model metadata ({exc})", path=target) from None
    d, c, s = layout.d, int(meta["n_classes"]), int(meta["n_context"])
    check_arrays(arrays, {"W": (d, c), "b": (c,), "V": (s, d)}, target)
    check_arrays(arrays, {"objective": (None,), "objective_W": (None,), "objective_V": (None,)}, target, finite=False)
    model.modalities_ = layout.as_list()
    model.sensors_ = list(layout.sensors)
    model.layout_ = layout
    model.n_classes_, model.n_features_in_, model.n_context_ = c, d, s
    model.W_, model.b_, model.V_ = arrays["W"], arrays["b"], arrays["V"]
    model.objective_, model.objective_W_, model.objective_V_ = arrays["objective"], arrays["objective_W"], arrays["objective_V"]
    model.n_iter_, model.n_iter_W_, model.n_iter_V_ = int(meta["n_iter"]), int(meta["n_iter_W"]), int(meta["n_iter_V"])
    model.solver_info_ = dict(meta.get("solver", {}))
    model.meta_ = dict(meta.get("extra", {}))
    model._prepare_scoring()
    return model


# --- other models of this package (ROPA+): the same container, their own format name ----------
def save_arrays(path, arrays: dict, meta: dict) -> Path | None:
    """``arrays`` and the JSON ``meta`` (which names its ``format``) as one .npz, no pickle,
    fixed zip timestamps (the same model gives the same bytes). ``path`` is a file name
    (``.npz`` added when missing; the name written is returned) or an open binary file."""
    target = None if hasattr(path, "write") else model_path(path)
    try:
        text = json.dumps(meta, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise BadFile(f"model metadata is not JSON-able ({exc})",
                      path=target if target is not None else getattr(path, "name", "model")) from None
    write_npz(path if target is None else target, dict(arrays, meta=np.frombuffer(text.encode("utf-8"), dtype=np.uint8)))
    return target


def write_npz(file: str | Path | BinaryIO, arrays: dict[str, np.ndarray]) -> None:
    """An ``.npz`` of ``arrays`` (members in the order given) with fixed member timestamps and
    mode, so equal arrays give equal bytes; ``file`` is a path or an open binary file."""
    with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` at ``path``, read without pickle; an empty, damaged or
    non-npz file is a one-line ValueError, a missing one FileNotFoundError."""
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise BadFile("is empty, not a saved array file", path=path)
        with np.load(path, allow_pickle=False) as npz:
            if not isinstance(npz, np.lib.npyio.NpzFile):
                raise BadFile("holds a single array, not a saved array file (.npz)", path=path)
            return {k: np.asarray(npz[k]) for k in npz.files}
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: saved array file missing") from None
    except BadFile:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, NotImplementedError) as exc:
        raise BadFile(f"not a readable array file ({type(exc).__name__}: {exc})", path=path) from None


def check_arrays(arrays: dict[str, np.ndarray], spec: dict[str, Shape | None], path: str | Path,
                 finite: bool = True) -> dict[str, np.ndarray]:
    """Each array of ``spec`` present, of real numbers, of its shape, and (``finite``) free of
    NaN and inf; else a ValueError naming ``path``.

    A str in a shape is a size shared by every array that names it (the first one fixes it).
    """
    sizes: dict[str, int] = {}
    for name, shape in spec.items():
        if name not in arrays:
            raise BadFile(f"missing array {name}", path=path)
        a = arrays[name]
        if a.dtype.kind not in "fiu":
            raise BadFile(f"array {name} holds {a.dtype}, not real numbers", path=path)
        if shape is not None:
            expected = tuple(
                a.shape[k] if dim is None or k >= a.ndim else sizes.setdefault(dim, a.shape[k]) if isinstance(dim, str) else dim
                for k, dim in enumerate(shape)
            )
            if a.shape != expected:
                raise BadFile(f"array {name} has shape {a.shape}, expected {expected}", path=path)
        if finite and a.dtype.kind == "f" and not np.isfinite(a).all():
            raise BadFile(f"array {name} holds NaN or infinite values", path=path)
    return arrays


def load_arrays(path, fmt: str, names: tuple[str, ...]) -> tuple[dict, dict, Path]:
    """(arrays, meta, file) of a file ``save_arrays`` wrote in format ``fmt``; anything else is a
    ValueError (a missing file FileNotFoundError) naming the file."""
    target = model_path(path)
    try:
        with np.load(target, allow_pickle=False) as z:
            missing = [k for k in names + ("meta",) if k not in z.files]
            if missing:
                raise BadFile(f"not a {fmt} model (missing {', '.join(missing)})", path=target)
            arrays = {k: np.asarray(z[k]) for k in names}
            meta = json.loads(bytes(z["meta"]).decode("utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{target}: no saved model here") from None
    except BadFile:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, UnicodeDecodeError) as exc:
        raise BadFile(f"not a readable model ({type(exc).__name__}: {exc})", path=target) from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise BadFile(f"model format {meta.get('format') if isinstance(meta, dict) else None!r}, expected {fmt}", path=target)
    return arrays, meta, target
