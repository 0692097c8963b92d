"""The seed's Table 4.1 on a singer data set, the individuality check, tempo robustness, figures.

Protocol (seed section 4.4): for each singer, train on one song and test on the other
song of the same singer. Rows of Table 4.1:

- Sing+Song+Mouth, NMF (K = 7): the full model
- Sing+Song+Mouth without compression
- Sing+Song (NMF)
- Sing (NMF)
- ridge baseline: ridge regression from the full model's own inputs (voice, song, mouth
  features, normalised) at frames t, t-2, t-4 to the face parameters, its penalty chosen
  on the held-out end of the training take (:func:`fit_ridge`): what a linear model makes
  of the same information
- mean pose: the training take's mean of every parameter (a floor any model must beat)
- NMF reconstruction: the test capture itself encoded on the K = 7 basis and decoded, about
  the best any NMF row can do (not a model: it sees the answer)

Error: mean squared error over the non-mouth blendshape weights and the head angles,
weights in percent (0-100) and angles in degrees, so one unit is a 1 % weight or a 1 degree
angle (the seed does not give its units; its values, 82-103, suggest a similar scale).

Individuality (seed section 4.4): a singer's model tested on the *same singer's other song*
versus on *another singer's take of the training song*; lower error on the former means the
model learned the singer, not the song.

Tempo robustness (the seed's future work): the full model and one trained with time-stretch
augmentation (the training take at ``1/s, 1, s`` times its tempo, for a third of the epochs:
the same number of gradient steps) tested on the other song at its own tempo and at a tempo
20 % faster.
"""
from __future__ import annotations

import numpy as np

from .arkit import HEAD_CHANNELS
from .singing import predict_singing, stretch_take, train_singing

__all__ = ["STATEFUL_ROW", "SEED_NETWORK", "face_mse", "ABLATIONS", "evaluate_singers", "plot_curves", "mean_pose_mse", "nmf_floor_mse", "overall",
           "fit_ridge", "predict_ridge", "ridge_mse", "CHANNEL_GROUPS", "group_mse", "split_take",
           "evaluate_real_voice"]

#: channel groups of the non-mouth outputs an evaluation reports separately
CHANNEL_GROUPS = {"eyes": ("eye",), "brows": ("brow",), "cheeks/nose": ("cheek", "nose"), "head": ("head",)}

#: Table 4.1's rows: (label, input groups, NMF components)
ABLATIONS = [
    ("Sing+Song+Mouth, NMF", ("sing", "song", "mouth"), 7),
    ("Sing+Song+Mouth, no NMF", ("sing", "song", "mouth"), None),
    ("Sing+Song, NMF", ("sing", "song"), 7),
    ("Sing, NMF", ("sing",), 7),
]
#: the full model with kagura's default network (truncated BPTT over whole takes, stacked inputs,
#: the skip path, phrase inputs), beside the seed's windowed rows of Table 4.1 when those use
#: the seed's recipe
STATEFUL_ROW = "Sing+Song+Mouth, NMF, stateful network"
#: train_singing settings of the seed's rows of Table 4.1 (the caller's ``lstm`` overrides them)
SEED_NETWORK = {"mode": "windowed", "phrase_gap": None}


def _scale(names):
    return np.array([1.0 if n in HEAD_CHANNELS else 100.0 for n in names])


def face_mse(pred_channels, pred, take, targets) -> dict:
    """MSE of predicted non-mouth weights and head angles against a take's capture.

    Parameters
    ----------
    pred_channels : list of str; pred : np.ndarray [shape=(T, C)]
    take : SingingTake
    targets : list of str
        channels scored (the model's non-mouth set and head angles).

    Returns
    -------
    errors : dict
        ``all`` (every target), ``weights`` (blendshapes only), ``head`` (angles only),
        ``per_channel`` (list).
    """
    T = min(len(pred), take.n_frames)
    p = pred[:T, [pred_channels.index(c) for c in targets]].astype(np.float64)
    g = take.capture[:T, [take.channels.index(c) for c in targets]].astype(np.float64)
    s = _scale(targets)
    se = ((p - g) * s) ** 2
    head = np.array([c in HEAD_CHANNELS for c in targets])
    return {"all": float(se.mean()), "weights": float(se[:, ~head].mean()), "head": float(se[:, head].mean()),
            "per_channel": se.mean(axis=0).tolist(), "frames": T}


def nmf_floor_mse(model, test) -> dict:
    """The error of the NMF basis alone: the test capture encoded on a model's basis and decoded.

    About the best an NMF row of Table 4.1 can do (the encoding minimises the normalised
    error, the table weighs channels by their units): the price of compression.
    """
    from ..audio.normalize import apply_minmax, invert_minmax
    from .nmf import nmf_decode, nmf_encode

    cfg, arr = model["config"], model["arrays"]
    targets = cfg["targets"]
    x = apply_minmax(test.capture[:, [test.channels.index(c) for c in targets]], arr["out_lo"], arr["out_hi"])
    rec = invert_minmax(nmf_decode(nmf_encode(x, arr["nmf_W"]), arr["nmf_W"]), arr["out_lo"], arr["out_hi"])
    return face_mse(list(targets), rec, test, targets)


def group_mse(errors: dict, targets) -> dict:
    """Mean of :func:`face_mse`'s per-channel errors over each of :data:`CHANNEL_GROUPS`."""
    per = np.asarray(errors["per_channel"])
    out = {}
    for g, prefixes in CHANNEL_GROUPS.items():
        sel = [i for i, c in enumerate(targets) if c.startswith(prefixes)]
        if sel:
            out[g] = float(per[sel].mean())
    return out


def fit_ridge(model, takes, *, offsets=(0, -2, -4), alphas=(0.01, 0.1, 1.0, 10.0, 100.0),
              held_out: float = 0.2) -> dict:
    """The ridge baseline: the model's network inputs at frames ``t + offsets`` -> face parameters.

    Parameters
    ----------
    model : dict
        a trained model (:func:`train_singing`): its normalisers, mouth model and song
        settings make the inputs (:func:`singing_inputs`), so the baseline sees exactly
        what the network sees.
    takes : list of SingingTake
        the training takes.
    offsets : sequence of int
        frame offsets stacked side by side (past and present: causal like the network).
    alphas : sequence of float
        ridge penalties tried; the one with the lowest error on the last `held_out` part
        of every take is refitted on all frames.

    Returns
    -------
    params : dict
        ``coef`` [shape=(D_in * len(offsets) + 1, D_out)], ``offsets``, ``alpha``, ``targets``.
    """
    from .mouth import fit_mouth, stack_context
    from .singing import held_out_mask, singing_inputs

    targets = model["config"]["targets"]
    X, Y = [], []
    for tk in takes:
        x, _ = singing_inputs(model, tk.audio, tk.sr, tk.song, n_frames=tk.n_frames)
        X.append(x.astype(np.float64))
        Y.append(tk.capture[:len(x), [tk.channels.index(c) for c in targets]].astype(np.float64))
    masks = [held_out_mask(len(x), held_out) for x in X]
    best = None
    for a in alphas:
        p = fit_mouth([x[~m] for x, m in zip(X, masks)], [y[~m] for y, m in zip(Y, masks)], offsets=offsets, alpha=a)
        coef = np.asarray(p["coef"], dtype=np.float64)
        err = np.mean(np.concatenate([(stack_context(x, offsets) @ coef[:-1] + coef[-1] - y)[m] ** 2
                                      for x, y, m in zip(X, Y, masks)]) * _scale(targets) ** 2)
        if best is None or err < best[0]:
            best = (err, a)
    p = fit_mouth(X, Y, offsets=offsets, alpha=best[1])
    return {"coef": np.asarray(p["coef"], dtype=np.float64), "offsets": tuple(offsets), "alpha": best[1],
            "targets": list(targets)}


def predict_ridge(model, params: dict, take) -> np.ndarray:
    """The ridge baseline's face parameters [shape=(T, D_out)] for a take, weights clipped to [0, 1]."""
    from .arkit import HEAD_CHANNELS as _HEAD
    from .mouth import stack_context
    from .singing import singing_inputs

    x, _ = singing_inputs(model, take.audio, take.sr, take.song, n_frames=take.n_frames)
    coef = params["coef"]
    y = stack_context(x.astype(np.float64), params["offsets"]) @ coef[:-1] + coef[-1]
    w = np.array([c not in _HEAD for c in params["targets"]])
    y[:, w] = np.clip(y[:, w], 0.0, 1.0)
    return y


def ridge_mse(model, train_takes, test) -> dict:
    """:func:`face_mse` of the ridge baseline fitted on `train_takes`, tested on `test`."""
    params = fit_ridge(model, list(train_takes))
    return face_mse(params["targets"], predict_ridge(model, params, test), test, params["targets"])


def mean_pose_mse(train, test, targets) -> dict:
    """The error of always predicting the training take's mean pose."""
    mean = train.capture[:, [train.channels.index(c) for c in targets]].mean(axis=0)
    pred = np.repeat(mean[None, :], test.n_frames, axis=0)
    return face_mse(list(targets), pred, test, targets)


def _mean_errors(errs):
    """Average of :func:`face_mse` results over training seeds (plus the seeds' spread)."""
    out = {k: float(np.mean([e[k] for e in errs])) for k in ("all", "weights", "head")}
    out["per_channel"] = np.mean([e["per_channel"] for e in errs], axis=0).tolist()
    out["frames"] = errs[0]["frames"]
    out["all_seeds"] = [e["all"] for e in errs]
    return out


def evaluate_singers(dataset, *, train_song: str, test_song: str, tempo_song: str | None = None,
                     tempo_stretch: float = 1.2, epochs: int = 200, threads="auto", seeds=(0,),
                     mouth_from_all: bool = True, lstm: dict | None = None, on_progress=None) -> dict:
    """Run Table 4.1, the individuality check and (optionally) the tempo test on a data set.

    Parameters
    ----------
    dataset : SingerDataset
    train_song, test_song : str
        the song trained on and the song tested on, for every singer.
    tempo_song : str or None
        a take name suffix of the test song performed at another tempo (the demo set's
        ``song_b_fast``); None skips the tempo test.
    tempo_stretch : float
        augmentation factor ``s`` (training take at 1/s, 1 and s times its duration).
    epochs, threads, lstm :
        training settings (``lstm``: other :func:`train_singing` hyper-parameters). Table 4.1
        is the seed's experiment, so its rows train the seed's windowed network on the seed's
        song dimensions (:data:`SEED_NETWORK`) unless ``lstm`` says otherwise; with the
        windowed rows, :data:`STATEFUL_ROW` is the full model with kagura's default network
        (``lstm`` without the seed's settings), trained the same way.
    seeds : sequence of int
        training seeds; Table 4.1 and the individuality check average over them (one seed's
        ranking of close rows is noise), the tempo test uses the first.
    mouth_from_all : bool
        fit each singer's audio-to-mouth model on every singer's `train_song` take (the
        stand-in for VisemeNet's training on other people; the test song is never seen).
    on_progress : callable(done) or None
        called after every model trained.

    Returns
    -------
    results : dict
        ``table`` (rows of Table 4.1 per singer and over all), ``individuality``, ``tempo``,
        ``curves`` (one singer's predictions for :func:`plot_curves`), ``singers``.
    """
    user = dict(lstm or {})
    # the seed's rows: its windowed network on its three song dimensions (no phrases)
    lstm = {**SEED_NETWORK, **user}
    seeds = list(seeds)
    singers = sorted({t.singer for t in dataset.takes})
    done = [0]

    def tick():
        done[0] += 1
        if on_progress is not None:
            on_progress(done[0])

    def score(m, tk):
        ch, pred = predict_singing(m, tk.audio, tk.sr, tk.song, n_frames=tk.n_frames, threads=threads)
        return ch, pred, face_mse(ch, pred, tk, m["config"]["targets"])

    rows = {label: {} for label, _, _ in ABLATIONS}
    stateful_row = lstm["mode"] == "windowed"
    if stateful_row:
        rows[STATEFUL_ROW] = {}
    rows["ridge baseline"] = {}
    rows["mean pose"] = {}
    rows["NMF reconstruction (floor)"] = {}
    indiv, tempo, curves, first_models = {}, {}, None, {}
    lstm["mouth_takes"] = [dataset.get(o, train_song) for o in singers] if mouth_from_all else None
    for s in singers:
        train, test = dataset.get(s, train_song), dataset.get(s, test_song)
        own, other = [], []
        for label, inputs, k in ABLATIONS:
            errs = []
            for sd in seeds:
                m = train_singing([train], inputs=inputs, nmf_k=k, epochs=epochs, threads=threads, seed=sd, **lstm)
                ch, pred, err = score(m, test)
                errs.append(err)
                if label == ABLATIONS[0][0]:
                    # individuality: the same model on the other singers' takes of the training song
                    own.append(err["all"])
                    other += [score(m, dataset.get(o, train_song))[2]["all"] for o in singers if o != s]
                    if sd == seeds[0]:
                        first_models[s] = m
                        if curves is None:
                            curves = {"singer": s, "song": test_song, "channels": ch, "pred": pred,
                                      "true": test.capture[:len(pred), [test.channels.index(c) for c in ch]],
                                      "fps": test.fps}
                tick()
            rows[label][s] = _mean_errors(errs)
        if stateful_row:
            _, inputs, k = ABLATIONS[0]
            errs = []
            for sd in seeds:
                m = train_singing([train], inputs=inputs, nmf_k=k, epochs=epochs, threads=threads, seed=sd,
                                  **{**user, "mouth_takes": lstm["mouth_takes"], "mode": "stateful"})
                errs.append(score(m, test)[2])
                tick()
            rows[STATEFUL_ROW][s] = _mean_errors(errs)
        rows["ridge baseline"][s] = ridge_mse(first_models[s], [train], test)
        rows["mean pose"][s] = mean_pose_mse(train, test, first_models[s]["config"]["targets"])
        rows["NMF reconstruction (floor)"][s] = nmf_floor_mse(first_models[s], test)
        indiv[s] = {"same_singer_other_song": float(np.mean(own)),
                    "other_singer_same_song": float(np.mean(other)) if other else None}
    if tempo_song is not None:
        for s in singers:
            train = dataset.get(s, train_song)
            aug_takes = [stretch_take(train, 1.0 / tempo_stretch), train, stretch_take(train, tempo_stretch)]
            # three times the frames per epoch: a third of the epochs keeps the number of
            # gradient steps (and the time) of the plain model, so only the data differs
            aug = train_singing(aug_takes, epochs=max(1, round(epochs / len(aug_takes))), threads=threads,
                                seed=seeds[0], **lstm)
            tick()
            res = {}
            for name, m in (("plain", first_models[s]), ("augmented", aug)):
                for label, tk in (("test song", dataset.get(s, test_song)),
                                  ("test song 20% faster", dataset.get(s, tempo_song))):
                    res[f"{name} / {label}"] = score(m, tk)[2]["all"]
            tempo[s] = res
    return {"table": rows, "individuality": indiv, "tempo": tempo, "curves": curves, "singers": singers,
            "models": first_models, "seeds": seeds}


def overall(per_singer: dict) -> float:
    """Frame-weighted MSE over singers."""
    tot = sum(v["all"] * v["frames"] for v in per_singer.values())
    return float(tot / sum(v["frames"] for v in per_singer.values()))


def plot_curves(curves: dict, path, channels=("browInnerUp", "eyeBlinkLeft", "cheekSquintLeft", "eyeWideLeft",
                                              "headYaw", "headPitch", "headRoll")) -> None:
    """PNG of predicted vs ground-truth curves of a few channels over a test song."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = curves["channels"]
    chans = [c for c in channels if c in names]
    t = np.arange(len(curves["pred"])) / curves["fps"]
    fig, axes = plt.subplots(len(chans), 1, figsize=(11, 1.6 * len(chans) + 0.6), sharex=True)
    for ax, c in zip(np.atleast_1d(axes), chans):
        j = names.index(c)
        ax.plot(t, curves["true"][:, j], color="0.3", lw=1.0, label="capture")
        ax.plot(t, curves["pred"][:, j], color="tab:red", lw=1.0, label="predicted")
        ax.set_ylabel(c + (" (deg)" if c in HEAD_CHANNELS else ""), fontsize=8)
        ax.tick_params(labelsize=7)
    np.atleast_1d(axes)[0].legend(loc="upper right", fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("time (s)")
    fig.suptitle(f"{curves['singer']} singing {curves['song']}: model trained on the other song", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def split_take(take, fraction: float):
    """(first part, rest) of a take at `fraction` of its frames; the rest's song is shifted so
    its frame 0 is song time 0 (each part is a take of its own)."""
    from ..audio.song import SongInfo
    from .singing import SingingTake

    n = int(round(take.n_frames * fraction))
    t0 = n / take.fps
    cut = int(round(t0 * take.sr))
    s = take.song
    notes = s.notes.copy()
    notes[:, :2] -= t0
    rest_song = SongInfo(notes=notes, beats=s.beats - t0, beat_in_bar=s.beat_in_bar, beats_per_bar=s.beats_per_bar,
                         tempo_bpm=s.tempo_bpm, duration=s.duration - t0, source=s.source, meta={**s.meta, "shift": t0})
    part = lambda nm, a, c, song: SingingTake(name=nm, audio=a, sr=take.sr, fps=take.fps,  # noqa: E731
                                              channels=list(take.channels), capture=c, song=song,
                                              singer=take.singer, meta=dict(take.meta))
    return (part(f"{take.name}[:{fraction:g}]", take.audio[:cut], take.capture[:n], s),
            part(f"{take.name}[{fraction:g}:]", take.audio[cut:], take.capture[n:], rest_song))


def evaluate_real_voice(takes_by_style: dict, *, train_fraction: float = 0.6, seeds=(0, 1, 2),
                        train: dict | None = None, on_progress=None) -> dict:
    """The real-voice evaluation: per style, one model trained on the first `train_fraction`
    of every take of that style (several songs of one singer), tested on the rest.

    Parameters
    ----------
    takes_by_style : dict of str -> list of SingingTake
        the takes of each singer (style); song information as the user would have it
        (from the audio alone in the benchmark).
    seeds : sequence of int
        training seeds the full model's errors are averaged over.
    train : dict or None
        :func:`train_singing` settings of the full model.

    Returns
    -------
    results : dict
        ``rows`` {"full model", "ridge baseline", "mean pose", "seeds averaged"} -> {style -> errors}
        ("seeds averaged": the mean of the seeds' predictions, an ensemble of ``len(seeds)``
        members, scored once),
        errors being ``all`` and one entry per :data:`CHANNEL_GROUPS` group, frame-weighted
        over the test parts; ``overall`` {row -> the same, over every style}; ``models``.
    """
    train = dict(train or {})
    rows = {"full model": {}, "ridge baseline": {}, "mean pose": {}, "seeds averaged": {}}
    frames = {}
    models = {}
    done = 0
    for style, takes in takes_by_style.items():
        parts = [split_take(tk, train_fraction) for tk in takes]
        tr, te = [p[0] for p in parts], [p[1] for p in parts]
        per_seed, preds = [], []
        for sd in seeds:
            m = train_singing(tr, seed=sd, **train)
            targets = m["config"]["targets"]
            preds.append([predict_singing(m, tk.audio, tk.sr, tk.song, n_frames=tk.n_frames) for tk in te])
            per_seed.append([face_mse(*p, tk, targets) for p, tk in zip(preds[-1], te)])
            models.setdefault(style, m)
            done += 1
            if on_progress is not None:
                on_progress(done)
        m = models[style]
        targets = m["config"]["targets"]
        ridge = fit_ridge(m, tr)
        mean = np.concatenate([tk.capture[:, [tk.channels.index(c) for c in targets]] for tk in tr]).mean(axis=0)
        frames[style] = [tk.n_frames for tk in te]
        rows["full model"][style] = _pool([_mean_errors([e[i] for e in per_seed]) for i in range(len(te))], targets)
        rows["seeds averaged"][style] = _pool([face_mse(preds[0][i][0], np.mean([p[i][1] for p in preds], axis=0),
                                                        tk, targets) for i, tk in enumerate(te)], targets)
        rows["ridge baseline"][style] = _pool([face_mse(targets, predict_ridge(m, ridge, tk), tk, targets)
                                               for tk in te], targets)
        rows["mean pose"][style] = _pool([face_mse(targets, np.repeat(mean[None], tk.n_frames, 0), tk, targets)
                                          for tk in te], targets)
    overall_rows = {}
    for label, per in rows.items():
        tot = sum(sum(frames[s]) for s in per)
        overall_rows[label] = {k: sum(per[s][k] * sum(frames[s]) for s in per) / tot for k in next(iter(per.values()))}
    return {"rows": rows, "overall": overall_rows, "models": models, "seeds": list(seeds)}


def _pool(errs: list, targets) -> dict:
    """Frame-weighted ``all`` and group errors of several test parts."""
    n = np.array([e["frames"] for e in errs], dtype=np.float64)
    per = np.sum([np.asarray(e["per_channel"]) * k for e, k in zip(errs, n)], axis=0) / n.sum()
    return {"all": float(per.mean()), **group_mse({"per_channel": per}, targets)}
