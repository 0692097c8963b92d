"""A synthetic singer data set for the seed's chapter-4 protocol, made deterministically.

Three singers each sing two songs (different melodies, tempi and keys). A take is

- the singing voice: an additive harmonic source following the score (with the singer's
  key, timing deviations, portamento, vibrato and loudness shaping), filtered by vowel
  formants scaled to the singer's vocal tract, with consonant noise at note starts;
- the matching ground-truth capture: the 52 ARKit weights plus head yaw / pitch / roll in
  degrees. The mouth follows the vowel, consonant and loudness; the non-mouth shapes and
  the head follow each singer's own rules tied to pitch, loudness, vowel, phrase and beat
  (:data:`SINGERS`), plus blinks, gaze drift and noise nobody could predict from audio.

Everything is a function of ``seed``; the same seed gives the same bytes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kagura.runner.errors import InputError
from ..audio.song import SongInfo
from .arkit import ARKIT_52, HEAD_CHANNELS

__all__ = ["SINGERS", "SONGS", "VOWELS", "make_score", "perform", "synth_voice", "synth_capture",
           "make_take", "make_accompaniment", "SyntheticTake", "demo_takes"]

#: formant frequencies (Hz) and bandwidths of five sung vowels (Peterson & Barney style)
VOWELS = {
    "a": ((800, 1150, 2900, 3900), (80, 90, 120, 130)),
    "e": ((450, 2100, 2800, 3700), (70, 100, 120, 130)),
    "i": ((300, 2500, 3100, 3900), (60, 100, 120, 130)),
    "o": ((500, 800, 2800, 3500), (70, 80, 100, 130)),
    "u": ((330, 700, 2600, 3400), (50, 60, 170, 180)),
}
_VOWEL_KEYS = list(VOWELS)
#: per vowel: jaw opening, lip rounding, lip spreading (drive the mouth shapes)
_MOUTH = {"a": (1.0, 0.0, 0.3), "e": (0.55, 0.0, 0.8), "i": (0.3, 0.0, 1.0),
          "o": (0.7, 0.8, 0.0), "u": (0.35, 1.0, 0.0)}

#: the two songs: tempo (BPM), bars, beats per bar, tonic (MIDI), melody seed
SONGS = {
    "song_a": {"tempo": 92.0, "bars": 18, "beats_per_bar": 4, "tonic": 67, "seed": 11},
    "song_b": {"tempo": 126.0, "bars": 24, "beats_per_bar": 4, "tonic": 64, "seed": 23},
}

#: three singers: voice and timing, and the face rules that make each one individual
SINGERS = {
    "aiko": {"key": 5, "formants": 1.08, "vib_rate": 5.6, "vib_cents": 45, "lead_s": -0.06,
             "jitter_s": 0.02, "loud_accent": 0.25, "blink_rate": 0.35, "smile": 0.15,
             "rules": "raises her brows with pitch, nods on every downbeat, widens her eyes when loud,"
                      " squints her cheeks on spread vowels"},
    "bao": {"key": -7, "formants": 0.88, "vib_rate": 5.0, "vib_cents": 25, "lead_s": 0.09,
            "jitter_s": 0.03, "loud_accent": 0.1, "blink_rate": 0.25, "smile": 0.0,
            "rules": "closes his eyes while holding a high note, sways his head with the bar, lowers his"
                     " brows when loud, sneers on 'i'"},
    "chiara": {"key": 0, "formants": 1.0, "vib_rate": 6.3, "vib_cents": 60, "lead_s": 0.0,
               "jitter_s": 0.06, "loud_accent": 0.4, "blink_rate": 0.45, "smile": 0.3,
               "rules": "turns her head with the melody's direction, bobs on every beat, squints"
                        " when loud, sneers on loud high notes, lifts her chin with pitch"},
}

_CONSONANTS = ["", "m", "s", "t", "l"]


@dataclass
class SyntheticTake:
    """One generated take: what a singer sang, their voice and their face."""

    singer: str
    song: str
    score: SongInfo           # the score (what the MIDI file holds)
    audio: np.ndarray         # [shape=(n,), float32] voice at `sr`
    sr: int
    fps: float
    channels: list            # ARKIT_52 + HEAD_CHANNELS
    capture: np.ndarray       # [shape=(T, 55), float32]
    vowels: list              # vowel of each note (debug / docs)


def _rng(seed: int, *parts: str) -> np.random.Generator:
    """A generator for (seed, names) that does not depend on Python's salted str hash."""
    key = [int(seed)] + [int.from_bytes(p.encode(), "little") % (2 ** 32) for p in parts]
    return np.random.default_rng(key)


def make_score(song: str, *, seed: int = 0, tempo_scale: float = 1.0,
               bars: int | None = None) -> tuple[SongInfo, list, list]:
    """A melody in two-bar phrases with rests, long notes at phrase ends (seeded).

    Parameters
    ----------
    song : str
        a key of :data:`SONGS`.
    tempo_scale : float
        play the song this many times faster (1.2 = 20 % faster).
    bars : int or None
        length in bars (default: the song's own); the melody continues in the same style.

    Returns
    -------
    score : SongInfo
        notes in seconds, regular beat grid (four beats of lead-in silence).
    vowels, consonants : list of str
        one syllable per note.
    """
    spec = SONGS[song]
    rng = _rng(seed + spec["seed"], song)
    bpb, bars = spec["beats_per_bar"], bars or spec["bars"]
    scale = np.array([0, 2, 4, 5, 7, 9, 11, 12, 14])
    beat_s = 60.0 / (spec["tempo"] * tempo_scale)
    lead_in = 4  # beats of silence before the first phrase
    notes, vowels, cons = [], [], []
    degree = 2
    for phrase in range(bars // 2):
        beat = lead_in + phrase * 2 * bpb + (0.5 if rng.random() < 0.3 else 0.0)
        end = lead_in + (phrase + 1) * 2 * bpb - 1.0  # a beat of rest closes each phrase
        while beat < end - 0.25:
            dur = float(rng.choice([0.5, 1.0, 1.0, 1.5, 2.0], p=[0.3, 0.3, 0.2, 0.1, 0.1]))
            if end - beat - dur < 0.5:
                dur = end - beat  # the last note of the phrase is held to the rest
            degree = int(np.clip(degree + rng.choice([-2, -1, 0, 1, 1, 2, 3]), 0, len(scale) - 1))
            notes.append((beat * beat_s, (beat + dur * 0.92) * beat_s, spec["tonic"] + scale[degree]))
            vowels.append(str(rng.choice(_VOWEL_KEYS)))
            cons.append(str(rng.choice(_CONSONANTS)))
            beat += dur
    n_beats = lead_in + bars * bpb + 2
    beats = np.arange(n_beats) * beat_s
    score = SongInfo(notes=np.array(notes, dtype=np.float64), beats=beats,
                     beat_in_bar=(np.arange(n_beats) % bpb).astype(np.int64),
                     beats_per_bar=np.full(n_beats, bpb, dtype=np.int64),
                     tempo_bpm=spec["tempo"] * tempo_scale, duration=float(beats[-1] + beat_s),
                     source=f"synthetic:{song}", meta={"lead_in_beats": lead_in, "seed": seed})
    return score, vowels, cons


def perform(score: SongInfo, singer: str, *, seed: int = 0) -> np.ndarray:
    """The singer's timing of the score: note (onset, offset, pitch) rows [shape=(N, 3)].

    Each singer leads (negative ``lead_s``) or lags the score by a habit of their own plus
    random jitter; the pitch is transposed to their key.
    """
    p = SINGERS[singer]
    rng = _rng(seed, singer, score.source, str(round(score.tempo_bpm, 3)))
    n = score.notes.copy()
    shift = p["lead_s"] + p["jitter_s"] * rng.standard_normal(len(n))
    n[:, 0] += shift
    n[:, 1] += shift + 0.5 * p["jitter_s"] * rng.standard_normal(len(n))
    n[:, 1] = np.maximum(n[:, 1], n[:, 0] + 0.08)
    n[1:, 0] = np.maximum(n[1:, 0], n[:-1, 1] - 0.02)
    n[:, 0] = np.maximum(n[:, 0], 0.0)
    n[:, 2] += p["key"]
    return n


def _control(perf: np.ndarray, vowels, cons, score: SongInfo, singer: str, t: np.ndarray, seed: int):
    """Per-time performance signals shared by the voice and the face (at times `t`)."""
    p = SINGERS[singer]
    k = np.searchsorted(perf[:, 0], t, side="right") - 1
    kc = np.clip(k, 0, None)
    on, off = perf[kc, 0], perf[kc, 1]
    inside = (k >= 0) & (t < off)
    since = t - on
    # loudness: attack, release, a phrase arc, accents on strong beats, louder high notes
    attack = 1 - np.exp(-np.clip(since, 0, None) / 0.03)
    release = np.clip((off - t) / 0.06, 0, 1)
    pitch = perf[kc, 2]
    # a singer's sense of "high" is their own voice's, the same in every song
    centre = 69.0 + p["key"]
    beat_pos = np.interp(perf[kc, 0], score.beats, np.arange(len(score.beats)))
    strong = (np.round(beat_pos) % score.beats_per_bar[0] == 0) & (np.abs(beat_pos - np.round(beat_pos)) < 0.15)
    phrase_arc = 0.75 + 0.25 * np.sin(np.pi * np.clip(since / np.maximum(off - on, 0.1), 0, 1))
    loud = inside * attack * release * phrase_arc * (0.7 + 0.04 * (pitch - centre)) * (1 + p["loud_accent"] * strong)
    loud = np.clip(loud, 0, 1.2)
    # vowel weights with 60 ms transitions
    vw = np.zeros((len(t), len(_VOWEL_KEYS)))
    vw[np.arange(len(t)), [_VOWEL_KEYS.index(vowels[i]) for i in kc]] = 1.0
    cons_k = np.array([cons[i] for i in kc])
    return {"k": k, "inside": inside, "since": since, "dur": off - on, "pitch": pitch,
            "pitch_rel": pitch - centre, "loud": loud, "vowel": vw, "cons": cons_k}


def _smooth(x: np.ndarray, fs: float, tau: float) -> np.ndarray:
    """First-order low-pass (time constant `tau` s) along axis 0, run forwards then backwards."""
    from scipy.signal import filtfilt

    a = np.exp(-1.0 / (tau * fs))
    return filtfilt([1 - a], [1, -a], x, axis=0, padlen=min(len(x) - 1, int(3 * tau * fs) + 1))


def synth_voice(perf: np.ndarray, vowels, cons, score: SongInfo, singer: str, *, sr: int = 24000,
                duration: float | None = None, seed: int = 0) -> np.ndarray:
    """The singing voice of a performance [shape=(n,), float32] at `sr` Hz."""
    p = SINGERS[singer]
    rng = _rng(seed, singer, "voice", score.source, str(round(score.tempo_bpm, 3)))
    duration = duration or score.duration
    n = int(round(duration * sr))
    cr = 200.0  # control rate (Hz)
    tc = np.arange(int(duration * cr) + 2) / cr
    c = _control(perf, vowels, cons, score, singer, tc, seed)
    # f0: portamento into each note, vibrato that grows after 0.25 s, slow drift
    target = c["pitch"]
    midi = _smooth(target, cr, 0.035)
    vib = p["vib_cents"] / 100 * np.clip((c["since"] - 0.25) / 0.3, 0, 1) * np.sin(2 * np.pi * p["vib_rate"] * tc)
    drift = _smooth(rng.standard_normal(len(tc)), cr, 0.3) * 0.08
    f0c = 440.0 * 2 ** ((midi + vib + drift - 69) / 12)
    loud = _smooth(c["loud"], cr, 0.012)
    vw = _smooth(c["vowel"], cr, 0.03)
    formants = np.einsum("tv,vf->tf", vw, np.array([VOWELS[v][0] for v in _VOWEL_KEYS])) * p["formants"]
    bws = np.einsum("tv,vf->tf", vw, np.array([VOWELS[v][1] for v in _VOWEL_KEYS]))

    ts = np.arange(n) / sr
    f0 = np.interp(ts, tc, f0c)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    n_harm = int(min(48, (sr / 2 - 200) // f0c.min()))
    gains = np.array([1.0, 0.7, 0.35, 0.2])
    h = np.arange(1, n_harm + 1)
    fh = h[None, :] * f0c[:, None]                                   # (control frames, harmonics)
    # resonances three times the formant bandwidth wide: a smooth envelope, so a harmonic
    # landing on a formant peak does not jump by 20 dB
    env = sum(g / (1 + ((fh - formants[:, i:i + 1]) / (1.5 * bws[:, i:i + 1])) ** 2)
              for i, g in enumerate(gains))
    amp = (h[None, :] ** -1.0) * (0.02 + env) * (fh < sr / 2 - 500)
    # the voice's RMS follows the loudness curve exactly: 0.1 at loudness 1
    amp *= (0.1 * loud / np.sqrt(0.5 * np.sum(amp ** 2, axis=1) + 1e-12))[:, None]
    y = np.zeros(n)
    for j in range(n_harm):
        y += np.interp(ts, tc, amp[:, j]) * np.sin((j + 1) * phase)
    # consonants at note onsets: fricative noise for 's', a burst for 't', a hum for 'm'
    noise = rng.standard_normal(n)
    onset_env = np.zeros(n)
    for i, (on, _off, _p) in enumerate(perf):
        s = int(on * sr)
        if cons[i] == "s":
            L = int(0.07 * sr)
            seg = noise[max(s - L, 0):s]
            onset_env[max(s - L, 0):s] += np.hanning(2 * len(seg))[:len(seg)] * 0.3 if len(seg) else 0
        elif cons[i] == "t":
            L = int(0.012 * sr)
            onset_env[s:s + L] += 0.6 * np.exp(-np.arange(min(L, n - s)) / (0.004 * sr))
    from scipy.signal import butter, sosfilt

    hiss = sosfilt(butter(4, [3000, 9000], btype="band", fs=sr, output="sos"), noise)
    breath = sosfilt(butter(2, [500, 4000], btype="band", fs=sr, output="sos"), rng.standard_normal(n))
    y = y + 0.1 * hiss * onset_env + breath * np.interp(ts, tc, loud) * 0.004
    y += 10 ** (-62 / 20) * rng.standard_normal(n)  # room noise floor
    y = y * (0.5 / (np.max(np.abs(y)) + 1e-9))
    return y.astype(np.float32)


def synth_capture(perf: np.ndarray, vowels, cons, score: SongInfo, singer: str, *, fps: float = 30.0,
                  duration: float | None = None, seed: int = 0) -> np.ndarray:
    """Ground-truth capture [shape=(T, 55)]: ARKIT_52 weights in [0, 1], then head yaw/pitch/roll (deg)."""
    p = SINGERS[singer]
    rng = _rng(seed, singer, "face", score.source, str(round(score.tempo_bpm, 3)))
    duration = duration or score.duration
    T = int(np.ceil(duration * fps - 1e-9))
    t = np.arange(T) / fps
    c = _control(perf, vowels, cons, score, singer, t, seed)
    W = np.zeros((T, len(ARKIT_52)))
    col = {n: i for i, n in enumerate(ARKIT_52)}
    loud = _smooth(c["loud"], fps, 0.03)
    vw = _smooth(c["vowel"], fps, 0.05)
    jaw, rnd, spread = (vw @ np.array([_MOUTH[v][j] for v in _VOWEL_KEYS]) for j in range(3))
    voiced = _smooth(c["inside"].astype(float), fps, 0.04)
    # ---- mouth: vowel shape scaled by loudness, lip closure on 'm', a little tongue on 'l'
    lips_closed = ((c["cons"] == "m") & (c["since"] > -0.08) & (c["since"] < 0.05)).astype(float)
    lips_closed = _smooth(lips_closed, fps, 0.03)
    W[:, col["jawOpen"]] = 0.75 * jaw * loud * (1 - 0.8 * lips_closed)
    W[:, col["mouthFunnel"]] = 0.6 * rnd * loud
    W[:, col["mouthPucker"]] = 0.5 * rnd * voiced
    for side in ("Left", "Right"):
        W[:, col[f"mouthStretch{side}"]] = 0.35 * spread * loud
        W[:, col[f"mouthSmile{side}"]] = 0.3 * spread * voiced + p["smile"] * 0.5
        W[:, col[f"mouthLowerDown{side}"]] = 0.4 * jaw * loud
        W[:, col[f"mouthUpperUp{side}"]] = 0.25 * spread * loud
        W[:, col[f"mouthPress{side}"]] = 0.5 * lips_closed
    W[:, col["mouthClose"]] = 0.6 * lips_closed + 0.1 * (1 - voiced)
    W[:, col["mouthRollLower"]] = 0.2 * lips_closed
    W[:, col["tongueOut"]] = 0.15 * _smooth(((c["cons"] == "l") & (np.abs(c["since"]) < 0.05)).astype(float), fps, 0.03)
    W[:, col["jawForward"]] = 0.1 * rnd * loud

    # ---- the singer's own rules for eyes, brows, cheeks, nose and head
    pitch = _smooth(np.where(c["k"] >= 0, c["pitch_rel"], 0.0), fps, 0.08)
    beats = score.beats
    head = np.zeros((T, 3))
    if singer == "aiko":
        brow = np.clip(0.35 + 0.06 * pitch, 0, 1) * (0.4 + 0.6 * voiced)
        W[:, col["browInnerUp"]] = brow
        W[:, col["browOuterUpLeft"]] = W[:, col["browOuterUpRight"]] = 0.7 * brow
        for side in ("Left", "Right"):
            W[:, col[f"eyeWide{side}"]] = 0.5 * np.clip(loud - 0.5, 0, None)
            W[:, col[f"cheekSquint{side}"]] = 0.4 * spread * voiced
        down = score.downbeats
        since_db = t - down[np.clip(np.searchsorted(down, t, side="right") - 1, 0, None)]
        nod = np.where(t >= down[0], np.exp(-since_db / 0.18) * (since_db >= 0), 0)
        head[:, 1] = -7.0 * nod + 0.5 * pitch                      # pitch (nod down is negative)
        head[:, 0] = 3.0 * np.sin(2 * np.pi * t / 7.0)             # slow yaw drift
    elif singer == "bao":
        # eyes close once a high note has been held for 0.35 s (a listener can tell from the
        # score and the sustained voice; the note's total length is not needed)
        long_high = (c["inside"] & (c["pitch_rel"] > 1.5) & (c["since"] > 0.35)).astype(float)
        closed = _smooth(long_high, fps, 0.1)
        for side in ("Left", "Right"):
            W[:, col[f"eyeBlink{side}"]] = 0.9 * closed
            W[:, col[f"eyeSquint{side}"]] = 0.35 * loud
            W[:, col[f"browDown{side}"]] = 0.45 * np.clip(loud - 0.3, 0, None)
            W[:, col[f"noseSneer{side}"]] = 0.5 * vw[:, _VOWEL_KEYS.index("i")] * voiced
        bpos = np.interp(t, beats, np.arange(len(beats)), left=np.nan)
        bpos = np.where(np.isnan(bpos), (t - beats[0]) / (beats[1] - beats[0]), bpos)
        head[:, 2] = 6.0 * np.sin(2 * np.pi * bpos / score.beats_per_bar[0])   # roll sways once a bar
        head[:, 1] = 2.0 * closed - 1.0
    else:  # chiara
        trend = pitch - _smooth(pitch, fps, 1.0)
        head[:, 0] = 4.0 * np.clip(trend, -3, 3)
        bpos = np.interp(t, beats, np.arange(len(beats)))
        head[:, 1] = 2.5 * np.exp(-(bpos % 1.0) * 60 / score.tempo_bpm / 0.12) + 0.8 * pitch
        for side in ("Left", "Right"):
            W[:, col[f"eyeSquint{side}"]] = 0.5 * loud
            W[:, col[f"cheekSquint{side}"]] = 0.3 * loud + 0.2 * spread * voiced
            W[:, col[f"noseSneer{side}"]] = 0.6 * np.clip(loud - 0.6, 0, None) * (pitch > 2)
        W[:, col["browInnerUp"]] = 0.25 + 0.15 * voiced
        W[:, col["cheekPuff"]] = 0.2 * rnd * (1 - voiced)

    # ---- what nobody could predict: blinks, gaze drift, noise
    # blinks: most at the breath after a phrase, the rest at random
    blink_t = [off + 0.1 + 0.1 * rng.random() for off, nxt in zip(perf[:-1, 1], perf[1:, 0])
               if nxt - off > 0.3 and rng.random() < 0.8]
    bt = 0.0
    while True:
        bt += rng.exponential(1 / (0.3 * p["blink_rate"]))
        if bt >= duration:
            break
        blink_t.append(bt)
    blinks = np.zeros(T)
    for b in blink_t:
        blinks += np.exp(-0.5 * ((t - b) / 0.05) ** 2)
    for side in ("Left", "Right"):
        W[:, col[f"eyeBlink{side}"]] = np.maximum(W[:, col[f"eyeBlink{side}"]], blinks)
    add_gaze(W, col, rng, fps)
    W += _smooth(rng.standard_normal(W.shape), fps, 0.05) * 0.01
    head = _smooth(head, fps, 0.08) + _smooth(rng.standard_normal(head.shape), fps, 0.3) * 0.4
    return np.concatenate([np.clip(W, 0, 1), head], axis=1).astype(np.float32)


def add_gaze(W: np.ndarray, col: dict, rng: np.random.Generator, fps: float) -> None:
    """Random gaze drift (0.8 s smoothing) onto the eyeLook weights of `W` [shape=(T, 52)], in place."""
    gaze = _smooth(rng.standard_normal((len(W), 2)), fps, 0.8)
    for side, sign in (("Left", 1), ("Right", -1)):
        W[:, col[f"eyeLookUp{side}"]] = np.clip(gaze[:, 0], 0, None) * 0.3
        W[:, col[f"eyeLookDown{side}"]] = np.clip(-gaze[:, 0], 0, None) * 0.3
        W[:, col[f"eyeLookIn{side}"]] = np.clip(sign * gaze[:, 1], 0, None) * 0.3
        W[:, col[f"eyeLookOut{side}"]] = np.clip(-sign * gaze[:, 1], 0, None) * 0.3


def make_accompaniment(score: SongInfo, *, sr: int = 24000, seed: int = 0) -> np.ndarray:
    """A drum-and-bass backing of the score [shape=(n,), float32]: kick on downbeats, snare
    on the other beats, a bass note on the tonic each beat (for beat tracking from audio)."""
    rng = _rng(seed, "accomp", score.source, str(round(score.tempo_bpm, 3)))
    n = int(round(score.duration * sr))
    y = np.zeros(n)
    kick_t = np.arange(int(0.15 * sr)) / sr
    kick = np.sin(2 * np.pi * (50 + 80 * np.exp(-kick_t / 0.03)) * kick_t) * np.exp(-kick_t / 0.08)
    snare = rng.standard_normal(int(0.12 * sr)) * np.exp(-np.arange(int(0.12 * sr)) / (0.03 * sr)) * 0.4
    bass_f = 440 * 2 ** ((score.notes[0, 2] - 24 - 69) / 12)
    period = 60.0 / score.tempo_bpm
    bass_t = np.arange(int(period * 0.8 * sr)) / sr
    bass = np.sin(2 * np.pi * bass_f * bass_t) * np.exp(-bass_t / 0.25) * 0.3
    for b, inb in zip(score.beats, score.beat_in_bar):
        s = int(round(b * sr))
        for sig in ((kick if inb == 0 else snare), bass):
            e = min(n, s + len(sig))
            if s < n:
                y[s:e] += sig[:e - s]
    return (y / (np.max(np.abs(y)) + 1e-9) * 0.6).astype(np.float32)


def make_take(singer: str, song: str, *, seed: int = 0, fps: float = 30.0, sr: int = 24000,
              tempo_scale: float = 1.0, bars: int | None = None) -> SyntheticTake:
    """Score, performance, voice and capture of one singer singing one song (seeded).

    Examples
    --------
    >>> take = make_take("aiko", "song_a", fps=30)
    >>> take.capture.shape[1], take.sr
    (55, 24000)
    """
    if singer not in SINGERS:
        raise InputError(f"unknown demo singer {singer!r}; known: {sorted(SINGERS)}")
    if song not in SONGS:
        raise InputError(f"unknown demo song {song!r}; known: {sorted(SONGS)}")
    score, vowels, cons = make_score(song, seed=seed, tempo_scale=tempo_scale, bars=bars)
    perf = perform(score, singer, seed=seed)
    audio = synth_voice(perf, vowels, cons, score, singer, sr=sr, seed=seed)
    capture = synth_capture(perf, vowels, cons, score, singer, fps=fps, seed=seed)
    return SyntheticTake(singer=singer, song=song, score=score, audio=audio, sr=sr, fps=fps,
                         channels=list(ARKIT_52) + list(HEAD_CHANNELS), capture=capture, vowels=vowels)


def demo_takes(*, seed: int = 0, fps: float = 30.0, sr: int = 24000, singers=None, songs=None,
               tempo_test: bool = True, tempo_scale: float = 1.2) -> list:
    """The demo data set as :class:`~kagura.nodes.face.singing.SingingTake` objects.

    Every singer sings every song; with `tempo_test` each singer also sings the last song
    `tempo_scale` times faster (take song ``<song>_fast``) for the tempo-robustness test.
    """
    from .singing import SingingTake

    singers = list(singers or SINGERS)
    songs = list(songs or SONGS)
    plan = [(s, g, 1.0, g) for s in singers for g in songs]
    if tempo_test:
        plan += [(s, songs[-1], tempo_scale, f"{songs[-1]}_fast") for s in singers]
    out = []
    for singer, song, scale, label in plan:
        tk = make_take(singer, song, seed=seed, fps=fps, sr=sr, tempo_scale=scale)
        out.append(SingingTake(name=f"{singer}_{label}", audio=tk.audio, sr=sr, fps=fps, channels=tk.channels,
                               capture=tk.capture, song=tk.score, singer=singer,
                               meta={"song": label, "tempo_scale": scale, "rules": SINGERS[singer]["rules"],
                                     "synthetic": True, "seed": seed}))
    return out
