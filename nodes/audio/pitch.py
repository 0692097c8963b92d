"""Pitch of a singing voice, and the notes it sings, for song information from audio.

The tracker is YIN (de Cheveigné & Kawahara 2002) on the voice resampled to 16 kHz with a
10 ms hop: the cumulative mean normalised difference ``d'(tau)`` of every frame, the first
dip below a threshold (else the global minimum), refined by parabolic interpolation. The
frame's *aperiodicity* is ``d'`` at the chosen lag (0 for a perfectly periodic frame).

Why not the others (measured on vocadito_1, 33 s, raw pitch accuracy at 50 cents against
its reference f0, time scaled to a 3-minute song, on the shared 2-core machine;
docs/singing_face.md):

- ``librosa.pyin`` at its defaults: 0.98 at about 66 s (its Viterbi over 2 x 600 pitch
  states per frame is the cost); at 16 kHz, hop 20 ms, 0.2-semitone bins: 0.98 at 15 s;
- kagura's earlier tracker (librosa.yin at 24 kHz, hop 21 ms, a loudness gate 30 dB below
  the loudest frame that drops quiet sung frames): 0.84;
- this module: 0.98 at about 1.5 s.

The pitch is reported for every frame (``f0`` never 0) with a separate voicing decision,
the convention of MIREX and mir_eval (an unvoiced frame's pitch is its best guess), so a
wrong voicing decision does not also lose the pitch.
"""
from __future__ import annotations

import numpy as np

__all__ = ["track_pitch", "PitchTrack", "notes_from_pitch", "hz_to_midi"]


class PitchTrack(dict):
    """``times`` [shape=(F,)] (s), ``f0`` [shape=(F,)] (Hz, every frame), ``aperiodicity``
    [shape=(F,)] (YIN's ``d'`` at the chosen lag, in [0, ~1.5]), ``voiced`` [shape=(F,), bool],
    ``rms_db`` [shape=(F,)], ``hop_s``."""


def hz_to_midi(f: np.ndarray) -> np.ndarray:
    """MIDI note number of frequencies in Hz (69 = A4 = 440 Hz)."""
    return 69.0 + 12.0 * np.log2(np.maximum(np.asarray(f, dtype=np.float64), 1e-6) / 440.0)


def _cmnd(frames: np.ndarray, tau_max: int) -> np.ndarray:
    """Cumulative mean normalised difference [shape=(F, tau_max + 1)] of frames [shape=(F, N)]
    over a window of ``W = N - tau_max`` samples (YIN eq. 6 and 8)."""
    from scipy.fft import irfft, next_fast_len, rfft

    F, N = frames.shape
    W = N - tau_max
    n = next_fast_len(N + W)
    a = rfft(frames[:, :W], n, axis=1)
    b = rfft(frames, n, axis=1)
    # r(tau) = sum_{j < W} x_j x_{j + tau}
    r = irfft(np.conj(a) * b, n, axis=1)[:, :tau_max + 1]
    c = np.concatenate([np.zeros((F, 1)), np.cumsum(frames.astype(np.float64) ** 2, axis=1)], axis=1)
    e0 = c[:, W]
    e_tau = c[:, W:W + tau_max + 1] - c[:, :tau_max + 1]
    d = np.maximum(e0[:, None] + e_tau - 2.0 * r, 0.0)
    out = np.ones_like(d)
    csum = np.cumsum(d[:, 1:], axis=1)
    out[:, 1:] = d[:, 1:] * np.arange(1, tau_max + 1)[None, :] / np.maximum(csum, 1e-12)
    return out


def track_pitch(y: np.ndarray, sr: int, *, fmin: float = 65.0, fmax: float = 1600.0,
                analysis_sr: int = 16000, hop_s: float = 0.01, threshold: float = 0.15,
                voicing_aperiodicity: float = 0.35, silence_db: float = -50.0,
                median_frames: int = 5) -> PitchTrack:
    """YIN pitch track of a monophonic voice (module docstring).

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
        mono voice at `sr` Hz.
    fmin, fmax : float
        pitch search range (Hz); 1600 Hz reaches a soprano's G6.
    analysis_sr : int
        the voice is resampled to this rate first (16 kHz keeps every voice harmonic that
        matters for the period and quarters the cost of 44.1 kHz).
    hop_s : float
        frame step (s); frame ``i`` is centred on ``i * hop_s``.
    threshold : float
        YIN's absolute threshold on ``d'`` for the first dip.
    voicing_aperiodicity : float
        a frame is voiced when its aperiodicity is below this ...
    silence_db : float
        ... and its RMS is above this level relative to the 95th percentile frame (dB).
    median_frames : int
        median filter (odd, in frames) on the pitch in semitones, which removes one- and
        two-frame octave blips; 1 turns it off.

    Returns
    -------
    track : PitchTrack

    Examples
    --------
    >>> sr = 16000
    >>> y = np.sin(2 * np.pi * 220.0 * np.arange(sr) / sr).astype(np.float32)
    >>> tr = track_pitch(y, sr)
    >>> bool(np.all(np.abs(tr["f0"][5:-5] - 220.0) < 1.0)), bool(tr["voiced"][5:-5].all())
    (True, True)
    """
    from scipy.ndimage import median_filter

    y = np.asarray(y, dtype=np.float32).reshape(-1)
    if sr != analysis_sr:
        import soxr

        y = soxr.resample(y, sr, analysis_sr, quality="HQ").astype(np.float32)
    sr = analysis_sr
    hop = int(round(hop_s * sr))
    tau_min = max(int(np.floor(sr / fmax)), 2)
    tau_max = int(np.ceil(sr / fmin))
    N = 2 * tau_max + 2        # the window W = N - tau_max holds at least one period of fmin
    n_frames = int(np.ceil(len(y) / hop)) + 1 if len(y) else 0
    pad = np.pad(y, (N // 2, N + hop))
    frames = np.lib.stride_tricks.sliding_window_view(pad, N)[::hop][:n_frames]
    f0 = np.empty(n_frames)
    aper = np.empty(n_frames)
    rms = np.empty(n_frames)
    for s in range(0, n_frames, 4096):  # bounded memory on long songs
        fr = frames[s:s + 4096].astype(np.float64)
        d = _cmnd(fr, tau_max)
        seg = d[:, tau_min:tau_max + 1]
        # first dip below the threshold: the first local minimum of d' under it
        inner = np.zeros_like(seg, dtype=bool)
        inner[:, 1:-1] = (seg[:, 1:-1] <= seg[:, :-2]) & (seg[:, 1:-1] < seg[:, 2:])
        below = inner & (seg < threshold)
        has = below.any(axis=1)
        k = np.where(has, np.argmax(below, axis=1), np.argmin(seg, axis=1))
        # parabolic interpolation of the dip
        km = np.clip(k, 1, seg.shape[1] - 2)
        rows = np.arange(len(seg))
        a, b, c = seg[rows, km - 1], seg[rows, km], seg[rows, km + 1]
        den = a - 2 * b + c
        shift = np.where((den > 1e-12) & (k == km), 0.5 * (a - c) / np.where(den > 1e-12, den, 1.0), 0.0)
        tau = tau_min + k + np.clip(shift, -0.5, 0.5)
        f0[s:s + 4096] = sr / tau
        aper[s:s + 4096] = seg[rows, k]
        w = fr[:, :N - tau_max]
        rms[s:s + 4096] = 10 * np.log10(np.mean(w ** 2, axis=1) + 1e-12)
    ref = np.percentile(rms, 95) if n_frames else 0.0
    voiced = (aper < voicing_aperiodicity) & (rms > ref + silence_db)
    if median_frames > 1 and n_frames:
        m = median_filter(hz_to_midi(f0), size=int(median_frames), mode="nearest")
        f0 = 440.0 * 2.0 ** ((m - 69.0) / 12.0)
    return PitchTrack(times=np.arange(n_frames) * hop / sr, f0=f0, aperiodicity=aper, voiced=voiced,
                      rms_db=rms, hop_s=hop / sr)


def notes_from_pitch(track: PitchTrack, *, min_note_s: float = 0.08, split_semitones: float = 0.75,
                     min_gap_s: float = 0.05) -> np.ndarray:
    """Notes ``(onset_s, offset_s, midi_pitch)`` [shape=(N, 3)] from a pitch track.

    A note is a stretch of voiced frames; it ends at an unvoiced gap of `min_gap_s` or
    more, or where the pitch leaves the note's running median by more than
    `split_semitones` for `min_note_s` (vibrato and scoops of a sustained note stay in
    it). Its pitch is the median of its frames rounded to a semitone; notes shorter than
    `min_note_s` are dropped.
    """
    t, f0, voiced, dt = track["times"], track["f0"], np.asarray(track["voiced"], dtype=bool), track["hop_s"]
    midi = hz_to_midi(f0)
    n_min = max(int(round(min_note_s / dt)), 1)
    gap = max(int(round(min_gap_s / dt)), 1)
    # close unvoiced gaps shorter than min_gap_s (a consonant inside a legato line)
    v = voiced.copy()
    idx = np.flatnonzero(voiced)
    if len(idx) > 1:
        for a, b in zip(idx[:-1], idx[1:]):
            if 1 < b - a <= gap:
                v[a:b] = True
    notes = []
    edges = np.flatnonzero(np.diff(np.r_[0, v.astype(np.int8), 0]))
    for s, e in zip(edges[::2], edges[1::2]):
        start = s
        i = s
        while i < e:
            cur = np.median(midi[start:i + 1])
            if abs(midi[i] - cur) > split_semitones and i - start >= n_min:
                run = np.abs(midi[i:min(i + n_min, e)] - cur) > split_semitones
                if run.all() and len(run) == n_min:
                    notes.append((start, i))
                    start = i
            i += 1
        notes.append((start, e))
    out = [(t[a], t[b - 1] + dt, float(np.round(np.median(midi[a:b][voiced[a:b]] if voiced[a:b].any() else midi[a:b]))))
           for a, b in notes if b - a >= n_min]
    return np.array(out, dtype=np.float64).reshape(-1, 3)
