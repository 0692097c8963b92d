"""Controller mappings: scaling, encoders, buttons, validation with lines, MIDI learn."""
import threading
import time
from pathlib import Path

import mido
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.live.controller import learn, read_mapping
from tests.live.probe import cc as _cc, press as _note
from kagura.nodes.live.midi import SocketSource
from kagura.nodes.motion.mixer import ACTIONS

DDJ = Path(__file__).resolve().parents[2] / "graphs" / "controllers" / "ddj.yaml"


def test_ddj_layout_reads_and_covers_table_5_1():
    m = read_mapping(DDJ)
    actions = {c.action for c in m.controls}
    assert {"crossfader", "speed", "scrub", "toggle", "cue", "sync", "weights", "load"} <= actions <= set(ACTIONS)
    assert {c.args.get("deck") for c in m.controls if c.action == "speed"} == {"A", "B"}


def test_faders_scale_with_an_exact_centre():
    m = read_mapping(DDJ)
    assert m.actions(_cc(31, 0, 6)) == [{"do": "crossfader", "value": 0.0, "source": f"{DDJ}:12"}]
    assert m.actions(_cc(31, 64, 6))[0]["value"] == 0.5
    assert m.actions(_cc(31, 127, 6))[0]["value"] == 1.0
    assert m.actions(_cc(0, 64, 0)) == [{"do": "speed", "deck": "A", "value": 1.0, "source": f"{DDJ}:16"}]
    assert m.actions(_cc(0, 127, 1))[0] == {"do": "speed", "deck": "B", "value": 1.08, "source": f"{DDJ}:22"}
    assert m.actions(_cc(0, 0, 1))[0]["value"] == pytest.approx(0.92)
    w = m.actions(_cc(23, 127, 6))[0]
    assert (w["do"], w["w1"], w["w2"]) == ("weights", 0.0, 1.0)
    assert m.actions(_cc(31, 64, 5)) == []  # another channel: nothing
    assert m.actions(mido.Message("note_off", note=11)) == []


def test_jog_wheels_and_buttons(tmp_path):
    m = read_mapping(DDJ)
    assert m.actions(_cc(33, 66, 0))[0] == {"do": "scrub", "deck": "A", "value": 2.0, "source": f"{DDJ}:17"}
    assert m.actions(_cc(33, 61, 1))[0]["value"] == -3.0
    assert m.actions(_cc(33, 64, 0)) == []  # no movement
    assert m.actions(_note(12, 1))[0] == {"do": "cue", "deck": "B", "target": "best", "source": f"{DDJ}:25"}
    assert m.actions(_note(12, 1, velocity=0)) == []  # note on with velocity 0 is a release
    # SYNC toggles on, off, on
    assert [m.actions(_note(88, 0))[0]["value"] for _ in range(3)] == [True, False, True]
    assert m.actions(_note(3, 9))[0] == {"do": "load", "deck": "B", "clip": 3, "source": f"{DDJ}:37"}
    p = tmp_path / "enc.yaml"
    p.write_text("controls:\n"
                 "  - {cc: 20, action: scrub, deck: A, relative: twos_complement, step: 0.5}\n"
                 "  - {cc: 21, channel: 2, action: play, deck: B}\n"
                 "  - {type: control_change, control: 22, do: crossfader, range: [1, 0]}\n")
    e = read_mapping(p)
    assert [e.actions(_cc(20, v))[0]["value"] for v in (1, 3, 127, 125)] == [0.5, 1.5, -0.5, -1.5]
    # a button that sends cc: fires on the press only (127 after < 64), not on release or repeats
    fired = [len(e.actions(_cc(21, v, 2))) for v in (127, 127, 0, 127)]
    assert fired == [1, 0, 0, 1]
    assert e.actions(_cc(22, 0))[0]["value"] == 1.0  # the set-file spelling, a reversed range


def test_every_problem_of_a_mapping_is_reported_with_its_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("kagura_mapping: 1\n"
                 "controls:\n"
                 "  - {cc: 7, channel: 0, action: crossfader}\n"          # 3: fine
                 "  - {cc: 8, action: jump}\n"                            # 4
                 "  - {note: 11, action: play}\n"                         # 5
                 "  - {cc: 200, channel: 16, action: crossfader}\n"       # 6
                 "  - {cc: 7, action: weights}\n"                         # 7: clashes with 3
                 "  - {cc: 9, action: speed, deck: C}\n"                  # 8
                 "  - {cc: 10, action: speed, deck: A}\n"                 # 9: no range
                 "  - {note: 12, action: cue, deck: B}\n"                 # 10: no target
                 "  - {note: 13, channel: 1, action: crossfader}\n"       # 11: a button needs a value
                 "  - {cc: 14, action: play, deck: A, relative: true}\n")  # 12
    with pytest.raises(InputError) as e:
        read_mapping(p)
    msg = str(e.value)
    assert msg.startswith(f"controller mapping {p}: 11 problems")
    for line, what in [(4, "unknown action 'jump'"), (5, "action 'play' needs a deck"),
                       (6, "cc number must be an integer 0..127, got 200"), (6, "channel must be an integer 0..15"),
                       (7, "cc 7 on any channel is already bound at line 3"), (8, "deck must be A or B, got 'C'"),
                       (9, "a speed fader needs range"), (10, "a cue control needs target"),
                       (11, "a button (note) bound to 'crossfader' needs a fixed value"), (12, "relative: only a cc bound to scrub")]:
        assert f"{p}:{line}: {what}" in msg, (line, what, msg)
    p.write_text("controls: [{cc: 1, action: crossfader}\n")
    with pytest.raises(InputError, match=r"bad\.yaml:\d+: not valid YAML"):
        read_mapping(p)
    with pytest.raises(InputError, match=r"no such file"):
        read_mapping(tmp_path / "none.yaml")


def test_learn_binds_the_next_control_moved(tmp_path):
    src = SocketSource("127.0.0.1", 0)

    def performer():
        c = mido.sockets.connect(*src.address)
        for msg in (_cc(31, 10, 6), _cc(31, 12, 6), _note(11, 0), _cc(33, 65, 1)):
            time.sleep(0.15)
            c.send(msg)
        time.sleep(0.3)
        c.close()

    th = threading.Thread(target=performer)
    th.start()
    out = tmp_path / "learned.yaml"
    shown = []
    entries = learn(src, [{"action": "crossfader"}, {"action": "toggle", "deck": "A"},
                          {"action": "scrub", "deck": "B"}], timeout_s=3.0, out=out, on_prompt=shown.append)
    th.join()
    src.close()
    # the second crossfader value belongs to the control already bound, not to PLAY
    assert entries == [{"cc": 31, "channel": 6, "action": "crossfader"},
                       {"note": 11, "channel": 0, "action": "toggle", "deck": "A"},
                       {"cc": 33, "channel": 1, "action": "scrub", "deck": "B", "relative": "offset64"}]
    m = read_mapping(out)
    assert m.actions(_cc(33, 63, 1))[0]["value"] == -1.0
    assert shown[0] == "move the control for: crossfader"


def test_learn_cli_without_ports_says_what_to_use(tmp_path, capsys):
    from kagura.nodes.live.learn import main

    try:
        if mido.get_input_names():
            pytest.skip("this machine has MIDI ports")
    except Exception:  # noqa: BLE001 - no ALSA sequencer
        pass
    assert main(["port:DDJ", "-o", str(tmp_path / "m.yaml")]) == 2
    assert "use socket:HOST:PORT or file:PATH" in capsys.readouterr().err
    assert not (tmp_path / "m.yaml").exists()
