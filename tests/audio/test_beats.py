"""The parts of kagura.nodes.audio.beats on signals whose beats are known by construction (no
../shared needed): the tempo-phase Viterbi, the trimming of beats in silence, and the bass
band's half-period phase test, which must move a grid set on loud off-beats and leave drums,
where the kick marks the beat, alone."""
import mir_eval
import numpy as np
import pytest

from kagura.nodes.audio.beats import (ANALYSIS_SR, HOP, bass_onset_envelope, onset_envelope, tempo_candidates,
                                      track_beats, trim_beats, viterbi_beats)
from kagura.nodes.motion.demo import drum_track

FPS = ANALYSIS_SR / HOP


def _tone(sr, hz, dur, amp, decay):
    t = np.arange(int(dur * sr)) / sr
    return amp * np.sin(2 * np.pi * hz * t) * np.exp(-t / decay)


def syncopated(bpm=129.0, n=40, sr=22050, seed=0):
    """Bossa-nova-like comping: a quiet bass note on every beat, a louder bright chord (with a
    pick noise) on the "and" of beats 2, 3 and 4; both played with 8 ms timing spread.

    Returns the signal [shape=(samples,), float32] and the beat times [shape=(n,)]."""
    rng = np.random.default_rng(seed)
    period = 60.0 / bpm
    beats = 0.5 + period * np.arange(n)
    y = np.zeros(int((beats[-1] + 1.5) * sr))

    def add(t0, s):
        i = int(round(t0 * sr))
        m = min(len(s), len(y) - i)
        y[i:i + m] += s[:m]

    roots = (98.0, 146.8, 110.0, 130.8)
    for k, b in enumerate(beats):
        f = roots[k % 4]
        add(b + rng.normal(0, 0.008), _tone(sr, f, 0.4, 0.25, 0.15) + _tone(sr, 2 * f, 0.4, 0.08, 0.1))
        if k % 4:
            chord = sum(_tone(sr, hz, 0.25, 0.25, 0.08) for hz in (392.0, 494.0, 587.0, 740.0, 880.0))
            chord[:int(0.004 * sr)] += rng.normal(0, 0.5, int(0.004 * sr))
            add(b + period / 2 + rng.normal(0, 0.008), chord)
    return (0.8 * y / np.abs(y).max()).astype(np.float32), beats


def test_viterbi_keeps_one_phase_through_loud_syncopations():
    # unit onsets on a 40-frame grid, three times louder ones on a third of the off-beats: the
    # grid, carried from beat to beat, keeps the phase that is right over the whole excerpt
    rng = np.random.default_rng(1)
    act = np.zeros(2000)
    grid = np.arange(20, 1980, 40)
    act[grid] = 1.0
    act[rng.choice(grid[:-1], len(grid) // 3, replace=False) + 20] = 3.0
    got = viterbi_beats(act - act.mean(), 40.0)
    inside = got[(got >= grid[0]) & (got <= grid[-1])]
    np.testing.assert_array_equal(inside, grid)


def test_viterbi_follows_a_slow_tempo_change():
    # a 6 % ritardando: periods from 40 to 42.4 frames; every beat found within a frame
    t = np.cumsum(np.linspace(40.0, 42.4, 45))
    act = np.zeros(int(t[-1]) + 30)
    act[np.round(t).astype(int)] = 1.0
    got = viterbi_beats(act - act.mean(), 41.0)
    got = got[got >= t[0] - 2]      # the grid runs from frame 0; the music starts at t[0]
    err = np.abs(got[:, None] - np.round(t)[None, :]).min(axis=1)
    assert len(got) == len(t) and err.max() <= 1, (len(got), err.max())


def test_no_beats_in_the_silence_around_the_music():
    beats = 2.0 + 60.0 / 120.0 * np.arange(16)
    y = drum_track(beats, beats[-1] + 3.0, sr=22050)
    got = track_beats(y, 22050)["beats"]
    assert got[0] > beats[0] - 0.07 and got[-1] < beats[-1] + 0.07, (got[0], got[-1])


def test_trim_keeps_a_steady_grid_whole():
    env = np.tile(np.r_[1.0, np.zeros(39)], 30)
    frames = np.arange(0, 1200, 40)
    np.testing.assert_array_equal(trim_beats(frames, env, 40.0), frames)


@pytest.mark.parametrize("sr", [22050, 44100, 48000])
def test_bass_moves_a_grid_set_on_loud_off_beats(sr):
    y, truth = syncopated()
    if sr != 22050:
        import librosa

        y = librosa.resample(y, orig_sr=22050, target_sr=sr, res_type="soxr_hq")
    r = track_beats(y, sr)
    assert r["phase"]["shift"] and r["phase"]["p_value"] < 0.01, r["phase"]
    assert mir_eval.beat.f_measure(truth, r["beats"]) >= 0.9
    assert r["bpm"] == pytest.approx(129.0, rel=0.005)


def test_the_full_band_alone_would_take_the_off_beats():
    # the reason for the bass test: without it the loud chords win
    y, truth = syncopated()
    env = onset_envelope(y, 22050)
    period = 60.0 * FPS / tempo_candidates(env)["bpm"]
    act = env / env.std()
    grid = trim_beats(viterbi_beats(act - act.mean(), period), env, period) / FPS
    assert mir_eval.beat.f_measure(truth, grid) < 0.1


def test_drums_keep_their_phase():
    # kick on every beat, hi-hat on the off-beats: the bass is on the grid, nothing moves
    beats = 0.5 + 60.0 / 123.0 * np.arange(40)
    r = track_beats(drum_track(beats, beats[-1] + 1.0, sr=22050), 22050)
    assert not r["phase"]["shift"] and r["phase"]["bass_ratio"] < 0.5, r["phase"]
    assert mir_eval.beat.f_measure(beats, r["beats"]) == pytest.approx(1.0)


def test_no_bass_no_shift():
    # bright clicks only (above 2 kHz), every other one three times louder: the bass band holds
    # only their leakage (a thousandth of a bass note's flux), which follows the loud clicks the
    # full band's grid is on already, so the grid stays on them
    from scipy.signal import butter, sosfilt

    rng = np.random.default_rng(2)
    sr, period = 22050, 0.25
    loud = 0.5 + 2 * period * np.arange(30)
    y = np.zeros(int((loud[-1] + 1.0) * sr))
    click = sosfilt(butter(8, 2000.0, "highpass", fs=sr, output="sos"), rng.normal(0, 1, 512))[256:] * np.hanning(256)
    for b in loud:
        for t0, a in ((b, 0.6), (b + period, 0.2)):
            i = int(t0 * sr)
            y[i:i + 256] += a * click
    y = y.astype(np.float32)
    assert bass_onset_envelope(y, sr).max() < 1e-3 * bass_onset_envelope(syncopated()[0], 22050).max()
    r = track_beats(y, sr, bpm_range=(60.0, 150.0))
    assert not r["phase"]["shift"], r["phase"]
    assert mir_eval.beat.f_measure(loud, r["beats"]) == pytest.approx(1.0)
