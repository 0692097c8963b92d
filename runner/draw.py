"""Draw a graph's DAG: DOT text, or SVG/PNG rendered with matplotlib (no Graphviz needed)."""
from __future__ import annotations

from pathlib import Path

import networkx as nx

from .io import atomic_path
from .spec import Graph

__all__ = ["to_dot", "draw_graph"]


def _edges(g: Graph):
    for name, inst in g.nodes.items():
        for port, ref in inst.inputs.items():
            for r in (ref if isinstance(ref, list) else [ref]):
                yield r.node, name, f"{r.port} → {port}"


def _event_sources(g: Graph) -> set:
    """Live nodes with ``poll``: their events reach every live node over the bus, not an edge."""
    return {n for n, inst in g.nodes.items() if inst.type.live and callable(getattr(inst.type.func, "poll", None))}


def to_dot(g: Graph) -> str:
    sources = _event_sources(g)
    lines = [f'digraph "{g.name}" {{', "  rankdir=LR;", '  node [shape=box, style=rounded, fontname="Helvetica"];']
    for name, inst in g.nodes.items():
        # live nodes (ticked by `kagura live`) drawn apart from the batch ones
        style = ', style="rounded,filled", fillcolor="#fde7c8"' if inst.type.live else ""
        bus = "\\nevents → every live node" if name in sources else ""
        lines.append(f'  "{name}" [label="{name}\\n{inst.type.name}{bus}"{style}];')
    for a, b, label in _edges(g):
        lines.append(f'  "{a}" -> "{b}" [label="{label}", fontsize=9];')
    lines.append("}")
    return "\n".join(lines)


def draw_graph(g: Graph, output: str | None = None) -> str:
    """Return DOT text; with `output` ending in .dot/.svg/.png, also write that file."""
    dot = to_dot(g)
    if output is None:
        return dot
    out = Path(output)
    if out.suffix == ".dot":
        with atomic_path(out) as tmp:
            tmp.write_text(dot + "\n")
        return dot
    if out.suffix not in (".svg", ".png"):
        raise ValueError(f"{output}: use a .dot, .svg or .png file name")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layers = list(nx.topological_generations(g.dag))
    pos = {}
    for x, layer in enumerate(layers):
        for y, n in enumerate(sorted(layer)):
            pos[n] = (x * 3.0, -(y - (len(layer) - 1) / 2) * 1.2)
    fig_w = max(6, 3 * len(layers))
    fig_h = max(3, 1.2 * max((len(l) for l in layers), default=1) + 1)
    fig, ax = plt.subplots(figsize=(min(fig_w, 40), min(fig_h, 40)))
    live = {n for n, inst in g.nodes.items() if inst.type.live}
    sources = _event_sources(g)
    boxes = {n: ax.text(x, y, f"{n}\n{g.nodes[n].type.name}" + ("\nevents → every live node" if n in sources else ""),
                        ha="center", va="center", fontsize=8,
                        bbox=dict(boxstyle="round,pad=0.4", fc="#fde7c8" if n in live else "#e8f0fe",
                                  ec="#d9822b" if n in live else "#3367d6"))
             for n, (x, y) in pos.items()}
    for a, b, label in _edges(g):
        # arrows end on the boxes' edges, whatever their text width
        ax.annotate("", xy=(0, 0.5), xycoords=boxes[b], xytext=(1, 0.5), textcoords=boxes[a],
                    arrowprops=dict(arrowstyle="->", color="#555", lw=1, shrinkA=2, shrinkB=2))
        (x0, y0), (x1, y1) = pos[a], pos[b]
        ax.text((x0 + x1) / 2, (y0 + y1) / 2 + 0.12, label, fontsize=7, ha="center", color="#333")
    ax.set_xlim(-1.5, 3.0 * max(len(layers) - 1, 0) + 1.5)
    ys = [y for _, y in pos.values()] or [0]
    ax.set_ylim(min(ys) - 1, max(ys) + 1)
    ax.set_axis_off()
    ax.set_title(g.name + ("  (orange: live nodes, ticked by kagura live)" if live else ""))
    with atomic_path(out) as tmp:
        fig.savefig(tmp, bbox_inches="tight", dpi=110, format=out.suffix[1:])
    plt.close(fig)
    return dot
