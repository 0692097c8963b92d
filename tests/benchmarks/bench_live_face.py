"""The live singing face: the causal model against the look-ahead one, error and latency (issue 16).

Two models trained the same way (:func:`kagura.nodes.face.singing.train_singing` defaults but
for ``look_ahead_s``): the seed's, whose voice deltas look 4 frames ahead, and the causal one
(``look_ahead_s=0``: deltas over the frame and the 8 before it). In one run:

- held-out error (MSE, weights in %, angles in degrees; :func:`kagura.nodes.face.evaluate.face_mse`)
  on the demo singers (each singer trained on song_a, with every singer's song_a for the mouth
  model as graphs/singing_train.yaml does, tested on song_b) and, with ../shared, on the
  real-voice evaluation of bench_singing.py (:func:`kagura.nodes.face.evaluate.evaluate_real_voice`:
  vocadito 1, 10, 14 in three face styles, first 60 % trained, song information from the audio);
- the algorithmic latency of each (:attr:`StreamingSingingPredictor.latency_s`);
- audio-in to face-frame-out: a demo voice fed at real time in blocks of 256, 512 and 1024
  samples at 24 kHz (the model's rate, at which audio.live_input and the performer page open
  the device) to :class:`kagura.nodes.face.live.LiveFacePredictor`, the live node's class. Block
  ``k`` arrives at ``t0 + (k + 1) B / sr`` (the moment its last sample was recorded); a frame's
  audio arrived with the block holding the sample at the frame's instant; its latency is the
  wall time at which the frame came out minus that arrival: the algorithmic look-ahead, the
  wait for the block that completes it, and compute. ``from_sound`` adds the block's own
  buffering (frame instant to block arrival).

The look-ahead model is the baseline: its figures are measured in the same run.

Usage: python tests/benchmarks/bench_live_face.py [--seeds 0 1 2] [--real-voice-seeds 0 1 2] [--singers aiko bao chiara]
       [--epochs 200] [--seconds 15] [--blocks 256 512 1024] [--no-real-voice] [--json PATH]
       python tests/benchmarks/bench_live_face.py --latency-only --epochs 2 [--seconds 15] [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

#: the two variants: train_singing's look_ahead_s
VARIANTS = {"lookahead": None, "causal": 0.0}


def _train(takes, *, look_ahead_s, **kw):
    from kagura.nodes.face.singing import ShortTrainingWarning, train_singing

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShortTrainingWarning)  # 51 s demo songs, 32 s real voices: expected
        return train_singing(takes, look_ahead_s=look_ahead_s, **kw)


def demo_figures(singers, seeds, epochs, threads) -> tuple[dict, dict]:
    """Held-out error on the demo singers; also the first singer's seed-0 models (for latency)."""
    from kagura.nodes.face.evaluate import face_mse
    from kagura.nodes.face.singing import predict_singing
    from kagura.nodes.face.synthetic import demo_takes

    takes = {(t.singer, t.meta["song"]): t for t in demo_takes(tempo_test=False)}
    mouth = [t for (s, g), t in takes.items() if g == "song_a"]
    errs = {v: [] for v in VARIANTS}
    models = {}
    for singer in singers:
        test = takes[(singer, "song_b")]
        for sd in seeds:
            for v, la in VARIANTS.items():
                m = _train([takes[(singer, "song_a")]], mouth_takes=mouth, seed=sd, epochs=epochs,
                           threads=threads, look_ahead_s=la)
                e = face_mse(*predict_singing(m, test.audio, test.sr, test.song, n_frames=test.n_frames,
                                              threads=threads), test, m["config"]["targets"])
                errs[v].append(e["all"])
                models.setdefault(v, m)
    out = {f"demo_{v}_heldout_mse": round(float(np.mean(e)), 3) for v, e in errs.items()}
    out["demo_heldout_mse_runs"] = len(errs["causal"])
    out["causal_over_lookahead_heldout_mse_ratio"] = round(out["demo_causal_heldout_mse"]
                                                           / out["demo_lookahead_heldout_mse"], 4)
    return out, models


def real_voice_figures(seeds, threads) -> dict:
    """The real-voice evaluation (bench_singing.py's takes) of both variants."""
    import bench_singing

    from kagura.nodes.face.evaluate import evaluate_real_voice

    by_style = bench_singing.real_voice_takes()
    out = {}
    for v, la in VARIANTS.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # short takes: expected, as in bench_singing
            res = evaluate_real_voice(by_style, seeds=seeds, train={"threads": threads, "look_ahead_s": la})
        for row in ("full model", "ridge baseline"):
            out[f"real_voice_{v}_{row.replace(' ', '_')}_mse"] = round(res["overall"][row]["all"], 3)
        out["real_voice_mean_pose_mse"] = round(res["overall"]["mean pose"]["all"], 3)
    out["real_voice_causal_over_lookahead_mse_ratio"] = round(out["real_voice_causal_full_model_mse"]
                                                              / out["real_voice_lookahead_full_model_mse"], 4)
    return out


def feed_real_time(model, take, *, block: int, seconds: float) -> dict:
    """Feed `take`'s voice at real time in blocks of `block` samples; per-frame latencies (ms)."""
    from kagura.nodes.face.live import LiveFacePredictor

    sr = take.sr
    y = take.audio[:int(seconds * sr)]
    # torch's first passes and the filter banks, before the clock starts (as the live node's warm_up)
    LiveFacePredictor(model, take.song, threads=1).push({"samples": y[:sr], "sr": sr, "index": 0, "t0": 0.0}, 0.0)
    live = LiveFacePredictor(model, take.song, threads=1)
    fps = live.fps
    arrive = {}          # block index -> wall time it was pushed
    out_at, out_idx, compute = [], [], []
    t0 = time.perf_counter()
    n_blocks = int(np.ceil(len(y) / block))
    for k in range(n_blocks):
        due = t0 + (k + 1) * block / sr
        wait = due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        arrive[k] = time.perf_counter()
        b = {"samples": y[k * block:(k + 1) * block], "sr": sr, "index": k, "t0": k * block / sr}
        c0 = time.perf_counter()
        frame = live.push(b, arrive[k] - t0)
        done = time.perf_counter()
        compute.append(done - c0)
        for f in frame["frames"]:
            out_at.append(done)
            out_idx.append(f["index"])
    idx = np.asarray(out_idx)
    sample = np.round(idx * sr / fps).astype(np.int64)         # the frame's instant
    blk = sample // block                                       # the block that brought it
    arrived = np.array([arrive[int(b)] for b in blk])
    lat = (np.asarray(out_at) - arrived) * 1e3
    from_sound = (np.asarray(out_at) - (t0 + sample / sr)) * 1e3
    return {"frames": len(idx), "latency_ms": lat, "from_sound_ms": from_sound,
            "compute_ms": np.asarray(compute) * 1e3, "algorithmic_ms": 1e3 * live.latency_s,
            "block_ms": 1e3 * block / sr, "late_blocks": int(np.sum(np.diff(list(arrive.values()))
                                                                    > 2 * block / sr))}


def latency_figures(models, take, *, blocks, seconds) -> tuple[dict, list]:
    out, rows = {}, []
    for v, m in models.items():
        for b in blocks:
            r = feed_real_time(m, take, block=b, seconds=seconds)
            lat, snd = r["latency_ms"], r["from_sound_ms"]
            row = {"model": v, "block": b, "block_ms": r["block_ms"], "algorithmic_ms": r["algorithmic_ms"],
                   "p50": np.median(lat), "p99": np.percentile(lat, 99), "max": lat.max(),
                   "sound_p99": np.percentile(snd, 99), "compute_p99": np.percentile(r["compute_ms"], 99),
                   "frames": r["frames"]}
            rows.append(row)
            key = f"{v}_block{b}"
            out.update({f"{key}_audio_to_face_latency_p50_ms": round(row["p50"], 2),
                        f"{key}_audio_to_face_latency_p99_ms": round(row["p99"], 2),
                        f"{key}_audio_to_face_latency_max_ms": round(row["max"], 2),
                        f"{key}_sound_to_face_latency_p99_ms": round(row["sound_p99"], 2),
                        f"{key}_push_compute_p99_ms": round(row["compute_p99"], 3)})
        out[f"{v}_algorithmic_latency_ms"] = round(1e3 * _latency_s(m), 2)
    return out, rows


def _latency_s(model) -> float:
    from kagura.nodes.face.singing import StreamingSingingPredictor

    return StreamingSingingPredictor(model, None).latency_s


def _print_errors(out, args):
    print(f"held-out MSE (weights %, angles deg), demo seeds {args.seeds} x {args.singers}, real-voice seeds "
          f"{out.get('real_voice_seeds')}, max {args.epochs} epochs")
    print(f"  {'model':<10} {'look-ahead':>11} {'demo singers':>13} {'real voices':>12} {'real ridge':>11}")
    for v in VARIANTS:
        print(f"  {v:<10} {out[f'{v}_algorithmic_latency_ms']:>8.1f} ms {out[f'demo_{v}_heldout_mse']:>13.3f} "
              f"{out.get(f'real_voice_{v}_full_model_mse', float('nan')):>12.3f} "
              f"{out.get(f'real_voice_{v}_ridge_baseline_mse', float('nan')):>11.3f}")
    print(f"  causal / look-ahead: demo {out['causal_over_lookahead_heldout_mse_ratio']}, real voices "
          f"{out.get('real_voice_causal_over_lookahead_mse_ratio', 'n/a')}; mean pose (real) "
          f"{out.get('real_voice_mean_pose_mse', 'n/a')}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    ap.add_argument("--real-voice-seeds", type=int, nargs="+", help="training seeds of the real-voice rows "
                    "(default: --seeds)")
    ap.add_argument("--singers", nargs="+", default=["aiko", "bao", "chiara"], help="demo singers")
    ap.add_argument("--epochs", type=int, default=200, help="most training epochs (held-out early stopping)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads for training")
    ap.add_argument("--seconds", type=float, default=15.0, help="seconds of voice fed at real time per run")
    ap.add_argument("--blocks", type=int, nargs="+", default=[256, 512, 1024], help="block sizes (samples, 24 kHz)")
    ap.add_argument("--headline-block", type=int, default=512, help="block of the headline latency keys")
    ap.add_argument("--no-real-voice", action="store_true", help="skip the real-voice evaluation")
    ap.add_argument("--latency-only", action="store_true",
                    help="only the latency table, with models of --epochs epochs (the network's size, not its "
                         "training, sets the cost)")
    ap.add_argument("--json", help="write the figures as one flat JSON object")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    out = {"load_average_1min_start": round(os.getloadavg()[0], 2), "seeds": list(args.seeds),
           "singers": list(args.singers), "epochs": args.epochs}
    if args.latency_only:
        args.seeds, args.singers, args.no_real_voice = args.seeds[:1], args.singers[:1], True
    demo, models = demo_figures(args.singers, args.seeds, args.epochs, args.threads)
    if not args.latency_only:
        out.update(demo)
    import bench_singing

    if not args.no_real_voice and bench_singing.AUDIO.is_dir():
        out["real_voice_seeds"] = list(args.real_voice_seeds or args.seeds)
        out.update(real_voice_figures(out["real_voice_seeds"], args.threads))
    from kagura.nodes.face.synthetic import demo_takes

    take = next(t for t in demo_takes(singers=[args.singers[0]], songs=["song_b"], tempo_test=False))
    lat, rows = latency_figures(models, take, blocks=args.blocks, seconds=args.seconds)
    out.update(lat)
    hb = args.headline_block if args.headline_block in args.blocks else args.blocks[0]
    for v in VARIANTS:
        for q in ("p50", "p99", "max"):
            out[f"{v}_audio_to_face_latency_{q}_ms"] = out[f"{v}_block{hb}_audio_to_face_latency_{q}_ms"]
    out["headline_block_samples_24khz"] = hb
    out["causal_over_lookahead_latency_p99_ratio"] = round(out["causal_audio_to_face_latency_p99_ms"]
                                                           / out["lookahead_audio_to_face_latency_p99_ms"], 4)
    out["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    out["bench_s"] = round(time.perf_counter() - t_start, 1)

    if not args.latency_only:
        _print_errors(out, args)
    print(f"audio-in to face-frame-out (ms), {args.seconds:g} s of {take.name} at real time")
    print(f"  {'model':<10} {'block':>11} {'algorithmic':>11} {'p50':>7} {'p99':>7} {'max':>7} "
          f"{'sound p99':>9} {'push p99':>8}")
    for r in rows:
        print(f"  {r['model']:<10} {r['block']:>5} {r['block_ms']:>4.1f}ms {r['algorithmic_ms']:>11.1f} "
              f"{r['p50']:>7.1f} {r['p99']:>7.1f} {r['max']:>7.1f} {r['sound_p99']:>9.1f} {r['compute_p99']:>8.2f}")
    print(f"load average {out['load_average_1min_start']} -> {out['load_average_1min_end']}, {out['bench_s']} s")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
