"""The singer's microphone at the page: audio-in to face-frame-out latency through the live graph.

A page sends a voice up the view server's WebSocket in real time, in 128-sample blocks at
24 kHz (5.3 ms, one render quantum: what mic.js sends; ``--block``), each stamped with the
page's clock when its last sample was "captured"; the live graph (view.microphone ->
face.live_predict -> view.dance, 60 Hz) sends the face back; the page takes, per face frame,
its arrival time minus the capture time of that frame's audio (the server maps a frame's time
to the page stamp). Reported: p50, p99 and max, beside the model's own look-ahead (the floor: a
frame needs its future audio; the causal model of the live graphs by default,
``--look-ahead-s -1`` for the seed's) and, as the baseline in the same run, the round trip of a
bare websockets echo server on this machine. ``--compare`` runs the previous path first in the
same run: the predictor at the loop's frames (``at_once: false``) and 256-sample blocks.

The page is a Python client by default (no browser's audio path), in this process, so its
clock is the server's and the latency splits (the breakdown, per face frame): the window (the
model's look-ahead: the frame's last needed sample), the block (until the block holding that
sample is complete and sent), up (the WebSocket to the server), wait (until the predictor takes
those samples), predict (the predictor's pass that makes the frame), publish (to the server's
newest face) and down (to the page). --browser measures in headless Chromium with the fake
microphone instead (tests/view/test_mic.py's show; the total only).

    .venv/bin/python tests/benchmarks/bench_mic.py [--seconds 10] [--compare] [--block 128] [--browser [--png docs/img/live_face.png]] [--json out.json]
"""
from __future__ import annotations

import argparse
import asyncio
import bisect
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
BLOCK = 128
SR = 24000
PARTS = ("window", "block", "up", "wait", "predict", "publish", "down")


def pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


def echo_baseline(seconds: float, block: int = BLOCK) -> np.ndarray:
    """Round trips (ms) of a microphone-sized message to a bare websockets echo server."""
    from websockets.asyncio.server import serve
    from websockets.sync.client import connect

    ready, stop, box = threading.Event(), None, {}

    async def main():
        nonlocal stop
        stop = asyncio.Event()

        async def echo(ws):
            async for m in ws:
                await ws.send(m)

        async with serve(echo, "127.0.0.1", 0) as server:
            box["port"] = server.sockets[0].getsockname()[1]
            box["loop"] = asyncio.get_running_loop()
            ready.set()
            await stop.wait()

    th = threading.Thread(target=lambda: asyncio.run(main()))
    th.start()
    ready.wait()
    rtt = []
    msg = bytes(12 + 2 * block)
    with connect(f"ws://127.0.0.1:{box['port']}") as ws:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            ws.send(msg)
            ws.recv()
            rtt.append((time.perf_counter() - t0) * 1000)
            time.sleep(block / SR)
    box["loop"].call_soon_threadsafe(stop.set)
    th.join()
    return np.array(rtt)


class Probes:
    """perf_counter stamps (ms) at the server's steps, for the breakdown: each microphone
    message as the server takes it (its page stamp, then when), each predictor pass (start,
    end) by the frames it made, each face taken as the newest (by frame index). Wraps the
    classes' methods in this process for the run (the code that runs is the real one)."""

    def __init__(self):
        from kagura.nodes.face.live import LiveFacePredictor
        from kagura.nodes.view.mic import HEADER, MicInput
        from kagura.nodes.view.server import ViewServer

        self.rx, self.feed, self.pub = [], {}, {}
        self.saved = [(MicInput, "_receive"), (LiveFacePredictor, "_feed"), (ViewServer, "publish_face")]
        self.saved = [(c, n, getattr(c, n)) for c, n in self.saved]
        (_, _, receive), (_, _, feed), (_, _, publish) = self.saved
        now = lambda: time.perf_counter() * 1000  # noqa: E731
        probes = self

        def _receive(mic, client, msg):
            t = now()
            if isinstance(msg, (bytes, bytearray)) and len(msg) > HEADER.size:
                probes.rx.append((HEADER.unpack_from(msg)[1], t))
            return receive(mic, client, msg)

        def _feed(pred, block, t):
            t0 = now()
            out = feed(pred, block, t)
            t1 = now()
            for f in out:
                probes.feed[f["index"]] = (t0, t1)
            return out

        def publish_face(server, face):
            t = now()
            took = publish(server, face)
            if took and face.get("i") is not None:
                probes.pub.setdefault(face["i"], t)
            return took

        MicInput._receive, LiveFacePredictor._feed, ViewServer.publish_face = _receive, _feed, publish_face

    def remove(self):
        for cls, name, fn in self.saved:
            setattr(cls, name, fn)

    def breakdown(self, faces, lookahead_ms: float) -> dict:
        """{part: ms per face frame} (PARTS, then "total"), for the frames every probe saw."""
        rx = sorted(self.rx)
        stamps = [r[0] for r in rx]
        out = {k: [] for k in (*PARTS, "total")}
        for i, cap, arrived in faces:
            need = cap + lookahead_ms
            j = bisect.bisect_left(stamps, need - 1e-6)   # the block holding the frame's last sample
            if j == len(rx) or i not in self.feed or i not in self.pub:
                continue
            sent, got = rx[j]
            f0, f1 = self.feed[i]
            pub = self.pub[i]
            for k, v in zip(out, (lookahead_ms, sent - need, got - sent, f0 - got, f1 - f0, pub - f1,
                                  arrived - pub, arrived - cap)):
                out[k].append(v)
        return {k: np.array(v) for k, v in out.items()}


def python_show(tmp: Path, y, model, song, seconds: float, *, block: int, at_once: bool, lookahead_ms: float) -> dict:
    """One real-time show with the Python page: latencies, breakdown, the live result."""
    from tests.live.probe import free_port
    from tests.view import livenodes
    from tests.view.test_mic import python_page, start_show, wait_listening

    tmp.mkdir(parents=True, exist_ok=True)
    port = free_port()
    probes = Probes()
    try:
        show, box = start_show(tmp, port, model, song, tmp / "cache", at_once=at_once)
        wait_listening(port, 120)
        got = python_page(port, y, seconds, block)
        livenodes.STOP.set()
        show.join()
    finally:
        probes.remove()
    return {"lat": got["lat"], "parts": probes.breakdown(got["faces"], lookahead_ms), "r": box["r"],
            "block": block, "at_once": at_once}


def print_show(name: str, run: dict) -> None:
    lat, parts, r = run["lat"], run["parts"], run["r"]
    print(f"{name}: {len(lat)} face frames, {run['block']}-sample blocks, predictor "
          f"{'at once' if run['at_once'] else 'at the loop frames'}; live loop {r.frames} frames, "
          f"{r.dropped_frames} dropped, {r.stop_reason}")
    print(f"  {'(ms)':34s}{'p50':>9s}{'p99':>9s}{'max':>9s}")
    print(f"  {'audio-in to face-out':34s}{pct(lat, 50):9.1f}{pct(lat, 99):9.1f}{_max(lat):9.1f}")
    print(f"  breakdown over {len(parts['total'])} frames (the parts' p99s do not add up to the total's):")
    for k in (*PARTS, "total"):
        v = parts[k]
        print(f"    {k:32s}{pct(v, 50):9.2f}{pct(v, 99):9.2f}{_max(v):9.2f}")


def _max(x) -> float:
    return float(np.max(x)) if len(x) else float("nan")


def show_keys(key: str, run: dict, lookahead_ms: float) -> dict:
    lat = run["lat"]
    out = {f"{key}_latency_p50_ms": round(pct(lat, 50), 2), f"{key}_latency_p99_ms": round(pct(lat, 99), 2),
           f"{key}_latency_max_ms": round(_max(lat), 2), f"{key}_frames": int(len(lat)),
           f"{key}_latency_p50_over_lookahead": round(pct(lat, 50) / lookahead_ms, 3),
           f"{key}_block_samples": run["block"]}
    for k, v in run.get("parts", {}).items():
        out[f"{key}_{k}_p50_ms"] = round(pct(v, 50), 3)
        out[f"{key}_{k}_p99_ms"] = round(pct(v, 99), 3)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of singing")
    ap.add_argument("--block", type=int, default=BLOCK, help="samples per page message (mic.js: 128)")
    ap.add_argument("--compare", action="store_true",
                    help="first the previous path in the same run: the predictor at the loop's frames, 256-sample blocks")
    ap.add_argument("--browser", action="store_true", help="headless Chromium with the fake microphone as the page")
    ap.add_argument("--audience", action="store_true",
                    help="with --browser: an audience page beside the performer's, in the same Chromium")
    ap.add_argument("--png", default=None, help="with --browser: a screenshot of the performer page, microphone on")
    ap.add_argument("--look-ahead-s", type=float, default=0.0,
                    help="the model's look-ahead (0: causal, what the live graphs use; -1: the seed's centred deltas)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    from kagura.nodes.audio.io import load_audio
    from kagura.nodes.face.singing import StreamingSingingPredictor, train_singing
    from kagura.nodes.face.synthetic import demo_takes
    from tests.view.conftest import launch
    from tests.view.test_mic import VOCADITO, run_show

    takes = {t.meta["song"]: t for t in demo_takes(singers=["aiko"], tempo_test=False)}
    # latency does not depend on the weights: a short training of the live graphs' model kind
    look = None if a.look_ahead_s < 0 else a.look_ahead_s
    model = train_singing([takes["song_a"]], epochs=2, hidden=16, layers=2, threads=1, look_ahead_s=look)
    import soxr

    if VOCADITO.is_file():
        y, _ = load_audio(VOCADITO, SR)
        voice = "vocadito_1"
    else:
        tk = takes["song_b"]
        y, voice = soxr.resample(tk.audio.astype(np.float32), tk.sr, SR), "demo take aiko song_b"
    y = np.asarray(y[:int(8 * SR)], dtype=np.float32)
    song = takes["song_b"].song  # the song only feeds the model's song inputs: latency does not depend on it
    lookahead_ms = StreamingSingingPredictor(model, song).latency_s * 1000
    tmp = Path(tempfile.mkdtemp(prefix="kagura_mic_"))
    load0 = os.getloadavg()[0]

    rtt = echo_baseline(3.0, a.block)
    out = {"mic_model_lookahead_ms": round(lookahead_ms, 2), "mic_model_causal": look == 0.0,
           "ws_echo_rtt_p50_ms": round(pct(rtt, 50), 3), "ws_echo_rtt_p99_ms": round(pct(rtt, 99), 3),
           "ws_echo_rtt_max_ms": round(_max(rtt), 3)}
    print(f"audio-in to face-out, voice {voice}, load {load0:.1f}; model look-ahead (the floor) {lookahead_ms:.1f} ms; "
          f"bare websockets echo RTT p50 / p99 / max {pct(rtt, 50):.2f} / {pct(rtt, 99):.2f} / {_max(rtt):.2f} ms")
    if a.browser:
        import soundfile as sf
        from playwright.sync_api import sync_playwright

        y48 = soxr.resample(y, SR, 48000)
        sf.write(tmp / "voice48k.wav", y48, 48000, subtype="PCM_16")
        with sync_playwright() as p:
            factory = lambda args: launch(p, args)  # noqa: E731
            r, _, page, _ = run_show(factory, (tmp / "voice48k.wav", y, song, voice), model, tmp, tmp / "cache",
                                     sing_s=a.seconds, after_s=0.5, png=a.png,
                                     audience=a.audience)
        lat = np.array(page["lat"])
        blocks = page["mic_on"]
        run = {"lat": lat, "r": r, "block": blocks["samples"] // max(blocks["blocks"], 1), "at_once": True}
        print(f"Chromium page (fake microphone): {len(lat)} face frames, {run['block']}-sample blocks; live loop "
              f"{r.frames} frames, {r.dropped_frames} dropped")
        print(f"  audio-in to face-out (ms) p50 / p99 / max {pct(lat, 50):.1f} / {pct(lat, 99):.1f} / {_max(lat):.1f}")
        out.update(show_keys("mic_browser", run, lookahead_ms))
    else:
        if a.compare:
            old = python_show(tmp / "tick", y, model, song, a.seconds, block=256, at_once=False, lookahead_ms=lookahead_ms)
            print_show("previous path", old)
            out.update(show_keys("mic_tick", old, lookahead_ms))
        run = python_show(tmp / "now", y, model, song, a.seconds, block=a.block, at_once=True, lookahead_ms=lookahead_ms)
        print_show("Python page (no browser audio path)", run)
        out.update(show_keys("mic", run, lookahead_ms))
        r = run["r"]
        if a.compare:
            out["mic_latency_p99_over_tick"] = round(out["mic_latency_p99_ms"] / out["mic_tick_latency_p99_ms"], 3)
    out.update({"live_frames": r.frames, "live_dropped_frames": r.dropped_frames,
                "load_avg_1min_start": round(load0, 2), "load_avg_1min_end": round(os.getloadavg()[0], 2)})
    print(f"load {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
