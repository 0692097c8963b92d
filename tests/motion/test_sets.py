"""Offline sets: YAML actions and MIDI recordings drive the mixer; errors name file and line."""
import mido
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.live.controller import read_mapping
from kagura.nodes.live.sets import load_set, midi_actions
from kagura.nodes.motion import sets as motion_sets
from kagura.nodes.motion.sets import render_set

SET = """kagura_set: 1
fps: 30
duration: 12
actions:
  - {beat: 0, do: load, deck: A, clip: bounce}
  - {beat: 0, do: play, deck: A}
  - {beat: 0, do: sync, deck: A}
  - {beat: 6, do: load, deck: B, clip: march}
  - {beat: 8, do: cue, deck: B, target: best}
  - {beat: 8, do: play, deck: B}
  - {beat: 8, do: sync, deck: B}
  - {beat: 8, do: crossfader, value: 1.0, over_beats: 2}
"""


def _music(bpm=120.0, n=40):
    beats = 0.5 + 60.0 / bpm * np.arange(n)
    return {"bpm": bpm, "beat_times": beats.tolist(), "downbeat_times": beats[::4].tolist(), "duration": beats[-1]}


def test_yaml_set_renders_the_mix(tmp_path, demo_lib, demo_table):
    p = tmp_path / "set.yaml"
    p.write_text(SET)
    spec = load_set(p)
    assert [a["line"] for a in spec["actions"]][:2] == [5, 6]
    r = render_set(spec, demo_lib, demo_table, _music())
    T = 12 * 30 + 1
    assert r["rotations"].shape == (T, 21, 4) and r["fps"] == 30.0
    t = np.arange(T) / 30.0
    beat8 = 0.5 + 8 * 0.5
    assert r["crossfader"][t < beat8].max() == 0.0 and r["crossfader"][-1] == 1.0
    fade = (t > beat8 + 0.05) & (t < beat8 + 0.95)
    assert np.all((r["crossfader"][fade] > 0) & (r["crossfader"][fade] < 1))
    # deck A (bounce) is synced: on the beats of the music its beat phase is 0
    on_beat = np.isin(np.round(t, 6), np.round(np.asarray(_music()["beat_times"]), 6)) & (t > 3) & (t < beat8)
    frac = (r["deck_beats"][on_beat, 0] + 0.5) % 1.0 - 0.5
    assert np.abs(frac).max() < 0.02
    cue = next(e for e in r["events"] if e["do"] == "cue")
    assert cue["frame"] == int(round(beat8 * 30))


@pytest.mark.parametrize("bad,pattern", [
    ("  - {beat: 3, do: jump, deck: A}\n", r"set\.yaml:13: unknown mixer action 'jump'"),
    ("  - {do: play, deck: A}\n", r"set\.yaml:13: an action needs exactly one time"),
    ("  - {beat: x, do: play, deck: A}\n", r"set\.yaml:13: action time must be a number"),
    ("  - {beat: 9, do: crossfader, value: 0.5, over_beat: 2}\n",
     r"set\.yaml:13: action 'crossfader': unknown key 'over_beat' \(did you mean 'over_beats'\?\)"),
    ("  - {beat: 9, do: crosfader, value: 0.5}\n", r"set\.yaml:13: unknown mixer action 'crosfader' \(did you mean 'crossfader'\?\)"),
    ("  - {beat: 9, do: play, deck: C}\n", r"set\.yaml:13: action 'play': no deck 'C'"),
    ("  - {beat: 9, do: load, deck: B}\n", r"set\.yaml:13: action 'load' needs clip"),
    # YAML 1.1 reads 005_12 as the octal number 330: a name, not an index
    ("  - {beat: 9, do: load, deck: B, clip: 005_12}\n",
     r"set\.yaml:13: clip 005_12 is read by YAML as the number 330, not the name '005_12': quote clip names"),
    ("  - {beat: 9, do: load, deck: B, clip: 1.5}\n", r"set\.yaml:13: action 'load': clip must be a clip name"),
])
def test_bad_set_lines_are_named(tmp_path, bad, pattern):
    p = tmp_path / "set.yaml"
    p.write_text(SET + bad)
    with pytest.raises(InputError, match=pattern):
        load_set(p)


def test_runtime_errors_name_the_action_line(tmp_path, demo_lib, demo_table):
    p = tmp_path / "set.yaml"
    p.write_text(SET + "  - {beat: 12, do: cue, deck: A, target: 500}\n")
    with pytest.raises(InputError, match=r"set\.yaml:13: action 'cue' at 6\.500 s \(frame 195\): deck A: beat 500 is outside"):
        render_set(load_set(p), demo_lib, demo_table, _music())


def test_midi_recording_with_a_mapping(tmp_path, demo_lib, demo_table):
    mapping = tmp_path / "controller.yaml"
    mapping.write_text("""kagura_mapping: 1
controls:
  - {type: note_on, note: 36, do: toggle, deck: A}
  - {type: note_on, note: 37, do: sync, deck: A}
  - {type: note_on, note: 40, do: play, deck: B}
  - {type: note_on, note: 41, do: sync, deck: B}
  - {type: note_on, note: 42, do: cue, deck: B, target: best}
  - {type: control_change, control: 8, do: crossfader}
  - {type: control_change, control: 9, do: speed, deck: A, range: [0.5, 1.5]}
""")
    mid = mido.MidiFile(ticks_per_beat=480)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    tr.append(mido.MetaMessage("set_tempo", tempo=500000, time=0))  # 120 BPM: 480 ticks = 0.5 s
    events = [(0, mido.Message("note_on", note=36, velocity=100)), (0, mido.Message("note_on", note=37, velocity=100)),
              (4 * 480, mido.Message("note_on", note=42, velocity=100)),
              (0, mido.Message("note_on", note=40, velocity=100)), (0, mido.Message("note_on", note=41, velocity=100)),
              (480, mido.Message("control_change", control=8, value=64)),
              (480, mido.Message("control_change", control=8, value=127)),
              (0, mido.Message("control_change", control=7, value=3))]           # unmapped: ignored
    for dt, msg in events:
        msg.time = dt
        tr.append(msg)
    midi = tmp_path / "perf.mid"
    mid.save(str(midi))
    acts = midi_actions(midi, read_mapping(mapping))
    assert [a["do"] for a in acts] == ["toggle", "sync", "cue", "play", "sync", "crossfader", "crossfader"]
    # the live mapping puts a fader's centre detent (64) at exactly the middle of its range
    assert acts[2]["at"] == pytest.approx(2.0) and acts[5]["value"] == pytest.approx(0.5)
    assert acts[5]["source"] == str(mapping) and acts[5]["line"] == 8
    st = tmp_path / "set.yaml"
    st.write_text("actions:\n  - {at: 0, do: load, deck: A, clip: wave}\n  - {at: 0, do: load, deck: B, clip: clap}\n"
                  "midi: {file: perf.mid, mapping: controller.yaml}\nduration: 5\n")
    r = render_set(load_set(st), demo_lib, demo_table, _music())
    t = np.arange(len(r["crossfader"])) / 60.0
    assert r["crossfader"][t < 2.49].max() == 0 and r["crossfader"][-1] == 1.0
    assert (r["deck_beats"][t > 3, 1] > 0).all()
    # motion, below live, reads no MIDI: its own reader points to the node that does
    with pytest.raises(InputError, match=r"set\.yaml: this set has a MIDI recording .*live\.offline_set"):
        motion_sets.load_set(st)


def test_bad_mapping(tmp_path):
    m = tmp_path / "map.yaml"
    m.write_text("controls:\n  - {type: note_on, do: play, deck: A}\n")
    with pytest.raises(InputError, match=r"map\.yaml:2: a control needs exactly one binding"):
        read_mapping(m)
    m.write_text("controls:\n  - {type: sysex, do: play}\n")
    with pytest.raises(InputError, match=r"map\.yaml:2: type must be control_change, note_on or pitchwheel, got 'sysex'"):
        read_mapping(m)



def test_quoted_and_index_clips_load(tmp_path, demo_lib, demo_table):
    p = tmp_path / "set.yaml"
    p.write_text(SET + "  - {beat: 12, do: load, deck: A, clip: '005_12'}\n  - {beat: 12, do: load, deck: A, clip: 2}\n")
    spec = load_set(p)
    assert [a["clip"] for a in spec["actions"][-2:]] == ["005_12", 2]
    # a clip the library does not hold is refused before the first frame, naming its line
    with pytest.raises(InputError, match=r"set\.yaml:13: no clip named '005_12' in the library; clips: bounce"):
        render_set(spec, demo_lib, demo_table, _music())


def test_inline_actions_are_checked():
    from kagura.nodes.motion.sets import inline_set

    with pytest.raises(InputError, match=r"actions param, action 2: action 'crossfader': unknown key 'over_beat'"):
        inline_set([{"beat": 0, "do": "load", "deck": "A", "clip": "bounce"},
                     {"beat": 4, "do": "crossfader", "value": 1, "over_beat": 2}])


def test_live_mixer_start_actions_are_checked(demo_lib):
    from kagura.nodes.motion.live import LiveMixer

    with pytest.raises(InputError, match=r"decks param \(B\): no clip named 'wavy'"):
        LiveMixer(demo_lib, decks={"A": "bounce", "B": "wavy"})
    with pytest.raises(InputError, match=r"actions param, action 1: action 'play': unknown key 'dek'"):
        LiveMixer(demo_lib, actions=[{"do": "play", "dek": "A"}])
