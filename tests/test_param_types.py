"""Node parameters are typed as tightly as the graph loader can check, so a bad value is a
load-time diagnostic with file:line, never a traceback from a running node."""
from __future__ import annotations

import re
import textwrap
import typing
from pathlib import Path

import pytest

import kagura
from kagura.runner.nodes import _strip_optional, all_node_types

ROOT = Path(__file__).resolve().parents[1]

#: the names that say what an int or float parameter measures: counts, rates, seconds,
#: probabilities and percentiles, and seeds (numpy rejects a negative one at run time)
MEASURES = re.compile(r"""^(
      n_\w+ | count | samples | epochs | threads | batch | hidden | layers | iterations
    | frames | look_back | depth | nmf_k | beats_per_bar | \w+_beats       # counts
    | fps | sr | bpm | \w+_bpm | lr | \w*rate                             # rates
    | \w+_s | duration | seconds                                          # seconds
    | percentile | prob\w* | \w+_tol                                      # probabilities, tolerances
    | seed | port
)$""", re.X)

#: domains whose node parameters are still being typed by their owners in this wave
#: (issue 10: face.read_capture's fps and the face and mesh seeds have no bound yet)
PENDING = set()


def _domain(nt) -> str | None:
    """kagura's own domain of a node type (None for a plugin's, e.g. the tests' test.*)."""
    parts = nt.func.__module__.split(".")
    return parts[2] if parts[:2] == ["kagura", "nodes"] else None


def _params():
    return [(nt, p) for nt in all_node_types() if _domain(nt) for p in nt.params.values()]


def _bounded(meta) -> bool:
    return any(getattr(meta, k) is not None for k in ("ge", "gt", "le", "lt"))


def test_every_measure_has_a_bound():
    loose = [f"{nt.name}.{p.name}: {p.type_text()}" for nt, p in _params()
             if _domain(nt) not in PENDING and _strip_optional(p.type)[0] in (int, float)
             and MEASURES.match(p.name) and not _bounded(p.meta)]
    assert not loose, "parameters that measure something but accept any number:\n  " + "\n  ".join(loose)


def test_the_measure_names_are_found():
    # the pattern must keep matching the parameters it was written for
    names = {p.name for nt, p in _params() if _strip_optional(p.type)[0] in (int, float) and MEASURES.match(p.name)}
    assert {"fps", "sr", "bpm", "seed", "tail_s", "window_beats", "n_beats", "samples", "percentile"} <= names


def test_every_default_passes_its_own_check():
    # the loader never checks defaults: a bound or a Literal that rejects its own default
    # would only show when someone sets the value back to it
    bad = [f"{nt.name}.{p.name} = {p.default!r}: {why}" for nt, p in _params()
           if not p.required and p.default is not None and (why := p.check(p.default))]
    assert not bad, "\n".join(bad)


def test_dance_styles_literal_lists_the_styles():
    from kagura.nodes.motion.demo import STYLES, DanceStyle

    assert typing.get_args(DanceStyle) == tuple(STYLES)


def _graph(tmp_path, body: str) -> Path:
    p = tmp_path / "g.yaml"
    p.write_text("kagura: 1\nnodes:\n" + textwrap.indent(textwrap.dedent(body).strip("\n"), "  ") + "\n")
    return p


# (node body in block style, the bad parameter's line in g.yaml, its name, what the loader says)
MAPPING = ROOT / "graphs" / "controllers" / "ddj.yaml"
BAD = {
    "a style outside the set": ("""
        d:
          type: motion.demo_dances
          params:
            styles: [bounce, tango]
        """, 6, "styles", "expected list['bounce' | 'march' | 'wave' | 'clap' | 'step_touch' | 'robot'] | None, "
                          "got ['bounce', 'tango']"),
    "a negative seed": ("""
        m:
          type: motion.demo_music
          params:
            seed: -1
        """, 6, "seed", "must be >= 0, got -1"),
    "an action that is not a mapping": ("""
        lib: {type: motion.library}
        s:
          type: motion.offline_set
          inputs: {library: lib.library}
          params:
            actions: [{at: 0, do: play, deck: A}, play B]
        """, 8, "actions", "expected list[dict] | None, got [{'at': 0, 'do': 'play', 'deck': 'A'}, 'play B']"),
    "a zero tempo window": ("""
        c:
          type: live.midi_clock
          params:
            window_beats: 0
        """, 6, "window_beats", "must be > 0, got 0"),
    "a negative beat to stop at": (f"""
        p:
          type: live.demo_performance
          params:
            until_beat: -4
            mapping: {MAPPING}
        """, 6, "until_beat", "must be >= 0, got -4"),
    "a port past 65535": ("""
        v:
          type: view.dance
          params:
            port: 70000
        """, 6, "port", "must be <= 65535, got 70000"),
    "a clipping policy outside the set": ("""
        a:
          type: audio.load
          params:
            on_clipping: clip
            path: g.yaml
        """, 6, "on_clipping", "must be one of ['warn', 'error', 'ignore'], got 'clip'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_the_loader_rejects_a_bad_value_with_file_and_line(tmp_path, case):
    body, line, param, why = BAD[case]
    diags = kagura.validate(_graph(tmp_path, body), cwd=tmp_path, out=tmp_path / "out")
    hits = [d for d in diags if d.port == param]
    assert len(hits) == 1, [str(d) for d in diags]
    (d,) = hits
    assert (Path(d.file).name, d.line) == ("g.yaml", line), str(d)
    assert d.message == f"bad value: {why}", str(d)
    assert str(d).startswith(f"g.yaml:{line}: node ") and f"'{param}': bad value" in str(d)


def test_good_values_of_the_same_nodes_load(tmp_path):
    # the rejections above are about the one value, not the rest of the graph
    good = {"styles": "[bounce, robot]", "seed": "3", "window_beats": "2.5", "until_beat": "8",
            "port": "0", "on_clipping": "error"}
    body = "".join(textwrap.dedent(BAD[c][0]) for c in sorted(BAD) if BAD[c][2] in good)
    for param, value in good.items():
        body = re.sub(rf"^(\s+{param}): .*$", rf"\1: {value}", body, flags=re.M)
    diags = kagura.validate(_graph(tmp_path, body), cwd=tmp_path, out=tmp_path / "out")
    assert all(len(re.findall(rf"^\s+{param}: ", body, flags=re.M)) == 1 for param in good)
    assert [str(d) for d in diags if d.port in good] == []


def test_a_value_only_the_domain_can_check_is_reported_as_the_users_mistake(tmp_path):
    # an even delta_width passes the loader's bound (ge=3); the domain's InputError must reach
    # the run report as a message, without the traceback of a bug
    p = _graph(tmp_path, """
        music:
          type: motion.demo_music
          params: {n_beats: 4}
        feats:
          type: audio.voice_features
          inputs: {audio: music.audio}
          params: {delta_width: 8}
        """)
    result = kagura.run(p, out=tmp_path / "out", cache=None, run_report=False)
    rec = result.records["feats"]
    assert (rec.status, rec.traceback) == ("failed", None), rec
    assert rec.error == "voice features: delta_width must be odd and >= 3, got 8"


def test_a_live_nodes_parameter_keeps_its_type_beside_an_input_of_the_same_name():
    # motion.live_mixer: __init__(*, actions: list[dict] | None) and tick(..., actions: list)
    nt = {t.name: t for t in all_node_types()}["motion.live_mixer"]
    assert nt.inputs["actions"].type is list
    spec = nt.params["actions"]
    assert spec.meta.doc and "actions" in spec.meta.doc
    assert spec.check([{"do": "play", "deck": "A"}]) is None
    assert spec.check([5]) is not None
