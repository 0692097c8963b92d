"""PNG figures of Character Transfer: error heat maps (seed fig. 3.7), the region segmentation
(fig. 3.4) and linear vs polar blending (fig. 3.5).

Meshes are drawn as seen from the front (x right, y up; the demo faces look along +z), with
triangles sorted back to front so that eyeballs and lips that curl forward stay visible.
matplotlib is imported inside the functions (Agg backend): importing this module is cheap.
"""
from __future__ import annotations

import numpy as np

__all__ = ["plot_error_maps", "plot_regions", "plot_blending", "plot_suggestion_curve"]


def _figure(n_panels, *, size=3.2):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, n_panels, figsize=(size * n_panels, size * 1.15), squeeze=False)
    for ax in axes[0]:
        ax.set_aspect("equal")
        ax.axis("off")
    return plt, fig, axes[0]


def _save(plt, fig, path, title=""):
    """Title, write as PNG and close a figure; returns `path`."""
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def _draw(ax, points, triangles, face_values, *, cmap, vmin=None, vmax=None, edge=False):
    from matplotlib.collections import PolyCollection

    p = np.asarray(points)
    t = np.asarray(triangles)
    order = np.argsort(p[t, 2].mean(axis=1))           # painter's algorithm along +z
    polys = p[t[order]][:, :, :2]
    col = PolyCollection(polys, array=np.asarray(face_values)[order], cmap=cmap,
                         edgecolors="k" if edge else "face", linewidths=0.05 if edge else 0.2)
    col.set_clim(vmin, vmax)
    ax.add_collection(col)
    ax.set_xlim(p[:, 0].min(), p[:, 0].max())
    ax.set_ylim(p[:, 1].min(), p[:, 1].max())
    return col


def plot_error_maps(path, rest, triangles, results, truth, *, title=""):
    """Per-vertex error heat maps, one panel per method (seed fig. 3.7).

    Parameters
    ----------
    path : str or Path
        PNG to write.
    rest : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    results : dict of str -> np.ndarray [shape=(V, 3)]
        Offsets of each method for one expression, e.g. ``{"DT": ..., "CT": ...}``.
    truth : np.ndarray [shape=(V, 3)]
        The artist's offsets.
    """
    panels = {"artist": truth, **results}
    plt, fig, axes = _figure(len(panels) + len(results))
    errs = {k: np.linalg.norm(v - truth, axis=1) for k, v in results.items()}
    vmax = max(float(e.max()) for e in errs.values()) or 1.0
    t = np.asarray(triangles)
    shade = np.linalg.norm(np.asarray(truth), axis=1)
    i = 0
    for name, off in panels.items():
        _draw(axes[i], rest + off, t, shade[t].mean(axis=1) if name == "artist"
              else np.linalg.norm(off, axis=1)[t].mean(axis=1), cmap="Greys", vmin=0, vmax=shade.max() or 1)
        axes[i].set_title(f"{name} (shape)", fontsize=9)
        i += 1
    for name, e in errs.items():
        col = _draw(axes[i], rest + results[name], t, e[t].mean(axis=1), cmap="jet", vmin=0, vmax=vmax)
        rmse = float(np.sqrt((e ** 2).mean()))
        axes[i].set_title(f"{name} error, RMSE {rmse:.3f}", fontsize=9)
        i += 1
    fig.colorbar(col, ax=list(axes[-len(errs):]), shrink=0.7, label="error (cm)")
    return _save(plt, fig, path, title)


def plot_regions(path, rest, triangles, labels_by_name, *, title=""):
    """Region segmentations side by side (seed fig. 3.4).

    Parameters
    ----------
    labels_by_name : dict of str -> np.ndarray [shape=(F,), int]
        e.g. one entry per tree level, or automatic vs hand-made.
    """
    plt, fig, axes = _figure(len(labels_by_name))
    for ax, (name, lab) in zip(axes, labels_by_name.items()):
        lab = np.asarray(lab)
        # scramble colours so neighbouring region numbers do not get neighbouring hues
        perm = np.random.default_rng(3).permutation(int(lab.max()) + 1)
        _draw(ax, rest, triangles, perm[lab], cmap="tab20", vmin=0, vmax=max(19, int(lab.max())), edge=False)
        ax.set_title(f"{name} ({int(lab.max()) + 1} regions)", fontsize=9)
    return _save(plt, fig, path, title)


def plot_blending(path, rest, triangles, shapes, flipped, *, title=""):
    """Linear vs polar blending on one expression (seed fig. 3.5).

    Parameters
    ----------
    shapes : dict of str -> np.ndarray [shape=(V, 3)], offsets per panel
    flipped : dict of str -> np.ndarray [shape=(F,), bool], triangles to mark in red
    """
    plt, fig, axes = _figure(len(shapes))
    t = np.asarray(triangles)
    for ax, (name, off) in zip(axes, shapes.items()):
        p = rest + off
        bad = np.asarray(flipped.get(name, np.zeros(len(t), bool)))
        n = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
        shade = np.abs(n[:, 2]) / np.maximum(np.linalg.norm(n, axis=1), 1e-12)
        vals = np.where(bad, 1.1, 0.2 + 0.7 * shade)
        _draw(ax, p, t, vals, cmap=_shade_cmap(), vmin=0, vmax=1.1)
        ax.set_title(f"{name}: {int(bad.sum())} flipped or collapsed", fontsize=9)
    return _save(plt, fig, path, title)


def _shade_cmap():
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("shade_red", [(0, "#202020"), (0.82, "#f0f0f0"),
                                                           (0.83, "#ff0000"), (1, "#ff0000")])


def plot_suggestion_curve(path, curves, *, ylabel="RMSE over all expressions (cm)", title=""):
    """Error after adding 0, 1, 2 ... training examples, one line per ordering.

    Parameters
    ----------
    curves : dict of str -> (x, y, y_low, y_high) with y_low/y_high None for a single order
    """
    plt, fig, axes = _figure(1, size=4.5)
    ax = axes[0]
    ax.axis("on")
    ax.set_aspect("auto")
    for name, (x, y, lo, hi) in curves.items():
        ax.plot(x, y, marker="o", label=name)
        if lo is not None:
            ax.fill_between(x, lo, hi, alpha=0.2)
    ax.set_xlabel("training examples added")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path
