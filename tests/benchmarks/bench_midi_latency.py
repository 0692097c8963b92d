"""MIDI latency: a controller message over a 127.0.0.1 socket until the mixer frame that applied it.

Runs graphs/dance_live.yaml in real time with `--set midi=socket:127.0.0.1:PORT`; a bridge
thread connects as a controller would and moves the crossfader N times about 20 times a second
(at random phases of the frame). A probe node at the end of the chain notes when each value was applied.
Baseline, in the same run: the bare transport, the same messages sent to a SocketSource
polled in a tight loop (no live loop, no mixer). At 60 fps the loop's floor is the wait for the
next frame, 0-16.7 ms.

    .venv/bin/python tests/benchmarks/bench_midi_latency.py [--messages 100] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def _connect(port: int, tries: int = 600):
    import mido

    for _ in range(tries):
        try:
            return mido.sockets.connect("127.0.0.1", port)
        except OSError:
            time.sleep(0.02)
    raise RuntimeError(f"nothing listens on 127.0.0.1:{port}")


def _stats(ms: np.ndarray, prefix: str) -> dict:
    return {f"{prefix}_ms_median": float(np.median(ms)), f"{prefix}_ms_p99": float(np.percentile(ms, 99)),
            f"{prefix}_ms_max": float(ms.max()), f"{prefix}_messages": int(ms.size)}


def bench_transport(n: int) -> dict:
    """The bare socket: send -> SocketSource.poll sees it, polled as fast as possible."""
    import mido

    from kagura.nodes.live.midi import SocketSource

    src = SocketSource("127.0.0.1", 0)
    try:
        c = mido.sockets.connect(*src.address)
        lat = []
        for v in range(n):
            t0 = time.perf_counter()
            c.send(mido.Message("control_change", control=31, value=v % 128, channel=6))
            while not src.poll(0.0):
                pass
            lat.append(time.perf_counter() - t0)
            time.sleep(0.005)
        c.close()
    finally:
        src.close()
    return _stats(np.asarray(lat) * 1000, "socket_alone")


def bench_loop(tmp: Path, n: int) -> dict:
    import mido

    from kagura.nodes.live.controller import _unit
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph
    from tests.live.probe import PROBE, dance_live_with, free_port

    port = free_port()
    dance_live_with("{type: testlive.probe, inputs: {frame: mixer.frame}}", tmp / "g.yaml")
    graph = load_graph(tmp / "g.yaml", {"midi": f"socket:127.0.0.1:{port}", "view_port": 0}, out_dir=tmp / "out")
    cache = Cache(tmp / "cache")
    run_live(load_graph(tmp / "g.yaml", {"midi": "", "view_port": 0}, out_dir=tmp / "out"), cache,
             frames=1, realtime=False)     # the batch part once, so the timed show starts at once
    sent = {}

    # intervals of 40 ms plus a random part of one frame: a fixed interval near a multiple of
    # the frame (50 ms = 3 frames) would lock every message to one phase of the frame
    gaps = 0.040 + np.random.default_rng(0).uniform(0.0, 1 / 60, n)

    def bridge():
        c = _connect(port)
        time.sleep(0.3)
        for k in range(n):
            v = 1 + k % 126
            t = time.perf_counter()
            c.send(mido.Message("control_change", control=31, value=v, channel=6))
            sent.setdefault(v, []).append(t)
            time.sleep(gaps[k])
        c.close()

    th = threading.Thread(target=bridge, daemon=True)
    th.start()
    r = run_live(graph, cache, duration=0.3 + n * 0.05 + 1.5, realtime=True)
    th.join(5)
    if not r.ok:
        raise RuntimeError(r.error)
    applied = {}
    for wall, acts in PROBE:
        for a in acts:
            if a["do"] == "crossfader":
                applied.setdefault(round(a["value"], 9), []).append(wall)
    lat = []
    for v, times in sent.items():
        got = applied.get(round(_unit("cc", v), 9), [])
        lat += [g - t for t, g in zip(times, got)]
    out = _stats(np.asarray(lat) * 1000, "midi_to_frame")
    out.update({"messages_sent": sum(len(t) for t in sent.values()), "loop_dropped_frames": r.dropped_frames,
                "loop_late_frames": r.late_frames, "mixer_tick_ms_median": r.stats["mixer"]["median_ms"]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=100)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.live.probe"]))
    import tests.live.probe  # noqa: F401

    f = {"loadavg_1min_at_start": os.getloadavg()[0]}
    f.update(bench_transport(args.messages))
    with tempfile.TemporaryDirectory(prefix="kagura-bench-midi-") as d:
        f.update(bench_loop(Path(d), args.messages))
    f["midi_to_frame_vs_socket_alone_median_ratio"] = f["midi_to_frame_ms_median"] / max(f["socket_alone_ms_median"], 1e-6)
    print(f"MIDI latency ({os.cpu_count()} CPUs, load average {f['loadavg_1min_at_start']:.2f}): "
          f"{f['messages_sent']} crossfader messages, 40-57 ms apart, over 127.0.0.1\n")
    print(f"  {'path':<44}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}{'received':>10}")
    print(f"  {'socket alone (send -> poll sees it)':<44}{f['socket_alone_ms_median']:>11.2f}"
          f"{f['socket_alone_ms_p99']:>9.2f}{f['socket_alone_ms_max']:>9.2f}{f['socket_alone_messages']:>10}")
    print(f"  {'kagura live, 60 fps (send -> mixer frame)':<44}{f['midi_to_frame_ms_median']:>11.2f}"
          f"{f['midi_to_frame_ms_p99']:>9.2f}{f['midi_to_frame_ms_max']:>9.2f}{f['midi_to_frame_messages']:>10}")
    print(f"\n  loop: {f['loop_dropped_frames']} dropped, {f['loop_late_frames']} late frames; mixer tick median "
          f"{f['mixer_tick_ms_median']:.2f} ms; floor at 60 fps: 0-16.7 ms (mean 8.3) waiting for the next frame")
    if args.json:
        Path(args.json).write_text(json.dumps(f, indent=1))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
