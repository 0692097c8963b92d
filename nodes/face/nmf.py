"""Non-negative matrix factorisation of the face parameters (seed section 4.3, K = 7).

The seed compresses the 22 output parameters (non-mouth weights and head rotation, all
non-negative after min-max normalisation) as ``X ~= W H^T`` and trains the network to
predict ``H``. Here ``X`` is stored frame-major: ``X`` [shape=(T, D)] ``~= H @ W.T`` with the
basis ``W`` [shape=(D, K)] and activations ``H`` [shape=(T, K)].
"""
from __future__ import annotations

import warnings

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["nmf_fit", "nmf_encode", "nmf_decode"]


def nmf_fit(X: np.ndarray, k: int = 7, *, seed: int = 0, max_iter: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Fit the basis and the training activations (scikit-learn, NNDSVDa init, deterministic).

    Parameters
    ----------
    X : np.ndarray [shape=(T, D)]
        non-negative data (normalised face parameters); negatives are clipped to 0.
    k : int
        number of components, at most D.

    Returns
    -------
    W : np.ndarray [shape=(D, k)]
    H : np.ndarray [shape=(T, k)]
    """
    from sklearn.decomposition import NMF

    X = np.clip(np.asarray(X, dtype=np.float64), 0.0, None)
    if not 1 <= k <= X.shape[1]:
        raise InputError(f"nmf_k = {k}: NMF needs 1 <= K <= {X.shape[1]} (the number of face parameters)")
    from sklearn.exceptions import ConvergenceWarning

    model = NMF(n_components=k, init="nndsvda", max_iter=max_iter, tol=1e-4, random_state=seed)
    with warnings.catch_warnings():
        # reaching max_iter leaves a basis within tol of a stationary point; the model
        # records the reconstruction error it got (config train.nmf_recon_mse)
        warnings.simplefilter("ignore", ConvergenceWarning)
        H = model.fit_transform(X)
    return model.components_.T.copy(), H


def nmf_encode(X: np.ndarray, W: np.ndarray, *, max_iter: int = 2000) -> np.ndarray:
    """Activations [shape=(T, k)] of data [shape=(T, D)] on a fixed basis ``W`` [shape=(D, k)]."""
    from sklearn.decomposition import non_negative_factorization
    from sklearn.exceptions import ConvergenceWarning

    X = np.clip(np.asarray(X, dtype=np.float64), 0.0, None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        H, _, _ = non_negative_factorization(X, H=np.ascontiguousarray(W.T, dtype=np.float64),
                                             n_components=W.shape[1], update_H=False, init="custom",
                                             max_iter=max_iter, tol=1e-4)
    return H


def nmf_decode(H: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Data [shape=(T, D)] from activations [shape=(T, k)]: ``H @ W.T``."""
    return np.asarray(H, dtype=np.float64) @ np.asarray(W, dtype=np.float64).T
