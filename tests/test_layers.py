"""The layer picture holds: read from every import statement (ast), never by importing.

- the engine (kagura.runner) imports no domain;
- a domain imports only its own modules and domains of lower layers (kagura.nodes.LAYERS);
- no cycle among kagura's modules at all, counting imports inside functions too;
- every domain is placed in a layer and registers its nodes.py as an entry point.
"""
from __future__ import annotations

import ast
import sys
import tomllib
from pathlib import Path

import networkx as nx
import pytest

from kagura.nodes import LAYERS

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"kagura": ROOT / "kagura", "kagura.runner": ROOT / "runner", "kagura.nodes": ROOT / "nodes"}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg, folder in FOLDERS.items():
        for f in folder.rglob("*.py"):
            parts = list(f.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join([pkg, *parts])] = f
    return mods


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, int]]:
    """(kagura module imported, line) for every import in the file, relative ones resolved to
    the module (or package) they name."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = []
    for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(n, ast.Import):
            targets = [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - (n.level - 1)] if n.level else []
            mod = ".".join(base + ([n.module] if n.module else [])) if n.level else n.module or ""
            # `from pkg import sub` imports the submodule when there is one
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in n.names]
        else:
            continue
        for t in targets:
            while t and t not in MODULES and "." in t:
                t = t.rsplit(".", 1)[0]
            if t in MODULES and t != name:
                found.append((t, n.lineno))
    return found


def _domain(mod: str) -> str | None:
    parts = mod.split(".")
    return parts[2] if parts[:2] == ["kagura", "nodes"] and len(parts) > 2 else None


EDGES = [(m, t, line) for m, p in MODULES.items() for t, line in _imports(m, p)]


def test_the_engine_imports_no_domain():
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line} imports {t}" for m, t, line in EDGES
           if m.startswith(("kagura.runner", "kagura.__")) or m == "kagura"
           if t.startswith("kagura.nodes")]
    assert not bad, "\n".join(bad)


def test_every_domain_has_a_layer_and_an_entry_point():
    domains = {p.name for p in (ROOT / "nodes").iterdir() if (p / "__init__.py").exists()}
    assert domains == set(LAYERS), f"domains without a layer: {domains - set(LAYERS)}; stale: {set(LAYERS) - domains}"
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["kagura.nodes"]
    with_nodes = {d for d in domains if (ROOT / "nodes" / d / "nodes.py").exists()}
    assert {v for v in eps.values()} == {f"kagura.nodes.{d}.nodes" for d in with_nodes}


def test_domains_depend_one_way():
    bad = []
    for m, t, line in EDGES:
        a, b = _domain(m), _domain(t)
        if a and t.startswith("kagura.nodes") and b != a and (b is None or LAYERS[b] >= LAYERS[a]):
            bad.append(f"{MODULES[m].relative_to(ROOT)}:{line}: {a} (layer {LAYERS[a]}) imports {t}"
                       f" ({'layer %d' % LAYERS[b] if b else 'outside every domain'})")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_no_import_cycles():
    g = nx.DiGraph((m, t) for m, t, _ in EDGES)
    # a package's __init__ importing its own modules is how packages re-export, not a cycle of code
    g.remove_edges_from([(m, t) for m, t in list(g.edges) if t.startswith(m + ".") or m.startswith(t + ".")])
    cycles = list(nx.simple_cycles(g))
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c + [c[0]]) for c in cycles[:10])


def test_the_checker_sees_a_violation(tmp_path, monkeypatch):
    """The checks can fail: a mesh module importing live is reported with its file and line."""
    fake = tmp_path / "bad.py"
    fake.write_text("import numpy\n\ndef f():\n    from kagura.nodes.live import controller\n")
    got = _imports("kagura.nodes.mesh.bad", fake)
    assert got == [("kagura.nodes.live.controller", 4)]
    assert LAYERS[_domain(got[0][0])] >= LAYERS["mesh"]


def draw(path: str) -> None:
    """The domain graph as a picture (docs/img/layers.png): one row per layer, an arrow per
    domain-to-domain dependence, labelled with how many import statements make it."""
    import collections

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = collections.Counter()
    for m, t, _ in EDGES:
        a, b = _domain(m), _domain(t)
        if a and b and a != b:
            counts[a, b] += 1
    rows = collections.defaultdict(list)
    for d, layer in sorted(LAYERS.items(), key=lambda x: (x[1], x[0])):
        rows[layer].append(d)
    pos = {"engine (kagura.runner)": (0.5, -1.0)}
    for layer, ds in rows.items():
        # alternate layers spread wide and narrow, so that long arrows pass between boxes
        spread = 0.8 if layer % 2 == 0 else 0.45
        for k, d in enumerate(ds):
            x = 0.5 if len(ds) == 1 else 0.5 - spread / 2 + spread * k / (len(ds) - 1)
            pos[d] = (x, float(layer))
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for (a, b), n in counts.items():
        ax.annotate("", xy=pos[b], xytext=pos[a],
                    arrowprops=dict(arrowstyle="->", color="#4a6fa5", lw=0.6 + 0.15 * min(n, 12), shrinkA=18, shrinkB=18))
        mx, my = (pos[a][0] + pos[b][0]) / 2, (pos[a][1] + pos[b][1]) / 2
        ax.text(mx, my, str(n), fontsize=7, color="#4a6fa5", ha="center", va="center",
                bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none"))
    for d, (x, y) in pos.items():
        ax.text(x, y, d, ha="center", va="center", fontsize=10,
                bbox=dict(boxstyle="round,pad=0.4", fc="#f3e6c4" if d in LAYERS else "#dddddd", ec="#555555"))
    for layer in rows:
        ax.text(-0.02, layer, f"layer {layer}", ha="right", va="center", fontsize=9, color="#777777")
    ax.set_xlim(-0.15, 1.05)
    ax.set_ylim(-1.5, max(rows) + 0.5)
    ax.axis("off")
    ax.set_title("kagura's domains: every arrow points down (numbers: import statements)", fontsize=10)
    fig.savefig(path, dpi=130, bbox_inches="tight")


if __name__ == "__main__":
    # python tests/test_layers.py --draw docs/img/layers.png
    if len(sys.argv) == 3 and sys.argv[1] == "--draw":
        draw(sys.argv[2])
    else:
        sys.exit("usage: python tests/test_layers.py --draw PNG")
