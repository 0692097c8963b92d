"""Mouth-shape features from the voice alone (stand-in for the seed's VisemeNet input).

The seed feeds VisemeNet's 22 viseme features, estimated from the voice, to its network
(section 4.2.3). VisemeNet is not available, so kagura trains its own audio-to-mouth
model on the capture's mouth and jaw blendshapes (NOTES.md section 2): ridge regression
from the normalised voice features of a few neighbouring frames to the mouth weights.
Its output is (a) the mouth-shape input of the non-mouth LSTM, at training time as at
inference time, so the LSTM learns from the same imperfect estimate it will get, and (b)
the mouth channels of the written animation.

The context offsets default to past and present frames only (``(-4, -2, 0)``), so the
mouth model adds no latency to the streaming predictor.
"""
from __future__ import annotations

import numpy as np

__all__ = ["stack_context", "ridge_solve", "fit_mouth", "predict_mouth"]


def stack_context(x: np.ndarray, offsets) -> np.ndarray:
    """Features of frames ``t + o`` for each offset, side by side; ends repeat the edge frame.

    Parameters
    ----------
    x : np.ndarray [shape=(T, D)]
    offsets : sequence of int

    Returns
    -------
    stacked : np.ndarray [shape=(T, D * len(offsets))]
    """
    T = len(x)
    idx = np.clip(np.arange(T)[:, None] + np.asarray(offsets)[None, :], 0, T - 1)
    return x[idx].reshape(T, -1)


def ridge_solve(A, Y, alpha: float) -> np.ndarray:
    """Ridge regression ``[A 1] coef ~= Y`` over lists of blocks [shape=(T_i, P)], [shape=(T_i, K)] ->
    coef [shape=(P + 1, K)] (the bias is not penalised)."""
    A = np.concatenate([np.asarray(a, dtype=np.float64) for a in A])
    A = np.hstack([A, np.ones((len(A), 1))])
    Y = np.concatenate([np.asarray(y, dtype=np.float64) for y in Y])
    reg = alpha * np.eye(A.shape[1])
    reg[-1, -1] = 0.0
    return np.linalg.solve(A.T @ A + reg, A.T @ Y)


def fit_mouth(features: np.ndarray, mouth: np.ndarray, *, offsets=(-4, -2, 0),
              alpha: float = 1.0) -> dict:
    """Fit the ridge audio-to-mouth model.

    Parameters
    ----------
    features : np.ndarray [shape=(T, D)] or list of such arrays (one per take)
        normalised voice features.
    mouth : np.ndarray [shape=(T, M)] or list
        the capture's mouth weights.
    offsets : sequence of int
        frame offsets of the context.
    alpha : float
        ridge penalty (on the normalised features; the bias is not penalised).

    Returns
    -------
    params : dict
        ``coef`` [shape=(D * len(offsets) + 1, M)], ``offsets`` [shape=(k,)].
    """
    feats = features if isinstance(features, (list, tuple)) else [features]
    mouths = mouth if isinstance(mouth, (list, tuple)) else [mouth]
    coef = ridge_solve([stack_context(np.asarray(f, dtype=np.float64), offsets) for f in feats], mouths, alpha)
    return {"coef": coef.astype(np.float32), "offsets": np.asarray(offsets, dtype=np.int64)}


def predict_mouth(features: np.ndarray, params: dict) -> np.ndarray:
    """Mouth weights [shape=(T, M)] in [0, 1] from normalised voice features [shape=(T, D)]."""
    A = stack_context(np.asarray(features, dtype=np.float64), params["offsets"])
    coef = np.asarray(params["coef"], dtype=np.float64)
    return np.clip(A @ coef[:-1] + coef[-1], 0.0, 1.0).astype(np.float32)
