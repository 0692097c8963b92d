"""Deformation Transfer (Sumner & Popovic 2004), the rough input of Character Transfer.

A source rig's expressions are carried to a target mesh triangle by triangle: every target
triangle takes the deformation gradient of its corresponding source triangle(s), and the
target's vertices are the least-squares fit of those gradients (NOTES.md section 1, step 2).
The normal matrix is factorised once per target (:class:`~kagura.nodes.mesh.solver.GradientSolver`)
and reused for every blendshape.

Decisions where the seed is silent
----------------------------------
- A target triangle paired with several source triangles takes the mean of their gradients,
  so every target triangle has one term of weight 1 and Deformation Transfer and Character
  Transfer (eq. 3.22) share one matrix and one factorisation.
- A target triangle with no source triangle keeps the identity gradient (it follows its
  neighbours rigidly); :func:`~kagura.nodes.mesh.correspondence` reports their share.
- The translation of every connected component is fixed by one pinned vertex at its rest
  position, chosen where the corresponding source triangles move least (:func:`pin_scores`).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from kagura.runner.errors import InputError

from .gradient import deformation_gradients, triangle_frames
from .solver import GradientSolver, for_each_shape, shape_threads

__all__ = [
    "correspondence_matrix",
    "identity_pairs",
    "transfer_gradients",
    "pin_scores",
    "deformation_transfer",
    "check_shapes",
]


def check_shapes(neutral, offsets, names=None, *, what="rig"):
    """Validate a rig's arrays; raise :class:`InputError` naming the bad shape or vertex.

    Parameters
    ----------
    neutral : np.ndarray [shape=(V, 3)]
    offsets : np.ndarray [shape=(K, V, 3)]
    names : list of str or None
    what : str
        How the rig is named in messages (a file path, a node name).
    """
    neutral = np.asarray(neutral)
    offsets = np.asarray(offsets)
    if neutral.ndim != 2 or neutral.shape[1] != 3 or len(neutral) == 0:
        raise InputError(f"{what}: the neutral mesh is empty or not (V, 3) (shape {neutral.shape})")
    if offsets.ndim != 3 or offsets.shape[1:] != neutral.shape:
        raise InputError(f"{what}: blendshape offsets have shape {offsets.shape}, expected "
                         f"(K, {len(neutral)}, 3) to match the neutral's {len(neutral)} vertices")
    bad = np.argwhere(~np.isfinite(neutral))
    if len(bad):
        raise InputError(f"{what}: the neutral has a non-finite coordinate at vertex {int(bad[0, 0])}")
    bad = np.argwhere(~np.isfinite(offsets))
    if len(bad):
        k, v = int(bad[0, 0]), int(bad[0, 1])
        label = names[k] if names is not None and k < len(names) else f"#{k}"
        raise InputError(f"{what}: blendshape {label!r} has a non-finite coordinate at vertex {v}")


def identity_pairs(n_triangles):
    """Correspondence pairs of two meshes with the same topology [shape=(F, 2)]."""
    i = np.arange(n_triangles, dtype=np.int64)
    return np.stack([i, i], axis=1)


def correspondence_matrix(pairs, n_target, n_source):
    """Averaging matrix of a triangle correspondence.

    Parameters
    ----------
    pairs : np.ndarray [shape=(P, 2), int]
        ``(target_triangle, source_triangle)`` pairs (a target triangle may appear in many).
    n_target, n_source : int

    Returns
    -------
    M : scipy.sparse.csr_matrix [shape=(n_target, n_source)]
        Row i averages the source triangles paired with target triangle i (empty if none).
    matched : np.ndarray [shape=(n_target,), bool]
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    M = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_target, n_source))
    M.sum_duplicates()
    M.data[:] = 1.0
    count = np.asarray(M.sum(axis=1)).ravel()
    matched = count > 0
    scale = np.divide(1.0, count, out=np.zeros_like(count), where=matched)
    return sp.diags(scale) @ M, matched


def transfer_gradients(source_gradients, M, matched):
    """Target gradients from source gradients through a correspondence.

    Parameters
    ----------
    source_gradients : np.ndarray [shape=(Fs, 3, 3)]
    M, matched : from :func:`correspondence_matrix`

    Returns
    -------
    gradients : np.ndarray [shape=(Ft, 3, 3)], identity where a target triangle is unmatched
    """
    g = (M @ np.asarray(source_gradients).reshape(-1, 9)).reshape(-1, 3, 3)
    g[~matched] = np.eye(3)
    return g


def pin_scores(target_triangles, n_target_vertices, source_neutral, source_offsets,
               source_triangles, M, matched):
    """How much each target vertex is expected to move: lower is a better pin.

    The source's largest vertex motion over all expressions, carried to the target through
    the correspondence (unmatched triangles score as the most mobile).

    Returns
    -------
    scores : np.ndarray [shape=(Vt,)]
    """
    motion = np.linalg.norm(np.asarray(source_offsets), axis=2).max(axis=0) if len(source_offsets) \
        else np.zeros(len(source_neutral))
    src_tri = motion[np.asarray(source_triangles)].max(axis=1)
    tgt_tri = M @ src_tri
    tgt_tri[~matched] = src_tri.max(initial=0.0) + 1.0
    scores = np.zeros(n_target_vertices)
    t = np.asarray(target_triangles)
    for k in range(3):
        np.maximum.at(scores, t[:, k], tgt_tri)
    return scores


def deformation_transfer(source_neutral, source_offsets, source_triangles, solver, pairs, *,
                         on_progress=None, threads=None):
    """Transfer every source blendshape onto the target (Sumner & Popovic 2004).

    Parameters
    ----------
    source_neutral : np.ndarray [shape=(Vs, 3)]
    source_offsets : np.ndarray [shape=(K, Vs, 3)]
        Source blendshapes as offsets from the neutral.
    source_triangles : np.ndarray [shape=(Fs, 3), int]
    solver : GradientSolver
        Factorised on the target's rest mesh.
    pairs : np.ndarray [shape=(P, 2), int]
        ``(target_triangle, source_triangle)`` correspondence.
    on_progress : callable or None
        Called with the number of shapes done, in order.
    threads : int or None
        Shapes solved at once (:func:`kagura.nodes.mesh.solver.shape_threads`; None: by the
        mesh's size), the same numbers to the bit.

    Returns
    -------
    offsets : np.ndarray [shape=(K, Vt, 3)]
        Target blendshapes as offsets from the target's rest mesh.
    """
    src = np.asarray(source_neutral, dtype=np.float64)
    tri = np.asarray(source_triangles, dtype=np.int64)
    if not isinstance(solver, GradientSolver):
        raise TypeError("solver must be a GradientSolver factorised on the target")
    if len(tri) and (tri.min() < 0 or tri.max() >= len(src)):
        raise InputError(f"source triangle indices reach {int(tri.max())} but the source has "
                         f"{len(src)} vertices")
    M, matched = correspondence_matrix(pairs, solver.n_triangles, len(tri))
    rest_inv = np.linalg.inv(triangle_frames(src, tri))
    out = np.empty((len(source_offsets),) + solver.rest.shape)

    def shape(k):
        J = deformation_gradients(src, src + source_offsets[k], tri, rest_inverse=rest_inv)
        out[k] = solver.solve(transfer_gradients(J, M, matched)) - solver.rest

    for_each_shape(len(source_offsets), shape, threads=shape_threads(solver, threads), on_progress=on_progress)
    return out
