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
import re
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from kagura.runner.errors import InputError
from kagura.runner.yamlines import parse_yaml, read_text

from .gradient import frame_operator, triangle_normals
from .solver import connected_components, factorize

__all__ = [
    "read_markers",
    "check_markers",
    "vertex_normals",
    "triangle_adjacency",
    "deform_source_to_target",
    "pair_triangles",
    "marker_correspondence",
    "markers_to_json",
    "shared_edge_share",
    "vertex_identity_pairs",
    "fill_unmatched",
    "similarity_transform",
    "apply_alignment",
    "choose_alignment",
    "unmatched_share",
    "same_part_pairs",
    "describe_alignment",
]


_PAIR = re.compile(r"^\s*(-?\d+)\s*:\s*(-?\d+)\s*$")      # ``source:target``, the common text form


def _pair_text(text):
    """``(s, t)`` of a ``source:target`` entry (a YAML list item's text too), else None."""
    m = _PAIR.match(re.sub(r"^\s*-\s+", "", text).strip().strip("'\""))
    return (int(m.group(1)), int(m.group(2))) if m else None


def read_markers(path):
    """Read marker vertex pairs from a text, YAML or JSON file.

    Accepted forms: lines ``source:target`` (the form of other Deformation Transfer tools;
    blank lines and ``#`` comments skipped), a list of ``[source_vertex, target_vertex]``
    pairs, a list of ``{source: i, target: j}`` mappings, a list of ``"source:target"``
    strings, or any of the lists under a top-level ``markers:`` key.

    YAML 1.1 reads an unquoted ``12:34`` as the sexagesimal number 754, so list items are
    taken from their text when it has the ``source:target`` form.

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
    text = read_text(path, what="marker file")
    rows = text.splitlines()
    body = [(i, r) for i, r in enumerate(rows, 1) if r.strip() and not r.lstrip().startswith("#")]
    if body and all(_PAIR.match(r) for _, r in body):
        return np.asarray([_pair_text(r) for _, r in body], dtype=np.int64), [i for i, _ in body]
    doc = parse_yaml(text, str(path))                  # JSON is YAML
    root, at = doc.data, ()
    if root is None:
        raise InputError(f"{path}: the marker file is empty")
    if isinstance(root, dict):
        if "markers" not in root:
            raise InputError(f"{doc.where()}: expected a list of marker pairs or a 'markers:' key")
        root, at = root["markers"], ("markers",)
    if not isinstance(root, list):
        raise InputError(f"{doc.where(*at)}: expected a list of marker pairs (or lines source:target)")
    markers, lines = [], []
    for i, value in enumerate(root):
        line = doc.line(*at, i)
        if isinstance(value, dict):
            value = [value.get("source"), value.get("target")]
        elif isinstance(value, (int, str)) and not isinstance(value, bool) and line and line <= len(rows):
            pair = _pair_text(rows[line - 1])
            value = list(pair) if pair else value
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in value)):
            raise InputError(f"{path}:{line}: a marker must be [source_vertex, target_vertex] "
                             f"(two integers), {{source: i, target: j}} or source:target, got {value!r}")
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
    # the smoothness and identity terms leave a part's translation free: a part no marker
    # touches (an eyeball) would be placed by the factorisation of a singular matrix in the
    # first solve, anywhere. A faint pull holds it; after the first solve it is moved as its
    # surroundings moved (the mean displacement of the nearest vertex of a marked part), the
    # one translation among the equally good ones that keeps it in place on the face
    labels, _ = connected_components(Vs, tri)
    loose = ~np.isin(labels, labels[m[:, 0]])
    w_loose = np.zeros(n_unknown)
    w_loose[:Vs] = 1e-6 * loose
    base = base + sp.diags(w_loose)
    anchor = y_rest.copy()
    tgt_tri = np.asarray(target_triangles, dtype=np.int64)
    samples = np.concatenate([tgt, tgt[tgt_tri].mean(axis=1)])
    sample_n = np.concatenate([vertex_normals(tgt, tgt_tri), triangle_normals(tgt, tgt_tri)])
    tree = cKDTree(samples)
    wcs = [0.0] + list(np.geomspace(w_closest[0], w_closest[1], max(iterations - 1, 1)))[: iterations - 1]
    y = y_rest.copy()
    y[fixed_idx] = y_fixed
    for it, wc in enumerate(wcs):
        Nmat = base.copy()
        rhs = base_rhs + w_loose[:, None] * anchor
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
        if it == 0 and loose.any():
            y, anchor = _follow_surroundings(y, y_rest, src, tri, labels, loose)
    return y[:Vs]


def _follow_surroundings(y, y_rest, points, triangles, labels, loose):
    """Translate every loose part (vertices and its triangles' fourth vertices) by the mean
    displacement of the nearest vertex of a marked part; returns ``(y, y)`` (the new anchor)."""
    Vs = len(points)
    fixed = np.flatnonzero(~loose)
    tree = cKDTree(points[fixed])
    y = y.copy()
    tri_label = labels[np.asarray(triangles)[:, 0]]
    for lab in np.unique(labels[loose]):
        members = np.flatnonzero(labels == lab)
        _, near = tree.query(points[members])
        shift = (y[fixed[near]] - y_rest[fixed[near]]).mean(axis=0) - (y[members] - y_rest[members]).mean(axis=0)
        y[members] += shift
        y[Vs + np.flatnonzero(tri_label == lab)] += shift
    return y, y.copy()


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
                          markers, *, iterations=5, max_distance=None, fill=True):
    """Marker-driven correspondence: deform, then pair (Sumner & Popovic 2004, sec. 5).

    fill : bool
        Give every target triangle left without a partner its closest valid source triangle
        (:func:`fill_unmatched`), so none keeps the identity gradient.

    Returns
    -------
    pairs : np.ndarray [shape=(P, 2), int], ``(target_triangle, source_triangle)``
    unmatched : float
        Share of target triangles with no source triangle, in [0, 1] (0 with `fill`).
    deformed : np.ndarray [shape=(Vs, 3)], the source deformed onto the target
    """
    deformed = deform_source_to_target(source_points, source_triangles, target_points,
                                       target_triangles, markers, iterations=iterations)
    pairs = pair_triangles(deformed, source_triangles, target_points, target_triangles,
                           max_distance=max_distance)
    pairs = same_part_pairs(pairs, source_triangles, len(source_points), target_triangles, len(target_points))
    if fill:
        pairs, _ = fill_unmatched(pairs, deformed, source_triangles, target_points, target_triangles)
    return pairs, unmatched_share(pairs, len(target_triangles)), deformed


def same_part_pairs(pairs, source_triangles, n_source, target_triangles, n_target):
    """Pairs between corresponding parts only (connected components: the face, each eyeball).

    A source part corresponds to the target part most of its pairs reach, and a target part
    to the source part most of its pairs come from; a pair that is neither (an eyeball's
    triangle next to the lid, paired with it by distance) would mix a still eyeball into
    the moving lid.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        return pairs
    ls, ns = connected_components(n_source, source_triangles)
    lt, nt = connected_components(n_target, target_triangles)
    ps = ls[np.asarray(source_triangles)[pairs[:, 1], 0]]
    pt = lt[np.asarray(target_triangles)[pairs[:, 0], 0]]
    votes = np.zeros((ns, nt), dtype=np.int64)
    np.add.at(votes, (ps, pt), 1)
    keep = (votes.argmax(axis=1)[ps] == pt) | (votes.argmax(axis=0)[pt] == ps)
    return pairs[keep]


def unmatched_share(pairs, n_target):
    """Share of the `n_target` target triangles that no pair names, in [0, 1]."""
    return float(1.0 - len(np.unique(np.asarray(pairs)[:, 0])) / n_target) if n_target else 0.0


def markers_to_json(markers):
    """Markers as a JSON string (the form :func:`read_markers` reads back)."""
    return json.dumps({"markers": np.asarray(markers).astype(int).tolist()})


# --------------------------------------------------------------------------- same vertices, other triangles
def _edges(triangles):
    """Every triangle's three edges, sorted ``(a, b)`` with the third vertex and the owner."""
    t = np.asarray(triangles, dtype=np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    third = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    return np.sort(e, axis=1), third, np.tile(np.arange(len(t)), 3)


def shared_edge_share(source_triangles, target_triangles, n_vertices):
    """Share of the target's edges that are also the source's, in [0, 1].

    Two triangulations of the same polygons share every polygon edge and differ only in the
    diagonals (a quad mesh split along other diagonals shares about 2/3 of its edges, an
    unrelated mesh with the same vertex count almost none), so this tells "same vertex order,
    other triangulation" from "another mesh".
    """
    es, _, _ = _edges(source_triangles)
    et, _, _ = _edges(target_triangles)
    ks = np.unique(es[:, 0] * n_vertices + es[:, 1])
    kt = np.unique(et[:, 0] * n_vertices + et[:, 1])
    return float(np.isin(kt, ks).mean()) if len(kt) else 0.0


def vertex_identity_pairs(points, source_triangles, target_triangles):
    """Triangle correspondence of two triangulations of the same vertices.

    A target triangle takes every source triangle that shares one of its edges, whose third
    vertex is joined to its own by an edge (of either mesh: both lie in one polygon) and lies
    on the same side of the shared edge: the source triangles it overlaps. The edge test keeps
    a neighbour across a sharp fold (closed lips, where the same-side test alone is fooled)
    out. A triangle of the other mesh that shares no edge with it is left to
    :func:`fill_unmatched`.

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)], positions of the shared vertices (the target's)
    source_triangles : np.ndarray [shape=(Fs, 3), int]
    target_triangles : np.ndarray [shape=(Ft, 3), int]

    Returns
    -------
    pairs : np.ndarray [shape=(P, 2), int64], ``(target_triangle, source_triangle)``
    """
    p = np.asarray(points, dtype=np.float64)
    V = len(p)
    es, ds, os_ = _edges(source_triangles)
    et, ct, ot = _edges(target_triangles)
    ks, kt = es[:, 0] * V + es[:, 1], et[:, 0] * V + et[:, 1]
    order = np.argsort(ks, kind="stable")
    ks, ds, os_ = ks[order], ds[order], os_[order]
    lo, hi = np.searchsorted(ks, kt, "left"), np.searchsorted(ks, kt, "right")
    n = hi - lo
    q = np.repeat(np.arange(len(kt)), n)                      # target edge of every candidate
    j = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + np.repeat(lo, n)
    a, b = p[et[q, 0]], p[et[q, 1]]
    same = ct[q] == ds[j]
    side = np.einsum("nc,nc->n", np.cross(b - a, p[ct[q]] - a), np.cross(b - a, p[ds[j]] - a))
    cd = np.sort(np.stack([ct[q], ds[j]], axis=1), axis=1)
    joined = np.isin(cd[:, 0] * V + cd[:, 1], np.concatenate([ks, kt]))
    keep = same | ((side > 0) & joined)
    pairs = np.stack([ot[q[keep]], os_[j[keep]]], axis=1)
    return np.unique(pairs, axis=0).astype(np.int64)


def fill_unmatched(pairs, source_points, source_triangles, target_points, target_triangles, *, k=16):
    """Give every target triangle without a source triangle its closest valid one.

    The closest source triangle (centroid distance, the source fitted onto the target) of
    the corresponding part (the source part most of the target part's pairs come from:
    :func:`same_part_pairs`) whose normal is within 90 degrees of the target triangle's, at any
    distance; where none of the `k` nearest is compatible, the nearest. So no target triangle
    is left to the identity gradient, where Deformation Transfer would hold it at rest while
    its neighbours move.

    Returns
    -------
    pairs : np.ndarray [shape=(P', 2), int64], `pairs` and one pair per filled triangle
    n_filled : int
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    tt = np.asarray(target_triangles, dtype=np.int64)
    todo = np.setdiff1d(np.arange(len(tt)), pairs[:, 0])
    if len(todo) == 0:
        return pairs, 0
    sp_, st = np.asarray(source_points, dtype=np.float64), np.asarray(source_triangles, dtype=np.int64)
    tp = np.asarray(target_points, dtype=np.float64)
    ls, ns = connected_components(len(sp_), st)
    lt, nt = connected_components(len(tp), tt)
    ls, lt = ls[st[:, 0]], lt[tt[:, 0]]                       # part of every triangle
    votes = np.zeros((nt, ns), dtype=np.int64)
    np.add.at(votes, (lt[pairs[:, 0]], ls[pairs[:, 1]]), 1)
    part = np.where(votes.max(axis=1) > 0, votes.argmax(axis=1), -1)   # -1: any source part
    cs, ns_ = sp_[st].mean(axis=1), triangle_normals(sp_, st)
    ct, nt_ = tp[tt].mean(axis=1), triangle_normals(tp, tt)
    pick = np.empty(len(todo), dtype=np.int64)
    for p in np.unique(part[lt[todo]]):
        sel = todo[part[lt[todo]] == p]
        cand = np.arange(len(st)) if p < 0 else np.flatnonzero(ls == p)
        tree = cKDTree(cs[cand])
        kk = min(k, len(cand))
        _, idx = tree.query(ct[sel], k=kk)
        idx = cand[idx.reshape(len(sel), kk)]
        ok = np.einsum("nkc,nc->nk", ns_[idx], nt_[sel]) > 0.0
        pick[part[lt[todo]] == p] = idx[np.arange(len(sel)), np.argmax(ok, axis=1)]   # first compatible, else nearest
    filled = np.concatenate([pairs, np.stack([todo, pick], axis=1)])
    return filled[np.lexsort((filled[:, 1], filled[:, 0]))], int(len(todo))


# --------------------------------------------------------------------------- alignment
def similarity_transform(source, target, *, scale=True):
    """The rotation, scale and translation that best carry `source` points onto `target`
    (Umeyama 1991, eq. 40-42; Kabsch with ``scale=False``).

    Minimises ``sum_i |s R x_i + t - y_i|^2`` over rotations R (det +1), s > 0 and t.

    Parameters
    ----------
    source, target : np.ndarray [shape=(N, 3)], N >= 3 corresponding points, not all on a line

    Returns
    -------
    alignment : np.ndarray [shape=(4, 4)], ``[[s R, t], [0, 1]]``
    """
    x = np.asarray(source, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    U, S, Vt = np.linalg.svd(yc.T @ xc / len(x))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    var = (xc ** 2).sum() / len(x)
    s = float((S * np.diag(D)).sum() / var) if scale and var > 0 else 1.0
    out = np.eye(4)
    out[:3, :3] = s * R
    out[:3, 3] = my - s * R @ mx
    return out


def apply_alignment(alignment, points, offsets=None):
    """Points (and offsets, which only turn and scale) carried by a 4x4 similarity.

    Parameters
    ----------
    alignment : np.ndarray [shape=(4, 4)]
    points : np.ndarray [shape=(V, 3)]
    offsets : np.ndarray [shape=(K, V, 3)] or None

    Returns
    -------
    points [shape=(V, 3)], offsets [shape=(K, V, 3)] or None
    """
    A = np.asarray(alignment, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64) @ A[:3, :3].T + A[:3, 3]
    return pts, (None if offsets is None else np.asarray(offsets, dtype=np.float64) @ A[:3, :3].T)


def _rms(x, y):
    return float(np.sqrt(((np.asarray(x) - np.asarray(y)) ** 2).sum(axis=1).mean()))


def choose_alignment(source, target, mode="auto", *, where="markers", min_gain=2.0, min_offset=0.1):
    """The rigid or similarity alignment of the source to the target from corresponding
    points (the markers, or every vertex of two meshes with the same vertex order).

    Parameters
    ----------
    source, target : np.ndarray [shape=(N, 3)]
    mode : ``"auto"`` (a similarity, applied only where the points lie apart by more than
        `min_offset` of the target points' spread (their RMS distance from their centroid)
        and it cuts that distance by `min_gain` or more: two faces in one frame, which differ
        by their shapes, are left alone), ``"similarity"``, ``"rigid"`` (no scale) or ``"none"``
    where : str, how the points are named in messages

    Returns
    -------
    alignment : np.ndarray [shape=(4, 4)] or None (not applied)
    residual : (float, float), RMS distance of the points before and after it (after = before
        when it is not applied), in the target's units
    """
    x = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    y = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    before = _rms(x, y) if len(x) else 0.0
    if mode == "none":
        return None, (before, before)
    if mode not in ("auto", "rigid", "similarity"):
        raise InputError(f"align must be auto, similarity, rigid or none, got {mode!r}")
    sv = np.linalg.svd(x - x.mean(axis=0), compute_uv=False) if len(x) >= 3 else np.zeros(3)
    if len(x) < 3 or sv[1] <= 1e-9 * max(sv[0], 1e-300):
        if mode == "auto":
            return None, (before, before)
        raise InputError(f"{where}: a {mode} alignment needs at least 3 marker pairs not on one line "
                         f"(got {len(x)})")
    A = similarity_transform(x, y, scale=mode != "rigid")
    after = _rms(apply_alignment(A, x)[0], y)
    spread = float(np.sqrt(((y - y.mean(axis=0)) ** 2).sum(axis=1).mean()))
    if mode == "auto" and not (before > min_gain * after and before > min_offset * spread):
        return None, (before, before)
    return A, (before, after)


def describe_alignment(alignment):
    """``scale 0.01, rotation 30.0 deg, translation [..]`` of a 4x4 similarity."""
    A = np.asarray(alignment, dtype=np.float64)
    s = float(np.cbrt(np.linalg.det(A[:3, :3])))
    R = A[:3, :3] / s
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
    return f"scale {s:.4g}, rotation {angle:.1f} deg, translation {np.round(A[:3, 3], 4).tolist()}"
