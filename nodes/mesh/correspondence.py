"""Triangle correspondence between a source and a target mesh (Sumner & Popovic 2004, sec. 5).

Same topology: the identity. Different topology: a few user-given marker vertex pairs drive
an iterative deformation of the source onto the target, and the deformed source triangles are
paired with target triangles by centroid distance where their normals differ by less than
90 degrees (NOTES.md section 1, step 3). The deformation minimises the paper's three terms
(Sumner & Popovic 2004, sec. 5.1), the markers held as hard constraints::

    E_S = sum_i sum_{j in adj(i)} ||T_i - T_j||_F^2       smoothness: neighbours deform alike
    E_I = sum_i ||T_i - I||_F^2                          identity: no needless deformation
    E_C = sum_v ||v - c_v||^2                            closest valid point c_v on the target
    min  w_S E_S + w_I E_I + w_C E_C

with ``T_i`` the affine part of triangle ``i``'s deformation (the frame operator of
:mod:`kagura.nodes.mesh.gradient`); ``w_C`` rises over the iterations
(:func:`deform_source_to_target`).

Decisions where the seed and the paper leave a choice
-----------------------------------------------------
- Weights follow Sumner & Popovic: ``w_S = 1``, ``w_I = 0.001``, ``w_C`` = 0 in the first
  solve, then geometrically from 1 to 5000 over the remaining iterations.
- The closest valid point of a source vertex is the nearest target vertex or triangle
  centroid whose normal is within 90 degrees of the source vertex normal (a sampled
  surface, not an exact point-to-triangle projection).
- Pairing keeps, for every target triangle, the closest compatible source triangle, and for
  every source triangle the closest compatible target triangle (both directions, as the
  paper does), within ``max_distance`` (default 2.5 mean edge lengths).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from kagura.runner.errors import InputError
from kagura.runner.yamlines import read_yaml

from .gradient import frame_operator, triangle_normals
from .solver import factorize

__all__ = [
    "read_markers",
    "check_markers",
    "vertex_normals",
    "triangle_adjacency",
    "deform_source_to_target",
    "pair_triangles",
    "marker_correspondence",
    "markers_to_json",
]


def read_markers(path):
    """Read marker vertex pairs from a YAML or JSON file.

    Accepted forms: a list of ``[source_vertex, target_vertex]`` pairs, a list of
    ``{source: i, target: j}`` mappings, or either of these under a top-level ``markers:``
    key.

    Returns
    -------
    markers : np.ndarray [shape=(K, 2), int]
    lines : list of int
        1-based line of each marker in the file, for error messages.

    Raises
    ------
    InputError
        Naming the file and line of a malformed entry.
    """
    path = Path(path)
    doc = read_yaml(path, what="marker file")          # JSON is YAML
    root, at = doc.data, ()
    if root is None:
        raise InputError(f"{path}: the marker file is empty")
    if isinstance(root, dict):
        if "markers" not in root:
            raise InputError(f"{doc.where()}: expected a list of marker pairs or a 'markers:' key")
        root, at = root["markers"], ("markers",)
    if not isinstance(root, list):
        raise InputError(f"{doc.where(*at)}: expected a list of marker pairs")
    markers, lines = [], []
    for i, value in enumerate(root):
        line = doc.line(*at, i)
        if isinstance(value, dict):
            value = [value.get("source"), value.get("target")]
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in value)):
            raise InputError(f"{path}:{line}: a marker must be [source_vertex, target_vertex] "
                             f"(two integers) or {{source: i, target: j}}, got {value!r}")
        markers.append(value)
        lines.append(line)
    if not markers:
        raise InputError(f"{path}: the marker list is empty; give at least one source/target pair")
    return np.asarray(markers, dtype=np.int64), lines


def check_markers(markers, n_source, n_target, *, where="markers", lines=None):
    """Raise :class:`InputError` if a marker is out of range or a source vertex repeats."""
    m = np.asarray(markers, dtype=np.int64).reshape(-1, 2)
    if len(m) == 0:
        raise InputError(f"{where}: no markers given; marker correspondence needs at least one pair")

    def at(i):
        return f"{where}:{lines[i]}" if lines is not None else f"{where} (marker {i})"

    for side, n, col in (("source", n_source, 0), ("target", n_target, 1)):
        bad = np.flatnonzero((m[:, col] < 0) | (m[:, col] >= n))
        if len(bad):
            i = int(bad[0])
            raise InputError(f"{at(i)}: {side} vertex {int(m[i, col])} is out of range "
                             f"(the {side} mesh has {n} vertices)")
    _, first, counts = np.unique(m[:, 0], return_index=True, return_counts=True)
    if (counts > 1).any():
        dup = int(m[first[np.argmax(counts > 1)], 0])
        rows = np.flatnonzero(m[:, 0] == dup)
        if len(np.unique(m[rows, 1])) > 1:
            raise InputError(f"{at(int(rows[1]))}: source vertex {dup} is paired with several "
                             "target vertices")
    return m


def vertex_normals(points, triangles):
    """Area-weighted unit vertex normals [shape=(V, 3)]."""
    n = triangle_normals(points, triangles, normalize=False)
    out = np.zeros((len(points), 3))
    for k in range(3):
        np.add.at(out, np.asarray(triangles)[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def triangle_adjacency(triangles):
    """Pairs of triangles that share an edge [shape=(E, 2)], each pair once."""
    t = np.asarray(triangles, dtype=np.int64)
    F = len(t)
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    edges.sort(axis=1)
    owner = np.tile(np.arange(F), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order], owner[order]
    same = (e[1:] == e[:-1]).all(axis=1)
    pairs = np.stack([o[:-1][same], o[1:][same]], axis=1)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def _closest_valid(tree, sample_normals, points, normals, k=8):
    """Nearest sample whose normal is within 90 degrees; returns (index, ok mask)."""
    k = min(k, tree.n)
    _, idx = tree.query(points, k=k)
    idx = idx.reshape(len(points), k)
    ok = np.einsum("nkc,nc->nk", sample_normals[idx], normals) > 0.0
    first = np.argmax(ok, axis=1)
    found = ok[np.arange(len(points)), first]
    return idx[np.arange(len(points)), first], found


def deform_source_to_target(source_points, source_triangles, target_points, target_triangles,
                            markers, *, iterations=5, w_smooth=1.0, w_identity=0.001,
                            w_closest=(1.0, 5000.0)):
    """Deform the source mesh onto the target (Sumner & Popovic 2004, sec. 5.1).

    Parameters
    ----------
    source_points : np.ndarray [shape=(Vs, 3)]
    source_triangles : np.ndarray [shape=(Fs, 3), int]
    target_points : np.ndarray [shape=(Vt, 3)]
    target_triangles : np.ndarray [shape=(Ft, 3), int]
    markers : np.ndarray [shape=(K, 2), int]
        ``(source_vertex, target_vertex)`` pairs, held as hard constraints.
    iterations : int
        Total solves; the first has no closest-point term.
    w_smooth, w_identity : float
    w_closest : (float, float)
        First and last closest-point weight of the iterations after the first.

    Returns
    -------
    deformed : np.ndarray [shape=(Vs, 3)]
    """
    src = np.asarray(source_points, dtype=np.float64)
    tri = np.asarray(source_triangles, dtype=np.int64)
    tgt = np.asarray(target_points, dtype=np.float64)
    m = check_markers(markers, len(src), len(tgt))
    Vs, Fs = len(src), len(tri)
    A, y_rest = frame_operator(src, tri)                       # (3Fs, Vs + Fs)
    adj = triangle_adjacency(tri)
    D = sp.csr_matrix((np.r_[np.ones(len(adj)), -np.ones(len(adj))],
                       (np.r_[np.arange(len(adj)), np.arange(len(adj))], np.r_[adj[:, 0], adj[:, 1]])),
                      shape=(len(adj), Fs))
    S = sp.kron(D, sp.eye(3), format="csr") @ A               # smoothness rows: T_i - T_j
    ident = np.tile(np.eye(3), (Fs, 1))                        # identity blocks, (3Fs, 3)
    n_unknown = Vs + Fs
    fixed = np.zeros(n_unknown, dtype=bool)
    fixed[m[:, 0]] = True
    free = np.flatnonzero(~fixed)
    y_fixed = tgt[m[:, 1]]
    fixed_idx = m[:, 0]
    base = w_smooth * (S.T @ S) + w_identity * (A.T @ A)
    base_rhs = w_identity * (A.T @ ident)
    tgt_tri = np.asarray(target_triangles, dtype=np.int64)
    samples = np.concatenate([tgt, tgt[tgt_tri].mean(axis=1)])
    sample_n = np.concatenate([vertex_normals(tgt, tgt_tri), triangle_normals(tgt, tgt_tri)])
    tree = cKDTree(samples)
    wcs = [0.0] + list(np.geomspace(w_closest[0], w_closest[1], max(iterations - 1, 1)))[: iterations - 1]
    y = y_rest.copy()
    y[fixed_idx] = y_fixed
    for wc in wcs:
        Nmat = base.copy()
        rhs = base_rhs.copy()
        if wc > 0:
            cur = y[:Vs]
            idx, ok = _closest_valid(tree, sample_n, cur, vertex_normals(cur, tri))
            wvec = np.zeros(n_unknown)
            wvec[:Vs] = wc * ok
            Nmat = Nmat + sp.diags(wvec)
            c = np.zeros((n_unknown, 3))
            c[:Vs] = samples[idx]
            rhs = rhs + wvec[:, None] * c
        Nmat = sp.csr_matrix(Nmat)
        Nff = Nmat[free][:, free]
        Nfx = Nmat[free][:, fixed_idx]
        solve, _ = factorize(Nff)
        y[free] = solve(rhs[free] - Nfx @ y_fixed)
        y[fixed_idx] = y_fixed
    return y[:Vs]


def pair_triangles(source_points, source_triangles, target_points, target_triangles, *,
                   max_distance=None, k=8):
    """Pair triangles by centroid distance with compatible normals (Sumner & Popovic, sec. 5.2).

    Parameters
    ----------
    source_points : np.ndarray [shape=(Vs, 3)]
        The source deformed onto the target (:func:`deform_source_to_target`).
    source_triangles : np.ndarray [shape=(Fs, 3), int]
    target_points : np.ndarray [shape=(Vt, 3)]
    target_triangles : np.ndarray [shape=(Ft, 3), int]
    max_distance : float or None
        Largest centroid distance of a pair; None: 2.5 times the mean edge length of the
        coarser mesh.

    Returns
    -------
    pairs : np.ndarray [shape=(P, 2), int], ``(target_triangle, source_triangle)``
    """
    sp_, st = np.asarray(source_points, dtype=np.float64), np.asarray(source_triangles)
    tp, tt = np.asarray(target_points, dtype=np.float64), np.asarray(target_triangles)
    cs, ct = sp_[st].mean(axis=1), tp[tt].mean(axis=1)
    ns, nt = triangle_normals(sp_, st), triangle_normals(tp, tt)
    if max_distance is None:
        def mean_edge(p, t):
            return float(np.linalg.norm(p[t] - p[np.roll(t, 1, axis=1)], axis=2).mean())
        max_distance = 2.5 * max(mean_edge(sp_, st), mean_edge(tp, tt))
    out = []
    for (qc, qn, tree_c, tree_n, flip) in ((ct, nt, cs, ns, False), (cs, ns, ct, nt, True)):
        tree = cKDTree(tree_c)
        kk = min(k, len(tree_c))
        dist, idx = tree.query(qc, k=kk, distance_upper_bound=max_distance)
        dist, idx = dist.reshape(len(qc), kk), idx.reshape(len(qc), kk)
        valid = np.isfinite(dist)
        safe = np.where(valid, idx, 0)
        ok = valid & (np.einsum("nkc,nc->nk", tree_n[safe], qn) > 0.0)
        first = np.argmax(ok, axis=1)
        has = ok[np.arange(len(qc)), first]
        q = np.flatnonzero(has)
        partner = safe[q, first[has]]
        out.append(np.stack([partner, q], axis=1) if flip else np.stack([q, partner], axis=1))
    pairs = np.unique(np.concatenate(out), axis=0)
    return pairs.astype(np.int64)


def marker_correspondence(source_points, source_triangles, target_points, target_triangles,
                          markers, *, iterations=5, max_distance=None):
    """Marker-driven correspondence: deform, then pair (Sumner & Popovic 2004, sec. 5).

    Returns
    -------
    pairs : np.ndarray [shape=(P, 2), int], ``(target_triangle, source_triangle)``
    unmatched : float
        Share of target triangles with no source triangle, in [0, 1].
    deformed : np.ndarray [shape=(Vs, 3)], the source deformed onto the target
    """
    deformed = deform_source_to_target(source_points, source_triangles, target_points,
                                       target_triangles, markers, iterations=iterations)
    pairs = pair_triangles(deformed, source_triangles, target_points, target_triangles,
                           max_distance=max_distance)
    n_t = len(target_triangles)
    unmatched = 1.0 - len(np.unique(pairs[:, 0])) / n_t if n_t else 0.0
    return pairs, float(unmatched), deformed


def markers_to_json(markers):
    """Markers as a JSON string (the form :func:`read_markers` reads back)."""
    return json.dumps({"markers": np.asarray(markers).astype(int).tolist()})
