"""Run reports and output files stay inside --out, and never overwrite an input."""
from pathlib import Path

import pytest

from .conftest import kagura, one_line_error, tree, write_graph

pytestmark = pytest.mark.timeout(120)

WRITER = """\
    kagura: 1
    name: {name}
    nodes:
      v: {{type: test.const, params: {{value: 2}}}}
      w: {{type: test.write_text, inputs: {{value: v.value}}, params: {{path: "{path}"}}}}
    """


def _outside(tmp_path):
    """Everything under tmp_path except the --out folder `o`."""
    return {k: v for k, v in tree(tmp_path).items() if not (k == "o" or k.startswith("o/"))}


# (a name that is not text, `name: {x: 1}`, is a load error: tests/hostile/test_loader.py)
@pytest.mark.parametrize("name, stem", [("../../x", "_.._x"), ("/tmp/kagura-abs-name", "_tmp_kagura-abs-name"),
                                        ("'.hidden'", "hidden")])
def test_a_hostile_graph_name_writes_its_report_inside_out(tmp_path, name, stem):
    g = write_graph(tmp_path / "g.yaml", WRITER.format(name=name, path="v.txt"))
    (tmp_path / "o").mkdir()
    before = _outside(tmp_path)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert (tmp_path / "o" / "runs" / f"{stem}.json").is_file()
    assert sorted(p.name for p in (tmp_path / "o" / "runs").iterdir()) == [f"{stem}.json"]
    assert _outside(tmp_path) == before
    assert not Path("/tmp/kagura-abs-name.json").exists() and not (tmp_path.parent / "x.json").exists()


@pytest.mark.parametrize("path", ["../escape.txt", "sub/../../escape.txt", "{tmp}/abs.txt"])
def test_an_output_outside_out_is_refused_before_anything_runs(tmp_path, path):
    path = path.format(tmp=tmp_path)
    g = write_graph(tmp_path / "g.yaml", WRITER.format(name="w", path=path))
    before = tree(tmp_path)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o")
    one_line_error(r, 2, "g.yaml:5", "node 'w'", "outside the output folder", "--write-outside")
    after = tree(tmp_path)
    assert after == before or set(after) - set(before) == {"o"}       # at most the empty --out


def test_write_outside_is_the_opt_in_for_an_absolute_output_folder(tmp_path):
    dest = tmp_path / "renders"
    g = write_graph(tmp_path / "g.yaml", WRITER.format(name="w", path=f"{dest}/v.txt"))
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o", "--write-outside", dest)
    assert r.returncode == 0, r.stderr
    assert (dest / "v.txt").read_text() == "2.0\n"
    # the opt-in covers that folder only
    g2 = write_graph(tmp_path / "g2.yaml", WRITER.format(name="w", path=f"{tmp_path}/elsewhere.txt"))
    one_line_error(kagura("run", g2, "--no-cache", "--out", tmp_path / "o", "--write-outside", dest), 2,
                   "elsewhere.txt", "outside the output folder")


def test_an_output_onto_an_input_of_the_same_run_is_refused_naming_both(tmp_path):
    src = tmp_path / "o" / "number.txt"
    src.parent.mkdir()
    src.write_text("3\n")
    g = write_graph(tmp_path / "g.yaml", """\
        kagura: 1
        nodes:
          r: {type: test.read_text, params: {path: o/number.txt}}
          w: {type: test.write_text, inputs: {value: r.value}, params: {path: number.txt}}
        """)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o", cwd=tmp_path)
    line = one_line_error(r, 2, "node 'w'", "would overwrite the input")
    assert "number.txt" in line and "node 'r'" in line and "g.yaml:3" in line
    assert src.read_text() == "3\n"


def test_an_output_through_a_symlink_onto_an_input_is_refused(tmp_path):
    src = tmp_path / "number.txt"
    src.write_text("3\n")
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "link.txt").symlink_to(src)
    g = write_graph(tmp_path / "g.yaml", f"""\
        kagura: 1
        nodes:
          r: {{type: test.read_text, params: {{path: {src}}}}}
          w: {{type: test.write_text, inputs: {{value: r.value}}, params: {{path: link.txt}}}}
        """)
    one_line_error(kagura("run", g, "--no-cache", "--out", tmp_path / "o"), 2, "link.txt", "would overwrite the input")
    assert src.read_text() == "3\n"


def test_an_output_onto_the_graph_file_itself_is_refused(tmp_path):
    g = tmp_path / "o" / "g.yaml"
    g.parent.mkdir()
    write_graph(g, WRITER.format(name="w", path="g.yaml"))
    text = g.read_text()
    one_line_error(kagura("run", g, "--no-cache", "--out", tmp_path / "o"), 2, "would overwrite the graph file")
    assert g.read_text() == text


def test_a_read_only_out_gives_one_line(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    g = write_graph(tmp_path / "g.yaml", WRITER.format(name="w", path="v.txt"))
    r = kagura("run", g, "--no-cache", "--out", out, read_only=[out])
    line = one_line_error(r, 2, f"output folder {out}", "cannot write")
    assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1, r.stderr
    assert "Read-only" in line or "Permission" in line
    assert list(out.iterdir()) == []
