"""Singing facial animation (seed chapter 4): training, offline prediction and a streaming predictor.

Inputs per capture frame, each min-max normalised with ranges fitted on the training takes
(NOTES.md section 2): the singing voice (42, :mod:`kagura.nodes.audio.features`), the song
(3, :mod:`kagura.nodes.audio.song`) and mouth shapes estimated from the voice (28,
:mod:`kagura.nodes.face.mouth`): 73 dimensions with ARKit's mouth set (the seed's 67 used
VisemeNet's 22). Outputs: the non-mouth blendshape weights (24 with ARKit names) and head
yaw / pitch / roll, normalised, compressed by NMF to K = 7 activations (each scaled to
[0, 1] by its training maximum, the range of the network's tanh), predicted by the LSTM
of :mod:`kagura.nodes.face.lstm`, then decoded and un-normalised. The mouth channels of
the result come from the mouth model.

A model is ``{"kind", "config", "arrays"}`` (the runner's Model port type has the same
fields): JSON configuration plus named numpy arrays, so it is stored without pickle.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..audio.features import FeatureConfig, VoiceFeatureStream, feature_names, voice_features
from ..audio.normalize import _EPS as _MINMAX_EPS, apply_minmax, fit_minmax, invert_minmax
from ..audio.song import PHRASE_FEATURES, PHRASE_GAP_S, SONG_FEATURES, SongInfo, song_features
from kagura.runner.errors import InputError
from . import lstm as _lstm
from .arkit import EYE_CHANNELS, HEAD_CHANNELS, MOUTH_PREFIXES, split_mouth
from .mouth import fit_mouth, predict_mouth, ridge_solve, stack_context
from .nmf import nmf_decode, nmf_encode, nmf_fit

__all__ = ["SingingTake", "MODEL_KIND", "LOOK_BACK_S", "LSTM_MODE", "WANT_DURATION_S", "ShortTrainingWarning",
           "held_out_mask", "calibrate", "INPUT_GROUPS", "check_take", "stretch_take", "shift_take",
           "train_singing", "predict_singing", "singing_inputs", "lstm_activations", "decode_activations",
           "StreamingSingingPredictor", "net_input", "model_parts", "output_channels", "activation_channels",
           "check_channels"]

MODEL_KIND = "kagura.singing_face"
#: the seed's look-back, 20 frames at 30 fps, in seconds
LOOK_BACK_S = 20 / 30
#: the network's mode when train_singing is given none (kagura.nodes.face.lstm.MODES): stateful,
#: chosen by held-out error and speed (docs/singing_face.md, "Speed"): on the 3-min benchmark song
#: a lower held-out error in a third of the time, on the real-voice evaluation no worse, in a quarter
LSTM_MODE = "stateful"
#: the ridge base's frame offsets (past and present: causal like the network) and penalties
BASE_OFFSETS = (0, -2, -4)
BASE_ALPHAS = (0.01, 0.1, 1.0, 10.0, 100.0)
#: the reservoir readout's penalties (fit="reservoir": more inputs than the ridge base, so wider)
FIT_ALPHAS = (0.01, 0.1, 1.0, 10.0, 100.0, 1000.0)
#: how train_singing fits the network
FITS = ("backprop", "reservoir")
#: training data below which train_singing warns (s): a few minutes of singing is what the
#: seed trained on; under a minute a 3 x 64 LSTM sees each face habit only a few times
WANT_DURATION_S = 60.0


class ShortTrainingWarning(UserWarning):
    """Less training data than the model wants; it trains anyway."""
#: the seed's input groups (Table 4.1 ablates them): voice, song information, mouth shapes
INPUT_GROUPS = ("sing", "song", "mouth")


@dataclass(eq=False)
class SingingTake:
    """A singer's take: the voice, the song it sings and the face capture that goes with it.

    audio : np.ndarray [shape=(n,), float32] mono at `sr`
    capture : np.ndarray [shape=(T, C), float32], channel c named ``channels[c]``, frame i at
        ``i / fps`` seconds after the first audio sample
    """

    name: str
    audio: np.ndarray
    sr: int
    fps: float
    channels: list
    capture: np.ndarray
    song: SongInfo
    singer: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(len(self.capture))


def model_parts(model) -> tuple[dict, dict]:
    """(config, arrays) of a model given as the runner's Model or a plain dict."""
    if isinstance(model, dict):
        kind, config, arrays = model.get("kind"), model["config"], model["arrays"]
    else:
        kind, config, arrays = model.kind, model.config, model.arrays
    if kind != MODEL_KIND:
        raise InputError(f"expected a {MODEL_KIND} model, got a {kind!r} model")
    return config, arrays


def check_take(take: SingingTake, *, min_duration: float = 0.0, max_mismatch_s: float = 0.5) -> int:
    """Check that voice and capture line up; the number of frames to use.

    A capture and a voice that differ in length by less than `max_mismatch_s` are cut to
    the shorter (both start at time 0); a larger difference is an error, because the two
    were probably not recorded together or one was trimmed at its start.
    """
    audio_s = len(take.audio) / take.sr
    cap_s = take.n_frames / take.fps
    if not np.all(np.isfinite(take.capture)):
        f = int(np.flatnonzero(~np.all(np.isfinite(take.capture), axis=1))[0])
        raise InputError(f"take {take.name}: capture frame {f} has NaN or infinite values")
    if abs(audio_s - cap_s) > max_mismatch_s:
        raise InputError(f"take {take.name}: the audio lasts {audio_s:.2f} s but the capture "
                         f"{take.n_frames} frames at {take.fps:g} fps = {cap_s:.2f} s; they differ by "
                         f"more than {max_mismatch_s} s (align or trim them first)")
    n = min(take.n_frames, int(np.floor(audio_s * take.fps + 1e-6)))
    if n / take.fps < min_duration:
        raise InputError(f"take {take.name}: {n / take.fps:.1f} s is too short to train on "
                         f"(at least {min_duration:g} s are needed)")
    return n


def shift_take(take: SingingTake, semitones: float) -> SingingTake:
    """The take sung `semitones` higher (pitch-shift augmentation): the voice pitch-shifted (same
    duration), the song's notes moved with it, the capture unchanged: a face that follows where
    a note lies in the singer's range, not its absolute pitch."""
    import librosa

    audio = librosa.effects.pitch_shift(np.asarray(take.audio, dtype=np.float32), sr=take.sr, n_steps=float(semitones))
    s = take.song
    notes = s.notes.copy()
    notes[:, 2] += semitones
    song = SongInfo(notes=notes, beats=s.beats, beat_in_bar=s.beat_in_bar, beats_per_bar=s.beats_per_bar,
                    tempo_bpm=s.tempo_bpm, duration=s.duration, source=s.source, meta={**s.meta, "shift": semitones})
    return SingingTake(name=f"{take.name}@{semitones:+g}st", audio=audio.astype(np.float32), sr=take.sr, fps=take.fps,
                       channels=list(take.channels), capture=take.capture, song=song, singer=take.singer,
                       meta={**take.meta, "pitch_shift": semitones})


def stretch_take(take: SingingTake, factor: float) -> SingingTake:
    """The take performed `factor` times slower: time-stretched voice (phase vocoder, same
    pitch), capture resampled in time, song times scaled (tempo-robustness augmentation)."""
    import librosa

    audio = librosa.effects.time_stretch(np.asarray(take.audio, dtype=np.float32), rate=1.0 / factor)
    n_new = int(round(take.n_frames * factor))
    src_t = np.arange(take.n_frames) / take.fps
    new_t = np.arange(n_new) / take.fps / factor
    cap = np.column_stack([np.interp(new_t, src_t, take.capture[:, c]) for c in range(take.capture.shape[1])])
    return SingingTake(name=f"{take.name}@x{factor:g}", audio=audio, sr=take.sr, fps=take.fps,
                       channels=list(take.channels), capture=cap.astype(np.float32),
                       song=take.song.stretched(factor), singer=take.singer,
                       meta={**take.meta, "stretch": factor})


def _look_ahead(look_ahead_s, fps, mouth_offsets, features):
    """The FeatureConfig override for `train_singing`'s ``look_ahead_s`` ({} when None)."""
    if look_ahead_s is None:
        return {}
    frames = int(round(float(look_ahead_s) * fps))
    future = max(0, max(int(o) for o in mouth_offsets))
    if look_ahead_s < 0 or future > frames:
        raise InputError(f"look_ahead_s={look_ahead_s:g}: must be >= 0 and cover the mouth context's "
                         f"{future} future frame(s) (mouth_offsets {list(mouth_offsets)}) at {fps:g} fps")
    width = FeatureConfig(**{**(features or {}), "fps": fps})["delta_width"]
    return {"delta_look_ahead": min(width // 2, frames - future)}


def _channels(take_channels, mouth_prefixes):
    names = [c for c in take_channels if c not in HEAD_CHANNELS]
    mouth, rest = split_mouth(names, mouth_prefixes)
    rest = [c for c in rest if c not in EYE_CHANNELS]  # eye rotations are kept, not predicted
    missing = [h for h in HEAD_CHANNELS if h not in take_channels]
    if missing:
        raise InputError(f"the capture has no {', '.join(missing)} channel(s): head rotation is a model output")
    return mouth, rest + list(HEAD_CHANNELS)


def _raw_inputs(voice_norm, song, n, fps, groups, mouth_params, song_cfg, mouth=None):
    """The network's inputs before their normaliser [shape=(T, D_in)]; `mouth`: the mouth model's
    prediction when already computed."""
    parts = []
    if "sing" in groups:
        parts.append(voice_norm)
    if "song" in groups:
        parts.append(song_features(song, n, fps, **song_cfg))
    if "mouth" in groups:
        parts.append(predict_mouth(voice_norm, mouth_params) if mouth is None else mouth)
    return np.concatenate(parts, axis=1)


@_lstm.one_training_at_a_time
def train_singing(takes, *, inputs=INPUT_GROUPS, nmf_k: int | None = 7, look_back_s: float = LOOK_BACK_S,
                  look_back: int | None = None, hidden: int = 64, layers: int = 3, batch: int = 200,
                  epochs: int = 200, lr: float = 1e-3, weight_decay: float = 0.0, dropout: float = 0.0,
                  seed: int = 0, threads="auto", recipe: str = "held_out", held_out: float = 0.2,
                  patience: int = 20, mode: str | None = None, mouth_prefixes=MOUTH_PREFIXES, mouth_offsets=(-4, -2, 0),
                  mouth_alpha: float = 1.0, onset_tau: float = 0.2, min_duration: float = 2.0,
                  want_duration: float = WANT_DURATION_S, features: dict | None = None,
                  mouth_takes=None, base: str | None = None, base_offsets=BASE_OFFSETS,
                  base_alphas=BASE_ALPHAS, look_ahead_s: float | None = None, phrase_gap: float | None = PHRASE_GAP_S,
                  skip: bool | None = None, skip_lr: float = 0.0, stack_offsets="auto", fit: str = "backprop",
                  fit_alphas=FIT_ALPHAS, refit: bool | None = None, augment_pitch=(), input_noise: float = 0.0,
                  on_progress=None) -> dict:
    """Train the singing-face model on one or more takes (seed section 4.3).

    Parameters
    ----------
    takes : list of SingingTake
        all at one frame rate with the same channels (seed protocol: one song of one singer).
    inputs : sequence of {"sing", "song", "mouth"}
        input groups (Table 4.1's ablation); "mouth" needs "sing".
    nmf_k : int or None
        NMF components for the outputs; None trains on the normalised parameters directly.
    look_back_s : float
        the LSTM's look-back window in seconds, turned into frames at the takes' rate
        (the seed's 20 frames at 30 fps = 0.667 s), so a 60 fps capture trains like a
        30 fps one.
    look_back : int or None
        the window in frames, overriding `look_back_s`.
    hidden, layers, batch, epochs, lr, weight_decay, dropout, seed, threads :
        see :func:`kagura.nodes.face.lstm.train_lstm`; with ``recipe="held_out"``
        `epochs` is the most that are run.
    recipe : {"held_out", "seed"}
        ``"held_out"``: the last `held_out` fraction of every take is kept out of
        training; training stops `patience` epochs after its lowest held-out loss and
        keeps that epoch's weights, and each activation (NMF component, or face parameter
        without NMF) is then shrunk towards its training mean by the factor that fits the
        held-out frames best (:func:`calibrate`), so none does worse there than holding
        its mean. ``"seed"``: every frame is trained
        on for exactly `epochs` epochs (seed section 4.3), no shrinking.
    mode : {"stateful", "windowed"} or None
        how the network reads the past (:func:`kagura.nodes.face.lstm.train_lstm`):
        ``"windowed"``, the seed's look-back windows; ``"stateful"``, truncated
        backpropagation through time over the takes in chunks of the look-back, the state
        carried; it predicts in one pass and streams one LSTM step per frame. None:
        :data:`LSTM_MODE`. A model saved without a mode is windowed.
    mouth_prefixes : sequence of str
        names of the mouth set (:func:`kagura.nodes.face.arkit.split_mouth`).
    mouth_offsets, mouth_alpha :
        the audio-to-mouth model (:func:`kagura.nodes.face.mouth.fit_mouth`).
    onset_tau : float
        decay of the note-onset song dimension (s).
    min_duration : float
        shortest take accepted for training (s); below it training is refused.
    want_duration : float
        training data (s, all takes together, the held-out part included) below which a
        :class:`ShortTrainingWarning` says how much the model wants.
    features : dict or None
        :class:`FeatureConfig` overrides (``sr``, ``n_fft`` ...); ``fps`` comes from the takes.
    look_ahead_s : float or None
        the most the model may look past a frame's time (s) beyond half an analysis window,
        for a live predictor: the voice deltas' window ends ``round(look_ahead_s * fps)``
        frames after the frame, less any future mouth context (``mouth_offsets > 0``,
        refused when longer). 0: causal (the live graphs' model, docs/singing_face.md "A
        causal live model"). None: the seed's centred deltas (``delta_width // 2`` frames).
        The streaming predictor's latency follows (:attr:`StreamingSingingPredictor.latency_s`).
    base : {"ridge", None}
        ``"ridge"``: the network learns the residual of a ridge regression from the same
        inputs at frames ``t + base_offsets`` to the activations (penalty from
        `base_alphas`, chosen on the held-out frames), and its correction is scaled per
        activation by the least-squares factor in [0, 1] on the held-out frames
        (:func:`calibrate` about the ridge's prediction), so on those frames the model is
        never worse than the linear fit; on little data (a minute of singing) the linear
        part carries what the voice tells linearly and the LSTM only what it adds.
        None (the default): no fixed base; the network predicts the activations, through its
        own linear skip path when `skip` is on (kagura's default, stateful), alone otherwise
        (the seed's model). The ridge base is an option, not the default: on the real-voice evaluation it
        brings full / ridge from 1.086 to 1.022, but on the demo set it erases the gain of
        the mouth input (Table 4.1, 3 seeds: Sing+Song+Mouth 39.16 vs Sing+Song 38.46).
    phrase_gap : float or None
        with a gap (s; :data:`kagura.nodes.audio.song.PHRASE_GAP_S`, a breath, by default), the
        song input gains the phrase dimensions (:data:`kagura.nodes.audio.song.PHRASE_FEATURES`:
        position in the phrase, time since its start, the breath after it) of phrases split
        at rests of that length. None: the seed's three song dimensions.
    stack_offsets : sequence of int, None or "auto"
        the network reads the inputs of frames ``t + o`` side by side (offsets <= 0, within
        the look-back), as the ridge baseline does. None: frame ``t``'s alone (the seed's).
        ``"auto"``: the ridge baseline's :data:`BASE_OFFSETS` with `skip`, else None.
        Stateful mode only.
    skip : bool or None
        None: on for a stateful network without `base` (kagura's default), off otherwise.
        True: a linear skip path from the network's inputs to its outputs beside the LSTM
        (:func:`kagura.nodes.face.lstm.build_network`), trained with it; it starts at the
        ridge fit of the training frames (penalty from `base_alphas` chosen on the held-out
        end) with a zero LSTM correction, and the early stopping's epoch 0 is that start, so
        on the held-out frames the model is never worse than its linear part. Stateful mode
        only; not with `base`.
    skip_lr : float
        the skip path's learning rate as a fraction of `lr`
        (:func:`kagura.nodes.face.lstm.train_lstm`).
    input_noise : float
        Gaussian noise (standard deviation, normalised input units) on the LSTM's inputs while
        training (:func:`kagura.nodes.face.lstm.train_lstm`); 0: none.
    augment_pitch : sequence of float
        semitone shifts: each take is also trained on sung that much higher or lower
        (:func:`shift_take`: voice and score notes shifted, face unchanged). Empty: none.
    refit : bool or None
        None: on with `skip` and ``recipe="held_out"``. With ``recipe="held_out"``: once the held-out end has chosen the number of epochs, train
        again from the start on every frame for that many (no shrinking towards the mean: no
        frame is left to fit it on).
    mouth_takes : list of SingingTake or None
        more takes (other singers, other songs) for the audio-to-mouth model only, the way
        the seed's VisemeNet was trained on other people's speech: mouth shapes follow
        the vowel much the same way in every singer, and a mouth model fitted on the
        training take alone only repeats what the voice features already tell the LSTM.

    Returns
    -------
    model : dict
        ``{"kind", "config", "arrays"}``.
    """
    n_sung = len(takes)        # the takes sung; the augmented copies add no singing
    if augment_pitch and takes:
        # copies sung higher and lower (shift_take) beside the originals
        takes = list(takes) + [shift_take(tk, st) for st in augment_pitch for tk in takes]
    inputs = tuple(inputs)
    if not inputs or set(inputs) - set(INPUT_GROUPS):
        raise InputError(f"inputs: must be a non-empty subset of {list(INPUT_GROUPS)}, got {list(inputs)}")
    if "mouth" in inputs and "sing" not in inputs:
        raise InputError(f"inputs {list(inputs)}: the mouth features are estimated from the voice: 'mouth' needs 'sing'")
    if not takes:
        raise InputError("no takes to train on")
    fps = float(takes[0].fps)
    for tk in takes:
        if float(tk.fps) != fps or list(tk.channels) != list(takes[0].channels):
            raise InputError(f"take {tk.name}: every training take needs the same fps and channels as "
                             f"{takes[0].name} ({fps:g} fps, {len(takes[0].channels)} channels)")
    cfg = FeatureConfig(**{**(features or {}), "fps": fps, **_look_ahead(look_ahead_s, fps, mouth_offsets, features)})
    mouth_names, target_names = _channels(takes[0].channels, mouth_prefixes)
    col = {c: i for i, c in enumerate(takes[0].channels)}
    lengths = [check_take(tk, min_duration=min_duration) for tk in takes]
    if recipe not in ("held_out", "seed"):
        raise InputError(f"recipe: 'held_out' or 'seed', got {recipe!r}")
    mode = LSTM_MODE if mode is None else mode
    if mode not in _lstm.MODES:
        raise InputError(f"mode: one of {list(_lstm.MODES)}, got {mode!r}")
    if look_back is None:
        look_back = max(1, int(round(look_back_s * fps)))
    total_s = sum(lengths[:n_sung]) / fps
    notes = []
    if total_s < want_duration:
        notes.append(f"{total_s:.1f} s of training data ({', '.join(tk.name for tk in takes)}); the model wants "
                     f"at least {want_duration:g} s (a few minutes of singing is better): expect a face that "
                     f"follows the voice loosely")
        warnings.warn(notes[-1], ShortTrainingWarning, stacklevel=2)

    names = {tk.name for tk in takes}
    mouth_takes = [tk for tk in (mouth_takes or []) if tk.name not in names]
    for tk in mouth_takes:
        if float(tk.fps) != fps or any(c not in tk.channels for c in mouth_names):
            raise InputError(f"mouth take {tk.name}: needs {fps:g} fps and the mouth channels of {takes[0].name}")
    mouth_lengths = [check_take(tk) for tk in mouth_takes]
    voice = []
    for tk, n in zip(takes + mouth_takes, lengths + mouth_lengths):
        if tk.sr != cfg["sr"]:
            raise InputError(f"take {tk.name}: audio at {tk.sr} Hz; resample to {cfg['sr']} Hz first (load_audio)")
        voice.append(voice_features(tk.audio, tk.sr, fps, n_frames=n, **{k: v for k, v in cfg.items() if k not in ("sr", "fps")}))
    voice_lo, voice_hi = fit_minmax(np.concatenate(voice))
    voice_all = [apply_minmax(v, voice_lo, voice_hi) for v in voice]
    voice_n = voice_all[:len(takes)]
    mouth_true = [tk.capture[:n, [tk.channels.index(c) for c in mouth_names]]
                  for tk, n in zip(takes + mouth_takes, lengths + mouth_lengths)]
    mouth_params = fit_mouth(voice_all, mouth_true, offsets=mouth_offsets, alpha=mouth_alpha)
    song_cfg = {"onset_tau": onset_tau, **({"phrase_gap": float(phrase_gap)} if phrase_gap is not None else {})}
    raw = [_raw_inputs(v, tk.song, n, fps, inputs, mouth_params, song_cfg)
           for v, tk, n in zip(voice_n, takes, lengths)]
    in_lo, in_hi = fit_minmax(np.concatenate(raw))
    X = [apply_minmax(r, in_lo, in_hi) for r in raw]

    Y_raw = [tk.capture[:n, [col[c] for c in target_names]].astype(np.float64) for tk, n in zip(takes, lengths)]
    out_lo, out_hi = fit_minmax(np.concatenate(Y_raw))
    Y_norm = [apply_minmax(y, out_lo, out_hi) for y in Y_raw]
    arrays = {"voice_lo": voice_lo, "voice_hi": voice_hi, "in_lo": in_lo, "in_hi": in_hi,
              "out_lo": out_lo, "out_hi": out_hi, "mouth_coef": mouth_params["coef"]}
    if nmf_k:
        W, H_all = nmf_fit(np.concatenate(Y_norm), nmf_k, seed=seed)
        h_scale = np.maximum(H_all.max(axis=0), 1e-6)
        splits = np.cumsum([len(y) for y in Y_norm])[:-1]
        targets = [h / h_scale for h in np.split(H_all, splits)]
        arrays.update(nmf_W=W, h_scale=h_scale)
        recon = np.mean((nmf_decode(H_all, W) - np.concatenate(Y_norm)) ** 2)
    else:
        targets = Y_norm
        recon = 0.0
    masks = None
    if recipe == "held_out":
        masks = [held_out_mask(n, held_out, look_back) for n in lengths]
    if base not in ("ridge", None):
        raise InputError(f"base: 'ridge' or None, got {base!r}")
    net_targets, base_cfg = targets, None
    # kagura's default network (stateful): stacked inputs, the skip path, refitted on every frame;
    # a windowed network is the seed's (docs/singing_face.md, "Real-voice evaluation")
    stateful = mode == "stateful" and not base
    skip = (stateful and fit == "backprop") if skip is None else bool(skip)
    stack_offsets = (BASE_OFFSETS if skip else None) if isinstance(stack_offsets, str) else stack_offsets
    refit = (skip and recipe == "held_out") if refit is None else bool(refit)
    stack = None if stack_offsets is None else [int(o) for o in stack_offsets]
    if (skip or stack) and mode != "stateful":
        raise InputError(f"skip / stack_offsets need mode='stateful' (got mode={mode!r})")
    if skip and base:
        raise InputError("skip and base: choose one linear part (the skip path is trained with the network)")
    if input_noise and mode != "stateful":
        raise InputError(f"input_noise needs mode='stateful' (got mode={mode!r})")
    if stack and not all(-look_back < o <= 0 for o in stack):
        raise InputError(f"stack_offsets {stack}: each must be <= 0 and within the look-back ({look_back} frames)")
    X_net = X if not stack else [stack_context(x, stack) for x in X]
    skip_init = None
    fit_how = fit        # `fit` names the fitted frames below
    if fit_how not in FITS:
        raise InputError(f"fit: one of {list(FITS)}, got {fit_how!r}")
    if fit_how == "reservoir":
        if mode != "stateful" or base:
            raise InputError("fit='reservoir' needs mode='stateful' and no base")
        skip, layers = True, 1
    if skip and fit_how == "backprop":
        sel = masks or [held_out_mask(n, held_out, look_back) for n in lengths]
        skip_alpha = min(base_alphas, key=lambda a: _ridge_err(X_net, targets, sel, a))
        fit = [~m for m in masks] if masks is not None else [np.ones(n, bool) for n in lengths]
        skip_init = ridge_solve([x[f] for x, f in zip(X_net, fit)], [t[f] for t, f in zip(targets, fit)], skip_alpha)
    if base == "ridge":
        ctx = [base_context(_lstm.windows(x.astype(np.float32), look_back), base_offsets) for x in X]
        # the penalty is chosen on the held-out end even in the seed recipe, then refitted on
        # the frames the network trains on (all of them in the seed recipe)
        sel = masks or [held_out_mask(n, held_out, look_back) for n in lengths]
        alpha = min(base_alphas, key=lambda a: _ridge_err(ctx, targets, sel, a))
        fit = [~m for m in masks] if masks is not None else [np.ones(n, bool) for n in lengths]
        arrays["base_coef"] = ridge_solve([c[f] for c, f in zip(ctx, fit)], [t[f] for t, f in zip(targets, fit)], alpha)
        net_targets = [t - _ridge_apply(c, arrays["base_coef"]) for t, c in zip(targets, ctx)]
        base_cfg = {"kind": "ridge", "offsets": [int(o) for o in base_offsets], "alpha": float(alpha)}
    if fit_how == "reservoir":
        import time

        t0 = time.perf_counter()
        sel = masks or [held_out_mask(n, held_out, look_back) for n in lengths]
        state = _lstm.reservoir_state(X_net[0].shape[1], targets[0].shape[1], hidden=hidden, seed=seed, fps=fps)
        state, skip_alpha, val = _lstm.fit_readout(state, X_net, targets, sel, fit_alphas)
        hist = {"loss": [], "val_loss": [val], "best_epoch": 0, "seconds": time.perf_counter() - t0}
        # the readout is refitted on every frame, the held-out ones too: nothing is left to calibrate on
        masks = None
    else:
        state, hist = _lstm.train_lstm(X_net, net_targets, look_back=look_back, hidden=hidden, layers=layers,
                                       batch=batch, epochs=epochs, lr=lr, weight_decay=weight_decay,
                                       dropout=dropout, seed=seed, threads=threads, held_out=masks,
                                       patience=patience, mode=mode, skip_init=skip_init, skip_lr=skip_lr,
                                       input_noise=input_noise, on_progress=on_progress)
        if refit and masks is not None:
            # the epochs chosen on the held-out end, now on every frame (the end is the part of a
            # take nearest to what follows it); the skip path starts at the ridge fit of all frames
            if skip:
                skip_init = ridge_solve(X_net, targets, skip_alpha)
            first = hist
            state, hist = _lstm.train_lstm(X_net, net_targets, look_back=look_back, hidden=hidden, layers=layers,
                                           batch=batch, epochs=int(first["best_epoch"]), lr=lr,
                                           weight_decay=weight_decay, dropout=dropout, seed=seed, threads=threads,
                                           held_out=None, mode=mode, skip_init=skip_init, skip_lr=skip_lr,
                                           input_noise=input_noise)
            hist = {**first, "refit_epochs": len(hist["loss"]), "seconds": first["seconds"] + hist["seconds"]}
            masks = None
    arrays.update({f"lstm.{k}": v for k, v in state.items()})
    input_names = ((feature_names(cfg["n_mfcc"]) if "sing" in inputs else []) +
                   (list(SONG_FEATURES) + (list(PHRASE_FEATURES) if phrase_gap is not None else [])
                    if "song" in inputs else []) +
                   ([f"mouth:{m}" for m in mouth_names] if "mouth" in inputs else []))
    config = {
        "fps": fps, "features": dict(cfg), "inputs": list(inputs), "input_names": input_names,
        "song": song_cfg, "mouth_channels": mouth_names, "mouth_offsets": [int(o) for o in mouth_offsets],
        "targets": target_names, "nmf_k": int(nmf_k) if nmf_k else None, "base": base_cfg,
        "lstm": {"look_back": look_back, "look_back_s": look_back / fps, "hidden": hidden, "layers": layers,
                 "batch": batch, "epochs": epochs, "lr": lr, "weight_decay": weight_decay, "dropout": dropout,
                 "seed": seed, "mode": mode, "stack": stack, "skip": bool(skip), "fit": fit_how,
                 **({"input_noise": float(input_noise)} if input_noise else {}),
                 "skip_alpha": (skip_alpha if fit_how == "reservoir" else float(skip_alpha)) if skip else None, "skip_lr": float(skip_lr) if skip else None},
        "train": {"takes": [tk.name for tk in takes], "frames": int(sum(lengths)), "seconds_of_data": total_s,
                  "mouth_takes": [tk.name for tk in mouth_takes], "recipe": recipe,
                  "held_out": held_out if recipe == "held_out" else 0.0,
                  "epochs_run": len(hist["loss"]), "best_epoch": int(hist["best_epoch"]),
                  "final_loss": float(hist["loss"][-1]) if hist["loss"] else None,
                  "best_val_loss": float(min(hist["val_loss"])) if hist["val_loss"] else None,
                  "seconds": float(hist["seconds"]), "nmf_recon_mse": float(recon), "warnings": notes,
                  "refit_epochs": hist.get("refit_epochs")},
    }
    model = {"kind": MODEL_KIND, "config": config, "arrays": arrays}
    if masks is not None:
        # the activations the network should have given on the held-out frames, and its own
        true_h = [t * arrays["h_scale"] if nmf_k else t for t in targets]
        run = _lstm.LSTMRunner(state, X[0].shape[1], len(activation_channels(config)), hidden=hidden,
                               layers=layers, threads=threads, mode=mode)
        full = [_lstm.windows(x.astype(np.float32), look_back) for x in X]
        wins = [w[m] for w, m in zip(full, masks)]
        # a stateful network reads a take from its first frame; a windowed one each window alone
        outs = ([run(net_input(config, w))[m] for w, m in zip(full, masks)] if mode == "stateful"
                else [run(w) for w in wins])
        if base == "ridge":
            net = np.concatenate(outs)
            lin = np.concatenate([base_context(w, base_offsets) for w in wins])
            lin = _ridge_apply(lin, arrays["base_coef"])
            arrays["base_gain"] = calibrate(lin + net, np.concatenate([t[m] for t, m in zip(targets, masks)]), lin)
        pred = np.concatenate([_activations(config, arrays, network_outputs(config, arrays, run, w, y=o))
                               for w, o in zip(wins, outs)])
        mean = np.concatenate([h[~m] for h, m in zip(true_h, masks)]).mean(axis=0)
        gain = calibrate(pred, np.concatenate([h[m] for h, m in zip(true_h, masks)]), mean)
        arrays["calib_mean"], arrays["calib_gain"] = mean, gain
    return model


def held_out_mask(n: int, fraction: float, look_back: int = 1) -> np.ndarray:
    """The frames [shape=(n,), bool] of a take kept out of training: its last `fraction`, at
    least one look-back window and at most half the take (an early-stopping split that
    leaves the start, which a short take needs most, to training)."""
    k = int(round(n * float(fraction)))
    k = min(max(k, look_back, 1), n // 2)
    m = np.zeros(n, dtype=bool)
    m[n - k:] = True
    return m


def calibrate(pred: np.ndarray, true: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Per-channel shrink factors [shape=(D,)] in [0, 1] towards the training mean (of the
    activations, :func:`train_singing`).

    ``g = argmin_g sum_t (mean + g (pred_t - mean) - true_t)^2``, clipped to [0, 1]: the
    least-squares slope of the held-out truth on the prediction, both about the mean. A
    channel the network cannot predict (a head turn nothing in the audio announces) gets
    ``g`` near 0 and holds the mean; one it predicts well keeps ``g`` near 1. On the frames
    it is fitted on, the shrunk prediction is never worse than the mean pose.
    """
    dp = np.asarray(pred, dtype=np.float64) - mean
    dt = np.asarray(true, dtype=np.float64) - mean
    return np.clip(np.sum(dp * dt, axis=0) / np.maximum(np.sum(dp * dp, axis=0), 1e-12), 0.0, 1.0)


def base_context(win: np.ndarray, offsets) -> np.ndarray:
    """The ridge base's inputs from look-back windows [shape=(N, L, D)] -> [shape=(N, D * len(offsets))]:
    frames ``t + o`` of each window (offsets <= 0; one reaching before the window takes its first frame,
    which repeats frame 0 at a take's start, as :func:`kagura.nodes.face.mouth.stack_context` does)."""
    L = win.shape[1]
    idx = np.clip(L - 1 + np.asarray(offsets, dtype=np.int64), 0, L - 1)
    return win[:, idx, :].reshape(len(win), -1).astype(np.float64)


def _ridge_apply(A, coef):
    return A @ coef[:-1] + coef[-1]


def _ridge_err(ctx, targets, masks, alpha):
    """Held-out MSE of a ridge fit on the other frames."""
    coef = ridge_solve([c[~m] for c, m in zip(ctx, masks)], [t[~m] for t, m in zip(targets, masks)], alpha)
    return float(np.mean(np.concatenate([(_ridge_apply(c[m], coef) - t[m]) ** 2 for c, t, m in zip(ctx, targets, masks)])))


def network_outputs(config, arrays, run, win: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
    """The network stage's outputs [shape=(N, K)] for look-back windows [shape=(N, L, D)]: the LSTM's
    (`run`, an :class:`~kagura.nodes.face.lstm.LSTMRunner`), added to the ridge base's prediction with
    its held-out gain for a model that has one (:func:`train_singing`'s ``base``); `y`: the LSTM's outputs
    for `win` when already computed."""
    y = run(net_input(config, win)) if y is None else y
    if config.get("base"):
        lin = _ridge_apply(base_context(win, config["base"]["offsets"]), arrays["base_coef"])
        y = lin + arrays.get("base_gain", 1.0) * y
    return y


def net_input(config, win: np.ndarray) -> np.ndarray:
    """What the network reads from look-back windows [shape=(N, L, D)]: the windows, or for a model
    with ``stack_offsets`` the stacked frames ``t + o`` of each window [shape=(N, 1, D * len(offsets))]
    (a stateful network reads the last frame of each window; at a take's start the window repeats
    frame 0, as :func:`kagura.nodes.face.mouth.stack_context` does)."""
    stack = config["lstm"].get("stack")
    if not stack:
        return win
    return base_context(win, stack).astype(np.float32)[:, None, :]


def _lstm_state(arrays):
    return {k[5:]: v for k, v in arrays.items() if k.startswith("lstm.")}


def _lstm_mode(config) -> str:
    """The network's mode (:data:`kagura.nodes.face.lstm.MODES`); a model saved before modes is windowed."""
    return config["lstm"].get("mode", "windowed")


def _activations(config, arrays, y):
    """Network outputs [shape=(T, K)] (tanh, in [-1, 1]) -> the activations the decoder takes.

    With NMF, the network predicts ``H`` scaled to [0, 1] by its training maximum; negative
    outputs have no meaning as activations and are cut to 0. A model trained on held-out
    error then shrinks each activation towards its training mean (:func:`calibrate`): the
    network's stage, so the decoder decodes any activations as they are.
    """
    h = np.clip(y, 0.0, None) * arrays["h_scale"] if config["nmf_k"] else y
    if "calib_gain" in arrays:  # held-out shrinking towards the training mean (calibrate)
        h = arrays["calib_mean"] + arrays["calib_gain"] * (h - arrays["calib_mean"])
    return h


def _denormalise(config, arrays, h):
    """Activations [shape=(T, K)] -> face parameters in capture units [shape=(T, D)]:
    ``X = H W^T`` (seed section 4.3; NOTES.md section 2), then the min-max normaliser inverted."""
    if config["nmf_k"]:
        h = nmf_decode(h, arrays["nmf_W"])
    return invert_minmax(h, arrays["out_lo"], arrays["out_hi"])


def _decode(config, arrays, y):
    """Network outputs [shape=(T, K)] -> face parameters in capture units [shape=(T, D)]."""
    return _denormalise(config, arrays, _activations(config, arrays, y))


def output_channels(config) -> list[str]:
    """Channel names of a prediction: mouth channels, then non-mouth, then head angles."""
    return list(config["mouth_channels"]) + list(config["targets"])


def activation_channels(config) -> list[str]:
    """Channel names of the activations: ``nmf:0 .. nmf:K-1``, or, for a model trained without
    NMF, ``norm:<target>`` (the normalised face parameters, which the network predicts directly)."""
    if config["nmf_k"]:
        return [f"nmf:{k}" for k in range(int(config["nmf_k"]))]
    return [f"norm:{t}" for t in config["targets"]]


def check_channels(what: str, got, want) -> None:
    """InputError unless a track's channels are the ones a model stage expects, in order."""
    got, want = list(got), list(want)
    if got == want:
        return
    i = next(i for i in range(max(len(got), len(want))) if got[i:i + 1] != want[i:i + 1])
    have = repr(got[i]) if i < len(got) else "missing"
    expect = repr(want[i]) if i < len(want) else "no channel"
    raise InputError(f"{what}: channel {i} is {have} where the model has {expect} ({len(got)} channels, the "
                     f"model's {len(want)}): made with another model?")


def _clip_weights(config, values, channels=None):
    """Blendshape weights to [0, 1] (head angles untouched)."""
    n_w = len(channels if channels is not None else output_channels(config)) - len(HEAD_CHANNELS)
    values[:, :n_w] = np.clip(values[:, :n_w], 0.0, 1.0)
    return values


def singing_inputs(model, audio: np.ndarray, sr: int, song: SongInfo, *,
                   n_frames: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The network's inputs and the mouth weights for a whole song (the first stage of
    :func:`predict_singing`).

    Parameters
    ----------
    model : dict or Model
        from :func:`train_singing`.
    audio : np.ndarray [shape=(n,)]
        the singing voice at the model's ``features.sr``.
    song : SongInfo
        the song's score (or its estimate from audio).
    n_frames : int or None
        frames to produce; default: the audio's length at the model's fps.

    Returns
    -------
    x : np.ndarray [shape=(T, D_in)]
        min-max normalised inputs (training ranges), columns ``config["input_names"]``.
    mouth : np.ndarray [shape=(T, M), float32]
        mouth weights in [0, 1] from the mouth model, columns ``config["mouth_channels"]``.
    """
    config, arrays = model_parts(model)
    cfg = FeatureConfig(**config["features"])
    if sr != cfg["sr"]:
        raise InputError(f"audio at {sr} Hz; the model expects {cfg['sr']} Hz (load it with load_audio(sr={cfg['sr']}))")
    fps = config["fps"]
    voice = voice_features(audio, sr, fps, n_frames=n_frames, **{k: v for k, v in cfg.items() if k not in ("sr", "fps")})
    n = len(voice)
    voice_n = apply_minmax(voice, arrays["voice_lo"], arrays["voice_hi"])
    mouth_params = {"coef": arrays["mouth_coef"], "offsets": np.asarray(config["mouth_offsets"])}
    mouth = predict_mouth(voice_n, mouth_params)
    raw = _raw_inputs(voice_n, song, n, fps, config["inputs"], mouth_params, config["song"], mouth=mouth)
    return apply_minmax(raw, arrays["in_lo"], arrays["in_hi"]), mouth


def lstm_activations(model, x: np.ndarray, *, threads="auto") -> np.ndarray:
    """The LSTM's prediction for a whole input sequence (seed section 4.3).

    Parameters
    ----------
    model : dict or Model
    x : np.ndarray [shape=(T, D_in)]
        normalised inputs (:func:`singing_inputs`).

    Returns
    -------
    h : np.ndarray [shape=(T, K)]
        NMF activations ``H`` of ``X ~= H W^T`` (>= 0, in the basis' units), channels
        :func:`activation_channels`; for a model trained without NMF, the normalised face
        parameters [shape=(T, D)] themselves.
    """
    config, arrays = model_parts(model)
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[1] != len(arrays["in_lo"]):
        raise InputError(f"network inputs of shape {x.shape}; the model takes {len(arrays['in_lo'])} per frame")
    L = config["lstm"]
    run = _lstm.cached_runner(_lstm_state(arrays), x.shape[1], len(activation_channels(config)),
                              hidden=L["hidden"], layers=L["layers"], threads=threads, mode=_lstm_mode(config))
    x = np.asarray(x, dtype=np.float32)
    if _lstm_mode(config) == "stateful" and not config.get("base"):
        # one pass over the take: the stacked frames straight from the sequence (net_input's of
        # the look-back windows, the same numbers without building the windows)
        stack = L.get("stack")
        return _activations(config, arrays, run.sequence(stack_context(x, stack) if stack else x))
    y = network_outputs(config, arrays, run, _lstm.windows(x, L["look_back"]))
    return _activations(config, arrays, y)


def decode_activations(model, h: np.ndarray, mouth: np.ndarray | None = None) -> tuple[list[str], np.ndarray]:
    """Face parameters from activations: ``X = H W^T`` on the model's NMF basis, un-normalised
    (seed section 4.3), the mouth weights in front; blendshape weights clipped to [0, 1].

    A model trained without NMF decodes by un-normalising alone (its activations are the
    normalised parameters), so one graph serves both kinds of model.

    Parameters
    ----------
    model : dict or Model
    h : np.ndarray [shape=(T, K)]
        activations (:func:`lstm_activations`, or any other source on the same basis, e.g.
        :func:`kagura.nodes.face.nmf.nmf_encode` of a capture).
    mouth : np.ndarray [shape=(T, M)] or None
        mouth weights, columns ``config["mouth_channels"]``; None leaves them out.

    Returns
    -------
    channels : list of str
        ``config["mouth_channels"]`` (with `mouth`), the non-mouth weights, head yaw/pitch/roll.
    values : np.ndarray [shape=(T, C), float32]
        weights in [0, 1], head angles in degrees.
    """
    config, arrays = model_parts(model)
    h = np.asarray(h)
    k = len(activation_channels(config))
    if h.ndim != 2 or h.shape[1] != k:
        raise InputError(f"activations of shape {h.shape}; the model decodes {k} per frame")
    parts, channels = [_denormalise(config, arrays, h)], list(config["targets"])
    if mouth is not None:
        mouth = np.asarray(mouth)
        if mouth.shape != (len(h), len(config["mouth_channels"])):
            raise InputError(f"mouth weights of shape {mouth.shape} for {len(h)} frames of activations; the model "
                             f"has {len(config['mouth_channels'])} mouth channels")
        parts.insert(0, mouth)
        channels = list(config["mouth_channels"]) + channels
    values = np.concatenate(parts, axis=1)
    return channels, _clip_weights(config, values, channels).astype(np.float32)


def predict_singing(model, audio: np.ndarray, sr: int, song: SongInfo, *, n_frames: int | None = None,
                    threads="auto") -> tuple[list[str], np.ndarray]:
    """Face animation for a whole song (offline): :func:`singing_inputs`, then
    :func:`lstm_activations`, then :func:`decode_activations`.

    Parameters
    ----------
    model, audio, sr, song, n_frames :
        as :func:`singing_inputs`.
    threads : int or "auto"
        torch CPU threads (:func:`kagura.nodes.face.lstm.resolve_threads`).

    Returns
    -------
    channels : list of str
        :func:`output_channels` (mouth, non-mouth, head yaw/pitch/roll).
    values : np.ndarray [shape=(n_frames, C), float32]
        weights in [0, 1], head angles in degrees.
    """
    x, mouth = singing_inputs(model, audio, sr, song, n_frames=n_frames)
    return decode_activations(model, lstm_activations(model, x, threads=threads), mouth)


class StreamingSingingPredictor:
    """Face frames from a singing voice that arrives in audio blocks (for the live mode).

    ``push(block)`` takes the next samples (mono, the model's rate) and returns the frames
    that became ready, as ``(first_frame_index, values [shape=(k, C)])``; ``flush()`` ends the
    stream. Frame ``i`` is song time ``start + i / fps``; the song (score) is known ahead.
    Frames equal :func:`predict_singing`'s on the same audio (a test checks it).

    Latency: frame ``i`` is emitted once the audio reaches ``i / fps + latency_s`` seconds,
    i.e. :attr:`latency_frames` frames (the deltas' look-ahead, 4 frames by default and 0
    for a model trained with ``look_ahead_s=0``, plus any future mouth context) plus half an
    analysis window: 155 ms at 30 fps and 24 kHz, 21 ms for a causal model.

    Parameters
    ----------
    model : dict or Model
    song : SongInfo
    start : float
        song time of the first sample (s).
    threads : int
        torch threads for a windowed model's per-block network pass (1 keeps a live loop's
        other work going); a stateful model steps a numpy cell instead
        (:class:`kagura.nodes.face.lstm.CellRunner`), one LSTM step per layer and frame, and
        without a ridge base goes frame by frame through preallocated buffers (``_CellFrames``).
    """

    def __init__(self, model, song: SongInfo, *, start: float = 0.0, threads: int = 1):
        self.config, self.arrays = model_parts(model)
        self.song, self.start = song, float(start)
        self.fps = float(self.config["fps"])
        self._features = VoiceFeatureStream(FeatureConfig(**self.config["features"]))
        self._mouth = {"coef": self.arrays["mouth_coef"], "offsets": np.asarray(self.config["mouth_offsets"])}
        self._future = max(0, int(max(self.config["mouth_offsets"])))
        self._past = max(0, -int(min(self.config["mouth_offsets"])))
        L = self.config["lstm"]
        self._look_back = L["look_back"]
        n_out = len(activation_channels(self.config))
        # a stateful model's frame is one numpy LSTM step per layer, its state carried (a call
        # into torch costs more than the step); the window of the ridge base is still kept
        if _lstm_mode(self.config) == "stateful":
            self._net = _lstm.CellRunner(_lstm_state(self.arrays), layers=L["layers"])
        else:
            self._net = _lstm.LSTMRunner(_lstm_state(self.arrays), len(self.arrays["in_lo"]), n_out,
                                         hidden=L["hidden"], layers=L["layers"], threads=threads)
        self._voice = np.zeros((0, len(self.arrays["voice_lo"])), dtype=np.float32)  # normalised, recent
        self._voice_start = 0
        self._n_voice = 0
        self._x = np.zeros((0, len(self.arrays["in_lo"])), dtype=np.float32)          # network inputs, recent
        self._x_start = 0
        self._n_out = 0
        self.channels = output_channels(self.config)
        # a stateful model without a ridge base: each frame through preallocated buffers
        self._frames = (_CellFrames(self.config, self.arrays, self._net.cell, song, self.start)
                        if _lstm_mode(self.config) == "stateful" and not self.config.get("base") else None)

    @property
    def latency_frames(self) -> int:
        return self._features.latency_frames + self._future

    @property
    def latency_s(self) -> float:
        return self._features.latency_s + self._future / self.fps

    def push(self, block: np.ndarray) -> tuple[int, np.ndarray]:
        """Feed audio samples [shape=(n,)]; returns (index of the first new frame, frames [shape=(k, C)])."""
        if self._frames is not None:
            return self._frames.push(self._features.push(block))
        self._add_voice(self._features.push(block))
        return self._emit(self._n_voice - self._future)

    def flush(self, n_frames: int | None = None) -> tuple[int, np.ndarray]:
        """End of stream: the remaining frames (up to `n_frames` in total)."""
        if self._frames is not None:
            return self._frames.push(self._features.flush(n_frames), final=True)
        self._add_voice(self._features.flush(n_frames))
        return self._emit(self._n_voice, final=True)

    def _add_voice(self, frames):
        if len(frames):
            vn = apply_minmax(frames, self.arrays["voice_lo"], self.arrays["voice_hi"])
            self._voice = np.concatenate([self._voice, vn])
            self._n_voice += len(frames)

    def _emit(self, upto: int, final: bool = False) -> tuple[int, np.ndarray]:
        first = self._n_out
        if upto <= first:
            return first, np.zeros((0, len(self.channels)), dtype=np.float32)
        # mouth for frames first..upto-1 from voice context [first-past, upto+future)
        lo = max(first - self._past, 0)
        hi = min(upto + self._future, self._n_voice)
        v = self._voice[lo - self._voice_start:hi - self._voice_start]
        offs = self._mouth["offsets"]
        idx = np.arange(first, upto)[:, None] + offs[None, :]
        # clip to the stream's known ends exactly as the offline pass clips to the signal's
        idx = np.clip(idx, 0, (self._n_voice - 1)) - lo
        coef = np.asarray(self._mouth["coef"], dtype=np.float64)
        A = v[np.clip(idx, 0, len(v) - 1)].reshape(len(idx), -1).astype(np.float64)
        mouth = np.clip(A @ coef[:-1] + coef[-1], 0.0, 1.0).astype(np.float32)
        vcur = self._voice[first - self._voice_start:upto - self._voice_start]
        parts = []
        groups = self.config["inputs"]
        if "sing" in groups:
            parts.append(vcur)
        if "song" in groups:
            t0 = self.start + first / self.fps
            parts.append(song_features(self.song, upto - first, self.fps, start=t0, **self.config["song"]))
        if "mouth" in groups:
            parts.append(mouth)
        x_new = apply_minmax(np.concatenate(parts, axis=1), self.arrays["in_lo"], self.arrays["in_hi"])
        self._x = np.concatenate([self._x, x_new])
        # windows ending at first..upto-1; before frame 0 the first frame repeats
        L = self._look_back
        need = np.arange(first, upto)[:, None] + np.arange(-L + 1, 1)[None, :]
        win = self._x[np.clip(need, 0, None) - self._x_start]
        y = network_outputs(self.config, self.arrays, self._net, win)
        values = np.concatenate([mouth, _decode(self.config, self.arrays, y)], axis=1)
        self._n_out = upto
        self._trim()
        return first, _clip_weights(self.config, values).astype(np.float32)

    def _trim(self):
        keep_x = max(self._n_out - self._look_back + 1, 0)
        # frame 0 stays while a window may still repeat it
        if keep_x > self._x_start and keep_x > 0:
            cut = keep_x - self._x_start
            self._x, self._x_start = self._x[cut:], keep_x
        keep_v = max(self._n_out - self._past, 0)
        if keep_v > self._voice_start:
            cut = keep_v - self._voice_start
            self._voice, self._voice_start = self._voice[cut:], keep_v


class _CellFrames:
    """The frames of a stateful model without a ridge base (:class:`StreamingSingingPredictor`'s
    fast path), the numbers of the offline stages (:func:`singing_inputs`, :func:`lstm_activations`,
    :func:`decode_activations`) to float rounding.

    Voice frames go into a ring of the mouth context's frames, the network's inputs into a ring of
    the stacked offsets' frames, written straight into the cell's input (no look-back window); the
    song inputs of a stretch of frames are computed and normalised at once (the song is known
    ahead); the decoder (``H W^T``, the held-out shrinking, the min-max normaliser) is one affine
    map of the network's outputs. A frame is then a fixed, small set of numpy calls.
    """

    def __init__(self, config, arrays, cell, song, start):
        self.config, self.cell, self.song, self.start = config, cell, song, float(start)
        self.fps = float(config["fps"])
        offs = [int(o) for o in config["mouth_offsets"]]
        self._offs = offs
        self._future = max(0, max(offs))
        self._rv = max(0, -min(offs)) + self._future + 1        # voice frames a mouth frame reads
        nv = len(arrays["voice_lo"])
        self._voice_lo, self._voice_span = arrays["voice_lo"], _span(arrays["voice_lo"], arrays["voice_hi"])
        self._voice = np.zeros((self._rv, nv))                   # normalised voice (float32 values)
        coef = np.asarray(arrays["mouth_coef"], dtype=np.float64)
        self._mouth_w, self._mouth_b = coef[:-1], coef[-1]
        lo, span = np.asarray(arrays["in_lo"], np.float64), _span(arrays["in_lo"], arrays["in_hi"])
        groups, c = config["inputs"], 0
        self._cols = {}
        for g, n in (("sing", nv), ("song", None), ("mouth", len(config["mouth_channels"]))):
            if g in groups:
                n = n if n is not None else len(SONG_FEATURES) + (len(PHRASE_FEATURES) if "phrase_gap" in config["song"]
                                                                   else 0)
                self._cols[g] = (slice(c, c + n), lo[c:c + n], span[c:c + n])
                c += n
        self._stack = [int(o) for o in (config["lstm"].get("stack") or [0])]
        self._rx = max(-o for o in self._stack) + 1
        self._x = np.zeros((self._rx, len(lo)), np.float32)
        self._in = cell.input.reshape(len(self._stack), len(lo))
        self._song_rows, self._song_first = np.zeros((0, 0), np.float32), 0
        self._relu, self._dec_w, self._dec_b = _decode_affine(config, arrays)
        self._n_mouth = len(config["mouth_channels"])
        self._n_weights = len(output_channels(config)) - len(HEAD_CHANNELS)
        self._n_voice = self._n_out = 0

    def push(self, voice: np.ndarray, final: bool = False) -> tuple[int, np.ndarray]:
        """Feature frames [shape=(k, 42)] in; (first index, the frames that became ready) out."""
        first = self._n_out
        rows = []
        if len(voice):
            vn = ((np.asarray(voice, dtype=np.float64) - self._voice_lo) / self._voice_span).astype(np.float32)
            for v in vn:
                self._voice[self._n_voice % self._rv] = v
                self._n_voice += 1
                if self._n_voice - self._future > self._n_out:
                    rows.append(self._frame(self._n_out))
        while final and self._n_out < self._n_voice:
            rows.append(self._frame(self._n_out))
        out = np.array(rows, dtype=np.float32) if rows else np.zeros((0, self._n_weights + 3), np.float32)
        return first, out

    def _frame(self, i: int) -> np.ndarray:
        top = self._n_voice - 1
        rv = self._rv
        m = self._voice[[min(max(i + o, 0), top) % rv for o in self._offs]].reshape(-1) @ self._mouth_w
        m += self._mouth_b
        # np.clip's dispatch costs more than the two ufuncs (the same numbers)
        mouth = np.minimum(np.maximum(m, 0.0, out=m), 1.0, out=m).astype(np.float32)
        x = self._x[i % self._rx]
        for g, (cols, lo, span) in self._cols.items():
            if g == "sing":
                x[cols] = (self._voice[i % rv] - lo) / span
            elif g == "song":
                x[cols] = self._song(i)
            else:
                x[cols] = (mouth - lo) / span
        np.take(self._x, [max(i + o, 0) % self._rx for o in self._stack], axis=0, out=self._in)
        y = self.cell.advance()
        row = np.empty(self._n_mouth + len(self._dec_b), np.float32)
        row[:self._n_mouth] = mouth
        dec = (np.maximum(y, 0.0) if self._relu else y) @ self._dec_w
        dec += self._dec_b
        row[self._n_mouth:] = dec
        w = row[:self._n_weights]
        np.minimum(np.maximum(w, 0.0, out=w), 1.0, out=w)
        self._n_out = i + 1
        return row

    def _song(self, i: int) -> np.ndarray:
        """Frame `i`'s normalised song inputs, from a stretch computed ahead (the whole song first:
        frame times ``start + i / fps`` as the offline pass has them)."""
        k = i - self._song_first
        if not 0 <= k < len(self._song_rows):
            n = 512 if i else max(512, int(np.ceil(float(getattr(self.song, "duration", 0.0)) * self.fps)) + 8)
            t0 = self.start + i / self.fps if i else self.start
            cols, lo, span = self._cols["song"]
            raw = song_features(self.song, n, self.fps, start=t0, **self.config["song"])
            self._song_rows, self._song_first, k = ((raw - lo) / span).astype(np.float32), i, 0
        return self._song_rows[k]


def _span(lo, hi) -> np.ndarray:
    """The min-max normaliser's divisor (:func:`kagura.nodes.audio.normalize.apply_minmax`)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    return np.where(hi - lo > _MINMAX_EPS, hi - lo, 1.0)


def _decode_affine(config, arrays) -> tuple[bool, np.ndarray, np.ndarray]:
    """The decoder (:func:`_activations`, then :func:`_denormalise`) as ``f(y) @ M + b``:
    (whether f is the cut at 0 of an NMF model's outputs, M [shape=(K, D)], b [shape=(D,)])."""
    k = len(activation_channels(config))
    gain = arrays.get("calib_gain", np.ones(k))
    mean = arrays.get("calib_mean", np.zeros(k))
    scale = arrays["h_scale"] if config["nmf_k"] else np.ones(k)
    # h = mean + gain (f(y) scale - mean): diagonal in f(y), so the decoder stays affine
    basis = np.asarray(arrays["nmf_W"], np.float64).T if config["nmf_k"] else np.eye(k)
    span = _span(arrays["out_lo"], arrays["out_hi"])
    M = (gain * scale)[:, None] * basis * span
    b = ((1.0 - gain) * mean) @ basis * span + arrays["out_lo"]
    return bool(config["nmf_k"]), M, b
