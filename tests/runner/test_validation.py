"""Every class of invalid graph is reported before anything runs, with file:line and node."""
import subprocess
import sys
import textwrap

import pytest

from kagura.runner.errors import GraphError
from kagura.runner.spec import load_graph


def write(tmp_path, text, name="g.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip())
    return p


def errors_of(path, **kw):
    with pytest.raises(GraphError) as e:
        load_graph(path, cwd=path.parent, **kw)
    return [str(d) for d in e.value.diagnostics], e.value


def test_valid_graph_loads(tmp_path):
    p = write(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          b: {type: test.const}
          s: {type: test.add, inputs: {a: a.value, b: b.value}}
    """)
    g = load_graph(p, cwd=tmp_path)
    assert g.order() == ["a", "b", "s"] and g.name == "g"


@pytest.mark.parametrize("body, line, node, fragment", [
    ("""
      x: {type: test.cnst}
    """, 3, "x", "unknown node type 'test.cnst' (did you mean 'test.const'"),
    ("""
      x: {type: test.const, params: {valeu: 3}}
    """, 3, "x", "unknown parameter (did you mean value?)"),
    ("""
      x: {type: test.const, params: {value: "three"}}
    """, 3, "x", "'value': bad value: expected a number"),
    ("""
      x: {type: test.const, params: {value: 1000}}
    """, 3, "x", "must be <= 100"),
    ("""
      x: {type: test.const}
      y: {type: test.add, inputs: {a: x.value, c: x.value, b: x.value}}
    """, 4, "y", "'c': unknown input port"),
    ("""
      x: {type: test.const}
      y: {type: test.add, inputs: {a: x.value}}
    """, 4, "y", "'b': missing required input (float)"),
    ("""
      x: {type: test.big}
      y: {type: test.add, inputs: {a: x.track, b: x.track}}
    """, 4, "y", "type mismatch: Track from x.track into input of type float"),
    ("""
      x: {type: test.const}
      y: {type: test.add, inputs: {a: x.valu, b: x.value}}
    """, 4, "y", "node 'x' has no output 'valu'"),
    ("""
      x: {type: test.const, params: {value: "${missing}"}}
    """, 3, "x", "unresolved ${missing}"),
    ("""
      x: {type: test.const}
      x: {type: test.const}
    """, 4, "x", "duplicate node name 'x' (first defined on line 3)"),
    ("""
      x: {type: test.stats, params: {mode: cubed}}
    """, 3, "x", "must be one of ['plain', 'squared']"),
    ("""
      x: {type: test.read_text, params: {path: nowhere.txt}}
    """, 3, "x", "file not found: nowhere.txt"),
    ("""
      x: {type: test.read_text, params: {path: out/made/by/another.txt}}
    """, 3, "x", "file not found: out/made/by/another.txt (under the output folder: run the graph that writes it first)"),
])
def test_each_invalid_graph_names_file_line_and_node(tmp_path, body, line, node, fragment):
    p = write(tmp_path, "kagura: 1\nnodes:\n" + textwrap.indent(textwrap.dedent(body).strip("\n"), "  ") + "\n")
    errs, _ = errors_of(p)
    hits = [e for e in errs if fragment in e]
    assert hits, errs
    assert hits[0].startswith(f"g.yaml:{line}: node '{node}'"), hits[0]


def test_cycle_is_printed(tmp_path):
    p = write(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.add, inputs: {a: c.value, b: c.value}}
          b: {type: test.add, inputs: {a: a.value, b: a.value}}
          c: {type: test.add, inputs: {a: b.value, b: b.value}}
    """)
    errs, _ = errors_of(p)
    (cyc,) = [e for e in errs if "cycle" in e]
    assert "a -> b -> c -> a" in cyc and "g.yaml:3" in cyc and "b (g.yaml:4)" in cyc


def test_all_errors_are_reported_together(tmp_path):
    p = write(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.cnst}
          b: {type: test.const, params: {value: 500}}
          c: {type: test.add, inputs: {a: b.value}}
    """)
    errs, exc = errors_of(p)
    assert len(errs) == 3
    assert str(exc).startswith("3 errors in graph:")


def test_bad_yaml_and_wrong_version(tmp_path):
    p = write(tmp_path, "kagura: 1\nnodes:\n  a: {type: test.const\n")
    errs, _ = errors_of(p)
    assert errs[0].startswith("g.yaml:") and "not valid YAML" in errs[0]
    p = write(tmp_path, "kagura: 7\nnodes:\n  a: {type: test.const}\n")
    errs, _ = errors_of(p)
    assert "g.yaml:1:" in errs[0] and "unsupported format version" in errs[0]


def test_yaml_tags_are_not_constructed(tmp_path):
    # safe loading: a python tag is an error, never an object
    p = write(tmp_path, "kagura: 1\nnodes:\n  a: {type: test.const, params: {value: !!python/object/apply:os.system [echo hi]}}\n")
    errs, _ = errors_of(p)
    assert errs[0].startswith("g.yaml:3: not valid YAML") and "python/object/apply:os.system" in errs[0]


def test_params_substitution_and_overrides(tmp_path):
    p = write(tmp_path, """
        kagura: 1
        params: {v: 3, label: "run-${name}"}
        nodes:
          a: {type: test.const, params: {value: "${v}"}}
    """)
    g = load_graph(p, {"v": 4.5}, cwd=tmp_path)
    assert g.nodes["a"].params["value"] == 4.5
    errs, _ = errors_of(p, params={"w": 1})
    assert "unknown graph parameter 'w'" in errs[0]


def test_subgraph_composition_and_errors_name_both_files(tmp_path):
    write(tmp_path, """
        kagura: 1
        params: {k: 1}
        inputs: {x: float}
        outputs: {y: add.value}
        nodes:
          c: {type: test.const, params: {value: "${k}"}}
          add: {type: test.add, inputs: {a: input.x, b: c.value}}
    """, "sub.yaml")
    p = write(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          s: {graph: sub.yaml, params: {k: 5}, inputs: {x: a.value}}
          t: {type: test.add, inputs: {a: s.y, b: a.value}}
    """)
    g = load_graph(p, cwd=tmp_path)
    assert set(g.nodes) == {"a", "s/c", "s/add", "t"}
    assert g.nodes["s/c"].params["value"] == 5
    assert g.nodes["t"].inputs["a"].node == "s/add"
    # an error inside the subgraph names the subgraph's line and the including node's line
    write(tmp_path, """
        kagura: 1
        inputs: {x: float}
        outputs: {y: add.value}
        nodes:
          add: {type: test.add, inputs: {a: input.x, b: input.x}, params: {dleay: 1}}
    """, "sub.yaml")
    errs, _ = errors_of(p)
    (bad,) = [e for e in errs if "dleay" in e]
    assert bad.startswith("sub.yaml:5: node 'add', 'dleay': unknown parameter")
    assert "included from g.yaml:4 (node 's')" in bad
    # the parent passes k, which this version of the subgraph no longer declares
    assert any(e.startswith("sub.yaml:1: 'k': unknown graph parameter 'k'") for e in errs)


def test_cli_validate_exit_code_2(tmp_path):
    p = write(tmp_path, "kagura: 1\nnodes:\n  a: {type: test.cnst}\n")
    proc = subprocess.run([sys.executable, "-m", "kagura", "validate", str(p)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "g.yaml:3: node 'a': unknown node type" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "kagura", "run", str(p), "--no-cache"], capture_output=True, text=True)
    assert proc.returncode == 2
