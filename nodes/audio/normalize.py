"""The min-max normaliser of seed chapter 4 (every feature and target mapped to [0, 1]).

The range is fitted on training data only and stored with the model; test data is mapped
with the stored range and may fall outside [0, 1] (it is not refitted, not clipped).
"""
from __future__ import annotations

import numpy as np

__all__ = ["fit_minmax", "apply_minmax", "invert_minmax"]

#: a channel whose training range is narrower than this is treated as constant
_EPS = 1e-8


def fit_minmax(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel range of training data.

    Parameters
    ----------
    x : np.ndarray [shape=(T, C)]

    Returns
    -------
    lo, hi : np.ndarray [shape=(C,), float64]
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or len(x) == 0:
        raise ValueError(f"fit_minmax needs a non-empty (T, C) array, got shape {x.shape}")
    return x.min(axis=0), x.max(axis=0)


def apply_minmax(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Map `x` [shape=(T, C)] to ``(x - lo) / (hi - lo)``; a constant channel maps to ``x - lo``."""
    span = np.where(hi - lo > _EPS, hi - lo, 1.0)
    return ((np.asarray(x, dtype=np.float64) - lo) / span).astype(np.float32)


def invert_minmax(z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`apply_minmax`: ``z * (hi - lo) + lo`` [shape=(T, C)]."""
    span = np.where(hi - lo > _EPS, hi - lo, 1.0)
    return np.asarray(z, dtype=np.float64) * span + lo
