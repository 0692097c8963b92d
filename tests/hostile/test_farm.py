"""Hostile farm matrices and farm outputs: a named error with file:line, exit 2, no traceback."""
import json
import os

import pytest

from .conftest import kagura, one_line_error, tree, write_graph

pytestmark = pytest.mark.timeout(120)

GRAPH = """\
    kagura: 1
    params: {a: 1, out: v.txt}
    nodes:
      v: {type: test.const, params: {value: "${a}"}}
      w: {type: test.write_text, inputs: {value: v.value}, params: {path: "${out}"}}
    """


def _farm(tmp_path, matrix, *extra):
    g = write_graph(tmp_path / "g.yaml", GRAPH)
    return kagura("farm", g, "--matrix", matrix, "--out", tmp_path / "farm", "--cache", tmp_path / "c",
                  "--workers", 1, *extra, cwd=tmp_path, timeout=90)


@pytest.mark.parametrize("cell, needles", [
    ("9" * 5000, ("m.csv:3: column 'a': an integer of 5000 digits is too long",)),
    ("[" * 3000 + "]" * 3000, ("m.csv:3: column 'a': not valid YAML: exceeded maximum nesting depth",)),
])
def test_a_hostile_csv_cell_is_refused_with_its_line(tmp_path, cell, needles):
    (tmp_path / "m.csv").write_text(f"id,a\nfine,2\nbad,{cell}\n")
    line = one_line_error(_farm(tmp_path, "m.csv"), 2, *needles)
    assert len(line) < 300
    assert not (tmp_path / "farm").exists()


def test_a_self_referencing_csv_cell_makes_its_row_invalid(tmp_path):
    (tmp_path / "m.csv").write_text("id,a\nloop,${a}\n")
    r = _farm(tmp_path, "m.csv")
    one_line_error(r, 2, "g.yaml:4", "graph parameter 'a' refers to itself")
    manifest = json.loads((tmp_path / "farm" / "manifest.json").read_text())
    (inst,) = manifest["instances"]
    assert inst["status"] == "invalid" and inst["error"].startswith("row m.csv:2: ")


def test_a_hostile_yaml_matrix_is_refused_with_its_line(tmp_path):
    (tmp_path / "m.yaml").write_text(f"- {{a: 2}}\n- {{a: {'9' * 5000}}}\n")
    one_line_error(_farm(tmp_path, "m.yaml"), 2, "m.yaml:2: an integer of 5000 digits is too long")


def test_a_matrix_that_is_not_utf8_is_refused_with_its_line(tmp_path):
    (tmp_path / "m.csv").write_bytes(b"id,a\nok,1\nbad,caf\xe9\n")
    one_line_error(_farm(tmp_path, "m.csv"), 2, "m.csv:3", "not UTF-8 text")


@pytest.mark.parametrize("what", ["matrix", "graph"])
def test_a_fifo_as_matrix_or_graph_is_refused_before_reading(tmp_path, what):
    (tmp_path / "m.csv").write_text("id,a\nx,1\n")
    g = write_graph(tmp_path / "g.yaml", GRAPH)
    if what == "matrix":
        os.mkfifo(tmp_path / "pipe.csv")
        args = (g, "--matrix", "pipe.csv")
    else:
        os.mkfifo(tmp_path / "pipe.yaml")
        args = (tmp_path / "pipe.yaml", "--matrix", "m.csv")
    r = kagura("farm", *args, "--out", tmp_path / "farm", cwd=tmp_path, timeout=30)
    one_line_error(r, 2, "pipe.", "a FIFO, not a regular file")


@pytest.mark.parametrize("out", ["../../escape.txt", "{tmp}/abs.txt"])
def test_a_farm_output_outside_its_instance_folder_is_refused(tmp_path, out):
    out = out.format(tmp=tmp_path)
    (tmp_path / "m.csv").write_text(f"id,out\nesc,{out}\n")
    before = tree(tmp_path)
    r = _farm(tmp_path, "m.csv")
    one_line_error(r, 2, "g.yaml:5", "node 'w'", "outside the output folder", "--write-outside")
    after = tree(tmp_path)
    # only the farm's own folder, its cache and the graph file appear
    assert {k for k in set(after) - set(before) if k != "c" and not k.startswith(("farm", "c/", "g.yaml"))} == set()
    assert not (tmp_path / "escape.txt").exists() and not (tmp_path / "abs.txt").exists()


def test_write_outside_lets_a_farm_write_under_that_folder(tmp_path):
    dest = tmp_path / "renders"
    (tmp_path / "m.csv").write_text(f"id,a,out\none,3,{dest}/one.txt\n")
    r = _farm(tmp_path, "m.csv", "--write-outside", dest)
    assert r.returncode == 0, r.stderr
    assert (dest / "one.txt").read_text() == "3.0\n"
