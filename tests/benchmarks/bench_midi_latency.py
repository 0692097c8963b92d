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

    .venv/bin/python tests/benchmarks/bench_midi_latency.py [--messages 10000] [--rate 1000] [--compare] [--json out.json]

The breakdown follows each message: sent -> arrived (the source's arrival stamp, on its reader
thread) -> read (the frame that polled it) -> mapped (after live.controller) -> applied (at the
probe after the mixer), and the loop's own pacing (how late each frame woke, the poll).
``--compare`` runs the loop a second time as it read and woke before (the source read in
poll, the frame woken by a sleep alone), keys prefixed ``pollread_``, in the same run.
"""
from __future__ import annotations

import argparse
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


def _register_stage_probes() -> None:
    """Two bench-only live nodes that note each frame's wall clock when the sources were
    polled (after ``midi``'s poll: the messages read, with their arrival stamps) and after
    ``control`` (the actions mapped)."""
    from kagura.runner import node
    from kagura.runner.nodes import get_node_type

    if get_node_type("benchmidi.read") is not None:
        return

    @node("benchmidi.read", version=1, output="n")
    class Read:
        # an event source that sends nothing: polled right after `midi`, it notes when the
        # frame read the messages
        def __init__(self):
            READ.clear()
            self.polled = 0.0

        def poll(self, now: float) -> list:
            self.polled = time.perf_counter()
            return []

        def tick(self, t: float, events: list, messages: list) -> int:
            READ.append((t, self.polled, [e.t for e in events if e.source == "midi"]))
            return len(READ)

    @node("benchmidi.mapped", version=1, output="n")
    class Mapped:
        def __init__(self):
            MAPPED.clear()

        def tick(self, t: float, events: list, actions: list) -> int:
            MAPPED.append((t, time.perf_counter()))
            return len(MAPPED)


#: (t, perf_counter, [arrival stamps of the frame's MIDI events]) per frame, after `midi`
READ: list = []
#: (t, perf_counter) per frame, after `control`
MAPPED: list = []

#: the variants --compare runs: (name, the source reads on its own thread, the loop's spin_s)
VARIANTS = {"thread+spin": (True, 0.001), "poll-read+sleep": (False, 0.0), "poll-read+spin": (False, 0.001),
            "thread+sleep": (True, 0.0)}


def bench_loop(tmp: Path, n: int, rate: float, variant: str = "thread+spin") -> dict:
    """Send n crossfader moves at `rate` per second into dance_live in real time; each
    message's latency is until the first frame that applied it or a later value (faders are
    coalesced per frame: a frame applies the last value it received). `variant` (VARIANTS)
    picks how the source reads and how the loop wakes."""
    import gc

    import kagura.nodes.live.midi as midi
    from kagura.nodes.live.controller import _unit
    from kagura.runner.cache import Cache
    from kagura.runner.live import _Loop, run_live
    from kagura.runner.spec import load_graph
    from tests.live.probe import FRAMES, PROBE, dance_live_with, free_port

    reader, spin = VARIANTS[variant]
    _register_stage_probes()
    tmp.mkdir(parents=True, exist_ok=True)
    port = free_port()
    g = dance_live_with("{type: testlive.probe, inputs: {frame: mixer.frame}}", tmp / "g.yaml")
    marker = "  # ---- after the loop"
    g.write_text(g.read_text().replace(marker, "  readp:   {type: benchmidi.read, inputs: {messages: midi.messages}}\n"
                                       "  mapp:    {type: benchmidi.mapped, inputs: {actions: control.actions}}\n" + marker))
    graph = load_graph(g, {"midi": f"socket:127.0.0.1:{port}", "view_port": 0}, out_dir=tmp / "out")
    cache = Cache(tmp.parent / "cache")   # shared by the variants of a run
    run_live(load_graph(g, {"midi": "", "view_port": 0}, out_dir=tmp / "out"), cache,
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
    socket_source, spin0 = midi.SocketSource, _Loop.spin_s

    class Source(socket_source):
        def __init__(self, *a, **k):
            super().__init__(*a, reader=reader, **k)

    midi.SocketSource, _Loop.spin_s = Source, spin
    gc.callbacks.append(on_gc)
    try:
        r = run_live(graph, cache, duration=1.0 + n / rate + 1.5, realtime=True)
    finally:
        gc.callbacks.remove(on_gc)
        midi.SocketSource, _Loop.spin_s = socket_source, spin0
    bridge.wait(30)
    if not r.ok:
        raise RuntimeError(r.error)
    sent = np.load(times)
    # applied crossfader values in frame order; message k is served by the first applied
    # value of a message j >= k (a later frame never applies an older value). A frame applies
    # the last value it read, so j is searched back from the last message that frame had read
    # (values repeat every 126 messages: after a stall one frame reads more than that, and a
    # search forward from k would take an earlier message of the same value)
    unit = {v: round(_unit("cc", v), 9) for v in range(1, 127)}
    applied = [(wall, round(a["value"], 9)) for wall, acts in PROBE for a in acts if a["do"] == "crossfader"]
    t_of = {w: t for t, _, w in FRAMES}
    read_upto, count = {}, 0
    for t, _, arrivals in READ:
        count += len(arrivals)
        read_upto[t] = count
    lat = np.full(n, np.nan)
    k = 0
    for wall, val in applied:
        j = min(read_upto.get(t_of.get(wall), n), n) - 1
        while j >= k and unit[int(values[j])] != val:
            j -= 1
        if j < k:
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
    out.update(_stage_breakdown(sent, start, FRAMES))
    out.update(live_figures(r))
    return out


def live_figures(r) -> dict:
    """A live run's pacing (``loop_wake_late_p99_ms`` ...) and tick times
    (``tick_mixer_ms_median`` ...) as flat figures."""
    out = {}
    for what, st in r.pacing.items():
        for k in ("median_ms", "p99_ms", "max_ms"):
            if k in st:
                out[f"loop_{what}_{k}"] = st[k]
    for node_name, st in r.stats.items():
        out[f"tick_{node_name}_ms_median"] = st.get("median_ms", 0.0)
        out[f"tick_{node_name}_ms_p99"] = st.get("p99_ms", 0.0)
        out[f"tick_{node_name}_ms_max"] = st.get("max_ms", 0.0)
    return out


#: the stages of the breakdown: (key, from, to)
STAGES = [("arrival", "sent", "arrived"), ("arrival_to_read", "arrived", "read"),
          ("read_to_mapped", "read", "mapped"), ("mapped_to_applied", "mapped", "applied")]


def _stage_breakdown(sent: np.ndarray, start: float, frames: list) -> dict:
    """Each message's time in each stage (ms): sent -> arrived (the source's stamp: the socket
    and the reader) -> read (the frame that polled it, after live.midi_in) -> mapped (after
    live.controller) -> applied (after motion.live_mixer, at the probe). Messages keep their
    order over TCP, so the k-th event read is message k (nothing is dropped at this rate)."""
    stamps = [(a, wall, t) for t, wall, arr in READ for a in arr]
    if len(stamps) != sent.size:
        return {"breakdown_messages": len(stamps)}  # some lost or extra: no pairing
    mapped = dict(MAPPED)
    applied = {t: w for t, _, w in frames}
    at = {"sent": sent, "arrived": np.array([start + a for a, _, _ in stamps]),
          "read": np.array([w for _, w, _ in stamps]),
          "mapped": np.array([mapped.get(t, np.nan) for _, _, t in stamps]),
          "applied": np.array([applied.get(t, np.nan) for _, _, t in stamps])}
    out = {"breakdown_messages": int(sent.size)}
    for key, a, b in STAGES:
        ms = (at[b] - at[a]) * 1000
        ms = ms[~np.isnan(ms)]
        out.update({f"{key}_ms_median": float(np.median(ms)), f"{key}_ms_p99": float(np.percentile(ms, 99)),
                    f"{key}_ms_max": float(ms.max())})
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
    ap.add_argument("--compare", action="store_true",
                    help="also run the loop as it read and woke before (keys prefixed pollread_)")
    ap.add_argument("--variant", action="append", default=[], choices=sorted(VARIANTS),
                    help="also run the loop this way (source reader, frame wake-up), repeatable")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sys.path[:0] = [str(REPO), str(Path(__file__).resolve().parent)]
    from benchfig import end_figures, machine_text, start_figures, write_json

    os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.live.probe"]))
    import tests.live.probe  # noqa: F401

    f = start_figures()
    f.update(bench_transport(args.messages, args.rate))
    with tempfile.TemporaryDirectory(prefix="kagura-bench-midi-") as d:
        f.update(bench_loop(Path(d) / "a", args.messages, args.rate))
        if args.compare:
            # the way the loop read and woke before (issue 16): in the same run, same load
            old = bench_loop(Path(d) / "b", args.messages, args.rate, "poll-read+sleep")
            f.update({f"pollread_{k}": v for k, v in old.items()})
        for i, v in enumerate(args.variant):
            one = bench_loop(Path(d) / f"v{i}", args.messages, args.rate, v)
            key = v.replace("+", "_").replace("-", "")
            f.update({f"{key}_{k}": one[k] for k in one if k.startswith(("midi_to_frame", "loop_wake_late"))})
            print(f"  variant {v}: send -> applied frame median {one['midi_to_frame_ms_median']:.2f}, p99 "
                  f"{one['midi_to_frame_ms_p99']:.2f}, max {one['midi_to_frame_ms_max']:.2f} ms")
    end_figures(f)
    print(f"MIDI latency ({machine_text(f)}): {f['messages_sent']} crossfader messages at {args.rate:g}/s over 127.0.0.1\n")
    print(f"  {'path':<52}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}{'measured':>10}")
    rows = [("socket alone (send -> poll sees it)", "socket_alone"),
            ("kagura live, 60 fps (send -> mixer frame)", "midi_to_frame")]
    if args.compare:
        rows.append(("  before: read in poll, frame wakes by sleep alone", "pollread_midi_to_frame"))
    for label, key in rows:
        print(f"  {label:<52}{f[key + '_ms_median']:>11.2f}{f[key + '_ms_p99']:>9.2f}{f[key + '_ms_max']:>9.2f}"
              f"{f[key + '_messages']:>10}")
    for pre in [""] + (["pollread_"] if args.compare else []):
        print(f"\n  breakdown{' (before)' if pre else ''}:")
        if f"{pre}arrival_ms_median" in f:
            for key, a, b in STAGES:
                print(f"    {a + ' -> ' + b:<30}median {f[pre + key + '_ms_median']:6.2f}  p99 {f[pre + key + '_ms_p99']:6.2f}"
                      f"  max {f[pre + key + '_ms_max']:6.2f} ms")
        print(f"    wait for the next frame median {f[pre + 'wait_for_frame_ms_median']:.2f} ms (max "
              f"{f[pre + 'wait_for_frame_ms_max']:.2f}); frame late at the end of the chain median "
              f"{f[pre + 'frame_late_at_probe_ms_median']:.2f}, p99 {f[pre + 'frame_late_at_probe_ms_p99']:.2f}, max "
              f"{f[pre + 'frame_late_at_probe_ms_max']:.2f} ms; GC {f[pre + 'gc_pauses']} pauses, max "
              f"{f[pre + 'gc_pause_ms_max']:.2f} ms")
        print(f"    frame wake after its due time median {f[pre + 'loop_wake_late_median_ms']:.3f}, p99 "
              f"{f[pre + 'loop_wake_late_p99_ms']:.3f}, max {f[pre + 'loop_wake_late_max_ms']:.2f} ms; sources polled in "
              f"{f[pre + 'loop_poll_median_ms']:.3f} ms median (p99 {f[pre + 'loop_poll_p99_ms']:.3f})")
        tk = [k for k in f if k.startswith(pre + "tick_") and k.endswith("_ms_median")]
        print("    ticks (median / p99 / max ms): " + ", ".join(
            f"{k[len(pre) + 5:-10]} {f[k]:.2f}/{f[k[:-7] + '_p99']:.2f}/{f[k[:-7] + '_max']:.2f}" for k in tk))
        print(f"    loop: {f[pre + 'loop_dropped_frames']} dropped, {f[pre + 'loop_late_frames']} late frames")
    write_json(f, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
