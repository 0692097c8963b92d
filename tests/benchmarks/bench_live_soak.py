"""Live soak: graphs/dance_live.yaml in real time at 60 fps for minutes, a controller sending
all the while; memory at the start and the end (the process's RSS, the Python heap, the C
allocator), CPU use.

A controller bridge in its own process (bench_midi_latency's) moves the crossfader at
``--rate`` messages a second over a 127.0.0.1 socket for ``--soak-s`` seconds; the show runs
as shipped (MIDI in, the mapping, the MIDI clock, the mixer, the recorder, the browser
screen's server, OSC off). A sampler thread reads this process's RSS, CPU time and glibc's
heap in use once a second (into rows allocated before the show). A probe after the mixer
marks the start (its first frame ``--warmup-s`` after the loop's first frame: the steady
state, once the bounded logs and buffers are full) and the end (its first frame within half a
second of the show's end); at each it reads the same figures, the bytes Python's small-object
allocator has handed out (``sys._debugmallocstats``), the objects the garbage collector
tracks and the loop thread's CPU time, and at the end it calls glibc's ``malloc_trim(0)`` and
reads RSS again (what the allocator held free but kept). Reported: each figure at start and
end, the growth and the slope (least squares over the samples between the marks, MB per
minute), the RSS peaks; the process's CPU use (all threads, % of one core) and the loop
thread's; the frames ticked, dropped and late.

``--trace-frames N`` traces the Python heap with ``tracemalloc`` from before the show
(every Python object and numpy's array data; the heap's growth and slope are reported),
and ``--sites K`` diffs two snapshots taken at the marks and prints the K allocation sites
that grew most. Tracing costs CPU (the process's 15 % of a core became 26 % with one frame
per trace) and the snapshots a frame or two, and the start's snapshot stays in memory to the
end (in that run's RSS and object counts): a diagnostic run, not the figures'.

The recorder keeps every frame of the show by design (it writes the stage when the show
ends): its share of the growth is estimated from the recording (one root and one rotation
array per frame, sized by ``sys.getsizeof``, and the action dicts of the set file), and
``--no-record`` runs the show without it (and without the stage check after it), so what is
left is the loop's own memory.

    .venv/bin/python tests/benchmarks/bench_live_soak.py [--soak-s 600] [--rate 1000] [--no-record]
        [--warmup-s 60] [--trace-frames 0] [--sites 0] [--json out.json]
"""
from __future__ import annotations

import argparse
import ctypes
import gc
import os
import subprocess
import sys
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
BRIDGE = Path(__file__).resolve().parent / "bench_midi_latency.py"
MB = 2.0 ** 20


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / MB


def _cpu_s() -> float:
    t = os.times()
    return t.user + t.system


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(k, ctypes.c_size_t) for k in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]


try:
    _LIBC = ctypes.CDLL("libc.so.6")
    _LIBC.mallinfo2.restype = _Mallinfo2
except (OSError, AttributeError):  # not glibc (or older than 2.33): no allocator figures
    _LIBC = None


def _malloc_mb() -> tuple[float, float]:
    """glibc's heap: (bytes in use, free bytes it holds) in MB; NaN without glibc. In use
    counts numpy's array data and every block over 512 bytes; Python's small objects live in
    its own arenas, outside it."""
    if _LIBC is None:
        return float("nan"), float("nan")
    m = _LIBC.mallinfo2()
    return (m.uordblks + m.hblkhd) / MB, m.fordblks / MB


def _heap_mb() -> float:
    return tracemalloc.get_traced_memory()[0] / MB if tracemalloc.is_tracing() else float("nan")


def _pymalloc_mb() -> float:
    """Bytes in the blocks Python's small-object allocator has handed out (objects of 512
    bytes or less), in MB: ``sys._debugmallocstats``' count, read from the C stderr it writes
    to (0.3 ms; at the marks only)."""
    import re

    with tempfile.TemporaryFile() as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            sys._debugmallocstats()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        m = re.search(rb"# bytes in allocated blocks\s*=\s*([\d,]+)", tmp.read())
    return int(m.group(1).replace(b",", b"")) / MB if m else float("nan")


#: perf_counter of the loop's first and (so far) last frame, noted by benchsoak.span: two
#: numbers, so the probe itself holds no more memory as the show goes on
SPAN = [None, None]
#: what the probe measures at the start and end marks: {"start_t", "end_t", "sites"} in,
#: {"start": {...}, "end": {...}} out
MARKS: dict = {}


def _mark(snapshot: bool, trim: bool) -> dict:
    """The figures at one mark (in the loop's thread, inside a frame)."""
    used, free = _malloc_mb()
    m = {"perf": time.perf_counter(), "rss_mb": _rss_mb(), "heap_mb": _heap_mb(), "malloc_in_use_mb": used,
         "malloc_free_mb": free, "pymalloc_mb": _pymalloc_mb(),
         "gc_objects": len(gc.get_objects()) + gc.get_freeze_count(),
         "thread_cpu_s": time.thread_time()}
    if trim and _LIBC is not None:
        _LIBC.malloc_trim(0)
        m["rss_after_trim_mb"] = _rss_mb()
    if snapshot and tracemalloc.is_tracing():
        m["snapshot"] = tracemalloc.take_snapshot()
    return m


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
            if "start_t" in MARKS and t >= MARKS["start_t"] and "start" not in MARKS:
                MARKS["start"] = _mark(MARKS["sites"] > 0, False)
            if "end_t" in MARKS and t >= MARKS["end_t"] and "end" not in MARKS:
                MARKS["end"] = _mark(MARKS["sites"] > 0, True)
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
    return (n * per_frame + actions * one_action) / MB


def _slope(w: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y against w (seconds), per minute."""
    ok = ~np.isnan(y)
    return float(np.polyfit((w[ok] - w[ok][0]) / 60.0, y[ok], 1)[0]) if ok.sum() >= 3 else float("nan")


def _sites(start, end, n: int) -> list[tuple[str, float, int]]:
    """The n allocation sites whose traced memory grew most between two snapshots:
    (file:line, KB grown, blocks grown)."""
    keep = [tracemalloc.Filter(False, tracemalloc.__file__)]
    diff = end.filter_traces(keep).compare_to(start.filter_traces(keep), "lineno")
    return [(f"{d.traceback[0].filename}:{d.traceback[0].lineno}", d.size_diff / 1024.0, d.count_diff)
            for d in diff[:n]]


def soak(tmp: Path, seconds: float, rate: float, warmup_s: float, record: bool, trace_frames: int = 1,
         sites: int = 0) -> dict:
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
    duration = seconds + 2.0  # the bridge waits 0.5 s after connecting: the show outlasts it by a little
    if warmup_s >= duration - 1.0:
        raise RuntimeError(f"--warmup-s {warmup_s:g} leaves no soak in a {duration:g} s show")
    MARKS.clear()
    MARKS.update(start_t=warmup_s, end_t=duration - 0.5, sites=sites if trace_frames else 0)
    if trace_frames:
        tracemalloc.start(trace_frames)
    bridge = subprocess.Popen([sys.executable, str(BRIDGE), "--bridge", str(port), str(n), str(rate),
                               str(tmp / "sent.npy")], cwd=REPO)
    # once a second, into rows allocated now: the sampler itself holds no more memory as the
    # show goes on
    rows, n_rows, stop = np.full((int(duration) + 120, 5), np.nan), [0], threading.Event()

    def sample():
        while not stop.is_set() and n_rows[0] < len(rows):
            rows[n_rows[0]] = (time.perf_counter(), _rss_mb(), _cpu_s(), _heap_mb(), _malloc_mb()[0])
            n_rows[0] += 1
            stop.wait(1.0)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    t0 = time.perf_counter()
    try:
        r = run_live(graph, cache, duration=duration, realtime=True)
    finally:
        stop.set()
        sampler.join(2)
        bridge.wait(60)
        tracing_mb = tracemalloc.get_tracemalloc_memory() / MB if tracemalloc.is_tracing() else 0.0
        tracemalloc.stop()
    if not r.ok:
        raise RuntimeError(r.error)
    if "start" not in MARKS or "end" not in MARKS:
        raise RuntimeError("the probe missed a mark (a frame stalled past the show's end?)")
    a, b = MARKS["start"], MARKS["end"]
    # the loop's own span, between the marks: before it the batch part and the warm-up, after
    # it the recorder writing the stage
    loop_start, t_start, t_end = SPAN[0], a["perf"], b["perf"]
    samples = rows[:n_rows[0]]
    span = samples[(samples[:, 0] >= t_start) & (samples[:, 0] <= t_end)]
    if len(span) < 3:
        raise RuntimeError(f"too few samples ({len(span)}): a longer --soak-s or a shorter --warmup-s")
    w, mb, cpu, heap, used = span.T
    wall = t_end - t_start
    out = {"soak_s": float(seconds), "rate_per_s": rate, "record": record, "warmup_s": warmup_s,
           "batch_and_start_s": float(loop_start - t0), "measured_s": float(wall),
           "rss_start_mb": a["rss_mb"], "rss_end_mb": b["rss_mb"], "rss_growth_mb": b["rss_mb"] - a["rss_mb"],
           "rss_slope_mb_per_min": _slope(w, mb), "rss_peak_mb_in_loop": float(mb.max()),
           "rss_peak_mb": float(samples[:, 1].max()),
           "rss_peak_at_s_after_end_mark": float(samples[np.argmax(samples[:, 1]), 0] - t_end),
           "rss_end_after_malloc_trim_mb": b.get("rss_after_trim_mb", float("nan")),
           "trace_frames": trace_frames, "tracemalloc_own_mb": tracing_mb,
           "heap_start_mb": a["heap_mb"], "heap_end_mb": b["heap_mb"], "heap_growth_mb": b["heap_mb"] - a["heap_mb"],
           "heap_slope_mb_per_min": _slope(w, heap),
           "malloc_in_use_start_mb": a["malloc_in_use_mb"], "malloc_in_use_end_mb": b["malloc_in_use_mb"],
           "malloc_in_use_growth_mb": b["malloc_in_use_mb"] - a["malloc_in_use_mb"],
           "malloc_in_use_slope_mb_per_min": _slope(w, used),
           "malloc_free_held_start_mb": a["malloc_free_mb"], "malloc_free_held_end_mb": b["malloc_free_mb"],
           "pymalloc_start_mb": a["pymalloc_mb"], "pymalloc_end_mb": b["pymalloc_mb"],
           "pymalloc_growth_mb": b["pymalloc_mb"] - a["pymalloc_mb"],
           "gc_objects_start": a["gc_objects"], "gc_objects_end": b["gc_objects"],
           "gc_objects_growth": b["gc_objects"] - a["gc_objects"],
           "cpu_percent_of_one_core": float(100.0 * (cpu[-1] - cpu[0]) / (w[-1] - w[0])),
           "cpu_loop_thread_percent_of_one_core": float(100.0 * (b["thread_cpu_s"] - a["thread_cpu_s"]) / wall),
           "frames": r.frames, "dropped_frames": r.dropped_frames, "late_frames": r.late_frames,
           "loop_s": float(r.seconds)}
    if record:
        out["recording_mb"] = _recording_mb(r)
        out["rss_growth_less_recording_mb"] = out["rss_growth_mb"] - out["recording_mb"] * wall / max(r.seconds, 1e-9)
    if "snapshot" in a and "snapshot" in b:
        for i, (where, kb, count) in enumerate(_sites(a["snapshot"], b["snapshot"], sites), 1):
            out.update({f"heap_site_{i}": where, f"heap_site_{i}_kb": kb, f"heap_site_{i}_blocks": count})
    MARKS.clear()
    out.update(live_figures(r))
    return out


ROWS = [("RSS at start (MB, after the warm-up)", "rss_start_mb", ".1f"), ("RSS at end (MB)", "rss_end_mb", ".1f"),
        ("RSS growth (MB)", "rss_growth_mb", ".2f"), ("RSS slope (MB per minute)", "rss_slope_mb_per_min", ".3f"),
        ("RSS at end after malloc_trim(0) (MB)", "rss_end_after_malloc_trim_mb", ".1f"),
        ("RSS peak between the marks (MB)", "rss_peak_mb_in_loop", ".1f"),
        ("RSS peak of the whole run (batch part, after part) (MB)", "rss_peak_mb", ".1f"),
        ("  its time after the end mark (s)", "rss_peak_at_s_after_end_mark", ".1f"),
        ("recording held at the end (MB, estimate)", "recording_mb", ".1f"),
        ("RSS growth less the recording (MB)", "rss_growth_less_recording_mb", ".2f"),
        ("Python heap at start (MB, tracemalloc)", "heap_start_mb", ".2f"),
        ("Python heap at end (MB)", "heap_end_mb", ".2f"), ("Python heap growth (MB)", "heap_growth_mb", ".3f"),
        ("Python heap slope (MB per minute)", "heap_slope_mb_per_min", ".4f"),
        ("Python small objects at start (MB, pymalloc blocks)", "pymalloc_start_mb", ".2f"),
        ("Python small objects growth (MB)", "pymalloc_growth_mb", ".3f"),
        ("glibc heap in use at start (MB)", "malloc_in_use_start_mb", ".1f"),
        ("glibc heap in use growth (MB)", "malloc_in_use_growth_mb", ".3f"),
        ("glibc heap in use slope (MB per minute)", "malloc_in_use_slope_mb_per_min", ".4f"),
        ("glibc heap free but held at end (MB)", "malloc_free_held_end_mb", ".1f"),
        ("objects the collector tracks, growth", "gc_objects_growth", "d"),
        ("CPU, % of one core (all threads)", "cpu_percent_of_one_core", ".1f"),
        ("CPU of the loop thread, % of one core", "cpu_loop_thread_percent_of_one_core", ".1f"),
        ("frames ticked", "frames", "d"), ("frames dropped", "dropped_frames", "d"), ("late frames", "late_frames", "d"),
        ("frame wake after due, p99 (ms)", "loop_wake_late_p99_ms", ".3f")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--soak-s", type=float, default=600.0, help="seconds of show")
    ap.add_argument("--rate", type=float, default=1000.0, help="controller messages per second")
    ap.add_argument("--warmup-s", type=float, default=60.0,
                    help="seconds after the loop's first frame before the start mark (the steady state)")
    ap.add_argument("--no-record", action="store_true", help="the show without the recorder (and its check)")
    ap.add_argument("--trace-frames", type=int, default=0,
                    help="trace the Python heap with tracemalloc, this many frames per trace (0: off; "
                         "tracing costs CPU: 1 frame took the process from 15 to 26 %% of a core)")
    ap.add_argument("--sites", type=int, default=0, help="with tracing: the N allocation sites that grew most")
    ap.add_argument("--tick-buffer", type=int, default=None,
                    help="values the loop's tick-time buffers keep before folding (runner.live.Durations; "
                         "16384: as before the soak's fix, a baseline)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sys.path[:0] = [str(REPO), str(BRIDGE.parent)]
    from kagura.runner.live import Durations

    if args.tick_buffer is not None:
        Durations.__init__.__defaults__ = (int(args.tick_buffer),)
    from benchfig import end_figures, machine_text, print_rows, start_figures, write_json

    f = start_figures()
    f["tick_buffer_values"] = Durations.__init__.__defaults__[0]
    with tempfile.TemporaryDirectory(prefix="kagura-bench-soak-") as d:
        f.update(soak(Path(d), args.soak_s, args.rate, args.warmup_s, not args.no_record, args.trace_frames,
                      args.sites))
    end_figures(f)
    print(f"live soak ({machine_text(f)}): dance_live{'' if f['record'] else ' without the recorder'} at 60 fps "
          f"for {f['soak_s']:g} s, {f['rate_per_s']:g} crossfader messages/s; measured from {f['warmup_s']:g} s "
          f"after the first frame for {f['measured_s']:.0f} s; tick buffers fold at {f['tick_buffer_values']} values"
          f"{', traced by tracemalloc (its cost in the CPU figures)' if f['trace_frames'] else ''}\n")
    print_rows(f, [row for row in ROWS if not (isinstance(f.get(row[1]), float) and np.isnan(f[row[1]]))])
    print("  ticks (median / p99 ms): " + ", ".join(
        f"{k[5:-10]} {f[k]:.2f}/{f[k[:-7] + '_p99']:.2f}" for k in f if k.startswith("tick_") and k.endswith("_ms_median")))
    if any(k.startswith("heap_site_") for k in f):
        print("\n  allocation sites that grew most between the marks (KB, blocks):")
        i = 1
        while f"heap_site_{i}" in f:
            print(f"    {f[f'heap_site_{i}_kb']:9.1f} {f[f'heap_site_{i}_blocks']:7d}  {f[f'heap_site_{i}']}")
            i += 1
    write_json(f, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
