"""Live soak: graphs/dance_live.yaml in real time at 60 fps for minutes, a controller sending
all the while; memory at the start and the end, CPU use.

A controller bridge in its own process (bench_midi_latency's) moves the crossfader at
``--rate`` messages a second over a 127.0.0.1 socket for ``--soak-s`` seconds; the show runs
as shipped (MIDI in, the mapping, the MIDI clock, the mixer, the recorder, the browser
screen's server, OSC off). A sampler thread reads this process's RSS and CPU time once a
second. Reported: RSS once the show is warm (``--warmup-s`` after the loop's first frame) and
at its last frame (a probe after the mixer notes both), the growth and its slope (least squares over the samples), the peak; the process's CPU
use (all threads, % of one core) over the same span; the frames ticked, dropped and late.

The recorder keeps every frame of the show by design (it writes the stage when the show
ends): its share of the growth is estimated from the recording (one root and one rotation
array per frame, sized by ``sys.getsizeof``, and the action dicts of the set file), and
``--no-record`` runs the show without it (and without the stage check after it), so what is
left is the loop's own memory.

    .venv/bin/python tests/benchmarks/bench_live_soak.py [--soak-s 600] [--rate 1000] [--no-record] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
BRIDGE = Path(__file__).resolve().parent / "bench_midi_latency.py"


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


#: perf_counter of the loop's first and (so far) last frame, noted by benchsoak.span: two
#: numbers, so the probe itself holds no more memory as the show goes on
SPAN = [None, None]


def _register_span() -> None:
    from kagura.runner import node
    from kagura.runner.nodes import get_node_type

    if get_node_type("benchsoak.span") is not None:
        return

    @node("benchsoak.span", version=1, output="n")
    class Span:
        def __init__(self):
            SPAN[:] = [None, None]

        def tick(self, t: float, events: list, frame: dict) -> int:
            now = time.perf_counter()
            if SPAN[0] is None:
                SPAN[0] = now
            SPAN[1] = now
            return 0


def _graph(tmp: Path, record: bool) -> Path:
    """dance_live.yaml with benchsoak.span after the mixer; without the recorder and the check
    after it when not `record`."""
    from tests.live.probe import dance_live_with

    _register_span()
    text = dance_live_with("{type: benchsoak.span, inputs: {frame: mixer.frame}}", tmp / "with_span.yaml").read_text()
    if not record:
        lines, skip = [], False
        for line in text.splitlines():
            if line.startswith("  record:") or line.startswith("  check:"):
                skip = True
                continue
            if skip and line.startswith("    "):
                continue
            skip = False
            lines.append(line)
        text = "\n".join(l for l in lines if not l.startswith(("  stage:", "  report:"))
                         and l.strip() != "outputs:") + "\n"
    p = tmp / "soak.yaml"
    p.write_text(text)
    return p


def _recording_mb(r) -> float:
    """What the recorder held at the end: a root and a rotation array per frame, the actions."""
    if "record" not in r.final or r.final["record"].get("clip") is None:
        return 0.0
    clip = r.final["record"]["clip"]
    n, j = clip.rotations.shape[:2]
    per_frame = sys.getsizeof(np.zeros((1, 3))) + sys.getsizeof(np.zeros((1, j, 4)))
    actions = 0
    set_file = Path(r.graph.nodes["record"].params["set_path"])
    if set_file.is_file():
        actions = sum(1 for line in set_file.read_text().splitlines() if line.lstrip().startswith("- "))
    one_action = sys.getsizeof({"at": 0.0, "do": "crossfader", "value": 0.5}) + 2 * 24
    return (n * per_frame + actions * one_action) / 2 ** 20


def soak(tmp: Path, seconds: float, rate: float, warmup_s: float, record: bool) -> dict:
    from bench_midi_latency import live_figures
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph
    from tests.live.probe import free_port

    g = _graph(tmp, record)
    cache = Cache(tmp / "cache")
    warm = run_live(load_graph(g, {"midi": "", "view_port": 0}, out_dir=tmp / "warm"), cache, frames=1, realtime=False)
    if not warm.ok:
        raise RuntimeError(warm.error)
    port = free_port()
    graph = load_graph(g, {"midi": f"socket:127.0.0.1:{port}", "view_port": 0}, out_dir=tmp / "out")
    n = int(seconds * rate)
    bridge = subprocess.Popen([sys.executable, str(BRIDGE), "--bridge", str(port), str(n), str(rate),
                               str(tmp / "sent.npy")], cwd=REPO)
    samples, stop = [], threading.Event()

    def sample():
        while not stop.is_set():
            samples.append((time.perf_counter(), _rss_mb(), _cpu_s()))
            stop.wait(1.0)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    t0 = time.perf_counter()
    # the bridge waits 0.5 s after connecting: the show outlasts it by a little
    r = run_live(graph, cache, duration=seconds + 2.0, realtime=True)
    stop.set()
    sampler.join(2)
    bridge.wait(60)
    if not r.ok:
        raise RuntimeError(r.error)
    # the loop's own span: before it the batch part, after it the recorder writing the stage
    loop_start, t_end = SPAN
    span = [(w, m, c) for w, m, c in samples if loop_start + warmup_s <= w <= t_end]
    if len(span) < 3:
        raise RuntimeError(f"too few samples ({len(span)}): a longer --soak-s or a shorter --warmup-s")
    w = np.array([s[0] for s in span])
    mb = np.array([s[1] for s in span])
    cpu = np.array([s[2] for s in span])
    slope = float(np.polyfit((w - w[0]) / 60.0, mb, 1)[0])
    out = {"soak_s": float(seconds), "rate_per_s": rate, "record": record, "warmup_s": warmup_s,
           "batch_and_start_s": float(loop_start - t0),
           "rss_start_mb": float(mb[0]), "rss_end_mb": float(mb[-1]), "rss_growth_mb": float(mb[-1] - mb[0]),
           "rss_slope_mb_per_min": slope, "rss_peak_mb_in_loop": float(mb.max()),
           "rss_peak_mb": float(max(s[1] for s in samples)),
           "cpu_percent_of_one_core": float(100.0 * (cpu[-1] - cpu[0]) / (w[-1] - w[0])),
           "frames": r.frames, "dropped_frames": r.dropped_frames, "late_frames": r.late_frames,
           "loop_s": float(r.seconds)}
    if record:
        out["recording_mb"] = _recording_mb(r)
        out["rss_growth_less_recording_mb"] = out["rss_growth_mb"] - out["recording_mb"] * (
            (w[-1] - w[0]) / max(r.seconds, 1e-9))
    out.update(live_figures(r))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--soak-s", type=float, default=600.0, help="seconds of show")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller messages per second")
    ap.add_argument("--warmup-s", type=float, default=10.0, help="seconds after the loop's start before 'start'")
    ap.add_argument("--no-record", action="store_true", help="the show without the recorder (and its check)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sys.path[:0] = [str(REPO), str(BRIDGE.parent)]
    f = {"loadavg_1min_at_start": os.getloadavg()[0], "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="kagura-bench-soak-") as d:
        f.update(soak(Path(d), args.soak_s, args.rate, args.warmup_s, not args.no_record))
    f["loadavg_1min_at_end"] = os.getloadavg()[0]
    print(f"live soak ({f['cpus']} CPUs, load average {f['loadavg_1min_at_start']:.2f} -> {f['loadavg_1min_at_end']:.2f}): "
          f"dance_live{'' if f['record'] else ' without the recorder'} at 60 fps for {f['soak_s']:g} s, "
          f"{f['rate_per_s']:g} crossfader messages/s\n")
    print(f"  {'figure':<44}{'value':>12}")
    rows = [("RSS at start (MB, after warm-up)", "rss_start_mb", ".1f"), ("RSS at end (MB)", "rss_end_mb", ".1f"),
            ("RSS growth (MB)", "rss_growth_mb", ".1f"), ("RSS slope (MB per minute)", "rss_slope_mb_per_min", ".3f"),
            ("RSS peak in the loop (MB)", "rss_peak_mb_in_loop", ".1f"),
            ("RSS peak, the stage written after (MB)", "rss_peak_mb", ".1f")]
    if f["record"]:
        rows += [("recording held at the end (MB, estimate)", "recording_mb", ".1f"),
                 ("growth less the recording (MB)", "rss_growth_less_recording_mb", ".1f")]
    rows += [("CPU, % of one core (all threads)", "cpu_percent_of_one_core", ".1f"), ("frames ticked", "frames", "d"),
             ("frames dropped", "dropped_frames", "d"), ("late frames", "late_frames", "d"),
             ("frame wake after due, p99 (ms)", "loop_wake_late_p99_ms", ".3f")]
    for label, key, fmt in rows:
        print(f"  {label:<44}{format(f[key], fmt):>12}")
    print("  ticks (median / p99 ms): " + ", ".join(
        f"{k[5:-10]} {f[k]:.2f}/{f[k[:-7] + '_p99']:.2f}" for k in f if k.startswith("tick_") and k.endswith("_ms_median")))
    if args.json:
        Path(args.json).write_text(json.dumps(f, indent=1))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
