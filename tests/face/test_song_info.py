"""Song information for the singing face: the pitch tracker and notes from it (real voice
needs ../shared)."""
from pathlib import Path

import numpy as np
import pytest

from kagura.nodes.audio.pitch import hz_to_midi, notes_from_pitch, track_pitch
from kagura.nodes.face.synthetic import make_score, perform, synth_voice

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "audio"


def _pitch_at(notes, t):
    out = np.zeros(len(t))
    for on, off, p in notes:
        out[(t >= on) & (t < off)] = p
    return out


def test_pitch_of_a_synthetic_voice_follows_the_performance():
    score, vowels, cons = make_score("song_b")
    perf = perform(score, "bao")
    y = synth_voice(perf, vowels, cons, score, "bao")
    tr = track_pitch(y, 24000)
    sung = _pitch_at(perf, tr["times"])
    # inside notes, away from the 35 ms portamento at each start
    inside = _pitch_at(np.c_[perf[:, 0] + 0.08, perf[:, 1] - 0.03, np.ones(len(perf))], tr["times"]) > 0
    err = np.abs(hz_to_midi(tr["f0"][inside]) - sung[inside])
    assert np.mean(err < 0.5) > 0.97, np.mean(err < 0.5)   # vibrato is +-25 cents
    assert tr["voiced"][inside].mean() > 0.97
    lead_in = tr["times"] < perf[0, 0] - 0.1
    assert tr["voiced"][lead_in].mean() < 0.05
    notes = notes_from_pitch(tr)
    assert abs(len(notes) - len(perf)) <= 0.1 * len(perf)
    both = (_pitch_at(notes, tr["times"]) > 0) & inside
    assert np.mean(_pitch_at(notes, tr["times"])[both] == sung[both]) > 0.95


def test_pitch_track_hop_and_range():
    sr = 22050
    t = np.arange(2 * sr) / sr
    y = np.sin(2 * np.pi * 1200.0 * t) * (t < 1) + np.sin(2 * np.pi * 70.0 * t) * (t >= 1)
    tr = track_pitch(y.astype(np.float32), sr, hop_s=0.02)
    assert tr["hop_s"] == 0.02 and len(tr["times"]) == 101
    f = tr["f0"]
    assert np.all(np.abs(f[5:45] - 1200.0) < 6.0) and np.all(np.abs(f[55:95] - 70.0) < 0.5)


def test_vocadito_raw_pitch_accuracy():
    """Real singing against its reference f0: raw pitch accuracy (50 cents) at least 0.95."""
    if not (SHARED / "vocadito_1_f0.csv").is_file():
        pytest.skip("needs ../shared/data/audio/vocadito_1*")
    import mir_eval

    from kagura.nodes.audio.io import load_audio

    y, _ = load_audio(SHARED / "vocadito_1.wav", sr=24000)
    ref = np.loadtxt(SHARED / "vocadito_1_f0.csv", delimiter=",")
    tr = track_pitch(y, 24000)
    est = np.where(tr["voiced"], tr["f0"], -tr["f0"])
    rv, rc, ev, ec = mir_eval.melody.to_cent_voicing(ref[:, 0], ref[:, 1], tr["times"], est)
    rpa = mir_eval.melody.raw_pitch_accuracy(rv, rc, ev, ec)
    recall, false_alarm = mir_eval.melody.voicing_measures(rv, ev)
    print(f"vocadito_1: raw pitch accuracy {rpa:.4f}, voicing recall {recall:.3f}, false alarm {false_alarm:.3f}")
    assert rpa >= 0.95 and recall > 0.9 and false_alarm < 0.2


def test_notes_csv_layouts_and_mistakes(tmp_path):
    from kagura.nodes.audio.song import read_notes_csv
    from kagura.runner.errors import InputError

    hz = tmp_path / "a_notes.csv"     # vocadito's layout: onset, f0 (Hz), duration
    hz.write_text("0.50,440.0,0.40\n1.00,493.88,0.50\n1.60,523.25,0.30\n")
    s = read_notes_csv(hz)
    np.testing.assert_allclose(s.notes, [[0.5, 0.9, 69], [1.0, 1.5, 71], [1.6, 1.9, 72]])
    assert s.meta["layout"] == "onset,pitch,duration" and len(s.beats) >= 4
    off = tmp_path / "b.csv"          # onset, offset, MIDI pitch
    off.write_text("0.5,0.9,69\n1.0,1.5,71\n1.6,1.9,72\n")
    np.testing.assert_allclose(read_notes_csv(off).notes, s.notes)
    named = tmp_path / "c.csv"        # a header names the columns
    named.write_text("start,duration,midi\n0.5,0.4,69\n1.0,0.5,71\n1.6,0.3,72\n")
    np.testing.assert_allclose(read_notes_csv(named).notes, s.notes)
    grid = read_notes_csv(hz, beats=read_notes_csv(off))
    np.testing.assert_array_equal(grid.beats, read_notes_csv(off).beats)
    bad = tmp_path / "d.csv"
    bad.write_text("0.5,440,0.4\n# a comment\n\n1.0,x,0.5\n")
    with pytest.raises(InputError, match=r"d.csv: line 4: expected numbers, got '1.0,x,0.5'"):
        read_notes_csv(bad)
    back = tmp_path / "e.csv"
    back.write_text("0.5,0.9,69\n0.4,0.6,71\n")
    with pytest.raises(InputError, match=r"e.csv: line 2: the note ends at 0.6 s, not after its onset 0.4 s|"
                                         r"e.csv: line 2: onset 0.4 s is before"):
        read_notes_csv(back, layout="onset,offset,pitch")


def test_vocadito_notes_csv():
    if not (SHARED / "vocadito_1_notesA1.csv").is_file():
        pytest.skip("needs ../shared/data/audio/vocadito_1_notesA1.csv")
    from kagura.nodes.audio.song import read_notes_csv

    s = read_notes_csv(SHARED / "vocadito_1_notesA1.csv")
    raw = np.loadtxt(SHARED / "vocadito_1_notesA1.csv", delimiter=",")
    assert len(s.notes) == len(raw) and s.meta["layout"] == "onset,pitch,duration"
    np.testing.assert_allclose(s.notes[:, 0], raw[:, 0])
    assert np.all(np.abs(s.notes[:, 2] - hz_to_midi(raw[:, 1])) <= 0.5)
