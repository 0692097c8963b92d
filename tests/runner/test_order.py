"""The graph's topological order is networkx's lexicographical one, computed without networkx,
which a command imports only to draw a graph or to report a cycle."""
import random
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest

from kagura.runner.errors import GraphError
from kagura.runner.spec import load_graph, topological_order

REPO = Path(__file__).resolve().parents[2]


def test_the_order_is_networkx_lexicographical_topological_sort():
    rng = random.Random(0)
    pool = [f"n{i}" for i in range(60)] + list("abcdefghijklmnopqrstuvwxyz")
    for _ in range(500):
        names = rng.sample(pool, rng.randint(1, 25))
        # edges from earlier to later names in a random order of them (a DAG), some twice
        edges = [tuple(sorted(rng.sample(names, 2), key=names.index)) for _ in range(rng.randint(0, 3 * len(names)))
                 if len(names) > 1]
        dag = nx.DiGraph()
        dag.add_nodes_from(names)
        dag.add_edges_from(edges)
        assert topological_order(names, edges) == list(nx.lexicographical_topological_sort(dag))


def test_the_nodes_on_a_cycle_are_left_out_and_the_loader_names_the_cycle(tmp_path):
    assert topological_order(["a", "b", "c", "d"], [("a", "b"), ("b", "c"), ("c", "b"), ("c", "d")]) == ["a"]
    g = tmp_path / "cycle.yaml"
    g.write_text("kagura: 1\nnodes:\n  a: {type: core.sum, inputs: {values: [b.value]}}\n"
                 "  b: {type: core.sum, inputs: {values: [a.value]}}\n")
    with pytest.raises(GraphError, match="cycle: a -> b -> a"):
        load_graph(g)


@pytest.mark.parametrize("name", ["dance_live.yaml", "character_transfer.yaml", "hello.yaml"])
def test_a_repository_graph_in_the_same_order_as_its_dag(name):
    g = load_graph(REPO / "graphs" / name, {}, out_dir="out")
    assert g.order() == list(nx.lexicographical_topological_sort(g.dag)) and len(g.order()) == len(g.nodes)


def test_loading_and_ordering_a_graph_imports_no_networkx():
    script = ("import sys; from kagura.runner.spec import load_graph; "
              f"g = load_graph({str(REPO / 'graphs' / 'dance_live.yaml')!r}, {{}}, out_dir='out'); g.order(); "
              "assert 'networkx' not in sys.modules, 'networkx imported'; print('ok')")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
