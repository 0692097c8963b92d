"""Reading audio: any container soundfile reads (WAV, FLAC, OGG, MP3), any rate, mono or stereo.

A file is decoded, mixed down to mono and resampled once (soxr, high quality) to the
analysis rate, and then checked: an empty or silent signal is an error, clipping is
measured and reported (see :func:`check_audio`). A WAV file whose header claims more
samples than it holds (a copy cut short) is refused (see :func:`check_wav_length`):
libsndfile would quietly read what is there.
"""
from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["load_audio", "check_audio", "check_wav_length", "resample", "ClippingWarning",
           "SILENCE_DBFS", "CLIP_LEVEL"]

#: a signal whose peak is below this level (dB full scale) is silent
SILENCE_DBFS = -60.0
#: a sample at or above this magnitude counts as clipped
CLIP_LEVEL = 0.999


class ClippingWarning(UserWarning):
    """The audio has clipped samples; features near them are distorted but still computed."""


def resample(y: np.ndarray, sr_in: int, sr_out: int) -> np.ndarray:
    """Resample `y` [shape=(n,)] from `sr_in` to `sr_out` Hz (soxr HQ); a no-op when equal."""
    if int(sr_in) == int(sr_out):
        return np.ascontiguousarray(y, dtype=np.float32)
    import soxr

    return soxr.resample(np.asarray(y, dtype=np.float32), int(sr_in), int(sr_out), quality="HQ")


def check_audio(y: np.ndarray, sr: int, *, name: str = "audio", min_duration: float = 0.0,
                clip_fraction: float = 1e-3, on_clipping: str = "warn") -> dict:
    """Check a mono signal and measure it; raise :class:`InputError` on unusable audio.

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
        mono samples in [-1, 1].
    sr : int
        sample rate (Hz).
    name : str
        what to call the signal in messages (its file name).
    min_duration : float
        shortest accepted duration in seconds (training asks for more than prediction).
    clip_fraction : float
        fraction of clipped samples above which `on_clipping` applies.
    on_clipping : {"warn", "error", "ignore"}
        clipping does not stop feature extraction (MFCCs of a clipped voice are distorted,
        not meaningless), so the default warns with a :class:`ClippingWarning`.

    Returns
    -------
    info : dict
        ``duration_s``, ``peak_dbfs``, ``rms_dbfs``, ``clipped_fraction``.
    """
    if y.ndim != 1:
        raise InputError(f"{name}: expected mono samples, got an array of shape {y.shape}")
    if y.size == 0:
        raise InputError(f"{name}: the audio has no samples")
    if not np.all(np.isfinite(y)):
        bad = int(np.flatnonzero(~np.isfinite(y))[0])
        raise InputError(f"{name}: sample {bad} (t = {bad / sr:.3f} s) is NaN or infinite")
    duration = y.size / sr
    if duration < min_duration:
        raise InputError(f"{name}: the audio is {duration:.1f} s long; this step needs at least "
                         f"{min_duration:.1f} s")
    peak = float(np.max(np.abs(y)))
    peak_db = 20 * np.log10(peak) if peak > 0 else -np.inf
    if peak_db < SILENCE_DBFS:
        raise InputError(f"{name}: the audio is silent (peak {peak_db:.1f} dBFS, below "
                         f"{SILENCE_DBFS:.0f} dBFS): there is no voice to animate from")
    rms = float(np.sqrt(np.mean(np.square(y, dtype=np.float64))))
    clipped = float(np.mean(np.abs(y) >= CLIP_LEVEL))
    info = {"duration_s": duration, "peak_dbfs": float(peak_db),
            "rms_dbfs": float(20 * np.log10(max(rms, 1e-12))), "clipped_fraction": clipped}
    if clipped > clip_fraction and on_clipping != "ignore":
        msg = (f"{name}: {100 * clipped:.2f}% of the samples are clipped (|x| >= {CLIP_LEVEL}); "
               "the voice features of loud passages are distorted")
        if on_clipping == "error":
            raise InputError(msg)
        warnings.warn(msg, ClippingWarning, stacklevel=2)
    return info


def check_wav_length(path) -> None:
    """Refuse a RIFF/WAVE file whose ``data`` chunk is shorter than its header says.

    Files of other formats, and WAV files whose data size is unknown (0 or 0xFFFFFFFF, as
    writers that could not seek back leave it; RF64), pass unchecked.

    Parameters
    ----------
    path : str or Path

    Raises
    ------
    InputError
        ``path: truncated WAV file: the header declares N frames (S s), the file holds M``.
    """
    with open(path, "rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return
        size = f.seek(0, 2)
        pos, rate, align = 12, None, None
        while pos + 8 <= size:
            f.seek(pos)
            cid, n = struct.unpack("<4sI", f.read(8))
            if cid == b"fmt " and n >= 16:
                _, _, rate, _, align = struct.unpack("<HHIIH", f.read(14))
            elif cid == b"data":
                if n in (0, 0xFFFFFFFF) or not rate or not align:
                    return
                held = size - pos - 8
                if n > held:
                    raise InputError(f"{path}: truncated WAV file: the header declares {n // align} frames "
                                     f"({n / align / rate:.3f} s), the file holds {held // align} "
                                     f"({held / align / rate:.3f} s)")
                return
            pos += 8 + n + (n & 1)     # chunks are padded to an even length


def load_audio(path, sr: int = 24000, *, min_duration: float = 0.0,
               on_clipping: str = "warn") -> tuple[np.ndarray, dict]:
    """Decode an audio file to mono float32 at `sr` Hz, checked.

    Parameters
    ----------
    path : str or Path
        WAV, FLAC, OGG/Vorbis or MP3 (anything libsndfile >= 1.1 decodes).
    sr : int
        analysis rate. 24 kHz is divisible by the usual capture rates (24, 25, 30, 48, 50,
        60 fps), so every frame starts on a whole sample.
    min_duration, on_clipping :
        see :func:`check_audio`.

    Returns
    -------
    y : np.ndarray [shape=(n,), float32]
    info : dict
        :func:`check_audio`'s measurements plus ``path``, ``sr``, ``source_sr``, ``channels``.

    Raises
    ------
    InputError
        No such file, a truncated WAV (:func:`check_wav_length`), audio libsndfile cannot
        decode, or a signal :func:`check_audio` refuses.
    """
    import soundfile as sf

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such audio file")
    check_wav_length(path)
    try:
        data, source_sr = sf.read(str(path), dtype="float32", always_2d=True)
    except Exception as exc:  # soundfile raises LibsndfileError/RuntimeError with C messages
        raise InputError(f"{path}: cannot decode audio ({exc})") from None
    channels = int(data.shape[1])
    mono = data.mean(axis=1)
    # checked at the file's own rate: clipping is a property of the file, and resampling
    # rounds clipped plateaus off (or overshoots them)
    info = check_audio(mono, source_sr, name=str(path), min_duration=min_duration,
                       on_clipping=on_clipping)
    y = resample(mono, source_sr, sr)
    info.update(path=str(path), sr=int(sr), source_sr=int(source_sr), channels=channels)
    return y, info
