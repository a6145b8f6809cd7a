"""Save and load a fitted ROPA model: one .npz of numpy arrays plus JSON metadata.

The JSON travels inside the archive as a uint8 array, so ``np.load(allow_pickle=False)``
reads everything and loading a file can never run code. Zip entries carry a fixed
timestamp, so the same model gives the same bytes.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from peac.atomic import atomic_open
from peac.errors import PeacError
from peac.npz import check_arrays, read_npz
from ropa.groups import GroupLayout

FORMAT = "ropa-model/1"
ARRAYS = ("W", "b", "V", "objective", "objective_W", "objective_V")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def model_path(path) -> Path:
    """``path`` itself if it ends in .npz, else ``path.npz`` (the same rule for save and load)."""
    p = Path(path)
    return p if p.suffix == ".npz" else p.with_name(p.name + ".npz")


def save_model(model, path, extra_meta: dict | None = None) -> Path:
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
        raise PeacError("no saved ROPA model here", path=target)
    z = read_npz(target)
    missing = [k for k in ARRAYS + ("meta",) if k not in z]
    if missing:
        raise PeacError(f"not a ROPA model (missing {', '.join(missing)})", path=target)
    arrays = {k: z[k] for k in ARRAYS}
    try:
        if z["meta"].dtype != np.uint8:
            raise ValueError(f"meta is {z['meta'].dtype}, not bytes")
        meta = json.loads(bytes(z["meta"]).decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise PeacError(f"not a readable ROPA model ({type(exc).__name__}: {exc})", path=target) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PeacError(f"model format {meta.get('format') if isinstance(meta, dict) else None!r}, this peac reads {FORMAT}",
                        path=target)
    try:
        layout = GroupLayout.from_modalities([tuple(m) for m in meta["modalities"]], int(meta["n_features"]))
        model = cls(**meta["params"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PeacError(f"inconsistent model metadata ({exc})", path=target) from None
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
def save_arrays(path, arrays: dict, meta: dict) -> Path:
    """``arrays`` and the JSON ``meta`` (which names its ``format``) as one .npz, no pickle,
    fixed zip timestamps (the same model gives the same bytes)."""
    target = model_path(path)
    try:
        text = json.dumps(meta, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise PeacError(f"model metadata is not JSON-able ({exc})", path=target) from None
    members = dict(arrays, meta=np.frombuffer(text.encode("utf-8"), dtype=np.uint8))
    with atomic_open(target, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, arr in members.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
    return target


def load_arrays(path, fmt: str, names: tuple[str, ...]) -> tuple[dict, dict, Path]:
    """(arrays, meta, file) of a file ``save_arrays`` wrote in format ``fmt``; anything else is a PeacError."""
    target = model_path(path)
    try:
        with np.load(target, allow_pickle=False) as z:
            missing = [k for k in names + ("meta",) if k not in z.files]
            if missing:
                raise PeacError(f"not a {fmt} model (missing {', '.join(missing)})", path=target)
            arrays = {k: np.asarray(z[k]) for k in names}
            meta = json.loads(bytes(z["meta"]).decode("utf-8"))
    except FileNotFoundError:
        raise PeacError("no saved model here", path=target) from None
    except (zipfile.BadZipFile, OSError, ValueError, UnicodeDecodeError) as exc:
        if isinstance(exc, PeacError):
            raise
        raise PeacError(f"not a readable model ({type(exc).__name__}: {exc})", path=target) from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise PeacError(f"model format {meta.get('format') if isinstance(meta, dict) else None!r}, expected {fmt}",
                        path=target)
    return arrays, meta, target
