"""Music beat tracking that does not depend on the file's sample rate, with tempo octaves reported.

librosa's beat tracker works on an onset envelope whose frame rate is ``sr / hop``: the same
song at 22.05, 24 and 44.1 kHz gives envelopes at different rates, different tempo bins and
different tempi (64.6 / 100.4 / 129.2 BPM measured on one song). Here every signal is first
resampled to one analysis rate (:data:`ANALYSIS_SR`, soxr), so the envelope, the tempo and
the beats are those of the music, not of the file.

Tempo is the peak of the envelope's autocorrelation read as a comb (a period ``L`` also
correlates at ``2L``, ``3L``, ``4L``), scored with its octave neighbours (half and double
tempo) and a log-normal prior around 120 BPM (Ellis 2007's tempo prior); beats are placed
by dynamic programming at that tempo (Ellis 2007, librosa's ``beat_track``) and the reported
tempo is the slope of the beat grid. The competing octave (half or double) and its score are
returned, so a caller can say "this may be the double tempo" instead of guessing.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["ANALYSIS_SR", "HOP", "onset_envelope", "onset_envelope_low", "tempo_candidates", "track_beats", "downbeat_phase"]

#: every signal is analysed at this rate (the onset envelope then runs at ANALYSIS_SR / HOP Hz)
ANALYSIS_SR = 22050
HOP = 256


def onset_envelope(y: np.ndarray, sr: int) -> np.ndarray:
    """Onset strength [shape=(N,)] at ``ANALYSIS_SR / HOP`` frames per second (about 86 Hz).

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
    sr : int
        The signal's rate; it is resampled to :data:`ANALYSIS_SR` first.
    """
    import librosa

    y = np.asarray(y, dtype=np.float32)
    if sr != ANALYSIS_SR:
        y = librosa.resample(y, orig_sr=sr, target_sr=ANALYSIS_SR, res_type="soxr_hq")
    return librosa.onset.onset_strength(y=y, sr=ANALYSIS_SR, hop_length=HOP)


def tempo_candidates(env: np.ndarray, bpm_range=(60.0, 200.0), prior_bpm: float = 120.0,
                     prior_octaves: float = 1.0, step_bpm: float = 0.05) -> dict:
    """Tempo of an onset envelope, with the competing tempo octave.

    Parameters
    ----------
    env : np.ndarray [shape=(N,)]
        From :func:`onset_envelope`.
    bpm_range : (float, float)
        Tempi a beat may have.
    prior_bpm, prior_octaves : float
        Log-normal prior: centre and standard deviation in octaves.
    step_bpm : float
        Resolution of the search (the lag is interpolated, so this is not the frame grid's).

    Returns
    -------
    result : dict
        ``bpm`` (best), ``score``, ``octave_bpm`` (the better of half and double tempo) and
        ``octave_score``, ``octave_ratio`` (``octave_score / score``: near 1 means the octave
        is ambiguous).
    """
    fps = ANALYSIS_SR / HOP
    x = np.asarray(env, dtype=float)
    x = x - x.mean()
    n = len(x)
    if n < 8 or not np.any(x):
        raise InputError("no onsets to estimate a tempo from (silence or a constant signal)")
    ac = np.correlate(x, x, mode="full")[n - 1:] / (n - np.arange(n))
    ac = ac / ac[0]

    def comb(bpm):
        lag = 60.0 * fps / np.asarray(bpm, dtype=float)
        # beyond the signal the correlation is unknown: count it as none
        return sum(np.interp(k * lag, np.arange(n), ac, right=0.0) / k for k in (1, 2, 3, 4))

    def family(bpm):
        # a tempo is heard with its octaves: half and double tempo support it
        return comb(bpm) + 0.5 * (comb(bpm / 2.0) + comb(bpm * 2.0))

    lo, hi = bpm_range
    cand = np.arange(lo, hi + step_bpm / 2, step_bpm)
    prior = np.exp(-0.5 * (np.log2(cand / prior_bpm) / prior_octaves) ** 2)
    score = family(cand) * prior
    i = int(np.argmax(score))
    best = float(cand[i])
    octs = [(b, float(family(b) * np.exp(-0.5 * (np.log2(b / prior_bpm) / prior_octaves) ** 2)))
            for b in (best / 2.0, best * 2.0) if lo <= b <= hi]
    ob, os_ = max(octs, key=lambda p: p[1]) if octs else (float("nan"), 0.0)
    return {"bpm": best, "score": float(score[i]), "octave_bpm": float(ob), "octave_score": os_,
            "octave_ratio": os_ / float(score[i]) if score[i] > 0 else 0.0}


def track_beats(y: np.ndarray, sr: int, bpm_range=(60.0, 200.0), tightness: float = 100.0) -> dict:
    """Beat times of a music signal, the same at any sample rate.

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
    sr : int
    bpm_range : (float, float)
    tightness : float
        How strictly the beats keep the tempo (librosa's DP parameter).

    Returns
    -------
    result : dict
        ``beats`` [shape=(B,)] seconds, ``bpm`` (the grid's slope), ``envelope`` [shape=(N,)]
        and its ``fps``, and the :func:`tempo_candidates` fields under ``tempo``
        (``octave_bpm``, ``octave_ratio``: the tempo octave a listener might hear instead).

    Raises
    ------
    InputError
        Silence, or fewer than 4 beats.
    """
    import librosa

    env = onset_envelope(y, sr)
    tempo = tempo_candidates(env, bpm_range)
    _, frames = librosa.beat.beat_track(onset_envelope=env, sr=ANALYSIS_SR, hop_length=HOP, bpm=tempo["bpm"],
                                        tightness=tightness, units="frames")
    beats = librosa.frames_to_time(frames, sr=ANALYSIS_SR, hop_length=HOP)
    if len(beats) < 4:
        raise InputError(f"beat tracking found {len(beats)} beats; at least 4 are needed")
    k = np.arange(len(beats))
    bpm = float(60.0 / np.polyfit(k, beats, 1)[0])
    return {"beats": beats, "bpm": bpm, "envelope": env, "fps": ANALYSIS_SR / HOP, "tempo": tempo}


def downbeat_phase(y: np.ndarray, sr: int, beats: np.ndarray, beats_per_bar: int = 4) -> int:
    """Which beat of ``beats_per_bar`` starts the bar: the phase whose beats carry the strongest
    mean low-frequency (< 200 Hz) onset strength (kick drum or bass on the one; wrong for music
    whose low end does not mark the bar)."""
    env = onset_envelope_low(y, sr)
    frames = np.clip(np.round(np.asarray(beats) * ANALYSIS_SR / HOP).astype(int), 0, len(env) - 1)
    strength = env[frames]
    return int(np.argmax([strength[p::beats_per_bar].mean() if len(strength[p::beats_per_bar]) else -np.inf
                          for p in range(beats_per_bar)]))


def onset_envelope_low(y: np.ndarray, sr: int) -> np.ndarray:
    """:func:`onset_envelope` of the band below 200 Hz (16 mel bands)."""
    import librosa

    y = np.asarray(y, dtype=np.float32)
    if sr != ANALYSIS_SR:
        y = librosa.resample(y, orig_sr=sr, target_sr=ANALYSIS_SR, res_type="soxr_hq")
    return librosa.onset.onset_strength(y=y, sr=ANALYSIS_SR, hop_length=HOP, fmax=200.0, n_mels=16)
