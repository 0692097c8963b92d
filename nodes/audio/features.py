"""Singing-voice features at the capture frame rate (seed section 4.2.1).

Per frame: 13 MFCCs with their delta and delta-delta (39), and the frame's power with its
delta and delta-delta (3): 42 dimensions. Frame ``i`` is centred on time ``i / fps`` so
feature frames line up one to one with capture frames.

Decisions where the seed is silent (docs/singing_face.md):

- The MFCC pipeline is librosa's (Slaney mel filters, log power, orthonormal DCT-II) with
  one change: the log is taken against a fixed floor (``amin``), not clipped to 80 dB below
  the loudest frame of the whole file (librosa's ``top_db``), because a streaming
  predictor cannot see the loudest frame in advance. Offline and streaming features are
  then the same numbers.
- "Power (mean square amplitude)" is taken in decibels, ``10 log10(mean(x^2))``: raw mean
  square spans several decades and a min-max normaliser would squash every quiet frame
  to zero.
- Deltas are Savitzky-Golay derivatives over ``delta_width`` frames (librosa's
  ``feature.delta``) with the first/last frame repeated at the ends, which a stream can
  reproduce; a stream emits frame ``i`` once frame ``i + delta_width // 2`` is known.
- ``delta_look_ahead`` moves that regression window back for a live predictor: the window
  of frame ``i`` is ``[i - (delta_width - 1 - a), i + a]`` with ``a = delta_look_ahead``
  (0: causal, only past and present frames; None: centred, ``a = delta_width // 2``). The
  slope and curvature of the fit are the window's whatever the point they are reported
  at, so a causal delta is the centred one ``delta_width // 2 - a`` frames later; the
  model trained on it learns that lag (docs/singing_face.md, "A causal live model").
- Numba is not used, so there is no first-call JIT cost.
"""
from __future__ import annotations

import functools

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["FeatureConfig", "feature_names", "frame_centers", "n_frames_for", "base_features",
           "add_deltas", "voice_features", "VoiceFeatureStream", "N_VOICE"]

N_VOICE = 42


class FeatureConfig(dict):
    """Voice-feature settings, a plain dict so it is stored as JSON with a model.

    Keys: ``sr`` (24000), ``fps`` (30.0), ``n_fft`` (1024), ``n_mels`` (40), ``n_mfcc`` (13),
    ``fmin`` (40.0), ``fmax`` (None: sr / 2), ``delta_width`` (9), ``amin`` (1e-10),
    ``delta_look_ahead`` (None: centred deltas, ``delta_width // 2`` frames ahead; 0: causal).
    Settings come from node parameters and from model files, so a bad one is an
    :class:`InputError`.
    """

    DEFAULTS = {"sr": 24000, "fps": 30.0, "n_fft": 1024, "n_mels": 40, "n_mfcc": 13,
                "fmin": 40.0, "fmax": None, "delta_width": 9, "amin": 1e-10, "delta_look_ahead": None}

    def __init__(self, **kw):
        unknown = set(kw) - set(self.DEFAULTS)
        if unknown:
            raise InputError(f"voice features: unknown settings {sorted(unknown)}; known: {sorted(self.DEFAULTS)}")
        super().__init__({**self.DEFAULTS, **kw})
        if self["delta_width"] < 3 or self["delta_width"] % 2 == 0:
            raise InputError(f"voice features: delta_width must be odd and >= 3, got {self['delta_width']}")
        a = self["delta_look_ahead"]
        if a is not None and not (isinstance(a, (int, np.integer)) and 0 <= a <= self["delta_width"] // 2):
            raise InputError(f"voice features: delta_look_ahead must be empty (centred) or a whole number of "
                             f"frames from 0 to delta_width // 2 = {self['delta_width'] // 2}, got {a!r}")

    @property
    def ahead(self) -> int:
        """Frames after a frame that its deltas use (``delta_look_ahead``, centred when None)."""
        a = self["delta_look_ahead"]
        return self["delta_width"] // 2 if a is None else int(a)


def feature_names(n_mfcc: int = 13) -> list[str]:
    """Names of the ``3 * (n_mfcc + 1)`` voice-feature columns, in column order."""
    m = [f"mfcc{i}" for i in range(n_mfcc)]
    return m + [f"d_{x}" for x in m] + [f"dd_{x}" for x in m] + ["power_db", "d_power_db", "dd_power_db"]


def n_frames_for(n_samples: int, sr: int, fps: float) -> int:
    """Number of frames whose time ``i / fps`` lies inside a signal of `n_samples` samples."""
    return int(np.ceil(n_samples * fps / sr - 1e-9))


def frame_centers(start: int, stop: int, sr: int, fps: float) -> np.ndarray:
    """Sample index of the centre of frames ``start .. stop-1`` [shape=(stop-start,), int64]."""
    return np.round(np.arange(start, stop) * (sr / fps)).astype(np.int64)


@functools.lru_cache(maxsize=8)
def _bases(sr, n_fft, n_mels, fmin, fmax):
    import librosa

    mel = librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax).astype(np.float32)
    window = np.hanning(n_fft + 1)[:-1].astype(np.float32)  # periodic Hann, as scipy.signal.get_window("hann")
    return np.ascontiguousarray(mel.T), window


def base_features(padded: np.ndarray, offsets: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """MFCCs and log power of frames starting at `offsets` in a left-padded signal.

    Parameters
    ----------
    padded : np.ndarray [shape=(n,)]
        the signal with ``n_fft // 2`` zeros in front, so the frame centred on sample ``c``
        of the original starts at ``padded[c]``.
    offsets : np.ndarray [shape=(F,), int]
        frame starts in `padded`; each frame must lie inside it.
    cfg : FeatureConfig

    Returns
    -------
    base : np.ndarray [shape=(F, n_mfcc + 1), float64]
        columns ``mfcc0 .. mfcc{n-1}, power_db``.

    Notes
    -----
    The spectra are computed in float32 (as librosa does for float32 audio); the log-mel
    values agree with a float64 computation to about 1e-4 dB.
    """
    n_fft = cfg["n_fft"]
    out = np.empty((len(offsets), cfg["n_mfcc"] + 1))
    padded = np.asarray(padded, dtype=np.float32)
    offsets = np.asarray(offsets)
    steps = np.diff(offsets)
    if len(offsets) > 1 and np.all(steps == steps[0]) and steps[0] > 0:
        # a whole-sample hop: frames are a strided view, no copy (the common case)
        view = np.lib.stride_tricks.sliding_window_view(padded[offsets[0]:offsets[-1] + n_fft], n_fft)[::steps[0]]
    else:
        view = None
    idx = np.arange(n_fft)
    for s in range(0, len(offsets), 2048):  # bounded memory on long songs
        frames = view[s:s + 2048] if view is not None else padded[offsets[s:s + 2048, None] + idx]
        _base_rows(frames, cfg, out[s:s + 2048])
    return out


def _base_rows(frames: np.ndarray, cfg: FeatureConfig, out: np.ndarray) -> np.ndarray:
    """:func:`base_features`' arithmetic: frames [shape=(N, n_fft), float32] -> `out` [shape=(N,
    n_mfcc + 1)], written in place (MFCCs of the windowed frame's log-mel power, then log power)."""
    rfft, dct = _fft()
    mel_t, window = _bases(cfg["sr"], cfg["n_fft"], cfg["n_mels"], cfg["fmin"], cfg["fmax"])
    X = rfft(frames * window, axis=1)
    logmel = 10.0 * np.log10(np.maximum((X.real ** 2 + X.imag ** 2) @ mel_t, cfg["amin"]))
    out[:, :-1] = dct(logmel, type=2, norm="ortho", axis=1)[:, :cfg["n_mfcc"]]
    out[:, -1] = 10.0 * np.log10(np.mean(np.square(frames, dtype=np.float64), axis=1) + cfg["amin"])
    return out


@functools.lru_cache(maxsize=1)
def _fft():
    """scipy.fft's rfft and dct, imported once (an import statement in a per-frame function costs
    as much as the frame's DCT)."""
    from scipy.fft import dct, rfft

    return rfft, dct


def _one_base(padded: np.ndarray, offset: int, cfg: FeatureConfig) -> np.ndarray:
    """:func:`base_features` of the one frame starting at `offset` [shape=(1, n_mfcc + 1)], on a
    slice (a stream's frame; the batch path's bookkeeping is most of its cost)."""
    frame = np.asarray(padded[None, offset:offset + cfg["n_fft"]], dtype=np.float32)
    return _base_rows(frame, cfg, np.empty((1, cfg["n_mfcc"] + 1)))


@functools.lru_cache(maxsize=8)
def _delta_kernels(width, ahead):
    from scipy.signal import savgol_coeffs

    pos = width - 1 - ahead  # the frame's place in its window
    return (savgol_coeffs(width, 1, deriv=1, pos=pos, use="dot"),
            savgol_coeffs(width, 2, deriv=2, pos=pos, use="dot"))


def add_deltas(base: np.ndarray, width: int, left: int, right: int, ahead: int | None = None) -> np.ndarray:
    """Delta and delta-delta of base features; the 42-column voice-feature layout.

    Parameters
    ----------
    base : np.ndarray [shape=(F, B)]
        base features with `left` frames of context before and `right` after the frames
        to finish (``left = width - 1 - ahead``, ``right = ahead`` inside a signal; fewer
        at its ends, where the first / last frame is repeated).
    width : int
        Savitzky-Golay window (odd).
    ahead : int or None
        frames of the window after the frame (:class:`FeatureConfig` ``delta_look_ahead``);
        None: ``width // 2``, the centred window.

    Returns
    -------
    features : np.ndarray [shape=(F - left - right, 3 * B)]
        ``[mfcc, d mfcc, dd mfcc, power, d power, dd power]`` for ``B = n_mfcc + 1``.
    """
    ahead = width // 2 if ahead is None else int(ahead)
    x = np.pad(base, ((width - 1 - ahead - left, ahead - right), (0, 0)), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(x, width, axis=0)  # (F', B, width)
    k1, k2 = _delta_kernels(width, ahead)
    core = base[left:len(base) - right]
    d1, d2 = win @ k1, win @ k2
    return np.concatenate([core[:, :-1], d1[:, :-1], d2[:, :-1], core[:, -1:], d1[:, -1:], d2[:, -1:]],
                          axis=1).astype(np.float32)


def voice_features(y: np.ndarray, sr: int, fps: float = 30.0, n_frames: int | None = None,
                   **settings) -> np.ndarray:
    """Voice features of a whole signal, one row per capture frame (seed section 4.2.1).

    Parameters
    ----------
    y : np.ndarray [shape=(n,)]
        mono signal at `sr` Hz (see :func:`kagura.nodes.audio.io.load_audio`).
    sr : int
        sample rate; resample to ``FeatureConfig`` ``sr`` first.
    fps : float
        capture frame rate.
    n_frames : int or None
        number of frames to compute (the capture's length); the signal is padded with
        silence or cut. Default: :func:`n_frames_for` the signal.
    **settings :
        other :class:`FeatureConfig` keys.

    Returns
    -------
    features : np.ndarray [shape=(n_frames, 42), float32]
        columns :func:`feature_names`.

    Examples
    --------
    >>> y = np.sin(2 * np.pi * 220 * np.arange(24000) / 24000).astype(np.float32)
    >>> voice_features(y, 24000, fps=30).shape
    (30, 42)
    """
    cfg = FeatureConfig(sr=int(sr), fps=float(fps), **settings)
    stream = VoiceFeatureStream(cfg)
    n = n_frames_for(len(y), sr, fps) if n_frames is None else int(n_frames)
    return stream.run(np.asarray(y, dtype=np.float32), n)


class VoiceFeatureStream:
    """Voice features of a signal that arrives in blocks; the same numbers as offline.

    ``push(block)`` returns the frames that became final; ``flush()`` returns the rest at
    the end of the stream. A frame is final when its analysis window and the
    ``delta_look_ahead`` frames after it (``delta_width // 2`` by default) are known:
    :attr:`latency_frames` frames plus half a window behind the audio.

    Parameters
    ----------
    cfg : FeatureConfig or dict
    """

    def __init__(self, cfg=None):
        self.cfg = FeatureConfig(**(cfg or {}))
        self._half = self.cfg["n_fft"] // 2
        self._h = self.cfg.ahead                              # delta frames after a frame
        self._before = self.cfg["delta_width"] - 1 - self._h  # and before it
        self._audio = np.zeros(self._half, dtype=np.float32)  # left padding, then samples
        self._audio_start = 0        # index in the padded signal of self._audio[0]
        self._n_samples = 0          # real samples received
        self._base = np.zeros((0, self.cfg["n_mfcc"] + 1))
        self._base_start = 0         # frame index of self._base[0]
        self._n_base = 0             # base frames computed
        self._n_out = 0              # final frames emitted

    @property
    def latency_frames(self) -> int:
        """Frames a final feature frame lags the newest one whose window is complete."""
        return self._h

    @property
    def latency_s(self) -> float:
        """Seconds from a frame's time to the moment its features can be emitted."""
        return self._h / self.cfg["fps"] + self._half / self.cfg["sr"]

    def push(self, block: np.ndarray) -> np.ndarray:
        """Add samples [shape=(n,)]; return the newly final frames [shape=(k, 42)]."""
        block = np.asarray(block, dtype=np.float32).reshape(-1)
        self._audio = np.concatenate([self._audio, block])
        self._n_samples += len(block)
        sr, fps, n_fft = self.cfg["sr"], self.cfg["fps"], self.cfg["n_fft"]
        # frames whose window [c, c + n_fft) in padded coordinates is complete
        avail = self._half + self._n_samples
        last = int(np.floor((avail - n_fft) * fps / sr)) if avail >= n_fft else -1
        while last >= 0 and np.round(last * sr / fps) + n_fft > avail:
            last -= 1
        self._compute_base(last + 1)
        return self._emit(self._n_base - self._h, final=False)

    def flush(self, n_frames: int | None = None) -> np.ndarray:
        """End of stream: the remaining frames, up to `n_frames` in total [shape=(k, 42)]."""
        total = n_frames_for(self._n_samples, self.cfg["sr"], self.cfg["fps"]) if n_frames is None else n_frames
        if total > self._n_base:
            need = int(np.round((total - 1) * self.cfg["sr"] / self.cfg["fps"])) + self.cfg["n_fft"]
            pad = need - (self._audio_start + len(self._audio))
            if pad > 0:
                self._audio = np.concatenate([self._audio, np.zeros(pad, dtype=np.float32)])
            self._compute_base(total)
        return self._emit(total, final=True, total=total)

    def run(self, y: np.ndarray, n_frames: int) -> np.ndarray:
        """Features of a whole signal in one call (what :func:`voice_features` does)."""
        return np.concatenate([self.push(y), self.flush(n_frames)])[:n_frames]

    # ------------------------------------------------------------------ internals
    def _compute_base(self, upto: int):
        if upto <= self._n_base:
            return
        if upto == self._n_base + 1:
            # a live stream's common case: one frame; base_features' batch bookkeeping costs more
            # than the frame's arithmetic
            new = _one_base(self._audio, round(self._n_base * (self.cfg["sr"] / self.cfg["fps"])) - self._audio_start,
                            self.cfg)
            self._base = np.concatenate([self._base, new])
            self._n_base = upto
            return
        c = frame_centers(self._n_base, upto, self.cfg["sr"], self.cfg["fps"]) - self._audio_start
        new = base_features(self._audio, c, self.cfg)
        self._base = np.concatenate([self._base, new])
        self._n_base = upto

    def _emit(self, upto: int, final: bool, total: int | None = None) -> np.ndarray:
        upto = min(upto, self._n_base if final else self._n_base - self._h)
        if total is not None:
            upto = min(upto, total)
        if upto <= self._n_out:
            return np.zeros((0, 3 * (self.cfg["n_mfcc"] + 1)), dtype=np.float32)
        lo = max(self._n_out - self._before, 0)
        hi = min(upto + self._h, self._n_base if total is None else min(self._n_base, total))
        seg = self._base[lo - self._base_start:hi - self._base_start]
        left = self._n_out - lo
        right = hi - upto
        if upto == self._n_out + 1 and len(seg) == self.cfg["delta_width"]:
            # one frame with its whole window (add_deltas' padding and strides cost more than it)
            k1, k2 = _delta_kernels(self.cfg["delta_width"], self._h)
            core, d1, d2 = seg[left], k1 @ seg, k2 @ seg
            out = np.concatenate([core[:-1], d1[:-1], d2[:-1], core[-1:], d1[-1:], d2[-1:]])[None].astype(np.float32)
        else:
            out = add_deltas(seg, self.cfg["delta_width"], left, right, self._h)
        self._n_out = upto
        self._trim()
        return out

    def _trim(self):
        # keep the base frames later deltas need, and the audio later windows need
        keep_base = max(self._n_out - self._before, 0)
        if keep_base > self._base_start:
            self._base = self._base[keep_base - self._base_start:]
            self._base_start = keep_base
        first = int(np.round(self._n_base * self.cfg["sr"] / self.cfg["fps"]))
        if first > self._audio_start:
            drop = min(first - self._audio_start, len(self._audio))
            self._audio = self._audio[drop:]
            self._audio_start += drop
