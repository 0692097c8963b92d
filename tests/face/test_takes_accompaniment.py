"""A take's beat grid comes from the music it was sung to when that is beside the voice (issue 14)."""
import mir_eval
import numpy as np
import soundfile as sf

from kagura.nodes.face.arkit import ARKIT_52, HEAD_CHANNELS
from kagura.nodes.face.capture import write_livelink_csv
from kagura.nodes.face.synthetic import make_accompaniment, make_take
from kagura.nodes.face.takes import find_takes, load_take


def _f(ref, est):
    return mir_eval.beat.f_measure(mir_eval.beat.trim_beats(ref), mir_eval.beat.trim_beats(est))


def test_the_beat_comes_from_the_accompaniment_beside_the_voice(tmp_path):
    take = make_take("aiko", "song_a")
    sf.write(tmp_path / "song_a.wav", take.audio, take.sr)
    write_livelink_csv(tmp_path / "song_a_livelinkface.csv", list(ARKIT_52) + list(HEAD_CHANNELS), take.capture, take.fps)
    voice_only = load_take(find_takes([tmp_path])[0], song="audio")
    assert voice_only.meta["beats_from"].endswith("song_a.wav")

    sf.write(tmp_path / "song_a_accompaniment.wav", make_accompaniment(take.score), take.sr)
    entries = find_takes([tmp_path])
    assert len(entries) == 1 and entries[0]["accompaniment"].name == "song_a_accompaniment.wav"
    with_music = load_take(entries[0], song="audio")
    assert with_music.meta["beats_from"].endswith("song_a_accompaniment.wav")
    f_music, f_voice = _f(take.score.beats, with_music.song.beats), _f(take.score.beats, voice_only.song.beats)
    print(f"beat F against the score: from the accompaniment {f_music:.3f}, from the voice {f_voice:.3f}")
    assert f_music > 0.9 and f_music >= f_voice
    # the melody is still the voice's, not the drums'
    assert np.array_equal(with_music.song.notes, voice_only.song.notes)
