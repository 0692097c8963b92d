"""Song information: MIDI tempo maps, time signatures and melody choice; audio analysis; features."""
import mido
import numpy as np
import pytest

from kagura.nodes.audio.song import PHRASE_FEATURES, SongInfo, read_midi, song_features, song_phrases, write_midi
from kagura.runner.errors import InputError


def _midi(path, tracks, tpb=480):
    mid = mido.MidiFile(type=1, ticks_per_beat=tpb)
    for msgs in tracks:
        mid.tracks.append(mido.MidiTrack(msgs))
    mid.save(path)
    return path


def _notes(pitches, beat_ticks=480, channel=0, chord=False):
    msgs, t = [], 0
    for p in pitches:
        ps = p if isinstance(p, (list, tuple)) else [p]
        for q in ps:
            msgs.append(mido.Message("note_on", note=q, velocity=80, channel=channel, time=0))
        for k, q in enumerate(ps):
            msgs.append(mido.Message("note_off", note=q, velocity=0, channel=channel, time=beat_ticks if k == 0 else 0))
    return msgs


def test_tempo_change_and_three_four_time(tmp_path):
    conductor = [mido.MetaMessage("set_tempo", tempo=500000, time=0),       # 120 BPM
                 mido.MetaMessage("time_signature", numerator=3, denominator=4, time=0),
                 mido.MetaMessage("set_tempo", tempo=1000000, time=480 * 6)]  # 60 BPM after two bars
    melody = [mido.MetaMessage("track_name", name="vocal", time=0)] + _notes([60, 62, 64, 65, 67, 69, 71, 72])
    song = read_midi(_midi(tmp_path / "s.mid", [conductor, melody]))
    # 6 beats at 0.5 s, then 1 s per beat
    np.testing.assert_allclose(song.notes[:8, 0], [0, .5, 1, 1.5, 2, 2.5, 3, 4], atol=1e-6)
    np.testing.assert_allclose(song.beats[:8], [0, .5, 1, 1.5, 2, 2.5, 3, 4], atol=1e-6)
    assert list(song.beat_in_bar[:7]) == [0, 1, 2, 0, 1, 2, 0] and song.beats_per_bar[0] == 3
    np.testing.assert_allclose(song.downbeats[:3], [0, 1.5, 3], atol=1e-6)
    assert "vocal" in song.source


def test_melody_track_is_the_monophonic_top_line(tmp_path):
    chords = [mido.MetaMessage("track_name", name="piano", time=0)] + _notes([[48, 52, 55]] * 4, channel=1)
    bass = [mido.MetaMessage("track_name", name="bass", time=0)] + _notes([36, 38, 40, 41], channel=2)
    lead = [mido.MetaMessage("track_name", name="lead", time=0)] + _notes([72, 74, 76, 77], channel=3)
    drums = _notes([36, 38, 36, 38], channel=9)
    path = _midi(tmp_path / "band.mid", [[mido.MetaMessage("set_tempo", tempo=500000)], chords, bass, lead, drums])
    assert list(read_midi(path).notes[:, 2]) == [72, 74, 76, 77]
    assert list(read_midi(path, melody_track="bass").notes[:, 2]) == [36, 38, 40, 41]
    assert list(read_midi(path, melody_track=1).notes[:, 2]) == [55] * 4  # a chord track: its skyline
    with pytest.raises(InputError, match="melody track 'vocal' has no notes or does not exist; tracks: 0:-, 1:piano"):
        read_midi(path, melody_track="vocal")


def test_midi_without_a_melody_track_is_an_error(tmp_path):
    drums_only = _midi(tmp_path / "drums.mid", [[mido.MetaMessage("set_tempo", tempo=500000)],
                                                _notes([36, 38, 36, 38], channel=9)])
    with pytest.raises(InputError, match=r"drums.mid: no melody track: none of the 2 tracks .* has note events"):
        read_midi(drums_only)
    empty = _midi(tmp_path / "empty.mid", [[mido.MetaMessage("set_tempo", tempo=500000)]])
    with pytest.raises(InputError, match="no melody track"):
        read_midi(empty)
    junk = tmp_path / "junk.mid"
    junk.write_bytes(b"not a midi file")
    with pytest.raises(InputError, match="junk.mid: cannot read MIDI file"):
        read_midi(junk)


def test_write_then_read_round_trip(tmp_path):
    from kagura.nodes.face.synthetic import make_score

    score, _, _ = make_score("song_a")
    write_midi(score, tmp_path / "a.mid")
    back = read_midi(tmp_path / "a.mid")
    # times are quantised to ticks (480 per beat) and the tempo to whole microseconds
    np.testing.assert_allclose(back.notes, score.notes, atol=2e-3)
    np.testing.assert_allclose(back.beats[:len(score.beats) - 2], score.beats[:len(score.beats) - 2], atol=1e-3)
    assert abs(back.tempo_bpm - score.tempo_bpm) < 0.01


def test_song_features_in_silence_and_rests():
    song = SongInfo(notes=np.array([[1.0, 1.5, 60.0], [2.0, 3.0, 67.0]]), beats=np.arange(0, 4.01, 0.5),
                    beat_in_bar=np.arange(9) % 4, beats_per_bar=np.full(9, 4), tempo_bpm=120.0, duration=4.0)
    f = song_features(song, 150, 30.0)           # 5 s: past the last beat
    t = np.arange(150) / 30.0
    assert np.all(f[t < 2.0, 0] == 60) and np.all(f[t >= 2.0, 0] == 67)   # held through the rest, before the first note
    # beat phase: a bar lasts 2 s, so phase = (t mod 2) / 2, also after the grid ends at 4 s
    np.testing.assert_allclose(f[:, 1], np.mod(t, 2.0) / 2.0, atol=1e-5)
    assert f[30, 2] == pytest.approx(1.0) and f[36, 2] == pytest.approx(np.exp(-0.2 / 0.2), rel=1e-5)
    assert np.all(f[t < 1.0, 2] == 0)


def test_phrases_join_notes_across_short_rests():
    # rests of 0.1 s join; 0.5 s and 0.4 s end a phrase; an overlapping long note
    # keeps its phrase open past a shorter note's offset
    notes = np.array([[0.0, 0.4, 60], [0.5, 1.0, 62], [1.5, 3.0, 64], [1.6, 2.0, 65], [3.4, 4.0, 60]], float)
    np.testing.assert_allclose(song_phrases(notes, 0.3), [[0.0, 1.0], [1.5, 3.0], [3.4, 4.0]])
    np.testing.assert_allclose(song_phrases(notes, 0.6), [[0.0, 4.0]])
    assert song_phrases(np.zeros((0, 3)), 0.3).shape == (0, 2)


def test_phrase_features():
    song = SongInfo(notes=np.array([[1.0, 1.5, 60.0], [1.6, 3.0, 67.0], [4.0, 5.0, 62.0]]), beats=np.arange(0, 6.01, 0.5),
                    beat_in_bar=np.arange(13) % 4, beats_per_bar=np.full(13, 4), tempo_bpm=120.0, duration=6.0)
    plain = song_features(song, 180, 30.0)
    f = song_features(song, 180, 30.0, phrase_gap=0.3, phrase_tau=0.5)
    assert f.shape == (180, 3 + len(PHRASE_FEATURES))
    np.testing.assert_array_equal(f[:, :3], plain)     # the seed's three dimensions unchanged
    t = np.arange(180) / 30.0
    pos, onset, rest = f[:, 3], f[:, 4], f[:, 5]
    # phrase 1 spans 1.0-3.0 s (the 0.1 s rest joins), phrase 2 4.0-5.0 s
    assert pos[30] == 0.0 and pos[45] == pytest.approx(0.25) and pos[75] == pytest.approx(0.75)
    assert pos[135] == pytest.approx(0.5)
    assert np.all(pos[(t < 1.0) | ((t >= 3.0) & (t < 4.0)) | (t >= 5.0)] == 0)
    assert np.all(onset[t < 1.0] == 0) and onset[30] == pytest.approx(1.0) and onset[45] == pytest.approx(np.exp(-1.0), rel=1e-5)
    assert onset[120] == pytest.approx(1.0)            # the second phrase restarts it
    assert np.all(rest[(t >= 1.0) & (t < 3.0)] == 0) and rest[90] == pytest.approx(1.0)
    assert rest[105] == pytest.approx(np.exp(-1.0), rel=1e-5) and np.all(rest[t < 1.0] == 0)
