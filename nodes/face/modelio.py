"""A singing-face model on disk: one .npz of named arrays plus its JSON configuration.

The configuration is stored as a unicode string array (``__model__``), so the file loads
with ``allow_pickle=False``: opening a model never runs code.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["save_model", "load_model"]


def save_model(model: dict, path) -> Path:
    """Write ``{"kind", "config", "arrays"}`` to `path` (.npz)."""
    path = Path(path)
    head = json.dumps({"kind": model["kind"], "config": model["config"]})
    arrays = {k: np.asarray(v) for k, v in model["arrays"].items()}
    if "__model__" in arrays:
        raise ValueError("'__model__' is reserved")
    with open(path, "wb") as f:
        np.savez(f, __model__=np.array(head), **arrays)
    return path


def load_model(path) -> dict:
    """Read a model written by :func:`save_model` (no pickle)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            head = json.loads(str(z["__model__"]))
            arrays = {k: z[k] for k in z.files if k != "__model__"}
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a kagura model file ({exc})") from None
    from .lstm import MODES

    mode = (head.get("config", {}).get("lstm") or {}).get("mode", "windowed")
    if mode not in MODES:
        raise InputError(f"{path}: the model's lstm mode is {mode!r}; kagura knows {', '.join(MODES)}")
    return {"kind": head["kind"], "config": head["config"], "arrays": arrays}
