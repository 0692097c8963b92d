"""Audio input: every container, any rate, mono or stereo; silent and clipped audio."""
import warnings

import numpy as np
import pytest
import soundfile as sf

from kagura.nodes.audio.io import ClippingWarning, load_audio
from kagura.runner.errors import InputError


def _tone(sr, seconds=2.0, amp=0.3, stereo=False):
    t = np.arange(int(sr * seconds)) / sr
    y = amp * np.sin(2 * np.pi * 330 * t)
    return np.column_stack([y, 0.5 * y]) if stereo else y


@pytest.mark.parametrize("ext,fmt", [("wav", "WAV"), ("flac", "FLAC"), ("ogg", "OGG"), ("mp3", "MP3")])
def test_any_container_rate_and_channel_count(tmp_path, ext, fmt):
    path = tmp_path / f"tone.{ext}"
    sf.write(path, _tone(44100, stereo=True).astype(np.float32), 44100, format=fmt)
    y, info = load_audio(path, sr=24000)
    assert info["channels"] == 2 and info["source_sr"] == 44100 and info["sr"] == 24000
    # MP3 adds encoder delay/padding (a few ms); every other container keeps the length
    tol = 0.1 if ext == "mp3" else 1e-3
    assert abs(len(y) / 24000 - 2.0) < tol
    # the mono mix of (y, y/2) is 0.75 y: peak 0.225 (lossy codecs within a few %)
    assert abs(np.max(np.abs(y)) - 0.225) < 0.02
    # still a 330 Hz tone after resampling
    spec = np.abs(np.fft.rfft(y[:24000]))
    assert abs(np.argmax(spec) * 24000 / 24000 - 330) <= 1


def test_silent_audio_is_an_error(tmp_path):
    path = tmp_path / "silence.wav"
    sf.write(path, np.zeros(48000, dtype=np.float32), 48000)
    with pytest.raises(InputError, match=r"silence.wav: the audio is silent"):
        load_audio(path)


def test_clipped_audio_warns_with_the_fraction_or_fails_on_request(tmp_path):
    path = tmp_path / "clipped.wav"
    sf.write(path, np.clip(_tone(24000, amp=3.0), -1, 1).astype(np.float32), 24000, subtype="FLOAT")
    with pytest.warns(ClippingWarning, match=r"clipped.wav: .*% of the samples are clipped"):
        y, info = load_audio(path)
    assert 0.5 < info["clipped_fraction"] < 0.95  # a sine at 3x full scale is flat most of the time
    with pytest.raises(InputError, match="clipped"):
        load_audio(path, on_clipping="error")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_audio(path, on_clipping="ignore")


def test_missing_undecodable_and_too_short_files(tmp_path):
    with pytest.raises(InputError, match="no such audio file"):
        load_audio(tmp_path / "nope.wav")
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF1234WAVEjunk")
    with pytest.raises(InputError, match="bad.wav: cannot decode audio"):
        load_audio(bad)
    short = tmp_path / "short.wav"
    sf.write(short, _tone(24000, seconds=5.0).astype(np.float32), 24000)
    with pytest.raises(InputError, match=r"short.wav: the audio is 5.0 s long; this step needs at least 20.0 s"):
        load_audio(short, min_duration=20.0)
