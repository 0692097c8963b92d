"""Malformed graph files and --set values: one file:line error each, exit 2, no traceback, no hang."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import kagura, one_line_error, write_graph

pytestmark = pytest.mark.timeout(120)

BIG = "9" * 5000
DEEP = "[" * 3000 + "]" * 3000


# (graph text, the line the error names, a phrase of the error)
MALFORMED = {
    "non-UTF-8 bytes": (b'kagura: 1\nnodes:\n  a: {type: core.number, doc: "caf\xe9"}\n', 3, "not UTF-8 text"),
    "a 5,000-digit integer": (f"kagura: 1\nnodes:\n  a: {{type: core.number, params: {{value: {BIG}}}}}\n", 3,
                              "an integer of 5000 digits is too long (at most 4300)"),
    "a date that does not exist": ("kagura: 1\ndescription: 2024-13-45\nnodes:\n  a: {type: core.number}\n", 2,
                                   "not a valid timestamp"),
    "a parameter referring to itself": ('kagura: 1\nparams:\n  a: "${a}"\nnodes:\n'
                                        '  n: {type: core.number, params: {value: "${a}"}}\n', 5,
                                        "graph parameter 'a' refers to itself (${a} -> ${a})"),
    "parameters referring to each other": ('kagura: 1\nparams:\n  a: "x${b}"\n  b: "${a}"\nnodes:\n'
                                           '  n: {type: core.number, params: {value: "${a}"}}\n', 6,
                                           "(${a} -> ${b} -> ${a})"),
    "type: [x]": ("kagura: 1\nnodes:\n  a: {type: [x]}\n", 3, "`type` must be a node type name, got ['x']"),
    "node inputs: 5": ("kagura: 1\nnodes:\n  a: {type: core.number, inputs: 5}\n", 3,
                       "`inputs` must be a mapping of port: node.port, got 5"),
    "node outputs: 5": ("kagura: 1\nnodes:\n  a: {type: core.number, outputs: 5}\n", 3,
                        "`outputs` must be an output name or a list of them, got 5"),
    "node outputs: [{x: 1}]": ("kagura: 1\nnodes:\n  a: {type: core.number, outputs: [{x: 1}]}\n", 3,
                               "unknown output {'x': 1}"),
    "graph: 5": ("kagura: 1\nnodes:\n  a: {graph: 5}\n", 3, "`graph` must be a graph file name, got 5"),
    "a graph: parameter holding a list": ('kagura: 1\nparams: {g: [1]}\nnodes:\n  a: {graph: "${g}"}\n', 4,
                                          "`graph` must be a graph file name, got [1]"),
    "subgraph params: 5": ("kagura: 1\nnodes:\n  a: {graph: sub.yaml, params: 5}\n", 3, "`params` must be"),
    "top-level inputs: 5": ("kagura: 1\ninputs: 5\nnodes:\n  a: {type: core.number}\n", 2,
                            "`inputs` must be a mapping of input name: port type, got 5"),
    "top-level outputs: 5": ("kagura: 1\noutputs: 5\nnodes:\n  a: {type: core.number}\n", 2,
                             "`outputs` must be a mapping of output name: node.port, got 5"),
    "name: {x: 1}": ("kagura: 1\nname: {x: 1}\nnodes:\n  a: {type: core.number}\n", 2,
                     "`name` must be text, got {'x': 1}"),
    "description: [1]": ("kagura: 1\ndescription: [1]\nnodes:\n  a: {type: core.number}\n", 2,
                         "`description` must be text"),
    "doc: {x: 1}": ("kagura: 1\nnodes:\n  a: {type: core.number, doc: {x: 1}}\n", 3, "`doc` must be text"),
    "kagura: true": ("kagura: true\nnodes:\n  a: {type: core.number}\n", 1, "expected `kagura: 1`, got True"),
    "an anchor inside itself": ("kagura: 1\nx: &a [*a]\nnodes:\n  a: {type: core.number}\n", 2,
                                "an alias refers to a collection that contains it"),
    "nesting 3,000 deep": (f"kagura: 1\ndescription: {DEEP}\nnodes:\n  a: {{type: core.number}}\n", 2,
                           "exceeded maximum nesting depth"),
    "a NUL in a path": ('kagura: 1\nnodes:\n  r: {type: test.read_text, params: {path: "a\\0b"}}\n', 3,
                        "a path cannot contain a NUL character"),
    "a path too long": ("kagura: 1\nnodes:\n  r: {type: test.read_text, params: {path: " + "a" * 5000 + "}}\n", 3,
                        "File name too long"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_a_malformed_graph_is_one_error_with_its_line(tmp_path, case):
    text, line, phrase = MALFORMED[case]
    g = tmp_path / "g.yaml"
    g.write_bytes(text if isinstance(text, bytes) else text.encode())
    write_graph(tmp_path / "sub.yaml", "kagura: 1\nnodes:\n  a: {type: core.number}\n")
    r = kagura("validate", g, cwd=tmp_path, timeout=60)
    one_line_error(r, 2, f"g.yaml:{line}:", phrase)
    assert r.stderr.startswith("1 error in graph:"), r.stderr
    assert len(r.stderr) < 2000, r.stderr            # quoted values are cut, never pasted whole


def test_run_refuses_a_malformed_graph_before_anything_runs(tmp_path):
    text, line, phrase = MALFORMED["a parameter referring to itself"]
    g = write_graph(tmp_path / "g.yaml", text)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o")
    one_line_error(r, 2, f"g.yaml:{line}:", phrase)
    assert not (tmp_path / "o").exists()


SET_GRAPH = """\
    kagura: 1
    params: {a: 1}
    nodes:
      n: {type: core.number, params: {value: "${a}"}}
    """


@pytest.mark.parametrize("value, needles", [
    ("${a}", ("g.yaml:4:", "graph parameter 'a' refers to itself")),
    (BIG, ("--set a: an integer of 5000 digits is too long",)),
    (DEEP, ("--set a: not valid YAML: exceeded maximum nesting depth",)),
])
def test_a_hostile_set_value_is_one_error(tmp_path, value, needles):
    g = write_graph(tmp_path / "g.yaml", SET_GRAPH)
    for args in (("validate", g), ("run", g, "--no-cache", "--out", tmp_path / "o")):
        r = kagura(*args, "--set", f"a={value}", timeout=60)
        line = one_line_error(r, 2, *needles)
        assert len(line) < 300, line
    assert not (tmp_path / "o").exists()


def test_an_unparseable_set_value_is_text_as_before(tmp_path):
    g = write_graph(tmp_path / "g.yaml", SET_GRAPH)
    r = kagura("validate", g, "--set", "a=!!python/object:os.system [1", timeout=60)
    one_line_error(r, 2, "g.yaml:4:", "expected a number, got '!!python/object:os.system [1'")


def _fifo(tmp_path):
    p = tmp_path / "g.yaml"
    os.mkfifo(p)
    return p


@pytest.mark.parametrize("make, kind", [(_fifo, "a FIFO"), (lambda tmp: Path("/dev/zero"), "a character device")])
@pytest.mark.parametrize("cmd", ["validate", "run", "graph"])
def test_a_special_file_as_the_graph_is_refused_before_reading(tmp_path, make, kind, cmd):
    g = make(tmp_path)
    args = ("--no-cache", "--out", tmp_path / "o") if cmd == "run" else ()
    r = kagura(cmd, g, *args, timeout=30)
    one_line_error(r, 2, str(g), "cannot read graph file", f"{kind}, not a regular file")


BOMB = "kagura: 1\na: &a [lol,lol,lol,lol,lol,lol,lol,lol,lol]\n" + "".join(
    f"{c}: &{c} [{','.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")) + \
    "nodes: {x: {type: core.number}}\n"

MEASURE = """\
import json, resource, sys, time
from kagura.runner.errors import GraphError
from kagura.runner.spec import load_graph
import kagura.runner.nodes as N
N.registry()
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
try:
    load_graph(sys.argv[1])
    error = None
except GraphError as e:
    error = str(e)
seconds = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": seconds, "grew_mb": (peak - before) / 1024, "peak_mb": peak / 1024, "error": error}))
"""


def test_the_400_byte_alias_bomb_is_refused_in_under_a_second_and_100_mb(tmp_path):
    g = tmp_path / "bomb.yaml"
    g.write_text(BOMB)
    assert len(BOMB.encode()) <= 400
    # 9**9 = 387 million strings if expanded; refused after 100,000 copied values
    r = subprocess.run([sys.executable, "-c", MEASURE, str(g)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    print(f"alias bomb: refused in {m['seconds']:.3f} s, peak RSS grew {m['grew_mb']:.1f} MB "
          f"(process peak {m['peak_mb']:.0f} MB)")
    assert "aliases copy more than 100000 values" in m["error"] and "bomb.yaml:" in m["error"]
    assert m["seconds"] < 1.0 and m["grew_mb"] < 100
    one_line_error(kagura("validate", g, timeout=60), 2, "bomb.yaml:", "aliases copy more than 100000 values")


OUTSIDE = """\
    kagura: 1
    nodes:
      v: {type: test.const, params: {value: 2}}
      w: {type: test.write_text, inputs: {value: v.value}, params: {path: "../escape.txt"}}
    """


def test_validate_makes_the_output_checks_of_a_run(tmp_path):
    g = write_graph(tmp_path / "g.yaml", OUTSIDE)
    r = kagura("validate", g, "--out", tmp_path / "o")
    one_line_error(r, 2, "g.yaml:4", "node 'w'", "outside the output folder", "--write-outside")
    r = kagura("validate", g, "--out", tmp_path / "o", "--write-outside", tmp_path)
    assert r.returncode == 0 and "valid (2 nodes)" in r.stdout, r.stderr
    assert not (tmp_path / "escape.txt").exists() and not (tmp_path / "o").exists()


def test_the_graph_keeps_its_output_folder_and_normalised_output_paths(tmp_path):
    from kagura.runner.api import load, validate

    g = write_graph(tmp_path / "g.yaml", OUTSIDE.replace("../escape.txt", "sub/../deep/./v.txt"))
    graph = load(g, out="o", cwd=tmp_path)
    assert graph.out_dir == tmp_path.resolve() / "o"
    assert graph.nodes["w"].params["path"] == str(tmp_path.resolve() / "o" / "deep" / "v.txt")
    assert validate(g, out="o", cwd=tmp_path) == []
    problems = validate(write_graph(tmp_path / "g2.yaml", OUTSIDE), out="o", cwd=tmp_path)
    assert len(problems) == 1 and "outside the output folder" in str(problems[0])
