"""Blending per-triangle 3x3 mappings: polar (seed eq. 3.18-3.20) and linear (fig. 3.5).

A mapping ``f = R S`` is split by polar decomposition (Shoemake & Duff 1992) into a rotation
``R`` and a symmetric positive definite stretch ``S``. Blended with per-triangle weights
``w_m`` (NOTES.md section 1, step 7):

    Rot = prod_m slerp(identity, q(R_m), w_m)        (eq. 3.18)
    Sym = expm(sum_m w_m logm(S_m))                  (eq. 3.19, without the typo)
    F   = Rot Sym                                    (eq. 3.20)

All weights zero gives the identity. Linear blending ``I + sum_m w_m (f_m - I)`` is the
baseline the seed shows collapsing and flipping triangles.

Decisions
---------
- The product in eq. 3.18 runs over the examples in their given order (rotations do not
  commute; the order only matters when two examples rotate the same triangle).
- ``slerp(identity, q, w)`` takes the shorter arc (``q`` with a non-negative real part).
- An inverted mapping (det <= 0: the artist or DT folded a triangle) has no SPD stretch; it is
  blended through its nearest rotation and its absolute singular values, and counted
  (:func:`decompose`'s ``n_inverted``) so a caller can warn.
- Everything is closed-form and vectorised over triangles: batched 3x3 SVD and eigh, no
  per-triangle scipy calls (speed matters at 100K vertices).

Quaternions are (w, x, y, z), real part first, from :mod:`kagura.nodes.core.quat` (the one
SLERP of the project).
"""
from __future__ import annotations

import numpy as np

from kagura.nodes.core import quat

__all__ = [
    "polar",
    "decompose",
    "blend_polar",
    "blend_linear",
    "count_inverted",
]


def polar(f):
    """Polar decomposition ``f = R S`` of a batch of 3x3 matrices.

    Parameters
    ----------
    f : np.ndarray [shape=(..., 3, 3)]

    Returns
    -------
    R : np.ndarray [shape=(..., 3, 3)], rotations (det +1)
    U, sigma, Vt : the SVD ``f = U diag(sigma) Vt`` with ``det(U Vt) = +1``; ``sigma`` may
        carry one negative entry when ``det f < 0``. ``S = Vt^T diag(sigma) Vt``.
    """
    U, s, Vt = np.linalg.svd(np.asarray(f, dtype=np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    s = s.copy()
    s[..., 2] *= d
    return U @ Vt, U, s, Vt


def decompose(mappings):
    """Pre-compute what polar blending needs from M mappings of F triangles.

    Parameters
    ----------
    mappings : np.ndarray [shape=(M, F, 3, 3)]

    Returns
    -------
    quats : np.ndarray [shape=(M, F, 4)], q(R_m) of every mapping
    log_sym : np.ndarray [shape=(M, F, 3, 3)], logm(S_m)
    n_inverted : int, mappings with det <= 0 (see the module docstring)
    """
    R, U, s, Vt = polar(mappings)
    n_inverted = int((s[..., 2] <= 0).sum())
    logs = np.log(np.maximum(np.abs(s), 1e-12))
    log_sym = np.einsum("...ji,...j,...jk->...ik", Vt, logs, Vt)
    return quat.from_matrix(R), log_sym, n_inverted


def blend_polar(quats, log_sym, weights):
    """Polar blending of mappings (eq. 3.18-3.20).

    Parameters
    ----------
    quats, log_sym : from :func:`decompose` [shape=(M, F, 4)], [shape=(M, F, 3, 3)]
    weights : np.ndarray [shape=(F, M)], each triangle's blending weights

    Returns
    -------
    F : np.ndarray [shape=(F, 3, 3)]
    """
    w = np.asarray(weights, dtype=np.float64)
    M = quats.shape[0]
    one = quat.identity(quats.shape[1:2])
    rot = one
    for m in range(M):
        rot = quat.mul(rot, quat.slerp(one, quats[m], w[:, m]))
    L = np.einsum("fm,mfij->fij", w, log_sym)
    L = 0.5 * (L + L.transpose(0, 2, 1))
    lam, Q = np.linalg.eigh(L)
    sym = (Q * np.exp(lam)[:, None, :]) @ Q.transpose(0, 2, 1)
    return quat.to_matrix(rot) @ sym


def blend_linear(mappings, weights):
    """Linear blending ``I + sum_m w_m (f_m - I)`` (the seed's fig. 3.5 baseline).

    Parameters
    ----------
    mappings : np.ndarray [shape=(M, F, 3, 3)]
    weights : np.ndarray [shape=(F, M)]

    Returns
    -------
    F : np.ndarray [shape=(F, 3, 3)]
    """
    eye = np.eye(3)
    return eye + np.einsum("fm,mfij->fij", np.asarray(weights, dtype=np.float64), mappings - eye)


def count_inverted(mappings, *, tol=0.0):
    """Number of 3x3 mappings that invert or collapse a triangle (``det <= tol``)."""
    m = np.asarray(mappings)
    # the cofactor expansion, vectorised: a batched LU per 3x3 matrix is ~10x slower
    det = (m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
           - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
           + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0]))
    return int((det <= tol).sum())
