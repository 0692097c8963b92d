"""MIDI latency: a controller message over a 127.0.0.1 socket until the mixer frame that applied it.

Runs graphs/dance_live.yaml in real time with `--set midi=socket:127.0.0.1:PORT`; a bridge
thread connects as a controller would and moves the crossfader N times (10,000) at a steady
rate (1,000 a second, so about 17 per frame, at every phase of the frame). A probe node at the
end of the chain notes when each value was applied; faders are coalesced per frame, so a message
counts as applied by the first frame that applied it or a later value. The breakdown: the wait
for the next frame, how late frames run, tick times, garbage-collector pauses.
Baseline, in the same run: the bare transport, the same messages sent to a SocketSource
polled in a tight loop (no live loop, no mixer). At 60 fps the loop's floor is the wait for the
next frame, 0-16.7 ms.

    .venv/bin/python tests/benchmarks/bench_midi_latency.py [--messages 10000] [--rate 1000] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import subprocess
import tempfile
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


def _pace(k: int, t0: float, rate: float) -> None:
    """Sleep until message k's send time (k / rate after t0): a steady rate, no drift."""
    wait = t0 + k / rate - time.perf_counter()
    if wait > 0:
        time.sleep(wait)


def bench_transport(n: int, rate: float) -> dict:
    """The bare socket: send -> SocketSource.poll sees it, polled as fast as possible."""
    import mido

    from kagura.nodes.live.midi import SocketSource

    src = SocketSource("127.0.0.1", 0)
    try:
        c = mido.sockets.connect(*src.address)
        lat = []
        t_start = time.perf_counter()
        for v in range(n):
            _pace(v, t_start, rate)
            t0 = time.perf_counter()
            c.send(mido.Message("control_change", control=31, value=v % 128, channel=6))
            while not src.poll(0.0):
                pass
            lat.append(time.perf_counter() - t0)
        c.close()
    finally:
        src.close()
    return _stats(np.asarray(lat) * 1000, "socket_alone")


def bench_loop(tmp: Path, n: int, rate: float) -> dict:
    """Send n crossfader moves at `rate` per second into dance_live in real time; each
    message's latency is until the first frame that applied it or a later value (faders are
    coalesced per frame: a frame applies the last value it received)."""
    import gc

    import mido

    from kagura.nodes.live.controller import _unit
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph
    from tests.live.probe import FRAMES, PROBE, dance_live_with, free_port

    port = free_port()
    dance_live_with("{type: testlive.probe, inputs: {frame: mixer.frame}}", tmp / "g.yaml")
    graph = load_graph(tmp / "g.yaml", {"midi": f"socket:127.0.0.1:{port}", "view_port": 0}, out_dir=tmp / "out")
    cache = Cache(tmp / "cache")
    run_live(load_graph(tmp / "g.yaml", {"midi": "", "view_port": 0}, out_dir=tmp / "out"), cache,
             frames=1, realtime=False)     # the batch part once, so the timed show starts at once
    values = np.array([1 + k % 126 for k in range(n)])
    gc_pauses = []
    gc_t = [0.0]

    def on_gc(phase, info):
        if phase == "start":
            gc_t[0] = time.perf_counter()
        else:
            gc_pauses.append((gc_t[0], time.perf_counter() - gc_t[0], info["generation"]))

    # the controller bridge is its own process, as it is at a show (a thread here would
    # compete for this process's GIL); perf_counter is the system's monotonic clock in both
    times = tmp / "sent.npy"
    bridge = subprocess.Popen([sys.executable, __file__, "--bridge", str(port), str(n), str(rate), str(times)],
                              cwd=REPO)
    gc.callbacks.append(on_gc)
    try:
        r = run_live(graph, cache, duration=1.0 + n / rate + 1.5, realtime=True)
    finally:
        gc.callbacks.remove(on_gc)
    bridge.wait(30)
    if not r.ok:
        raise RuntimeError(r.error)
    sent = np.load(times)
    # applied crossfader values in frame order; message k is served by the first applied
    # value of a message j >= k (a later frame never applies an older value)
    unit = {v: round(_unit("cc", v), 9) for v in range(1, 127)}
    applied = [(wall, round(a["value"], 9)) for wall, acts in PROBE for a in acts if a["do"] == "crossfader"]
    lat = np.full(n, np.nan)
    k = 0
    for wall, val in applied:
        j = k
        while j < n and unit[int(values[j])] != val:
            j += 1
        if j == n:
            continue
        lat[k:j + 1] = wall - sent[k:j + 1]
        k = j + 1
    got = lat[~np.isnan(lat)] * 1000
    out = _stats(got, "midi_to_frame")
    # the breakdown: waiting for the next frame (arrival to the frame's due time), how late
    # the frame ran against its due time at the end of the chain, the ticks, GC
    start = FRAMES[0][2] - FRAMES[0][1]  # perf_counter at loop time 0
    due = np.array([start + t for t, _, _ in FRAMES])
    late_ms = np.array([(w - d) * 1000 for d, (_, _, w) in zip(due, FRAMES)])
    nxt = np.searchsorted(due, sent[~np.isnan(lat)])
    wait_ms = (due[np.minimum(nxt, len(due) - 1)] - sent[~np.isnan(lat)]) * 1000
    pauses = np.array([d for t0, d, _ in gc_pauses if start <= t0 <= due[-1]]) * 1000
    out.update({"messages_sent": n, "messages_measured": int(got.size), "rate_per_s": rate,
                "loop_dropped_frames": r.dropped_frames, "loop_late_frames": r.late_frames,
                "wait_for_frame_ms_median": float(np.median(wait_ms)), "wait_for_frame_ms_max": float(wait_ms.max()),
                "frame_late_at_probe_ms_median": float(np.median(late_ms)),
                "frame_late_at_probe_ms_p99": float(np.percentile(late_ms, 99)),
                "frame_late_at_probe_ms_max": float(late_ms.max()),
                "gc_pauses": int(pauses.size), "gc_pause_ms_max": float(pauses.max()) if pauses.size else 0.0,
                "gc_pause_ms_total": float(pauses.sum())})
    for node_name, st in r.stats.items():
        out[f"tick_{node_name}_ms_median"] = st.get("median_ms", 0.0)
        out[f"tick_{node_name}_ms_p99"] = st.get("p99_ms", 0.0)
        out[f"tick_{node_name}_ms_max"] = st.get("max_ms", 0.0)
    return out


def run_bridge(port: int, n: int, rate: float, times: str) -> None:
    """The controller bridge process: n crossfader moves at `rate`, send times saved to `times`."""
    import mido

    sent = np.zeros(n)
    c = _connect(port)
    time.sleep(0.5)
    t_start = time.perf_counter()
    for k in range(n):
        _pace(k, t_start, rate)
        sent[k] = time.perf_counter()  # before the send: the loop may apply it before send() returns
        c.send(mido.Message("control_change", control=31, value=1 + k % 126, channel=6))
    c.close()
    np.save(times, sent)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--bridge"]:
        run_bridge(int(argv[1]), int(argv[2]), float(argv[3]), argv[4])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=10000)
    ap.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.live.probe"]))
    import tests.live.probe  # noqa: F401

    f = {"loadavg_1min_at_start": os.getloadavg()[0], "cpus": os.cpu_count()}
    f.update(bench_transport(args.messages, args.rate))
    with tempfile.TemporaryDirectory(prefix="kagura-bench-midi-") as d:
        f.update(bench_loop(Path(d), args.messages, args.rate))
    f["loadavg_1min_at_end"] = os.getloadavg()[0]
    print(f"MIDI latency ({f['cpus']} CPUs, load average {f['loadavg_1min_at_start']:.2f} -> "
          f"{f['loadavg_1min_at_end']:.2f}): {f['messages_sent']} crossfader messages at {args.rate:g}/s over 127.0.0.1\n")
    print(f"  {'path':<44}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}{'measured':>10}")
    print(f"  {'socket alone (send -> poll sees it)':<44}{f['socket_alone_ms_median']:>11.2f}"
          f"{f['socket_alone_ms_p99']:>9.2f}{f['socket_alone_ms_max']:>9.2f}{f['socket_alone_messages']:>10}")
    print(f"  {'kagura live, 60 fps (send -> mixer frame)':<44}{f['midi_to_frame_ms_median']:>11.2f}"
          f"{f['midi_to_frame_ms_p99']:>9.2f}{f['midi_to_frame_ms_max']:>9.2f}{f['midi_to_frame_messages']:>10}")
    print(f"\n  breakdown: wait for the next frame median {f['wait_for_frame_ms_median']:.2f} ms (max "
          f"{f['wait_for_frame_ms_max']:.2f}); frame late at the end of the chain median "
          f"{f['frame_late_at_probe_ms_median']:.2f}, p99 {f['frame_late_at_probe_ms_p99']:.2f}, max "
          f"{f['frame_late_at_probe_ms_max']:.2f} ms; GC {f['gc_pauses']} pauses, max {f['gc_pause_ms_max']:.2f} ms")
    print("  ticks (median / p99 / max ms): " + ", ".join(
        f"{k[5:-10]} {f[k]:.2f}/{f[k[:-7] + '_p99']:.2f}/{f[k[:-7] + '_max']:.2f}"
        for k in f if k.startswith("tick_") and k.endswith("_ms_median")))
    print(f"  loop: {f['loop_dropped_frames']} dropped, {f['loop_late_frames']} late frames")
    if args.json:
        Path(args.json).write_text(json.dumps(f, indent=1))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
