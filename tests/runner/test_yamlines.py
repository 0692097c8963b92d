"""The one YAML-with-lines reader (kagura.runner.yamlines) and the readers built on it."""
import time

import pytest

from kagura.runner.errors import InputError, KaguraError
from kagura.runner.yamlines import MAX_ALIAS_COPIES, YamlError, parse_yaml, read_yaml

TEXT = """\
name: demo
nodes:
  a:
    type: x.y
    params: {k: 1, deep: {z: [10, 20]}}
  b: {type: x.z}
actions:
  - {beat: 0, do: load}

  - beat: 4
    do: play
"""


def test_lines_of_nested_mappings_and_list_items():
    doc = parse_yaml(TEXT, "s.yaml")
    assert doc.data["nodes"]["a"]["params"]["deep"]["z"] == [10, 20]
    assert doc.line() == 1
    assert doc.line("nodes") == 2
    assert doc.line("nodes", "a") == 3
    assert doc.line("nodes", "a", "type") == 4
    assert doc.line("nodes", "a", "params", "deep", "z", 1) == 5
    assert doc.line("nodes", "b", "type") == 6
    assert [doc.line("actions", k) for k in range(2)] == [8, 10]
    assert doc.line("actions", 1, "do") == 11
    # deeper than the file goes: the nearest enclosing path that has a line
    assert doc.line("nodes", "b", "params", "missing") == 6
    assert doc.where("actions", 1) == "s.yaml:10"
    assert str(doc.error("bad", "nodes", "a", "params")) == "s.yaml:5: bad"


def test_a_bad_file_is_named_with_its_line(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("a: 1\nb: [1, 2\nc: 3\n")
    with pytest.raises(YamlError) as e:
        read_yaml(p, shown="m.yaml")
    assert isinstance(e.value, InputError) and isinstance(e.value, KaguraError)
    assert str(e.value).startswith("m.yaml:3: not valid YAML: ")
    assert (e.value.file, e.value.line) == ("m.yaml", 3)
    with pytest.raises(YamlError, match=r"^gone\.yaml: cannot read marker file \(No such file"):
        read_yaml(tmp_path / "gone.yaml", shown="gone.yaml", what="marker file")
    p.write_bytes(b"a: \xff\n")
    with pytest.raises(YamlError, match=r"^m\.yaml:1: cannot read file \(not UTF-8"):
        read_yaml(p, shown="m.yaml")


@pytest.mark.parametrize("text,line,what", [
    ("a: 1\nb: !!python/object/apply:os.system [echo hi]\n", 2, "python/object/apply:os.system"),
    ("a: !!python/object:os.system {}\n", 1, "python/object:os.system"),
    ("a:\n  - !!python/name:os.system\n", 2, "python/name:os.system"),
    ("a: !!set {x, y}\n", 1, "tag:yaml.org,2002:set"),
    ("a: !mine 3\n", 1, "'!mine'"),
    ("a: &x {p: 1}\nb: {<<: *x, q: 2}\n", 2, "merge"),
])
def test_tags_are_refused_never_constructed(text, line, what):
    with pytest.raises(YamlError) as e:
        parse_yaml(text, "t.yaml")
    assert str(e.value).startswith(f"t.yaml:{line}: not valid YAML") and what in str(e.value)


def test_plain_scalars_and_string_keys():
    doc = parse_yaml("1: one\nyes: [true, null, 2.5, 2001-12-14, !!binary aGk=]\n")
    assert list(doc.data) == ["1", "True"]
    assert doc.data["True"][:3] == [True, None, 2.5] and doc.data["True"][4] == b"hi"


def test_duplicate_keys_are_errors_or_listed():
    text = "a: 1\nm:\n  k: 1\n  j: 2\n  k: 3\n"
    with pytest.raises(YamlError, match=r"^d\.yaml:5: duplicate key 'k' \(first defined on line 3\)"):
        parse_yaml(text, "d.yaml")
    doc = parse_yaml(text, "d.yaml", allow_duplicates=True)
    assert doc.duplicates == [(("m", "k"), 3, 5)]
    assert doc.data["m"]["k"] == 3


def test_aliases_are_independent_copies_and_bounded():
    doc = parse_yaml("a: &x {p: [1]}\nb:\n  - *x\n  - *x\n")
    assert doc.data["b"] == [{"p": [1]}, {"p": [1]}]
    doc.data["b"][0]["p"].append(2)
    assert doc.data["a"] == {"p": [1]} and doc.data["b"][1] == {"p": [1]}
    # a copy's line is where the alias is used, not where the anchor sits
    assert doc.line("b", 1, "p") == 2
    with pytest.raises(YamlError, match=r"^r\.yaml:2: not valid YAML: an alias refers to a collection that contains it"):
        parse_yaml("a: 1\nb: &x {c: [*x]}\n", "r.yaml")
    # nine levels of nine aliases would be 9**9 values: refused at once
    levels = ["l0: &l0 [x, x, x, x, x, x, x, x, x]"]
    levels += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, 9)]
    t0 = time.perf_counter()
    with pytest.raises(YamlError, match=f"aliases copy more than {MAX_ALIAS_COPIES} values"):
        parse_yaml("\n".join(levels) + "\n", "laughs.yaml")
    assert time.perf_counter() - t0 < 10.0


def test_empty_and_too_deep():
    doc = parse_yaml("", "e.yaml")
    assert doc.data is None and doc.line("a") is None and doc.where("a") == "e.yaml"
    with pytest.raises(YamlError, match=r"^e\.yaml(:\d+)?: not valid YAML"):
        parse_yaml("[" * 5000 + "]" * 5000, "e.yaml")


# every reader of a kagura file goes through yamlines: the same refusal, with the file and line
def _graph(p):
    from kagura.runner.spec import load_graph

    load_graph(p, cwd=p.parent)


def _matrix(p):
    from kagura.runner.farm import read_matrix

    read_matrix(str(p))


def _set(p):
    from kagura.nodes.motion.sets import load_set

    load_set(p)


def _mapping(p):
    from kagura.nodes.live.controller import read_mapping

    read_mapping(p)


def _markers(p):
    from kagura.nodes.mesh.correspondence import read_markers

    read_markers(p)


@pytest.mark.parametrize("reader,text", [
    (_graph, "kagura: 1\nnodes:\n  a: {type: test.const, params: {value: !!python/name:os.system ""}}\n"),
    (_matrix, "- {x: 1}\n- {x: 1}\n- {x: !!python/name:os.system ""}\n"),
    (_set, "kagura_set: 1\nactions:\n  - {beat: 0, do: !!python/name:os.system ""}\n"),
    (_mapping, "kagura_mapping: 1\ncontrols:\n  - {cc: !!python/name:os.system "", action: play}\n"),
    (_markers, "markers:\n  - [0, 1]\n  - [!!python/name:os.system "", 2]\n"),
])
def test_every_reader_refuses_tags_with_file_and_line(tmp_path, reader, text):
    p = tmp_path / "f.yaml"
    p.write_text(text)
    with pytest.raises(KaguraError) as e:
        reader(p)
    assert "f.yaml:3: not valid YAML" in str(e.value) and "python/name:os.system" in str(e.value)


@pytest.mark.parametrize("reader,text,line", [
    (_set, "kagura_set: 1\nactions:\n  - {beat: 0, do: load, deck: A, deck: B}\n", 3),
    (_mapping, "kagura_mapping: 1\ncontrols:\n  - cc: 1\n    cc: 2\n    action: play\n", 4),
    (_matrix, "- {x: 1}\n- x: 1\n  x: 2\n", 3),
])
def test_readers_refuse_a_key_given_twice(tmp_path, reader, text, line):
    p = tmp_path / "f.yaml"
    p.write_text(text)
    with pytest.raises(KaguraError, match=f"f.yaml:{line}: duplicate key"):
        reader(p)
