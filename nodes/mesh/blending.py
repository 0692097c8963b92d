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
- Everything is closed-form and vectorised over triangles, no per-triangle scipy calls (speed
  matters at 100K vertices): the polar parts from one batched eigh of ``f^T f`` per CT call,
  and per blended shape only elementwise work: SLERP from the identity in closed form
  (:func:`slerp_arcs` once), ``expm`` by scaling and squaring on the 6 entries of the
  symmetric log-stretch (:func:`expm_sym`; a batched eigh is one LAPACK call per 3x3 matrix).
  tests/mesh/test_speed_equivalence.py holds them to the SVD/eigh forms within 1e-9.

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
    "slerp_arcs",
    "expm_sym",
    "blend_linear",
    "count_inverted",
]


def polar(f):
    """Polar decomposition ``f = R S`` of a batch of 3x3 matrices.

    From the symmetric eigen-decomposition ``f^T f = V diag(sigma^2) V^T`` (one batched
    eigh: 4-5x faster than a batched SVD on 3x3 matrices, measured) and
    ``R = f V diag(d / sigma) V^T``, ``d`` flipping the smallest singular value when
    ``det f < 0`` so that ``det R = +1`` (the SVD form ``R = U diag(1, 1, d) V^T``).

    Parameters
    ----------
    f : np.ndarray [shape=(..., 3, 3)]

    Returns
    -------
    R : np.ndarray [shape=(..., 3, 3)], rotations (det +1)
    V : np.ndarray [shape=(..., 3, 3)], right singular vectors as columns
    sigma : np.ndarray [shape=(..., 3)], singular values, ascending; the first is negative
        when ``det f < 0``. ``S = V diag(sigma) V^T``.
    """
    f = np.asarray(f, dtype=np.float64)
    lam, V = np.linalg.eigh(np.swapaxes(f, -1, -2) @ f)
    s = np.sqrt(np.maximum(lam, 0.0))
    d = np.where(_det3(f) < 0, -1.0, 1.0)
    s[..., 0] *= d
    inv_s = np.divide(1.0, s, out=np.zeros_like(s), where=s != 0)
    R = f @ ((V * inv_s[..., None, :]) @ np.swapaxes(V, -1, -2))
    return R, V, s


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
    R, V, s = polar(mappings)
    n_inverted = int((s[..., 0] <= 0).sum())
    logs = np.log(np.maximum(np.abs(s), 1e-12))
    log_sym = (V * logs[..., None, :]) @ np.swapaxes(V, -1, -2)
    return quat.from_matrix(R), log_sym, n_inverted


def blend_polar(quats, log_sym, weights, *, arcs=None):
    """Polar blending of mappings (eq. 3.18-3.20).

    Parameters
    ----------
    quats, log_sym : from :func:`decompose` [shape=(M, F, 4)], [shape=(M, F, 3, 3)]
    weights : np.ndarray [shape=(F, M)], each triangle's blending weights
    arcs : from :func:`slerp_arcs` (of `quats`) or None
        Computed once when the same mappings are blended for many shapes.

    Returns
    -------
    F : np.ndarray [shape=(F, 3, 3)]
    """
    w = np.asarray(weights, dtype=np.float64)
    if arcs is None:
        arcs = slerp_arcs(quats)
    rot = None
    for m in range(quats.shape[0]):
        if not w[:, m].any():
            continue                                      # slerp(I, q, 0) = I, exactly
        step = _slerp_from_identity(quats[m], w[:, m], tuple(a[m] for a in arcs))
        rot = step if rot is None else quat.mul(rot, step)
    L = np.einsum("fm,mfij->fij", w, log_sym)
    sym = expm_sym(0.5 * (L + L.transpose(0, 2, 1)))
    return sym if rot is None else quat.to_matrix(rot) @ sym


def slerp_arcs(quats):
    """What ``quat.slerp(identity, q, t)`` needs of ``q`` whatever ``t`` [shape=(..., 4)]:
    the arc ``theta`` [shape=(...)] (``cos(theta) = |q_w|``), the axis scaled for the vector
    part ``sign(q_w) q_xyz / sin(theta)`` [shape=(..., 3)], and where ``sin(theta) < 1e-6``
    (quat.slerp's normalised LERP) [shape=(...), bool]."""
    q = np.asarray(quats, dtype=np.float64)
    sign = np.where(q[..., 0] < 0.0, -1.0, 1.0)
    theta = np.arccos(np.minimum(np.abs(q[..., 0]), 1.0))
    s = np.sin(theta)
    small = s < quat._SLERP_EPS
    return theta, (sign / np.where(small, 1.0, s))[..., None] * q[..., 1:], small


def _slerp_from_identity(q, t, arc):
    """``quat.slerp(identity, q, t)`` [shape=(F, 4)] in closed form,
    ``(cos(t theta), sin(t theta) / sin(theta) q_xyz)`` (the general SLERP's weight
    ``sin((1 - t) theta) / sin(theta)`` on the identity reduces to this), `arc` from
    :func:`slerp_arcs`; where ``sin(theta) < 1e-6`` quat.slerp's normalised LERP, as there."""
    theta, axis, small = arc
    tt = t * theta
    out = np.empty(q.shape)
    out[..., 0] = np.cos(tt)
    out[..., 1:] = np.sin(tt)[..., None] * axis
    if small.any():
        sign = np.where(q[small, 0] < 0.0, -1.0, 1.0)
        lerp = (t[small] * sign)[:, None] * q[small]
        lerp[:, 0] += 1.0 - t[small]
        out[small] = lerp / np.linalg.norm(lerp, axis=-1, keepdims=True)
    return out


#: Taylor coefficients 1/k! of the matrix exponential, to degree 16 (see :func:`expm_sym`)
_EXP_COEF = [1.0 / np.prod(np.arange(1, k + 1, dtype=np.float64)) for k in range(17)]
#: a symmetric 3x3 matrix as its 6 entries (xx, yy, zz, xy, xz, yz): _SYM[i, j] is entry (i, j)
_SYM = np.array([[0, 3, 4], [3, 1, 5], [4, 5, 2]])
_UPPER = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]


def _sym_mul(a, b):
    """``a @ b`` of symmetric 3x3 matrices that commute (powers of one matrix), as their 6
    entries [shape=(6, F)]: the product is symmetric too, so 6 of its 9 entries are computed."""
    out = np.empty_like(a)
    for p, (i, j) in enumerate(_UPPER):
        r, c = _SYM[i], _SYM[j]
        out[p] = a[r[0]] * b[c[0]] + a[r[1]] * b[c[1]] + a[r[2]] * b[c[2]]
    return out


def expm_sym(L):
    """Matrix exponential of a batch of symmetric 3x3 matrices [shape=(F, 3, 3)].

    Scaling and squaring around a degree-16 Taylor polynomial, evaluated Paterson-Stockmeyer
    style as a polynomial in ``X^4`` (six products), on the 6 distinct entries of each matrix
    as rows of one array: each matrix is scaled by ``2^-s`` so that its infinity norm is at
    most 1, where the truncation error is below ``e / 17! < 1e-14`` relative, then squared
    ``s`` times (most log-stretches of a face need s <= 1). About 4x faster than a batched
    eigh on 3x3 matrices (whose per-matrix LAPACK call dominates), and equal to
    ``Q exp(Lambda) Q^T`` to rounding (tests/mesh/test_speed_equivalence.py).
    """
    L = np.asarray(L, dtype=np.float64)
    if not len(L):
        return L.copy()
    norm = np.abs(L).sum(axis=-1).max(axis=-1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300)))).astype(np.int64)
    x = np.stack([L[:, i, j] for i, j in _UPPER]) * np.exp2(-s.astype(np.float64))
    c = _EXP_COEF
    x2 = _sym_mul(x, x)
    x3 = _sym_mul(x2, x)
    x4 = _sym_mul(x2, x2)

    def chunk(j):                                          # sum_{i<4} c[4j+i] X^i
        out = c[4 * j + 1] * x + c[4 * j + 2] * x2 + c[4 * j + 3] * x3
        out[:3] += c[4 * j]
        return out

    e = chunk(3) + c[16] * x4
    for j in (2, 1, 0):                                    # Horner in X^4
        e = chunk(j) + _sym_mul(x4, e)
    idx = np.flatnonzero(s > 0)
    for i in range(int(s.max())):
        idx = idx[s[idx] > i]
        e[:, idx] = _sym_mul(e[:, idx], e[:, idx])
    return e[_SYM].transpose(2, 0, 1)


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
    return int((_det3(np.asarray(mappings)) <= tol).sum())


def _det3(m):
    """Determinants of 3x3 matrices [shape=(..., 3, 3)] -> [shape=(...)]."""
    # the cofactor expansion, vectorised: a batched LU per 3x3 matrix is ~10x slower
    return (m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
            - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
            + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0]))
