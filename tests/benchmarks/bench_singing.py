"""Benchmark of the singing face (seed ch. 4) on a 3-minute synthetic song at 30 fps.

Measures, in one run on this machine:
- voice + song feature extraction of the 3-minute song: first call in a fresh process
  (imports, filter banks) and warm (median of 5); librosa.feature.mfcc + delta on the
  same song as the baseline, given as a ratio; song information estimated from the audio
  (beat tracking, YIN), first call (numba JIT) and warm;
- training with the seed's hyper-parameters (3 x 64 LSTM, look-back 20, batch 200,
  200 epochs, Adam) on that song; the seed took 13 min 21 s on a GTX 1080 Ti;
- offline inference over the whole song (warm), as a real-time factor;
- the streaming predictor fed one frame of audio at a time: time per frame (median, 99th
  percentile) against the frame period, and its latency in frames.

Usage: python tests/benchmarks/bench_singing.py [--epochs N] [--threads N] [--json PATH]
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
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    ap.add_argument("--bars", type=int, default=68, help="song length in bars (68 bars at 92 BPM = 3 min)")
    ap.add_argument("--json", help="write the figures as one flat JSON object")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    from kagura.nodes.audio import features as F          # first-call timing includes these imports
    from kagura.nodes.audio.song import song_features
    t_import = time.perf_counter() - t0

    from kagura.nodes.face.singing import (SingingTake, StreamingSingingPredictor, predict_singing,
                                           train_singing)
    from kagura.nodes.face.synthetic import make_take

    gen0 = time.perf_counter()
    st = make_take("aiko", "song_a", bars=args.bars)
    take = SingingTake(name="aiko_long", audio=st.audio, sr=st.sr, fps=st.fps, channels=st.channels,
                       capture=st.capture, song=st.score, singer="aiko")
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
    model = train_singing([take], epochs=args.epochs, threads=args.threads)
    train_s = time.perf_counter() - t0

    predict_singing(model, take.audio[: 5 * take.sr], take.sr, take.song, threads=args.threads)  # warm-up
    infer = statistics.median(_time(lambda: predict_singing(model, take.audio, take.sr, take.song,
                                                            threads=args.threads)) for _ in range(3))

    stream = StreamingSingingPredictor(model, take.song, threads=1)
    hop = int(round(take.sr / fps))
    per_frame = []
    emitted = 0
    for i in range(0, min(len(take.audio), 60 * take.sr), hop):
        t0 = time.perf_counter()
        _, frames = stream.push(take.audio[i:i + hop])
        dt = time.perf_counter() - t0
        if len(frames):
            per_frame.append(dt / len(frames))
            emitted += len(frames)
    per_frame = np.array(per_frame[fps.__int__():])  # the first second warms torch up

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
        "infer_offline_s_3min": round(infer, 3), "infer_realtime_factor": round(song_s / infer, 1),
        "stream_ms_per_frame_median": round(1e3 * float(np.median(per_frame)), 3),
        "stream_ms_per_frame_p99": round(1e3 * float(np.percentile(per_frame, 99)), 3),
        "stream_frame_period_ms": round(1e3 / fps, 2),
        "stream_latency_frames": stream.latency_frames, "stream_latency_ms": round(1e3 * stream.latency_s, 1),
    }
    width = max(map(len, out))
    print(f"singing face benchmark ({song_s:.0f} s song, {n} frames at {fps:g} fps)")
    for k, v in out.items():
        print(f"  {k.ljust(width)}  {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return out


def _time(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
