"""Triangle deformation gradients and the sparse gradient operator of Deformation Transfer.

This module is the one place where kagura computes a triangle's deformation gradient
(seed eq. 3.1-3.4, as corrected in shared/seed/NOTES.md section 1, step 1) and the linear
operator ``A`` of Sumner & Popovic (2004) that maps vertex positions to per-triangle
gradients (seed eq. 3.22-3.23).

The fourth vertex
-----------------
Eq. 3.1 adds an auxiliary vertex ``v4 = v1 + n / sqrt(|n|)``, ``n = (v2 - v1) x (v3 - v1)``
so that ``V = [v2 - v1, v3 - v1, v4 - v1]`` is invertible. Sumner & Popovic keep ``v4`` as a
free unknown in the solve. It appears in one triangle's term only, so it can be eliminated
exactly: what remains is ``|| E'_j pinv(E_j) - S_j P_j ||_F^2`` with ``E = [v2 - v1, v3 - v1]``
(3 x 2) and ``P_j`` the projector onto the rest triangle's plane. :func:`gradient_operator`
builds that vertex-only operator, so the unknowns are the N vertices alone (the seed's
``A in R^{3M x N}``, eq. 3.22) and the vertex positions it returns equal Sumner & Popovic's.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from kagura.runner.errors import InputError

__all__ = [
    "triangle_normals",
    "triangle_areas",
    "triangle_frames",
    "triangle_frames_soa",
    "deformation_gradients",
    "tangent_projectors",
    "gradient_operator",
    "frame_operator",
    "degenerate_triangles",
]


def triangle_normals(points, triangles, *, normalize=True):
    """Per-triangle normals ``(v2 - v1) x (v3 - v1)``.

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    normalize : bool
        Return unit normals (zero vectors stay zero) instead of area-weighted ones.

    Returns
    -------
    normals : np.ndarray [shape=(F, 3)]
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles)
    n = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    if normalize:
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    return n


def triangle_areas(points, triangles):
    """Triangle areas [shape=(F,)]."""
    return 0.5 * np.linalg.norm(triangle_normals(points, triangles, normalize=False), axis=1)


def degenerate_triangles(points, triangles, *, rel_tol=1e-10):
    """Indices of triangles whose area is below ``rel_tol`` times the squared mesh size.

    A triangle with (near) zero area has no deformation gradient (eq. 3.2 divides by it).

    Returns
    -------
    faces : np.ndarray [shape=(K,), int]
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0 or len(triangles) == 0:
        return np.zeros(0, dtype=np.int64)
    scale = float(np.ptp(p, axis=0).max()) ** 2
    return np.flatnonzero(triangle_areas(p, triangles) <= rel_tol * max(scale, 1e-300))


def triangle_frames(points, triangles):
    """The 3x3 frame ``V = [v2 - v1, v3 - v1, v4 - v1]`` of every triangle (eq. 3.1, 3.3).

    ``v4 - v1 = n / sqrt(|n|)``: the normal scaled so that the frame's third column has the
    length of an edge, which keeps ``V`` well conditioned (NOTES.md section 1, step 1).

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]

    Returns
    -------
    frames : np.ndarray [shape=(F, 3, 3)], columns are the three edge vectors
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles)
    e1 = p[t[:, 1]] - p[t[:, 0]]
    e2 = p[t[:, 2]] - p[t[:, 0]]
    n = np.cross(e1, e2)
    length = np.sqrt(np.linalg.norm(n, axis=1, keepdims=True))
    e3 = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    return np.stack([e1, e2, e3], axis=2)


def triangle_frames_soa(points, triangles, *, points_soa=False):
    """:func:`triangle_frames` as SoA [shape=(3, 3, F)]: ``frames[i, c, j]`` is component i of
    column c of triangle j's frame (batched 3x3 work is ~5x faster on rows of F numbers, see
    :mod:`~kagura.nodes.mesh.blending`).

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    points_soa : bool
        `points` given as SoA [shape=(3, V)] (a caller taking the frames of a few blocks of
        triangles transposes once).
    """
    p = np.asarray(points, dtype=np.float64) if points_soa else np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
    t = np.asarray(triangles).T
    # take, not p[:, t[0]]: numpy's fancy indexing along the last axis is ~6x slower (measured)
    p0 = p.take(t[0], axis=1)
    e1 = p.take(t[1], axis=1) - p0
    e2 = p.take(t[2], axis=1) - p0
    out = np.empty((3, 3, t.shape[1]))
    out[:, 0], out[:, 1] = e1, e2
    n = out[:, 2]
    n[0] = e1[1] * e2[2] - e1[2] * e2[1]
    n[1] = e1[2] * e2[0] - e1[0] * e2[2]
    n[2] = e1[0] * e2[1] - e1[1] * e2[0]
    length = np.sqrt(np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]))
    np.divide(n, length, out=n, where=length > 0)
    return out


def deformation_gradients(rest, deformed, triangles, *, rest_inverse=None):
    """Deformation gradient ``J = V' V^-1`` of every triangle (eq. 3.2).

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
        Undeformed vertex positions.
    deformed : np.ndarray [shape=(V, 3)] or [shape=(K, V, 3)]
        Deformed positions, or a stack of K deformed meshes.
    triangles : np.ndarray [shape=(F, 3), int]
    rest_inverse : np.ndarray [shape=(F, 3, 3)] or None
        ``inv(triangle_frames(rest))`` when the caller already has it (saves a batched
        inverse per call when many shapes share one rest mesh).

    Returns
    -------
    J : np.ndarray [shape=(F, 3, 3)] or [shape=(K, F, 3, 3)]

    Raises
    ------
    InputError
        If a rest triangle is degenerate (zero area): its gradient is undefined.
    """
    if rest_inverse is None:
        bad = degenerate_triangles(rest, triangles)
        if len(bad):
            raise InputError(
                f"{len(bad)} rest triangle(s) have zero area (first: triangle {int(bad[0])}, "
                f"vertices {np.asarray(triangles)[bad[0]].tolist()}); their deformation "
                "gradient is undefined")
        rest_inverse = np.linalg.inv(triangle_frames(rest, triangles))
    d = np.asarray(deformed, dtype=np.float64)
    if d.ndim == 2:
        return triangle_frames(d, triangles) @ rest_inverse
    return np.stack([triangle_frames(x, triangles) @ rest_inverse for x in d])


def tangent_projectors(points, triangles):
    """Projector ``P = I - n n^T`` onto each triangle's plane [shape=(F, 3, 3)].

    The target of the vertex-only solve is ``S P`` (see the module docstring): the part of a
    gradient that acts along the rest normal only moves the eliminated fourth vertex.
    """
    n = triangle_normals(points, triangles)
    return np.eye(3)[None] - n[:, :, None] * n[:, None, :]


def gradient_operator(points, triangles, *, weights=None):
    """Sparse operator ``A`` with ``(A X)[3j:3j+3] = T_j(X)^T`` (eq. 3.22).

    ``T_j(X) = [x2 - x1, x3 - x1] pinv([v2 - v1, v3 - v1])`` is the deformation gradient of
    triangle j taking the rest mesh `points` to positions ``X``, with the fourth vertex
    eliminated (module docstring). Stack target gradients ``G_j`` as ``(G_j P_j)^T`` blocks
    to get the right-hand side ``B`` of ``min ||A X - B||``.

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)]
        Rest positions of the mesh whose vertices are solved for.
    triangles : np.ndarray [shape=(F, 3), int]
    weights : np.ndarray [shape=(F,)] or None
        Per-triangle weights of the energy (Sumner & Popovic weigh every triangle 1). Rows of
        triangle j are scaled by ``sqrt(weights[j])``; scale B's rows the same way.

    Returns
    -------
    A : scipy.sparse.csr_matrix [shape=(3F, V)]
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    E = np.stack([p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]], axis=2)   # (F, 3, 2)
    G = np.linalg.pinv(E)                                                     # (F, 2, 3)
    g1, g2 = G[:, 0, :], G[:, 1, :]                                           # (F, 3)
    coef = np.stack([-(g1 + g2), g1, g2], axis=2)                             # (F, 3 comps, 3 verts)
    if weights is not None:
        coef = coef * np.sqrt(np.asarray(weights, dtype=np.float64))[:, None, None]
    F = len(t)
    rows = np.repeat(np.arange(3 * F), 3)
    cols = np.repeat(t, 3, axis=0).reshape(-1)
    return sp.csr_matrix((coef.reshape(-1), (rows, cols)), shape=(3 * F, len(p)))


def frame_operator(points, triangles):
    """Sumner & Popovic's operator with the fourth vertices kept as unknowns.

    Unknowns are the V vertices followed by one auxiliary vertex per triangle (eq. 3.1);
    ``(A Y)[3j:3j+3] = (Y'_j V_j^-1)^T`` where ``Y'_j`` is the deformed frame of triangle j.
    At rest (``Y = [points; v4 of every triangle]``) every block is the identity, which the
    smoothness term of the correspondence solve needs (the vertex-only operator of
    :func:`gradient_operator` is a rank-2 projector at rest, different on every triangle).

    Returns
    -------
    A : scipy.sparse.csr_matrix [shape=(3F, V + F)]
    rest_unknowns : np.ndarray [shape=(V + F, 3)], the rest value of the unknowns
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    F, V = len(t), len(p)
    W = np.linalg.inv(triangle_frames(p, t))                       # rows w1, w2, w3: (F, 3, 3)
    w1, w2, w3 = W[:, 0, :], W[:, 1, :], W[:, 2, :]
    coef = np.stack([-(w1 + w2 + w3), w1, w2, w3], axis=2)          # (F, 3 comps, 4 verts)
    idx = np.concatenate([t, (V + np.arange(F))[:, None]], axis=1)  # (F, 4)
    rows = np.repeat(np.arange(3 * F), 4)
    cols = np.repeat(idx, 3, axis=0).reshape(-1)
    A = sp.csr_matrix((coef.reshape(-1), (rows, cols)), shape=(3 * F, V + F))
    v4 = p[t[:, 0]] + triangle_frames(p, t)[:, :, 2]
    return A, np.concatenate([p, v4])
