"""Music beat tracking that does not depend on the file's sample rate, with tempo octaves reported.

librosa's beat tracker works on an onset envelope whose frame rate is ``sr / hop``: the same
song at 22.05, 24 and 44.1 kHz gives envelopes at different rates, different tempo bins and
different tempi (64.6 / 100.4 / 129.2 BPM measured on one song). Here every signal is first
resampled to one analysis rate (:data:`ANALYSIS_SR`, soxr), so the envelope, the tempo and
the beats are those of the music, not of the file.

Three stages, each from one principle:

1. **Period** (:func:`tempo_candidates`): the full-band onset envelope's autocorrelation read
   as a comb (a period ``L`` also correlates at ``2L``, ``3L``, ``4L``), scored with its octave
   neighbours (half and double tempo) and a log-normal prior around 120 BPM (Ellis 2007's tempo
   prior). A multiple of the lag that reaches past half the excerpt is not counted: it rests on
   too few frame pairs to mean anything (on the 2.8 s madmom sample it made 4/3 of the tempo win).
2. **Grid** (:func:`viterbi_beats`): a Viterbi search over a tempo-phase state space (the
   state is the current beat period and the frames since the last beat, as in madmom's DBN,
   Krebs et al. 2015), with Ellis's additive objective: onset strength at the beats, less
   ``tightness (log(P / tau))^2`` for a period ``P`` away from the tempo ``tau`` and
   ``change_weight (log(P' / P))^2`` for a change of period between two beats. Unlike Ellis's
   DP, whose beats may each pick the nearest strong onset, the period is part of the state, so
   the grid keeps one phase through syncopations instead of sliding between beat and off-beat.
3. **Phase** (:func:`bass_phase`): the full band finds the pulse but not which half of it is
   the beat: in syncopated music the off-beats carry the loudest onsets (bossa-nova comping,
   GuitarSet: 3.6x the beats'). The bass (40-180 Hz, a 4096-point STFT that resolves it) marks
   the beat in most styles, so the grid is moved by half a period when, and only when, the
   bass onsets on the moved grid are significantly stronger than on the grid (one-sided
   Wilcoxon signed-rank test over the beats, p < 0.05). Without such evidence (no bass, a
   short excerpt) the full band's phase stands.

The reported tempo is the slope of the beat grid. The competing octave (half or double) and its
score are returned, so a caller can say "this may be the double tempo" instead of guessing.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["ANALYSIS_SR", "HOP", "BASS_BAND_HZ", "analysis_signal", "onset_envelope", "onset_envelope_low",
           "bass_onset_envelope", "tempo_candidates", "viterbi_beats", "trim_beats", "bass_phase", "track_beats",
           "downbeat_phase"]

#: every signal is analysed at this rate (the onset envelope then runs at ANALYSIS_SR / HOP Hz)
ANALYSIS_SR = 22050
HOP = 256
#: the band whose onsets decide the beat phase: bass notes and kick drums
BASS_BAND_HZ = (40.0, 180.0)


def analysis_signal(y: np.ndarray, sr: int) -> np.ndarray:
    """``y`` [shape=(n,)] at ``sr`` resampled to :data:`ANALYSIS_SR` (float32, soxr_hq)."""
    import librosa

    y = np.asarray(y, dtype=np.float32)
    if sr != ANALYSIS_SR:
        y = librosa.resample(y, orig_sr=sr, target_sr=ANALYSIS_SR, res_type="soxr_hq")
    return y


def onset_envelope(y: np.ndarray, sr: int) -> np.ndarray:
    """Onset strength [shape=(N,)] at ``ANALYSIS_SR / HOP`` frames per second (about 86 Hz).

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
    sr : int
        The signal's rate; it is resampled to :data:`ANALYSIS_SR` first.
    """
    import librosa

    return librosa.onset.onset_strength(y=analysis_signal(y, sr), sr=ANALYSIS_SR, hop_length=HOP)


def onset_envelope_low(y: np.ndarray, sr: int) -> np.ndarray:
    """:func:`onset_envelope` of the band below 200 Hz (16 mel bands)."""
    import librosa

    return librosa.onset.onset_strength(y=analysis_signal(y, sr), sr=ANALYSIS_SR, hop_length=HOP,
                                        fmax=200.0, n_mels=16)


def bass_onset_envelope(y: np.ndarray, sr: int, band=BASS_BAND_HZ, n_fft: int = 4096) -> np.ndarray:
    """Spectral flux of the bass band [shape=(N,)], frames as :func:`onset_envelope`'s.

    The rise of magnitude, summed over the STFT bins inside ``band``. A 4096-point window
    (5.4 Hz bins at 22.05 kHz) resolves bass notes. The magnitude is not log-compressed: a
    bass note or a kick is loud there, while the broadband attack of a strum or a hi-hat is
    weak in this band and a log would raise it to the bass's level (a synthetic bossa nova's
    bass then no longer stands out); linear, the phase test is also independent of the level.

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
    sr : int
    band : (float, float)
        Hz.
    n_fft : int
        Window at :data:`ANALYSIS_SR`.
    """
    import librosa

    x = analysis_signal(y, sr)
    f = librosa.fft_frequencies(sr=ANALYSIS_SR, n_fft=n_fft)
    rows = (f >= band[0]) & (f < band[1])
    s = np.abs(librosa.stft(x, n_fft=n_fft, hop_length=HOP)[rows])
    flux = np.maximum(np.diff(s, axis=1), 0.0).sum(axis=0)
    # a centred window's magnitude rises as an onset enters its leading edge, half a window
    # early (93 ms at 4096 points): delayed by that, as librosa's onset_strength(center=True) is
    lead = n_fft // (2 * HOP)
    return np.concatenate([np.zeros(lead + 1), flux])[:s.shape[1]]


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
        # the fundamental lag always counts (beyond the signal its correlation is unknown: none);
        # a multiple past half the signal averages too few frame pairs to be evidence
        return sum(np.where((k == 1) | (k * lag <= n / 2.0), np.interp(k * lag, np.arange(n), ac, right=0.0), 0.0) / k
                   for k in (1, 2, 3, 4))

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


def viterbi_beats(act: np.ndarray, period: float, band: float = 0.12, tightness: float = 100.0,
                  change_weight: float = 1000.0) -> np.ndarray:
    """Beat frames of an activation by Viterbi over (beat period, frames since the last beat).

    Maximises ``sum act[beats] - sum_k tightness (log(P_k / period))^2
    - change_weight (log(P_k / P_{k-1}))^2`` over beat sequences whose intervals ``P_k``
    (integer frames) lie within ``band`` of ``period``: Ellis 2007's objective (with his
    tightness) on madmom's tempo-phase state space (Krebs et al. 2015), the period carried from
    beat to beat.

    Parameters
    ----------
    act : np.ndarray [shape=(T,)]
        Activation per frame; zero-mean, so that a beat on an ordinary frame gains nothing.
    period : float
        The tempo's beat period in frames.
    band : float
        Relative range of the beat periods searched.
    tightness, change_weight : float
        Weights of the two period terms, in units of ``act``.

    Returns
    -------
    frames : np.ndarray [shape=(B,), int]
        Increasing.
    """
    act = np.asarray(act, dtype=float)
    periods = np.arange(max(int(np.floor(period * (1.0 - band))), 2), int(np.ceil(period * (1.0 + band))) + 1)
    n_p = len(periods)
    # states are laid out period by period: start[i] + phase, phase 0 being a beat
    start = np.concatenate([[0], np.cumsum(periods)[:-1]])
    end = start + periods - 1
    lp = np.log(periods)
    step = -change_weight * (lp[None, :] - lp[:, None]) ** 2 - tightness * (lp[None, :] - np.log(period)) ** 2
    T = len(act)
    back = np.zeros((T, n_p), dtype=np.int32)
    score = np.zeros(int(periods.sum()))
    score[start] = act[0]
    cols = np.arange(n_p)
    for t in range(1, T):
        cand = score[end][:, None] + step
        back[t] = np.argmax(cand, axis=0)
        score = np.roll(score, 1)            # every phase advances one frame ...
        score[start] = cand[back[t], cols] + act[t]   # ... and a period's end starts a beat
    s = int(np.argmax(score))
    i = int(np.searchsorted(start, s, side="right") - 1)
    phase = s - start[i]
    beats = []
    for t in range(T - 1, -1, -1):
        if phase == 0:
            beats.append(t)
            i = back[t, i]
            phase = periods[i] - 1
        else:
            phase -= 1
    return np.asarray(beats[::-1], dtype=np.int64)


def trim_beats(frames: np.ndarray, env: np.ndarray, period: float) -> np.ndarray:
    """``frames`` without the leading and trailing beats in silence or near-silence.

    The Viterbi grid runs through the whole signal (its state must wrap every period); beats
    before the music starts or after it ends are dropped as librosa's ``beat_track(trim=True)``
    drops them: the envelope smoothed by a Gaussian one period wide, read at the beats and
    smoothed over 5 beats (Hann), against half its RMS.

    Parameters
    ----------
    frames : np.ndarray [shape=(B,)]
    env : np.ndarray [shape=(T,)]
    period : float
        Beat period in frames.
    """
    from scipy.signal import convolve
    from scipy.signal.windows import hann

    if len(frames) == 0:
        return frames
    k = np.arange(-int(period), int(period) + 1)
    local = np.convolve(env, np.exp(-0.5 * (k * 32.0 / period) ** 2), mode="same")
    at = convolve(local[frames], hann(5), mode="same")
    strong = np.flatnonzero(at > 0.5 * np.sqrt(np.mean(at ** 2)))
    return frames[strong[0]:strong[-1] + 1] if len(strong) else frames[:0]


def _local_max(x: np.ndarray, idx: np.ndarray, reach: int):
    """Largest ``x`` within ``reach`` frames of each of ``idx``: (values, frames), each [shape=(len(idx),)]."""
    idx = np.clip(np.asarray(idx, dtype=int), 0, len(x) - 1)
    win = np.clip(idx[:, None] + np.arange(-reach, reach + 1)[None, :], 0, len(x) - 1)
    at = win[np.arange(len(idx)), np.argmax(x[win], axis=1)]
    return x[at], at


def bass_phase(bass: np.ndarray, frames: np.ndarray, alpha: float = 0.05, reach: int = 2) -> dict:
    """Whether the beat is half a period after the grid: the bass's verdict (module docstring).

    Parameters
    ----------
    bass : np.ndarray [shape=(T,)]
        :func:`bass_onset_envelope`.
    frames : np.ndarray [shape=(B,)]
        The grid.
    alpha : float
        Significance level of the one-sided Wilcoxon signed-rank test.
    reach : int
        Frames either side of a position searched for its onset (timing spread of played notes).

    Returns
    -------
    result : dict
        ``shift`` (bool), ``p_value``, ``bass_ratio`` (mean bass onset on the moved grid over
        that on the grid), ``n`` (beat pairs compared), ``moved`` [shape=(B',)]: the grid half
        a period later (one more beat before the first where it fits).
    """
    from scipy.stats import wilcoxon

    frames = np.asarray(frames, dtype=int)
    if len(frames) < 6:
        return {"shift": False, "p_value": 1.0, "bass_ratio": float("nan"), "n": max(len(frames) - 1, 0),
                "moved": frames}
    on, _ = _local_max(bass, frames[:-1], reach)
    mid = np.concatenate([[frames[0] - (frames[1] - frames[0]) / 2.0], (frames[:-1] + frames[1:]) / 2.0])
    moved = np.round(mid[mid >= 0]).astype(int)
    off = _local_max(bass, moved, reach)[0][-len(on):]
    p = float(wilcoxon(off, on, alternative="greater").pvalue) if np.any(off != on) else 1.0
    ratio = float(off.mean() / on.mean()) if on.mean() > 0 else float("inf")
    return {"shift": p < alpha, "p_value": p, "bass_ratio": ratio, "n": len(on), "moved": moved}


def track_beats(y: np.ndarray, sr: int, bpm_range=(60.0, 200.0), tightness: float = 100.0) -> dict:
    """Beat times of a music signal, the same at any sample rate.

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
    sr : int
    bpm_range : (float, float)
    tightness : float
        How strictly the beats keep the tempo (Ellis's weight, as librosa's DP parameter).

    Returns
    -------
    result : dict
        ``beats`` [shape=(B,)] seconds, ``bpm`` (the grid's slope), ``envelope`` [shape=(N,)]
        (full band) and its ``fps``, the :func:`tempo_candidates` fields under ``tempo``
        (``octave_bpm``, ``octave_ratio``: the tempo octave a listener might hear instead), and
        :func:`bass_phase`'s verdict under ``phase``.

    Raises
    ------
    InputError
        Silence, or fewer than 4 beats.
    """
    x = analysis_signal(y, sr)
    fps = ANALYSIS_SR / HOP
    env = onset_envelope(x, ANALYSIS_SR)
    tempo = tempo_candidates(env, bpm_range)
    act = env / env.std() if env.std() > 0 else env
    period = 60.0 * fps / tempo["bpm"]
    frames = trim_beats(viterbi_beats(act - act.mean(), period, tightness=tightness), env, period)
    phase = bass_phase(bass_onset_envelope(x, ANALYSIS_SR)[:len(env)], frames)
    moved = phase.pop("moved")
    if phase["shift"]:
        # each moved beat on the onset it marks (the full band times onsets more sharply than
        # the bass band's long window)
        frames = _local_max(env, moved, 2)[1]
    beats = frames / fps
    if len(beats) < 4:
        raise InputError(f"beat tracking found {len(beats)} beats; at least 4 are needed")
    k = np.arange(len(beats))
    bpm = float(60.0 / np.polyfit(k, beats, 1)[0])
    return {"beats": beats, "bpm": bpm, "envelope": env, "fps": fps, "tempo": tempo, "phase": phase}


def downbeat_phase(y: np.ndarray, sr: int, beats: np.ndarray, beats_per_bar: int = 4) -> int:
    """Which beat of ``beats_per_bar`` starts the bar: the phase whose beats carry the strongest
    mean low-frequency (< 200 Hz) onset strength (kick drum or bass on the one; wrong for music
    whose low end does not mark the bar)."""
    env = onset_envelope_low(y, sr)
    frames = np.clip(np.round(np.asarray(beats) * ANALYSIS_SR / HOP).astype(int), 0, len(env) - 1)
    strength = env[frames]
    return int(np.argmax([strength[p::beats_per_bar].mean() if len(strength[p::beats_per_bar]) else -np.inf
                          for p in range(beats_per_bar)]))
