"""The singer's microphone at the page: audio-in to face-frame-out latency through the live graph.

A page sends a voice up the view server's WebSocket in real time, in 256-sample blocks at
24 kHz (10.7 ms, what mic.js sends), each stamped with the page's clock when its last sample
was "captured"; the live graph (view.microphone -> face.live_predict -> view.dance, 60 Hz)
sends the face back; the page takes, per face frame, its arrival time minus the capture
time of that frame's audio (the server maps a frame's time to the page stamp). Reported: p50,
p99 and max, beside the model's own look-ahead (the floor: a frame needs its future audio;
the causal model of the live graphs by default, ``--look-ahead-s -1`` for the seed's)
and, as the baseline in the same run, the round trip of a bare websockets echo server on
this machine. The page is a Python client by default (no browser's audio path); --browser
measures in headless Chromium with the fake microphone instead (tests/view/test_mic.py's show).

    .venv/bin/python tests/benchmarks/bench_mic.py [--seconds 10] [--browser [--png docs/img/live_face.png]] [--json out.json]
"""
from __future__ import annotations

import argparse
import asyncio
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
BLOCK = 256
SR = 24000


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


def python_page(port: int, y: np.ndarray, seconds: float) -> dict:
    """Send `y` (looped) in real time as the page does; collect each face frame's latency."""
    from websockets.sync.client import connect

    from kagura.nodes.view.mic import encode_block

    lat, seen, done = [], set(), threading.Event()
    with connect(f"ws://127.0.0.1:{port}/ws", open_timeout=30) as ws:
        def receive():
            while not done.is_set():
                try:
                    m = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                except Exception:  # noqa: BLE001 - the show ended
                    return
                f = (m.get("frame") or {}).get("face")
                now = time.perf_counter() * 1000
                if f and f.get("cap") is not None and f["i"] not in seen:
                    seen.add(f["i"])
                    lat.append(now - f["cap"])

        rx = threading.Thread(target=receive)
        rx.start()
        ws.send(json.dumps({"mic": "on", "sr": SR}))
        start, k = time.perf_counter(), 0
        while time.perf_counter() - start < seconds:
            # the block's last sample is "captured" at start + (k + 1) * BLOCK / SR
            due = start + (k + 1) * BLOCK / SR
            time.sleep(max(0.0, due - time.perf_counter()))
            i0 = (k * BLOCK) % (len(y) - BLOCK)
            ws.send(encode_block(k, due * 1000, y[i0:i0 + BLOCK]))
            k += 1
        ws.send(json.dumps({"mic": "off"}))
        time.sleep(0.5)
        done.set()
        rx.join()
    return {"lat": np.array(lat), "blocks": k}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of singing")
    ap.add_argument("--browser", action="store_true", help="headless Chromium with the fake microphone as the page")
    ap.add_argument("--png", default=None, help="with --browser: a screenshot of the performer page, microphone on")
    ap.add_argument("--look-ahead-s", type=float, default=0.0,
                    help="the model's look-ahead (0: causal, what the live graphs use; -1: the seed's centred deltas)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    from kagura.nodes.audio.io import load_audio
    from kagura.nodes.face.singing import StreamingSingingPredictor, train_singing
    from kagura.nodes.face.synthetic import demo_takes
    from tests.live.probe import free_port
    from tests.view import livenodes
    from tests.view.conftest import launch
    from tests.view.test_mic import VOCADITO, run_show, start_show, wait_listening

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

    rtt = echo_baseline(3.0)
    out = {"mic_model_lookahead_ms": round(lookahead_ms, 2), "mic_model_causal": look == 0.0,
           "ws_echo_rtt_p50_ms": round(pct(rtt, 50), 3), "ws_echo_rtt_p99_ms": round(pct(rtt, 99), 3)}
    if a.browser:
        import soundfile as sf
        from playwright.sync_api import sync_playwright

        y48 = soxr.resample(y, SR, 48000)
        sf.write(tmp / "voice48k.wav", y48, 48000, subtype="PCM_16")
        with sync_playwright() as p:
            factory = lambda args: launch(p, args)  # noqa: E731
            r, _, page, _ = run_show(factory, (tmp / "voice48k.wav", y, song, voice), model, tmp, tmp / "cache",
                                     sing_s=a.seconds, after_s=0.5, png=a.png)
        lat = np.array(page["lat"])
        where = "Chromium page (fake microphone)"
        key = "mic_browser"
    else:
        port = free_port()
        show, box = start_show(tmp, port, model, song, tmp / "cache")
        wait_listening(port, 120)
        got = python_page(port, y, a.seconds)
        livenodes.STOP.set()
        show.join()
        r = box["r"]
        lat = got["lat"]
        where = "Python page (no browser audio path)"
        key = "mic"
    out.update({f"{key}_latency_p50_ms": round(pct(lat, 50), 2), f"{key}_latency_p99_ms": round(pct(lat, 99), 2),
                f"{key}_latency_max_ms": round(float(lat.max()) if len(lat) else float("nan"), 2),
                f"{key}_frames": int(len(lat)),
                f"{key}_latency_p50_over_lookahead": round(pct(lat, 50) / lookahead_ms, 3),
                "live_frames": r.frames, "live_dropped_frames": r.dropped_frames,
                "load_avg_1min_start": round(load0, 2), "load_avg_1min_end": round(os.getloadavg()[0], 2)})
    print(f"audio-in to face-out, {where}, voice {voice}, {len(lat)} face frames, load {load0:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"{'':34s}{'p50':>9s}{'p99':>9s}{'max':>9s}")
    print(f"{'latency (ms)':34s}{pct(lat, 50):9.1f}{pct(lat, 99):9.1f}{(lat.max() if len(lat) else float('nan')):9.1f}")
    print(f"{'model look-ahead (ms, the floor)':34s}{lookahead_ms:9.1f}")
    print(f"{'bare websockets echo RTT (ms)':34s}{pct(rtt, 50):9.2f}{pct(rtt, 99):9.2f}{rtt.max():9.2f}")
    print(f"live loop: {r.frames} frames, {r.dropped_frames} dropped, {r.stop_reason}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
