"""Song information estimated from audio (no score): beats from the backing, melody from the voice."""
from pathlib import Path

import numpy as np
import pytest

from kagura.nodes.audio.song import PHRASE_GAP_S, song_features, song_from_audio, song_phrases
from kagura.runner.errors import InputError
from kagura.nodes.face.synthetic import make_accompaniment, make_score, perform, synth_voice

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"


def test_beats_and_melody_of_a_demo_song():
    import mir_eval

    score, vowels, cons = make_score("song_a")
    perf = perform(score, "aiko")
    voice = synth_voice(perf, vowels, cons, score, "aiko")
    backing = make_accompaniment(score)
    est = song_from_audio(backing + voice, 24000, melody=voice)
    f = mir_eval.beat.f_measure(mir_eval.beat.trim_beats(score.beats), mir_eval.beat.trim_beats(est.beats))
    assert f > 0.9, f
    assert abs(est.tempo_bpm - score.tempo_bpm) < 1.5
    # the downbeat heuristic finds the kick drum's beats
    down = est.downbeats
    assert np.mean(np.min(np.abs(down[:, None] - score.downbeats[None, :]), axis=1) < 0.07) > 0.9
    # melody: the sung pitch (the singer's key, their timing) in most frames where both have a note
    t = np.arange(0, score.duration, 0.01)
    sung = _pitch_at(perf, t)
    got = _pitch_at(est.notes, t)
    both = (sung > 0) & (got > 0)
    assert both.mean() > 0.6 * (sung > 0).mean()
    assert np.mean(np.abs(sung[both] - got[both]) < 0.6) > 0.85
    # the three song dimensions are defined in the silent lead-in too
    feats = song_features(est, 90, 30.0)
    assert np.all(np.isfinite(feats)) and feats[:60, 1].std() > 0.1


def _pitch_at(notes, t):
    out = np.zeros(len(t))
    for on, off, p in notes:
        out[(t >= on) & (t < off)] = p
    return out


def test_too_few_beats_is_an_error():
    rng = np.random.default_rng(0)
    y = (0.1 * rng.standard_normal(24000 * 2) * np.r_[np.ones(2400), np.zeros(24000 * 2 - 2400)]).astype(np.float32)
    with pytest.raises(InputError, match=r"beat tracking found \d beats; at least 4 are needed"):
        song_from_audio(y, 24000, name="burst.wav")


def test_vocadito_melody_against_its_note_annotation():
    """Real singing (needs ../shared): estimated notes vs the vocadito annotator's, by onset F-measure."""
    wav = SHARED / "data" / "audio" / "vocadito_1.wav"
    notes_csv = SHARED / "data" / "audio" / "vocadito_1_notesA1.csv"
    if not wav.is_file():
        pytest.skip("needs ../shared/data/audio/vocadito_1.wav")
    import librosa
    import mir_eval

    from kagura.nodes.audio.io import load_audio

    y, _ = load_audio(wav, sr=24000)
    est = song_from_audio(y, 24000, name=wav.name)
    ref = np.loadtxt(notes_csv, delimiter=",")  # onset (s), f0 (Hz), duration (s)
    ref_iv = np.c_[ref[:, 0], ref[:, 0] + ref[:, 2]]
    est_hz = librosa.midi_to_hz(est.notes[:, 2])
    p, r, f, _ = mir_eval.transcription.precision_recall_f1_overlap(
        ref_iv, ref[:, 1], est.notes[:, :2], est_hz, offset_ratio=None, onset_tolerance=0.1)
    # a rounding-and-splitting note tracker, not a transcriber: most notes are found with
    # their pitch and onset within 100 ms; the number measured is printed for the docs
    print(f"vocadito_1 notes: precision {p:.2f} recall {r:.2f} F {f:.2f}")
    assert f > 0.3


def test_vocadito_phrase_boundaries_against_its_note_annotation():
    """Phrases (rests of PHRASE_GAP_S or more) from the audio's notes vs from the annotated notes
    of vocadito_1 (needs ../shared): boundary F-measure within 0.2 s, starts and ends apart."""
    wav = SHARED / "data" / "audio" / "vocadito_1.wav"
    if not wav.is_file():
        pytest.skip("needs ../shared/data/audio/vocadito_1.wav")
    import mir_eval

    from kagura.nodes.audio.io import load_audio

    y, _ = load_audio(wav, sr=24000)
    est = song_phrases(song_from_audio(y, 24000, name=wav.name).notes, PHRASE_GAP_S)
    ref = np.loadtxt(SHARED / "data" / "audio" / "vocadito_1_notesA1.csv", delimiter=",")
    ref = song_phrases(np.c_[ref[:, 0], ref[:, 0] + ref[:, 2]], PHRASE_GAP_S)
    f_start = mir_eval.onset.f_measure(ref[:, 0], est[:, 0], window=0.2)[0]
    f_end = mir_eval.onset.f_measure(ref[:, 1], est[:, 1], window=0.2)[0]
    print(f"vocadito_1 phrases: {len(ref)} annotated, {len(est)} from audio; F(0.2 s) starts {f_start:.3f} "
          f"ends {f_end:.3f}")
    assert len(ref) >= 5 and f_start >= 0.8 and f_end >= 0.8
