"""Hierarchical region segmentation of a target face (seed eq. 3.11-3.15, fig. 3.4).

Every target triangle i gets a feature vector ``p_i`` (eq. 3.11): the rest positions of its
three vertices (9 numbers) and their displacements in each of the M training examples
(9 M numbers). Triangles are split recursively into two clusters by 2-means (eq. 3.12-3.14),
with the geometry part and the motion part of ``p_i`` weighted per tree level (eq. 3.15):
geometry dominates the first splits (left/right, upper/lower), motion the later ones
(NOTES.md section 1, step 5). Depth 4 gives the seed's 16 regions.

Decisions where the seed is silent or garbled
---------------------------------------------
- The geometry and motion parts are each divided by their own RMS over all triangles before
  the level weights apply, so a weight of 1 means the same on a 5 cm or a 50 cm face.
- Default level weights (geometry, motion): (1, 0), (1, 0.1), (0.3, 1), (0.15, 1): the first
  two splits are geometric, the last two follow the motion of the examples.
- 2-means is deterministic: initialised by splitting along the principal axis of the
  weighted features at their mean, then Lloyd iterations. No random seed to pick.
- Regions are made connected patches: every leaf is split into its connected components
  (triangles sharing an edge) and components below ``min_size`` triangles are absorbed into
  the neighbouring region they share most edges with. A leaf that falls into several large
  patches keeps them as separate regions, so the final count may differ from ``2**depth``;
  it is reported.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from kagura.runner.errors import InputError

from .correspondence import triangle_adjacency
from .solver import thin_blas

__all__ = [
    "DEFAULT_LEVEL_WEIGHTS",
    "triangle_features",
    "two_means",
    "hierarchical_segmentation",
    "connect_regions",
    "region_vertices",
    "read_regions_file",
]

#: (geometry weight, motion weight) per tree level, top first
DEFAULT_LEVEL_WEIGHTS = ((1.0, 0.0), (1.0, 0.1), (0.3, 1.0), (0.15, 1.0))


def triangle_features(rest, triangles, example_offsets):
    """Geometry and motion parts of the feature vector of eq. 3.11.

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    example_offsets : np.ndarray [shape=(M, V, 3)]
        Training examples as displacements from `rest`.

    Returns
    -------
    geometry : np.ndarray [shape=(F, 9)]
    motion : np.ndarray [shape=(F, 9 M)]
    """
    t = np.asarray(triangles, dtype=np.int64)
    geometry = np.asarray(rest, dtype=np.float64)[t].reshape(len(t), 9)
    d = np.asarray(example_offsets, dtype=np.float64)
    motion = d[:, t].transpose(1, 0, 2, 3).reshape(len(t), -1)
    return geometry, motion


def two_means(x, *, iterations=50):
    """Deterministic 2-means of the rows of `x` (eq. 3.12-3.14).

    Parameters
    ----------
    x : np.ndarray [shape=(n, d)]

    Returns
    -------
    labels : np.ndarray [shape=(n,), int] in {0, 1}; all zero if `x` cannot be split
    """
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    if n < 2:
        return np.zeros(n, dtype=np.int64)
    c = x - x.mean(axis=0)
    if not np.any(c):
        return np.zeros(n, dtype=np.int64)
    # principal axis from the small (d x d) scatter matrix, sign fixed: deterministic
    _, vecs = np.linalg.eigh(c.T @ c)
    axis = vecs[:, -1] * (1.0 if vecs[:, -1][np.argmax(np.abs(vecs[:, -1]))] >= 0 else -1.0)
    labels = (c @ axis > 0).astype(np.int64)
    total = x.sum(axis=0)
    for _ in range(iterations):
        n1 = int(labels.sum())
        if n1 == 0 or n1 == n:
            break
        s1 = labels.astype(np.float64) @ x          # sums by a product, not boolean copies
        c0, c1 = (total - s1) / (n - n1), s1 / n1
        # nearer to c1 than to c0 <=> x . (c1 - c0) > (|c1|^2 - |c0|^2) / 2: one product per row
        new = (x @ (c1 - c0) > 0.5 * float(c1 @ c1 - c0 @ c0)).astype(np.int64)
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def hierarchical_segmentation(rest, triangles, example_offsets, *, depth=4, level_weights=None,
                              min_size=None):
    """Segment the target's triangles into regions (eq. 3.11-3.15).

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    example_offsets : np.ndarray [shape=(M, V, 3)]
        The artist's training examples as displacements from `rest`.
    depth : int
        Levels of binary splits; ``2**depth`` leaves (the seed: 4, 16 regions).
    level_weights : sequence of (float, float) or None
        (geometry, motion) weight per level; shorter lists repeat their last entry.
        None: :data:`DEFAULT_LEVEL_WEIGHTS`.
    min_size : int or None
        Connected patches smaller than this are absorbed by a neighbour; None: 15% of the
        mean leaf size.

    Returns
    -------
    labels : np.ndarray [shape=(F,), int], region of every triangle, numbered 0..R-1
    """
    t = np.asarray(triangles, dtype=np.int64)
    if depth < 0:
        raise InputError(f"segmentation depth must be >= 0, got {depth}")
    lw = list(level_weights if level_weights is not None else DEFAULT_LEVEL_WEIGHTS)
    if not lw:
        raise InputError("level_weights is empty; give one (geometry, motion) pair per level")
    for i, w in enumerate(lw):
        if len(w) != 2 or min(w) < 0 or max(w) == 0:
            raise InputError(f"level_weights[{i}] = {list(w)}: need two non-negative weights, "
                             "not both zero")
    lw += [lw[-1]] * max(0, depth - len(lw))
    geom, motion = triangle_features(rest, t, example_offsets)

    def rms(a):
        a = a - a.mean(axis=0)
        r = float(np.sqrt((a ** 2).sum(axis=1).mean())) if a.size else 0.0
        return r if r > 0 else 1.0

    geom = geom / rms(geom)
    motion = motion / rms(motion) if motion.size else motion
    labels = np.zeros(len(t), dtype=np.int64)
    with thin_blas():
        for level in range(depth):
            wg, wm = lw[level]
            feats = np.concatenate([wg * geom, wm * motion], axis=1)
            new = np.empty_like(labels)
            for leaf in np.unique(labels):
                idx = np.flatnonzero(labels == leaf)
                new[idx] = 2 * leaf + two_means(feats[idx])
            labels = new
    n_leaves = len(np.unique(labels))
    if min_size is None:
        min_size = max(1, int(0.15 * len(t) / max(n_leaves, 1)))
    return connect_regions(labels, t, min_size=min_size)


def connect_regions(labels, triangles, *, min_size=1):
    """Make every region a connected patch and absorb patches smaller than `min_size`.

    Parameters
    ----------
    labels : np.ndarray [shape=(F,), int]
    triangles : np.ndarray [shape=(F, 3), int]
    min_size : int

    Returns
    -------
    labels : np.ndarray [shape=(F,), int], renumbered 0..R-1 in order of first triangle
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    F = len(labels)
    adj = triangle_adjacency(triangles)
    while True:
        same = labels[adj[:, 0]] == labels[adj[:, 1]]
        a = adj[same]
        g = sp.coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(F, F))
        _, comp = csgraph.connected_components(g, directed=False)
        sizes = np.bincount(comp)
        small = sizes < min_size
        cross = adj[~same]
        cross = cross[comp[cross[:, 0]] != comp[cross[:, 1]]]
        pa = np.concatenate([comp[cross[:, 0]], comp[cross[:, 1]]])   # patch
        pb = np.concatenate([comp[cross[:, 1]], comp[cross[:, 0]]])   # its neighbour patch
        keep = small[pa]
        pa, pb = pa[keep], pb[keep]
        if len(pa) == 0:
            labels = comp
            break
        pairs, counts = np.unique(np.stack([pa, pb], axis=1), axis=0, return_counts=True)
        big = ~small[pairs[:, 1]]
        if big.any():
            # small patches next to a big one join it, all at once (they cannot swap)
            pairs, counts = pairs[big], counts[big]
        else:
            # only small patches touch each other: merge the smallest one, then look again
            c = pairs[np.argmin(sizes[pairs[:, 0]]), 0]
            pairs, counts = pairs[pairs[:, 0] == c], counts[pairs[:, 0] == c]
        order = np.lexsort((-counts, pairs[:, 0]))
        pairs = pairs[order]
        first = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]
        target = np.arange(len(sizes))
        target[pairs[first, 0]] = pairs[first, 1]
        labels = target[comp]
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(first)
    remap = np.empty(len(first), dtype=np.int64)
    remap[order] = np.arange(len(first))
    return remap[np.searchsorted(np.unique(labels), labels)]


def region_vertices(labels, triangles, n_vertices):
    """Vertex membership of every region (a vertex on a border belongs to both).

    Returns
    -------
    members : list of np.ndarray [shape=(n_r,), int], one per region 0..R-1
    """
    t = np.asarray(triangles, dtype=np.int64)
    labels = np.asarray(labels)
    out = []
    for r in range(int(labels.max()) + 1 if len(labels) else 0):
        out.append(np.unique(t[labels == r]))
    return out


def read_regions_file(path, *, n_triangles=None):
    """Read hand-made regions from JSON/YAML.

    Either ``{"labels": [region of triangle 0, ...], "names": [...]}`` or a mapping
    ``{region name: [triangle index, ...]}`` (triangles in no region raise an error).

    Returns
    -------
    labels : np.ndarray [shape=(F,), int64]
    names : list of str
    """
    from pathlib import Path

    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise InputError(f"{path}: cannot read regions ({e})") from None
    if not isinstance(doc, dict) or not doc:
        raise InputError(f"{path}: expected a mapping of region name -> triangle list, or labels:")
    if "labels" in doc:
        labels = np.asarray(doc["labels"])
        if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer) or (labels < 0).any():
            raise InputError(f"{path}: labels must be a list of non-negative integers")
        names = [str(n) for n in doc.get("names", [f"region{r}" for r in range(int(labels.max()) + 1)])]
        if labels.max() >= len(names):
            raise InputError(f"{path}: label {int(labels.max())} has no name ({len(names)} names)")
    else:
        names = [str(k) for k in doc]
        size = n_triangles or 1 + max((max(v) for v in doc.values() if v), default=-1)
        labels = np.full(size, -1, dtype=np.int64)
        for r, (name, tris) in enumerate(doc.items()):
            t = np.asarray(tris, dtype=np.int64)
            if len(t) and (t.min() < 0 or t.max() >= size):
                raise InputError(f"{path}: region {name!r} lists triangle {int(t.max())}, out of range 0..{size - 1}")
            labels[t] = r
        if (labels < 0).any():
            raise InputError(f"{path}: triangle {int(np.flatnonzero(labels < 0)[0])} is in no region")
    if n_triangles is not None and len(labels) != n_triangles:
        raise InputError(f"{path}: {len(labels)} triangles labelled, the mesh has {n_triangles}")
    return labels.astype(np.int64), names
