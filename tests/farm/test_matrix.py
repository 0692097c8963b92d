"""Reading farm matrices: YAML rows, CSV rows, NAME=GLOB, and errors that name file and line."""
import textwrap

import pytest

from kagura.runner.farm import MatrixError, read_matrix


def write(path, text):
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def test_yaml_rows_keep_types_ids_and_lines(tmp_path):
    write(tmp_path / "m.yaml", """
        - {x: 1, name: a}
        - id: second
          x: 2.5
          flag: true
        - {}
    """)
    rows = read_matrix("m.yaml", cwd=tmp_path)
    assert [r.id for r in rows] == ["000", "second", "002"]
    assert rows[0].params == {"x": 1, "name": "a"}
    assert rows[1].params == {"x": 2.5, "flag": True}
    assert rows[2].params == {}
    assert [r.source for r in rows] == ["m.yaml:1", "m.yaml:2", "m.yaml:5"]


def test_csv_cells_parse_like_set_values_and_empty_cells_keep_defaults(tmp_path):
    write(tmp_path / "m.csv", """
        id,bpm,song,loud
        intro,120,a.wav,true
        ,98.5,b.wav,

        outro,60,"c, d.wav",false
    """)
    rows = read_matrix(str(tmp_path / "m.csv"))
    assert [r.id for r in rows] == ["intro", "001", "outro"]
    assert rows[0].params == {"bpm": 120, "song": "a.wav", "loud": True}
    assert rows[1].params == {"bpm": 98.5, "song": "b.wav"}
    assert rows[2].params == {"bpm": 60, "song": "c, d.wav", "loud": False}
    assert rows[2].source.endswith("m.csv:5")


def test_glob_gives_one_row_per_file_named_after_its_stem(tmp_path):
    (tmp_path / "songs" / "b").mkdir(parents=True)
    for name in ("b/x.wav", "a.wav", "c d.wav", "notes.txt"):
        (tmp_path / "songs" / name).write_bytes(b"")
    rows = read_matrix("song=songs/**/*.wav", cwd=tmp_path)
    by_song = {r.params["song"]: r.id for r in rows}
    assert by_song == {"songs/a.wav": "a", "songs/b/x.wav": "x", "songs/c d.wav": "c_d"}


def test_glob_stems_that_collide_get_suffixes(tmp_path):
    for d in ("one", "two"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "take.wav").write_bytes(b"")
    rows = read_matrix("song=*/take.wav", cwd=tmp_path)
    assert [r.id for r in rows] == ["take", "take-2"]


@pytest.mark.parametrize("name,text,expected", [
    ("m.yaml", "a: 1\n", r"m\.yaml:1: a YAML matrix must be a list of mappings"),
    ("m.yaml", "- {x: 1}\n- [1, 2]\n", r"m\.yaml:2: row 1 must be a mapping"),
    ("m.yaml", "- {x: 1\n", r"m\.yaml:\d+: not valid YAML"),
    ("m.yaml", "- {id: a, x: 1}\n- {id: a, x: 2}\n", r"m\.yaml:2: instance id 'a' is used twice \(first at m\.yaml:1\)"),
    ("m.yaml", "- {id: ../up}\n", r"m\.yaml:1: instance id '\.\./up' must start"),
    ("m.csv", "x,y\n1,2\n3\n", r"m\.csv:3: 1 cells, the header has 2 \(x, y\)"),
    ("m.csv", "x,x\n1,2\n", r"m\.csv:1: the header row must name each column once"),
    ("m.csv", "", r"m\.csv:1: empty CSV matrix"),
    ("m.csv", "x\n", r"m\.csv: no rows"),
    ("m.txt", "x\n", r"expected a \.yaml, \.yml or \.csv file"),
])
def test_bad_matrices_name_the_file_and_line(tmp_path, name, text, expected):
    (tmp_path / name).write_text(text)
    with pytest.raises(MatrixError, match=expected):
        read_matrix(name, cwd=tmp_path)


def test_glob_without_matches_and_bad_names_are_errors(tmp_path):
    with pytest.raises(MatrixError, match=r"no file matches 'songs/\*\.wav' \(relative to "):
        read_matrix("song=songs/*.wav", cwd=tmp_path)
    with pytest.raises(MatrixError, match="'2song' is not a graph parameter name"):
        read_matrix("2song=*.wav", cwd=tmp_path)
    with pytest.raises(MatrixError, match="missing.yaml: file not found"):
        read_matrix("missing.yaml", cwd=tmp_path)
