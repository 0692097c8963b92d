"""Live loop benchmark: the loop's own cost per node and frame, and how evenly it paces frames.

1. Overhead: a chain of N live nodes (default 100 `test.live_gain`, one multiply each) ticked
   for F frames with ``--fast``. Baseline, in the same run: the same node objects ticked by a
   bare Python loop (no runner). Overhead per node-tick = (loop - bare) / (N x F).
2. Pacing: a real-time run at 60 fps for S seconds (default 5) with one node that notes the
   wall clock at each tick. Reported: the frame-to-frame interval (median, p99, max) and each
   frame's lateness against its schedule (start + k / fps). Baseline: a bare
   ``time.sleep``-paced Python loop doing nothing, measured the same way.

    .venv/bin/python tests/benchmarks/bench_live.py [--nodes 100] [--frames 3000] [--seconds 5] [--json out.json]

Timings depend on what else runs on the machine; the 1-minute load average is stored.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def _setup():
    sys.path.insert(0, str(REPO))
    os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.runner.testnodes"]))
    import tests.runner.testnodes  # noqa: F401


def bench_overhead(tmp: Path, nodes: int, frames: int) -> dict:
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.nodes import get_node_type
    from kagura.runner.spec import load_graph

    lines = ["kagura: 1", "name: chain", "nodes:", "  a: {type: test.const, params: {value: 1}}",
             "  g0: {type: test.live_gain, inputs: {value: a.value}}"]
    lines += [f"  g{i}: {{type: test.live_gain, inputs: {{value: g{i - 1}.value}}}}" for i in range(1, nodes)]
    p = tmp / "chain.yaml"
    p.write_text("\n".join(lines) + "\n")
    graph = load_graph(p, out_dir=tmp / "out")
    t0 = time.perf_counter()
    r = run_live(graph, Cache(tmp / "cache"), frames=frames, realtime=False)
    loop_s = time.perf_counter() - t0 - sum(rec.seconds for rec in r.batch.records.values())
    assert r.ok, r.error
    # baseline: the same node class ticked by a bare loop
    cls = get_node_type("test.live_gain").func
    objs = [cls(gain=1.0) for _ in range(nodes)]
    t0 = time.perf_counter()
    for k in range(frames):
        t = k / 60.0
        v = 1.0
        for o in objs:
            v = o.tick(t, [], v)
    bare_s = time.perf_counter() - t0
    return {"overhead_nodes": nodes, "overhead_frames": frames, "loop_s": loop_s, "bare_loop_s": bare_s,
            "loop_vs_bare_ratio": loop_s / bare_s,
            "overhead_per_node_tick_us": 1e6 * (loop_s - bare_s) / (nodes * frames),
            "frame_ms_per_100_nodes": 1000 * loop_s / frames * 100 / nodes}


def _pacing_stats(stamps: np.ndarray, fps: float, prefix: str) -> dict:
    intervals = np.diff(stamps) * 1000
    late = (stamps - stamps[0] - np.arange(len(stamps)) / fps) * 1000
    return {f"{prefix}_interval_ms_median": float(np.median(intervals)),
            f"{prefix}_interval_ms_p99": float(np.percentile(intervals, 99)),
            f"{prefix}_interval_ms_max": float(intervals.max()),
            f"{prefix}_lateness_ms_median": float(np.median(late)),
            f"{prefix}_lateness_ms_p99": float(np.percentile(late, 99)),
            f"{prefix}_frames": int(len(stamps))}


def bench_pacing(tmp: Path, seconds: float, fps: float = 60.0) -> dict:
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph

    p = tmp / "clock.yaml"
    p.write_text("kagura: 1\nname: clock\nnodes:\n  a: {type: test.const}\n"
                 "  clock: {type: test.live_clock, inputs: {value: a.value}}\n")
    r = run_live(load_graph(p, out_dir=tmp / "out"), Cache(tmp / "cache"), duration=seconds, fps=fps)
    assert r.ok, r.error
    out = _pacing_stats(np.asarray(r.final["clock"]["stamps"]), fps, "kagura")
    out["kagura_dropped_frames"] = r.dropped_frames
    # baseline: the simplest paced loop
    stamps = []
    start = time.perf_counter()
    for k in range(int(seconds * fps)):
        wait = start + k / fps - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        stamps.append(time.perf_counter())
    out.update(_pacing_stats(np.asarray(stamps), fps, "bare_sleep"))
    out["lateness_p99_vs_bare_ratio"] = out["kagura_lateness_ms_p99"] / max(out["bare_sleep_lateness_ms_p99"], 1e-6)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    _setup()
    figures = {"loadavg_1min_at_start": os.getloadavg()[0], "cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="kagura-bench-live-") as d:
        figures.update(bench_overhead(Path(d), args.nodes, args.frames))
        figures.update(bench_pacing(Path(d), args.seconds))
    f = figures
    print(f"live loop benchmark ({f['cpu_count']} CPUs, load average {f['loadavg_1min_at_start']:.2f})\n")
    print(f"overhead: chain of {f['overhead_nodes']} live nodes x {f['overhead_frames']} frames (--fast)")
    print(f"  kagura loop {f['loop_s']:.3f} s, bare Python loop {f['bare_loop_s']:.3f} s ({f['loop_vs_bare_ratio']:.1f}x); "
          f"{f['overhead_per_node_tick_us']:.2f} us per node-tick, {f['frame_ms_per_100_nodes']:.3f} ms per frame per 100 nodes\n")
    print(f"pacing: {args.seconds:g} s at 60 fps (ideal interval 16.67 ms)")
    print(f"  {'loop':<12}{'interval median':>17}{'p99':>8}{'max':>8}{'late median':>13}{'late p99':>10}")
    for who in ("kagura", "bare_sleep"):
        print(f"  {who:<12}{f[who + '_interval_ms_median']:>17.2f}{f[who + '_interval_ms_p99']:>8.2f}"
              f"{f[who + '_interval_ms_max']:>8.2f}{f[who + '_lateness_ms_median']:>13.2f}{f[who + '_lateness_ms_p99']:>10.2f}")
    print(f"  dropped frames: {f['kagura_dropped_frames']}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
