"""Evaluation of Character Transfer against artist ground truth (seed Tables 3.1 and 3.2).

- Table 3.1: RMSE over all vertices of held-out expressions vs. the artist's sculpts, per
  method (Deformation Transfer, Character Transfer with hand-made regions, Character
  Transfer), per expression and on average.
- Table 3.2: RMSE over all vertices and frames of a 270-frame random animation of all
  blendshapes, each method's rig against the artist's rig driven by the same weights.
- Inverted triangles (fig. 3.5): triangles whose normal points away (more than 90 degrees)
  from the same triangle in the artist's sculpt, and collapsed triangles (area below 20% of
  the artist's).

RMSE is ``sqrt(mean_v |x_v - y_v|^2)`` over vertices (and frames), in the mesh's units (cm
for the demo). The seed does not define its RMSE further; this is the usual reading.
"""
from __future__ import annotations

import numpy as np

from .gradient import triangle_areas, triangle_normals

__all__ = [
    "rmse",
    "flipped_triangles",
    "collapsed_triangles",
    "random_animation",
    "animation_rmse",
    "heldout_table",
]


def rmse(offsets, truth):
    """Root mean square vertex distance [float] between two offset (or position) arrays.

    Parameters
    ----------
    offsets, truth : np.ndarray [shape=(..., V, 3)]
    """
    d = np.asarray(offsets, dtype=np.float64) - np.asarray(truth, dtype=np.float64)
    return float(np.sqrt((d ** 2).sum(axis=-1).mean()))


def flipped_triangles(rest, triangles, offsets, truth):
    """Triangles of ``rest + offsets`` facing away from the same triangle of ``rest + truth``.

    Returns
    -------
    mask : np.ndarray [shape=(F,), bool]
    """
    a = triangle_normals(rest + offsets, triangles)
    b = triangle_normals(rest + truth, triangles)
    return np.einsum("fc,fc->f", a, b) < 0.0


def collapsed_triangles(rest, triangles, offsets, truth, *, ratio=0.2):
    """Triangles of ``rest + offsets`` with less than `ratio` of the truth's area [shape=(F,), bool]."""
    return triangle_areas(rest + offsets, triangles) < ratio * triangle_areas(rest + truth, triangles)


def random_animation(n_shapes, *, n_frames=270, seed=0, key_every=10, active=0.35):
    """Random blendshape weights [shape=(n_frames, n_shapes)] in [0, 1] (seed Table 3.2).

    Every `key_every` frames each shape gets a new random key (non-zero with probability
    `active`); weights are interpolated with a smoothstep between keys, so the animation
    moves like a face rather than flickering.
    """
    rng = np.random.default_rng(seed)
    n_keys = n_frames // key_every + 2
    keys = rng.uniform(0, 1, (n_keys, n_shapes)) * (rng.uniform(0, 1, (n_keys, n_shapes)) < active)
    f = np.arange(n_frames) / key_every
    i = np.floor(f).astype(int)
    t = f - i
    t = t * t * (3 - 2 * t)
    return (1 - t)[:, None] * keys[i] + t[:, None] * keys[i + 1]


def animation_rmse(offsets, truth, weights, *, chunk=30):
    """RMSE over all vertices and frames between two rigs driven by the same weights.

    Parameters
    ----------
    offsets, truth : np.ndarray [shape=(K, V, 3)]
        Blendshape offsets of the evaluated rig and of the artist's rig.
    weights : np.ndarray [shape=(T, K)]

    Returns
    -------
    rmse : float
    """
    diff = (np.asarray(offsets) - np.asarray(truth)).reshape(len(offsets), -1)
    w = np.asarray(weights, dtype=np.float64)
    total = 0.0
    for s in range(0, len(w), chunk):
        frames = w[s:s + chunk] @ diff                    # (t, V*3)
        total += float((frames ** 2).sum())
    n_vertices = diff.shape[1] // 3
    return float(np.sqrt(total / (len(w) * n_vertices)))


def heldout_table(names, heldout, truth, methods):
    """Per-expression RMSE of every method on the held-out expressions (Table 3.1).

    Parameters
    ----------
    names : list of str
        All blendshape names (K).
    heldout : list of str
        The held-out ones (not training examples).
    truth : np.ndarray [shape=(K, V, 3)]
    methods : dict of str -> np.ndarray [shape=(K, V, 3)]

    Returns
    -------
    rows : list of [name, rmse per method ...]
    mean : dict of method -> mean RMSE over the held-out expressions
    """
    rows = []
    for n in heldout:
        k = names.index(n)
        rows.append([n] + [rmse(m[k], truth[k]) for m in methods.values()])
    mean = {m: float(np.mean([r[1 + i] for r in rows])) if rows else float("nan")
            for i, m in enumerate(methods)}
    return rows, mean
