"""Voice features: librosa's numbers, frame alignment with the capture, stream == offline."""
import numpy as np
import pytest

from kagura.nodes.audio.features import (FeatureConfig, VoiceFeatureStream, feature_names, n_frames_for,
                                         voice_features)

SR = 24000


def _signal(seconds=6.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    y = 0.2 * np.sin(2 * np.pi * 220 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 0.7 * t)) + 0.02 * rng.standard_normal(len(t))
    return y.astype(np.float32)


def test_mfcc_and_deltas_match_librosa():
    import librosa
    import scipy.fft

    y = _signal()
    ours = voice_features(y, SR, fps=30.0)
    assert ours.shape == (180, 42)
    assert feature_names()[:2] == ["mfcc0", "mfcc1"] and feature_names()[39] == "power_db"
    # librosa with the same analysis, log against a fixed floor (no top_db) and centred frames
    S = librosa.feature.melspectrogram(y=y, sr=SR, n_fft=1024, hop_length=800, n_mels=40, fmin=40.0)
    mf = scipy.fft.dct(librosa.power_to_db(S, top_db=None, amin=1e-10), axis=0, type=2, norm="ortho")[:13]
    assert np.abs(mf.T[:180] - ours[:, :13]).max() < 1e-3
    d1 = librosa.feature.delta(mf, width=9)
    d2 = librosa.feature.delta(mf, width=9, order=2)
    inner = slice(5, 175)  # librosa's edges use polynomial extrapolation, ours repeat the edge frame
    assert np.abs(d1.T[inner] - ours[inner, 13:26]).max() < 1e-3
    assert np.abs(d2.T[inner] - ours[inner, 26:39]).max() < 1e-3


def test_power_rises_on_the_frame_the_voice_starts():
    y = np.zeros(3 * SR, dtype=np.float32)
    y[SR:] = 0.3 * np.sin(2 * np.pi * 300 * np.arange(2 * SR) / SR)  # the voice starts at t = 1.0 s
    f = voice_features(y, SR, fps=30.0)
    power = f[:, 39]
    # frame 30 is centred on t = 1.0 s: half its window is voiced, frame 28's is silent
    assert power[27] < -80 and power[30] > -20
    assert np.argmax(np.diff(power)) in (29, 30)


@pytest.mark.parametrize("fps", [30.0, 60.0, 29.97])
def test_stream_gives_the_offline_numbers(fps):
    y = _signal(4.0, seed=1)
    off = voice_features(y, SR, fps=fps)
    assert len(off) == n_frames_for(len(y), SR, fps)
    stream = VoiceFeatureStream(FeatureConfig(fps=fps))
    rng = np.random.default_rng(2)
    parts, i = [], 0
    while i < len(y):
        n = int(rng.integers(1, 2500))
        parts.append(stream.push(y[i:i + n]))
        i += n
    parts.append(stream.flush())
    on = np.concatenate(parts)
    assert on.shape == off.shape
    np.testing.assert_allclose(on, off, atol=1e-4)
    assert stream.latency_frames == 4


def test_n_frames_pads_or_cuts():
    y = _signal(2.0)
    assert voice_features(y, SR, fps=30.0, n_frames=75).shape == (75, 42)
    short = voice_features(y, SR, fps=30.0, n_frames=40)
    np.testing.assert_allclose(short[:30], voice_features(y, SR, fps=30.0)[:30], atol=1e-5)


def test_bad_settings_are_input_errors():
    # settings come from node parameters and model files: the user's mistake, not a bug
    from kagura.runner.errors import InputError

    with pytest.raises(InputError, match=r"unknown settings \['n_mfc'\]; known: \['amin'"):
        FeatureConfig(n_mfc=13)
    with pytest.raises(InputError, match=r"delta_width must be odd and >= 3, got 8"):
        FeatureConfig(delta_width=8)
