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
