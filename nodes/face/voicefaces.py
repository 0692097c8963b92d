"""Face captures made by rule for a *real* singing voice: the real-voice evaluation's ground truth.

No face capture of the shared real voices exists (vocadito has audio, f0 and notes; the one
real Live Link Face take has no audio). So each voice is given faces by rules of three
singing styles, driven by what a listener hears, measured independently of kagura's own
analysis: the pitch (a reference f0 track, or librosa's pYIN), the loudness, the note
onsets and the phrases (voiced stretches between breaths). Every rule has its own time
course (a brow that rises over a third of a second, eyes that close while a note is held,
a nod that decays after a phrase starts), which a frame-by-frame linear model cannot
follow but a listener's face does; blinks, gaze, head drift and noise are random, as in
:mod:`kagura.nodes.face.synthetic`.

Styles (:data:`STYLES`):

- ``warm``: brows rise with pitch, eyes widen on loud note starts, cheeks squint on long
  loud notes, a nod at each phrase start, the head turning slowly through a phrase;
- ``intense``: eyes close while a high note is held, brows lower with sustained loudness,
  sneers on loud high notes, the chin lifts with pitch, the head tilts with the melody's
  rise over the phrase;
- ``lively``: a head bob on every note start, the head turning with the melody's
  direction, squints with loudness, brows up at phrase ends, a puff of the cheeks in
  breaths.
"""
from __future__ import annotations

import numpy as np

from .arkit import ARKIT_52
from .synthetic import _rng, _smooth, add_gaze

__all__ = ["STYLES", "VoiceControl", "voice_control", "style_capture"]

STYLES = ("warm", "intense", "lively")


class VoiceControl(dict):
    """Per-frame signals of a performance at `fps`: ``t``, ``voiced`` [0/1], ``pitch_rel``
    (semitones from the singer's median, held through breaths), ``loud`` [0, 1],
    ``since_onset``, ``held`` (s the current note has been held; 0 unvoiced),
    ``since_phrase``, ``since_phrase_end`` (s), ``phrase_pos`` [0, 1], ``fps``."""


def _since(events: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Seconds since the latest event at or before each time (inf before the first)."""
    events = np.sort(np.asarray(events, dtype=np.float64))
    k = np.searchsorted(events, t, side="right") - 1
    return np.where(k >= 0, t - events[np.clip(k, 0, None)], np.inf)


def voice_control(audio: np.ndarray, sr: int, f0_times: np.ndarray, f0_hz: np.ndarray, onsets,
                  *, fps: float = 30.0, n_frames: int | None = None, breath_s: float = 0.3) -> VoiceControl:
    """The control signals of a voice from its pitch track and note onsets.

    Parameters
    ----------
    audio : np.ndarray [shape=(n,)]
        the voice (its loudness is measured here).
    f0_times, f0_hz : np.ndarray [shape=(F,)]
        a pitch track; 0 (or less) is unvoiced.
    onsets : sequence of float
        note onset times (s).
    breath_s : float
        an unvoiced gap at least this long ends a phrase.
    """
    T = int(np.ceil(len(audio) / sr * fps - 1e-9)) if n_frames is None else int(n_frames)
    t = np.arange(T) / fps
    k = np.clip(np.searchsorted(f0_times, t), 0, len(f0_times) - 1)
    f = np.asarray(f0_hz, dtype=np.float64)[k]
    voiced = f > 0
    midi = np.where(voiced, 69 + 12 * np.log2(np.maximum(f, 1e-6) / 440.0), np.nan)
    centre = float(np.nanmedian(midi)) if voiced.any() else 60.0
    rel = midi - centre
    idx = np.where(voiced, np.arange(T), 0)
    np.maximum.accumulate(idx, out=idx)              # hold the last voiced pitch through breaths
    rel = np.where(voiced.any(), np.nan_to_num(rel[idx], nan=0.0), 0.0)
    # loudness: RMS over 40 ms, 0 at 40 dB below the loud end, 1 at it
    half = int(0.02 * sr)
    c = np.clip(np.round(t * sr).astype(int), 0, max(len(audio) - 1, 0))
    sq = np.concatenate([[0.0], np.cumsum(np.asarray(audio, dtype=np.float64) ** 2)])
    lo, hi = np.clip(c - half, 0, len(audio)), np.clip(c + half, 0, len(audio))
    db = 10 * np.log10((sq[hi] - sq[lo]) / np.maximum(hi - lo, 1) + 1e-10)
    top = np.percentile(db, 95)
    loud = np.clip((db - (top - 40.0)) / 40.0, 0.0, 1.0)
    # phrases: voiced stretches separated by breaths of breath_s or more
    v = voiced.astype(np.int8)
    edges = np.flatnonzero(np.diff(np.r_[0, v, 0]))
    segs = list(zip(edges[::2], edges[1::2]))
    phrases = []
    for s, e in segs:
        if phrases and (s - phrases[-1][1]) / fps < breath_s:
            phrases[-1] = (phrases[-1][0], e)
        else:
            phrases.append((s, e))
    starts = np.array([p[0] for p in phrases]) / fps
    ends = np.array([p[1] for p in phrases]) / fps
    pos = np.zeros(T)
    for s, e in phrases:
        pos[s:e] = np.linspace(0, 1, e - s, endpoint=False)
    since_on = _since(onsets, t)
    held = np.where(voiced, np.minimum(since_on, _since(starts, t)), 0.0)
    return VoiceControl(t=t, voiced=voiced.astype(float), pitch_rel=rel, loud=loud, since_onset=since_on,
                        held=held, since_phrase=_since(starts, t), since_phrase_end=_since(ends, t),
                        phrase_pos=pos, fps=fps)


def style_capture(ctl: VoiceControl, style: str, *, seed: int = 0, name: str = "") -> np.ndarray:
    """A capture [shape=(T, 55), float32] for a voice in one of :data:`STYLES`: ARKIT_52 weights in
    [0, 1], then head yaw / pitch / roll in degrees (the layout of the demo singers)."""
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; known: {STYLES}")
    fps, t = ctl["fps"], ctl["t"]
    T = len(t)
    rng = _rng(seed, "voiceface", style, name)
    col = {n: i for i, n in enumerate(ARKIT_52)}
    W = np.zeros((T, len(ARKIT_52)))
    voiced = _smooth(ctl["voiced"], fps, 0.05)
    loud = _smooth(ctl["loud"], fps, 0.04)
    pitch = _smooth(ctl["pitch_rel"], fps, 0.1)
    decay = lambda since, tau: np.where(np.isfinite(since), np.exp(-np.nan_to_num(since, posinf=1e3) / tau), 0.0)  # noqa: E731
    # the mouth: open with loudness, a little rounding and spreading with pitch
    W[:, col["jawOpen"]] = 0.6 * loud * voiced
    W[:, col["mouthFunnel"]] = 0.3 * np.clip(-pitch / 6, 0, 1) * voiced
    for side in ("Left", "Right"):
        W[:, col[f"mouthStretch{side}"]] = 0.3 * np.clip(pitch / 6, 0, 1) * loud
        W[:, col[f"mouthLowerDown{side}"]] = 0.35 * loud * voiced
    W[:, col["mouthClose"]] = 0.15 * (1 - voiced)
    head = np.zeros((T, 3))
    if style == "warm":
        brow = np.clip(0.3 + 0.05 * _smooth(pitch, fps, 0.3), 0, 1) * (0.5 + 0.5 * voiced)
        W[:, col["browInnerUp"]] = brow
        W[:, col["browOuterUpLeft"]] = W[:, col["browOuterUpRight"]] = 0.7 * brow
        wide = _smooth(decay(ctl["since_onset"], 0.4) * np.clip(loud - 0.4, 0, None) * 2, fps, 0.05)
        long_loud = _smooth(np.clip(ctl["held"] - 0.4, 0, 1.0) * loud, fps, 0.2)
        for side in ("Left", "Right"):
            W[:, col[f"eyeWide{side}"]] = 0.6 * wide
            W[:, col[f"cheekSquint{side}"]] = 0.5 * long_loud
        head[:, 1] = -6.0 * decay(ctl["since_phrase"], 0.35) + 0.3 * pitch
        head[:, 0] = 5.0 * np.sin(np.pi * ctl["phrase_pos"]) * voiced
    elif style == "intense":
        closing = _smooth(((ctl["held"] > 0.35) & (ctl["pitch_rel"] > 1.0)).astype(float), fps, 0.15)
        sustained = _smooth(loud, fps, 0.5)
        for side in ("Left", "Right"):
            W[:, col[f"eyeBlink{side}"]] = 0.85 * closing
            W[:, col[f"eyeSquint{side}"]] = 0.3 * sustained
            W[:, col[f"browDown{side}"]] = 0.5 * np.clip(sustained - 0.3, 0, None)
            W[:, col[f"noseSneer{side}"]] = 0.6 * np.clip(loud - 0.5, 0, None) * (pitch > 1)
        rise = pitch - _smooth(pitch, fps, 1.5)
        head[:, 2] = 5.0 * np.clip(_smooth(rise, fps, 0.4), -2, 2)
        head[:, 1] = 1.2 * np.clip(pitch, -4, 6) + 2.0 * closing
    else:  # lively
        bob = decay(ctl["since_onset"], 0.15) * voiced
        trend = _smooth(pitch, fps, 0.2) - _smooth(pitch, fps, 1.0)
        end_lift = decay(ctl["since_phrase_end"], 0.5) * (1 - voiced)
        for side in ("Left", "Right"):
            W[:, col[f"eyeSquint{side}"]] = 0.5 * loud
            W[:, col[f"cheekSquint{side}"]] = 0.35 * loud
            W[:, col[f"noseSneer{side}"]] = 0.3 * np.clip(loud - 0.6, 0, None) * 2
        W[:, col["browInnerUp"]] = 0.2 + 0.5 * end_lift
        W[:, col["cheekPuff"]] = 0.25 * _smooth(1 - ctl["voiced"], fps, 0.2) * (ctl["since_phrase_end"] < 1.0)
        head[:, 1] = 3.0 * bob
        head[:, 0] = 4.0 * np.clip(trend, -3, 3)
    # what nobody could predict from the voice: blinks, gaze, head drift, noise. Blinks as
    # in the real Live Link Face take (../shared: 0.33 a second, peaks ~0.85, eyeBlink std
    # 0.15): most at the breath after a phrase, the rest at random
    ends = t[np.flatnonzero(np.diff(ctl["voiced"]) < 0)]
    ends = ends[np.isin(np.round(ends * fps).astype(int) + 1,
                        np.flatnonzero(np.isfinite(ctl["since_phrase_end"]) & (ctl["since_phrase_end"] < 0.5 / fps)))]
    blink_t = [e + 0.08 + 0.1 * rng.random() for e in ends if rng.random() < 0.7]
    blink_t += list(rng.uniform(0, t[-1] + 1 / fps, size=rng.poisson(0.15 * (t[-1] + 1 / fps))))
    blinks = 0.85 * np.clip(sum((np.exp(-0.5 * ((t - b) / 0.045) ** 2) for b in blink_t), np.zeros(T)), 0, 1)
    for side in ("Left", "Right"):
        W[:, col[f"eyeBlink{side}"]] = np.maximum(W[:, col[f"eyeBlink{side}"]], blinks)
    add_gaze(W, col, rng, fps)
    W += _smooth(rng.standard_normal(W.shape), fps, 0.05) * 0.01
    head = _smooth(head, fps, 0.08) + _smooth(rng.standard_normal(head.shape), fps, 0.5) * 0.6
    return np.concatenate([np.clip(W, 0, 1), head], axis=1).astype(np.float32)
