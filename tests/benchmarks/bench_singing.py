"""Benchmark of the singing face (seed ch. 4) on a 3-minute synthetic song at 30 fps.

Measures, in one run on this machine:
- voice + song feature extraction of the 3-minute song: first call in a fresh process
  (imports, filter banks) and warm (median of 5); librosa.feature.mfcc + delta on the
  same song as the baseline, given as a ratio; song information estimated from the audio
  (beat tracking, YIN), first call (numba JIT) and warm;
- training with the seed's hyper-parameters (3 x 64 LSTM, look-back 20, batch 200,
  200 epochs, Adam) on that song (``train_s``, the baseline); the seed took 13 min 21 s on a
  GTX 1080 Ti;
- the two network modes (windowed, the seed's look-back windows; stateful, truncated BPTT
  over the take) trained by held-out error (early stopping on the last 20 %, at most
  --epochs): seconds, epochs and the best held-out MSE of each, stateful / windowed ratios;
- for each mode's model: offline inference over the whole song (warm), whole and the network
  stage alone, as real-time factors; the streaming predictor fed one frame of audio at a
  time: time per frame (median, 99th percentile) against the frame period, the network's
  share, and its latency in frames; the unsuffixed keys are the default mode's;
- with ../shared (real voices): the pitch tracker's raw pitch accuracy on vocadito_1 against
  its reference f0 (mir_eval, 50 cents) and its time per 3-minute song (warm), phrase
  boundaries from the audio against those of the annotated notes (F within 0.2 s), and the
  real-voice evaluation (:func:`kagura.nodes.face.evaluate.evaluate_real_voice`): vocadito_1,
  _10 and _14 given faces in three styles by kagura.nodes.face.voicefaces (pitch from the
  reference f0 for vocadito_1, from librosa's pYIN for the others; onsets from the note
  annotation or pYIN's notes), song information from the audio alone, each style's model
  trained on the first 60 % of its three takes and tested on the rest, 3 training seeds;
  rows: full model, ridge baseline, mean pose, per channel group.

Usage: python tests/benchmarks/bench_singing.py [--epochs N] [--threads N] [--json PATH]
       [--real-voice-only] [--seeds 0 1 2] [--real-voice-train JSON] [--curves EPOCHS]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=200, help="training epochs (seed: 200)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--bars", type=int, default=68, help="song length in bars (68 bars at 92 BPM = 3 min)")
    ap.add_argument("--json", help="write the figures as one flat JSON object")
    ap.add_argument("--real-voice-only", action="store_true", help="only the pitch and real-voice figures")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds of the real-voice rows")
    ap.add_argument("--real-voice-train", default="{}",
                    help="train_singing options of the real-voice full model, as JSON (a variant's row), "
                         "e.g. '{\"nmf_k\": null}'")
    ap.add_argument("--inference-only", action="store_true",
                    help="only the offline and stream rows (infer_*, stream_*), on models of each mode trained "
                         "--epochs epochs (the network's size, not its training, sets their cost)")
    ap.add_argument("--curves", type=int, metavar="EPOCHS",
                    help="only the real-voice learning curves: train / held-out / test loss per epoch of the "
                         "3 x 64 stateful network alone (no NMF) over EPOCHS epochs, against the ridge")
    args = ap.parse_args(argv)
    out = {}
    if args.inference_only:
        out.update(inference_figures(args))
    elif args.curves:
        out.update(learning_curves(args.curves))
    elif AUDIO.is_dir():
        out.update(pitch_figures())
        out.update(real_voice_figures(args.seeds, threads=args.threads, train=json.loads(args.real_voice_train)))
    if not args.real_voice_only and not args.curves and not args.inference_only:
        out.update(synthetic_figures(args))
    width = max(map(len, out))
    for k, v in out.items():
        print(f"  {k.ljust(width)}  {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return out


AUDIO = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "audio"


def pitch_figures() -> dict:
    """Raw pitch accuracy of kagura's tracker on vocadito_1, and its warm time per 3 minutes."""
    import mir_eval

    from kagura.nodes.audio.io import load_audio
    from kagura.nodes.audio.pitch import track_pitch

    y, _ = load_audio(AUDIO / "vocadito_1.wav", sr=24000)
    ref = np.loadtxt(AUDIO / "vocadito_1_f0.csv", delimiter=",")
    track_pitch(y[:24000], 24000)
    dt = statistics.median(_time(lambda: track_pitch(y, 24000)) for _ in range(3))
    tr = track_pitch(y, 24000)
    est = np.where(tr["voiced"], tr["f0"], -tr["f0"])
    rv, rc, ev, ec = mir_eval.melody.to_cent_voicing(ref[:, 0], ref[:, 1], tr["times"], est)
    return {"raw_pitch_accuracy_vocadito_1": round(float(mir_eval.melody.raw_pitch_accuracy(rv, rc, ev, ec)), 4),
            "voicing_recall_vocadito_1": round(float(mir_eval.melody.voicing_measures(rv, ev)[0]), 4),
            "pitch_track_warm_s_per_3min": round(dt * 180.0 / (len(y) / 24000), 3), **phrase_figures(y)}


def phrase_figures(y) -> dict:
    """Phrase boundaries (rests of PHRASE_GAP_S or more) from the audio's notes against those of
    vocadito_1's annotated notes: F-measure of starts and of ends within 0.2 s."""
    import mir_eval

    from kagura.nodes.audio.song import PHRASE_GAP_S, song_from_audio, song_phrases

    est = song_phrases(song_from_audio(y, 24000).notes, PHRASE_GAP_S)
    ref = np.loadtxt(AUDIO / "vocadito_1_notesA1.csv", delimiter=",")
    ref = song_phrases(np.c_[ref[:, 0], ref[:, 0] + ref[:, 2]], PHRASE_GAP_S)
    return {"phrases_vocadito_1_annotated": len(ref), "phrases_vocadito_1_from_audio": len(est),
            "phrase_start_f_0_2s_vocadito_1": round(float(mir_eval.onset.f_measure(ref[:, 0], est[:, 0], window=0.2)[0]), 4),
            "phrase_end_f_0_2s_vocadito_1": round(float(mir_eval.onset.f_measure(ref[:, 1], est[:, 1], window=0.2)[0]), 4)}


def real_voices() -> list[dict]:
    """The shared voices with a pitch track and onsets measured apart from kagura's tracker."""
    import librosa

    from kagura.nodes.audio.io import load_audio
    from kagura.nodes.audio.pitch import PitchTrack, notes_from_pitch

    out = []
    for name in ("vocadito_1", "vocadito_10", "vocadito_14"):
        y, _ = load_audio(AUDIO / f"{name}.wav", sr=24000)
        if (AUDIO / f"{name}_f0.csv").is_file():
            ref = np.loadtxt(AUDIO / f"{name}_f0.csv", delimiter=",")
            ft, fh = ref[:, 0], ref[:, 1]
            onsets = np.loadtxt(AUDIO / f"{name}_notesA1.csv", delimiter=",")[:, 0]
        else:
            y16 = librosa.resample(y, orig_sr=24000, target_sr=16000)
            f0, vf, _ = librosa.pyin(y16, fmin=65, fmax=1600, sr=16000, frame_length=1024, hop_length=160,
                                     resolution=0.2)
            ft = librosa.times_like(f0, sr=16000, hop_length=160)
            fh = np.where(vf, np.nan_to_num(f0), 0.0)
            tr = PitchTrack(times=ft, f0=np.where(np.isfinite(f0), f0, 100.0), voiced=vf, hop_s=0.01)
            onsets = notes_from_pitch(tr)[:, 0]
        out.append({"name": name, "audio": y, "f0_times": ft, "f0_hz": fh, "onsets": onsets})
    return out


def real_voice_takes() -> dict:
    """The real-voice evaluation's takes: {style: [a SingingTake per shared voice]}, song
    information from the audio alone."""
    from kagura.nodes.audio.song import song_from_audio
    from kagura.nodes.face.arkit import ARKIT_52, HEAD_CHANNELS
    from kagura.nodes.face.singing import SingingTake
    from kagura.nodes.face.voicefaces import STYLES, style_capture, voice_control

    voices = real_voices()
    songs = {v["name"]: song_from_audio(v["audio"], 24000, name=v["name"]) for v in voices}
    by_style = {}
    for st in STYLES:
        by_style[st] = []
        for v in voices:
            ctl = voice_control(v["audio"], 24000, v["f0_times"], v["f0_hz"], v["onsets"], fps=30.0)
            by_style[st].append(SingingTake(name=f"{st}_{v['name']}", audio=v["audio"], sr=24000, fps=30.0,
                                            channels=list(ARKIT_52) + list(HEAD_CHANNELS),
                                            capture=style_capture(ctl, st, name=v["name"]),
                                            song=songs[v["name"]], singer=st))
    return by_style


def learning_curves(epochs: int) -> dict:
    """Why the network does not beat the ridge: per style, the 3 x 64 stateful network on frame t's
    inputs (no NMF, phrase inputs, seed 0) trained `epochs` epochs without early stopping; its loss
    on the normalised face parameters of the training frames, the held-out end and the test part
    per epoch, against the ridge on t, t-2, t-4 (penalty chosen on the held-out end)."""
    import warnings

    import torch

    from kagura.nodes.audio.normalize import apply_minmax
    from kagura.nodes.face.evaluate import split_take
    from kagura.nodes.face.lstm import train_lstm
    from kagura.nodes.face.mouth import ridge_solve, stack_context
    from kagura.nodes.face.singing import held_out_mask, singing_inputs, train_singing

    out = {}
    for st, tks in real_voice_takes().items():
        parts = [split_take(t, 0.6) for t in tks]
        tr, te = [p[0] for p in parts], [p[1] for p in parts]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = train_singing(tr, epochs=1, hidden=4, layers=1, threads=1, nmf_k=None, skip=False)  # its normalisers
        a, tg = m["arrays"], m["config"]["targets"]
        X = lambda tks: [singing_inputs(m, t.audio, t.sr, t.song, n_frames=t.n_frames)[0] for t in tks]  # noqa: E731
        Y = lambda tks: [apply_minmax(t.capture[:, [t.channels.index(c) for c in tg]].astype(np.float64),  # noqa: E731
                                      a["out_lo"], a["out_hi"]).astype(np.float32) for t in tks]
        xtr, ytr, xte, yte = X(tr), Y(tr), X(te), Y(te)
        masks = [held_out_mask(len(x), 0.2, m["config"]["lstm"]["look_back"]) for x in xtr]

        def test_loss(net):
            return float(np.mean(np.concatenate([((net.sequence(torch.from_numpy(x)[None])[0][0].numpy() - y) ** 2).ravel()
                                                 for x, y in zip(xte, yte)])))

        _, h = train_lstm(xtr, ytr, look_back=m["config"]["lstm"]["look_back"], epochs=epochs, seed=0, threads=1,
                          held_out=masks, patience=10 ** 6, mode="stateful", monitor=test_loss)
        S = lambda xs: [stack_context(x.astype(np.float64), (0, -2, -4)) for x in xs]  # noqa: E731
        mse = lambda c, xs, ys, sel=None: float(np.mean(np.concatenate(  # noqa: E731
            [((s @ c[:-1] + c[-1] - y)[k if sel else slice(None)]) ** 2
             for s, y, k in zip(S(xs), ys, sel or [None] * len(xs))])))
        fit = lambda al, sel: ridge_solve([s[~k] for s, k in zip(S(xtr), sel)], [y[~k] for y, k in zip(ytr, sel)], al)  # noqa: E731
        alpha = min((0.01, 0.1, 1.0, 10.0, 100.0), key=lambda al: mse(fit(al, masks), xtr, ytr, masks))
        c = ridge_solve(S(xtr), ytr, alpha)
        for e in (5, 10, 20, 40, 80, 120, 160, 200):
            if e <= epochs:
                out[f"curves_{st}_epoch{e}_train_held_out_test"] = [round(h["loss"][e - 1], 5),
                                                                   round(h["val_loss"][e - 1], 5),
                                                                   round(h["monitor"][e - 1], 5)]
        out[f"curves_{st}_best_held_out"] = [round(min(h["val_loss"]), 5), int(np.argmin(h["val_loss"]) + 1)]
        out[f"curves_{st}_best_test"] = [round(min(h["monitor"]), 5), int(np.argmin(h["monitor"]) + 1)]
        out[f"curves_{st}_ridge_held_out"] = round(mse(fit(alpha, masks), xtr, ytr, masks), 5)
        out[f"curves_{st}_ridge_train_test"] = [round(mse(c, xtr, ytr), 5), round(mse(c, xte, yte), 5)]
    return out


def real_voice_figures(seeds, threads=1, train=None) -> dict:
    import warnings

    from kagura.nodes.face.evaluate import CHANNEL_GROUPS, evaluate_real_voice
    from kagura.nodes.face.singing import ShortTrainingWarning
    from kagura.nodes.face.voicefaces import STYLES

    by_style = real_voice_takes()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShortTrainingWarning)   # 32 s per style: the warning is expected
        res = evaluate_real_voice(by_style, seeds=seeds, train={"threads": threads, **(train or {})})
    o = res["overall"]
    out = {"real_voice_seeds": list(seeds), "real_voice_train_s": round(time.perf_counter() - t0, 1)}
    for label, r in o.items():
        for k, v in r.items():
            out[f"real_voice_{label.replace(' ', '_')}_mse_{k.replace('/', '_')}"] = round(v, 3)
    for st in STYLES:
        for label in ("full model", "ridge baseline", "mean pose"):
            out[f"real_voice_{st}_{label.replace(' ', '_')}_mse_all"] = round(res["rows"][label][st]["all"], 3)
    out["real_voice_full_over_ridge_mse_ratio"] = round(o["full model"]["all"] / o["ridge baseline"]["all"], 4)
    out["real_voice_seeds_averaged_over_ridge_mse_ratio"] = round(o["seeds averaged"]["all"] / o["ridge baseline"]["all"], 4)
    ratios = {g: o["full model"][g] / o["mean pose"][g] for g in CHANNEL_GROUPS}
    out["real_voice_full_over_mean_pose_mse_ratio_max"] = round(max(ratios.values()), 4)
    out["real_voice_full_over_mean_pose_worst_group"] = max(ratios, key=ratios.get)
    return out


def synthetic_figures(args) -> dict:

    t0 = time.perf_counter()
    from kagura.nodes.audio import features as F          # first-call timing includes these imports
    from kagura.nodes.audio.song import song_features
    t_import = time.perf_counter() - t0

    from kagura.nodes.face.singing import train_singing

    gen0 = time.perf_counter()
    take = _long_take(args.bars)
    song_s = len(take.audio) / take.sr
    gen_s = time.perf_counter() - gen0
    fps, n = take.fps, take.n_frames

    def features():
        v = F.voice_features(take.audio, take.sr, fps, n_frames=n)
        s = song_features(take.song, n, fps)
        return v, s

    t0 = time.perf_counter()
    features()
    first = time.perf_counter() - t0 + t_import
    warm = statistics.median(_time(features) for _ in range(5))

    from kagura.nodes.audio.song import song_from_audio
    from kagura.nodes.face.synthetic import make_accompaniment

    mix = make_accompaniment(take.song) + take.audio
    t0 = time.perf_counter()
    song_from_audio(mix, take.sr, melody=take.audio)      # librosa beat tracking: numba compiles here
    est_first = time.perf_counter() - t0
    est_warm = _time(lambda: song_from_audio(mix, take.sr, melody=take.audio))

    import librosa

    def librosa_baseline():
        m = librosa.feature.mfcc(y=take.audio, sr=take.sr, n_mfcc=13, n_fft=1024, hop_length=800, n_mels=40)
        return librosa.feature.delta(m), librosa.feature.delta(m, order=2)

    t0 = time.perf_counter()
    librosa_baseline()
    lib_first = time.perf_counter() - t0
    lib_warm = statistics.median(_time(librosa_baseline) for _ in range(5))

    t0 = time.perf_counter()
    model = train_singing([take], epochs=args.epochs, threads=args.threads, recipe="seed",  # the seed's fixed epochs
                          mode="windowed")
    train_s = time.perf_counter() - t0
    out = {
        "song_s": round(song_s, 2), "frames": n, "fps": fps, "threads": args.threads, "generate_song_s": round(gen_s, 2),
        "features_first_call_s": round(first, 3), "features_warm_s_3min": round(warm, 4),
        "librosa_mfcc_delta_first_call_s": round(lib_first, 3), "librosa_mfcc_delta_warm_s_3min": round(lib_warm, 4),
        "features_warm_speed_vs_librosa_ratio": round(lib_warm / warm, 2),
        "song_from_audio_first_call_s": round(est_first, 3), "song_from_audio_warm_s_3min": round(est_warm, 3),
        "train_epochs": args.epochs, "train_s": round(train_s, 1),
        "train_s_per_epoch": round(train_s / args.epochs, 3),
        "train_vs_seed_gtx1080ti_801s_ratio": round(801.0 / train_s, 2),
        "train_final_loss": round(model["config"]["train"]["final_loss"], 5),
    }
    # the two network modes by held-out error (early stopping on the last 20 %, at most
    # --epochs epochs), then each model's offline pass and stream
    models = {}
    for mode in ("windowed", "stateful"):
        t0 = time.perf_counter()
        models[mode] = m = train_singing([take], epochs=args.epochs, threads=args.threads, mode=mode)
        tr = m["config"]["train"]
        out.update({f"train_{mode}_held_out_s": round(time.perf_counter() - t0, 1),
                    f"train_{mode}_held_out_network_s": round(tr["seconds"], 1),
                    f"train_{mode}_held_out_epochs_run": tr["epochs_run"],
                    f"train_{mode}_held_out_s_per_epoch": round(tr["seconds"] / tr["epochs_run"], 3),
                    f"train_{mode}_held_out_best_val_mse": round(tr["best_val_loss"], 6)})
    for k in ("s", "network_s", "s_per_epoch", "best_val_mse"):
        out[f"train_stateful_over_windowed_{k}_ratio"] = round(out[f"train_stateful_held_out_{k}"]
                                                                / out[f"train_windowed_held_out_{k}"], 3)
    out["train_stateful_over_seed_recipe_s_ratio"] = round(out["train_stateful_held_out_s"] / train_s, 3)
    out.update(_inference_rows(models, take))
    return out


def _long_take(bars):
    from kagura.nodes.face.singing import SingingTake
    from kagura.nodes.face.synthetic import make_take

    st = make_take("aiko", "song_a", bars=bars)
    return SingingTake(name="aiko_long", audio=st.audio, sr=st.sr, fps=st.fps, channels=st.channels,
                       capture=st.capture, song=st.score, singer="aiko")


def inference_figures(args) -> dict:
    """The offline and stream rows alone: a model of each mode trained `args.epochs` epochs by
    held-out error on the benchmark's song, then :func:`_inference_rows`."""
    import warnings

    from kagura.nodes.face.singing import ShortTrainingWarning, train_singing

    take = _long_take(args.bars)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShortTrainingWarning)
        models = {mode: train_singing([take], epochs=args.epochs, threads=args.threads, mode=mode)
                  for mode in ("windowed", "stateful")}
    return {"song_s": round(len(take.audio) / take.sr, 2), "frames": take.n_frames, "fps": take.fps,
            "inference_models_epochs": args.epochs, **_inference_rows(models, take)}


def _inference_rows(models, take) -> dict:
    """Each mode's offline pass and stream (:func:`_run_figures`, keys suffixed by the mode), the
    unsuffixed keys the default mode's, and the stateful / windowed ratios."""
    from kagura.nodes.face.singing import LSTM_MODE

    fps = take.fps
    out = {"lstm_default_mode": LSTM_MODE}
    for mode, m in models.items():
        out.update({f"{k}_{mode}" if not k.startswith("stream_") else f"stream_{mode}_{k[7:]}": v
                    for k, v in _run_figures(m, take).items()})
    # the rows of the table: the default mode's model
    out.update({k: out[f"{k}_{LSTM_MODE}"] for k in ("infer_offline_s_3min", "infer_realtime_factor",
                                                     "infer_network_s_3min", "infer_network_realtime_factor")})
    out.update({f"stream_{k}": out[f"stream_{LSTM_MODE}_{k}"] for k in ("ms_per_frame_median", "ms_per_frame_p99",
                                                                      "network_ms_per_frame_median")})
    out.update({"stream_frame_period_ms": round(1e3 / fps, 2), "stream_latency_frames": out["stream_windowed_latency_frames"],
                "stream_latency_ms": out["stream_windowed_latency_ms"]})
    out["infer_stateful_over_windowed_s_ratio"] = round(out["infer_offline_s_3min_stateful"] /
                                                        out["infer_offline_s_3min_windowed"], 3)
    out["stream_stateful_over_windowed_median_ratio"] = round(out["stream_stateful_ms_per_frame_median"] /
                                                              out["stream_windowed_ms_per_frame_median"], 3)
    return out


def _run_figures(model, take, threads=1) -> dict:
    """Offline inference over the whole song (warm; whole and network stage alone) and the
    stream fed one frame of audio at a time (per frame; the network's share)."""
    from kagura.nodes.face.singing import StreamingSingingPredictor, lstm_activations, predict_singing, singing_inputs

    song_s, fps = len(take.audio) / take.sr, take.fps
    predict_singing(model, take.audio[: 5 * take.sr], take.sr, take.song, threads=threads)  # warm-up
    infer = statistics.median(_time(lambda: predict_singing(model, take.audio, take.sr, take.song,
                                                            threads=threads)) for _ in range(3))
    x, _ = singing_inputs(model, take.audio, take.sr, take.song)
    net = statistics.median(_time(lambda: lstm_activations(model, x, threads=threads)) for _ in range(3))

    stream = StreamingSingingPredictor(model, take.song, threads=1)
    net_times = []
    # the network's share: a stateful model's cell step (its frame path calls the cell's
    # advance), a windowed model's per-block network pass
    cell = stream._frames.cell if stream._frames is not None else None
    run = cell.advance if cell is not None else stream._net

    def timed(*win):
        t0 = time.perf_counter()
        y = run(*win)
        net_times.append((time.perf_counter() - t0) / max(len(win[0]) if win else 1, 1))
        return y

    if cell is not None:
        cell.advance = timed
    else:
        stream._net = timed
    hop = int(round(take.sr / fps))
    per_frame = []
    for i in range(0, min(len(take.audio), 60 * take.sr), hop):
        t0 = time.perf_counter()
        _, frames = stream.push(take.audio[i:i + hop])
        dt = time.perf_counter() - t0
        if len(frames):
            per_frame.append(dt / len(frames))
    per_frame = np.array(per_frame[int(fps):])  # the first second warms torch up
    return {"infer_offline_s_3min": round(infer, 3), "infer_realtime_factor": round(song_s / infer, 1),
            "infer_network_s_3min": round(net, 4), "infer_network_realtime_factor": round(song_s / net, 1),
            "stream_ms_per_frame_median": round(1e3 * float(np.median(per_frame)), 3),
            "stream_ms_per_frame_p99": round(1e3 * float(np.percentile(per_frame, 99)), 3),
            "stream_network_ms_per_frame_median": round(1e3 * float(np.median(net_times[int(fps):])), 4),
            "stream_latency_frames": stream.latency_frames, "stream_latency_ms": round(1e3 * stream.latency_s, 1)}


def _time(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
