"""Music beats for DanceDJ (kagura.nodes.audio.beats): the same tempo at any sample rate, the
tempo octave reported, and the annotated real excerpts in ../shared/data/audio."""
import json
from pathlib import Path

import librosa
import mir_eval
import numpy as np
import pytest

from kagura.nodes.audio.beats import track_beats
from kagura.nodes.motion.demo import drum_track

AUDIO = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "audio"
RATES = (22050, 44100, 48000)


def _shared(name):
    p = AUDIO / name
    if not p.is_file():
        pytest.skip(f"needs ../shared/data/audio/{name} (the project's real-data folder)")
    return p


def _tempi_at_rates(y, sr):
    return [track_beats(librosa.resample(y, orig_sr=sr, target_sr=r, res_type="soxr_hq") if r != sr else y, r)["bpm"]
            for r in RATES]


def test_demo_drums_same_tempo_at_every_rate():
    beats = 0.5 + 60.0 / 123.0 * np.arange(40)
    y = drum_track(beats, beats[-1] + 1.0, sr=48000)
    tempi = _tempi_at_rates(y.astype(np.float32), 48000)
    assert max(tempi) / min(tempi) < 1.005, tempi
    assert tempi[0] == pytest.approx(123.0, rel=0.005)


def test_real_song_same_tempo_at_every_rate():
    y, sr = librosa.load(_shared("Kevin_MacLeod_-_Vibe_Ace.ogg"), sr=None)
    tempi = _tempi_at_rates(y, sr)
    # librosa's own tracker on the file's rate: 64.6 / 100.4 / 129.2 BPM on one song
    assert max(tempi) / min(tempi) < 1.005, tempi


def test_the_competing_octave_is_reported():
    beats = 0.5 + 60.0 / 100.0 * np.arange(30)
    r = track_beats(drum_track(beats, beats[-1] + 1.0, sr=22050).astype(np.float32), 22050)
    t = r["tempo"]
    assert t["bpm"] == pytest.approx(100.0, rel=0.01)
    assert t["octave_bpm"] in (pytest.approx(50.0, rel=0.01), pytest.approx(200.0, rel=0.01))
    assert 0.0 <= t["octave_ratio"] < 1.0


def _guitarset():
    p = _shared("beats/guitarset/00_BN1-129-Eb_comp_mic.wav")
    doc = json.loads(p.with_name("00_BN1-129-Eb_comp.jams").read_text())
    truth = np.array([o["time"] for a in doc["annotations"] if a["namespace"] == "beat_position" for o in a["data"]])
    y, sr = librosa.load(p, sr=None)
    return track_beats(y, sr), truth


def test_guitarset_tempo():
    r, truth = _guitarset()
    assert r["bpm"] == pytest.approx(60.0 / np.diff(truth).mean(), rel=0.005)


@pytest.mark.xfail(strict=True, reason="issue 13, open: the bossa-nova comping's off-beats (and the anticipated "
                   "'and of 4') are its strongest onsets; the grid keeps 129 BPM on the off-beat, and the bass band "
                   "does not mark the beat either (0.93x the off-beats' bass onsets, no shift); half a period "
                   "later F = 0.97")
def test_guitarset_f_measure():
    r, truth = _guitarset()
    assert mir_eval.beat.f_measure(truth, r["beats"]) >= 0.9


def test_madmom_sample_tempo():
    # it read as 117 BPM (4/3 of 87.5) while the comb counted lag multiples beyond half the excerpt
    y, sr = librosa.load(_shared("beats/madmom_sample/sample.wav"), sr=None)
    bpm = track_beats(y, sr)["bpm"]
    assert min(abs(bpm / 87.5 - 1), abs(bpm / 175.0 - 1)) < 0.04, bpm
