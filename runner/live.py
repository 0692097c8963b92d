"""The live loop: `kagura live GRAPH` ticks a graph's live nodes at a fixed frame rate.

A live graph has three parts, found from the node types alone (the loop knows no domain):

1. the **batch part**: every node with no live node upstream. It runs first, through the
   same cache as ``kagura run`` (a live show starts in seconds when nothing changed).
2. the **live part**: the live nodes (classes with ``tick``, see :func:`kagura.runner.node`).
   Each frame ``k`` they tick once in topological order at ``t = k / fps``. Inputs wired to a
   batch node get its (constant) value; inputs wired to a live node get that node's output of
   the same frame.
3. the **after part**: batch nodes downstream of a live node (a stage validator after a
   recorder). They run once, uncached, on the live nodes' final outputs when the loop ends.

Events. A live node with a ``poll(now)`` method is an event source (a MIDI port, a socket):
before each frame's ticks every source is polled and what it returns becomes
:class:`LiveEvent` objects that every live node receives as ``events``, sorted by time. The
sources are a bus, as MIDI is: a node that cares filters by ``event.source``. Routing events
over a bus rather than along edges keeps a controller mapping independent of how many
devices are plugged in, and costs nothing when a node ignores them.

Time. ``t`` is the frame's time, not the wall clock, so a run with ``realtime=False`` (the
CLI's ``--fast``) sees exactly the times a real-time run would: a recorded MIDI performance
renders identically at any speed, and tests are deterministic. In real time a frame that
finishes late makes the loop skip the frames it missed (``dropped_frames``), so ``t`` stays
on the wall clock and the show stays with the music instead of falling behind it.

Stopping. ``frames`` or ``duration`` reached, :class:`StopLive` raised by a node (a file
source that has played everything), or Ctrl-C, which is how a performer ends a show: all
three are a clean stop. Any other exception is an error naming the node, the frame and the
graph file line. In every case each live node's ``close()`` runs, producers first: what
``close()`` returns becomes the node's final output, and a consumer whose ``close()`` takes
input ports receives those final outputs (a predictor flushes its look-ahead, the recorder
after it writes those frames too, then its file).
"""
from __future__ import annotations

import contextlib
import contextvars
import gc
import json
import sys
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cache import Cache
from .execute import RunResult, error_text, run_local, run_node
from .io import atomic_path
from .progress import Reporter, current_node, current_run_info
from .spec import Graph

__all__ = ["LiveEvent", "StopLive", "LiveResult", "live_parts", "run_live", "write_live_report", "loop_time"]

#: the running loop's clock (a callable), for :func:`loop_time`
_LOOP_CLOCK: contextvars.ContextVar = contextvars.ContextVar("kagura_loop_clock", default=None)


def loop_time() -> float | None:
    """When the current frame really runs, in loop seconds; None outside a live loop.

    In a real-time run it is the wall clock since the loop started (``t`` plus how late the
    frame is); in a ``--fast`` run it is the frame's ``t`` itself, so a node that uses it
    (to stamp arrivals between two polls, say) stays deterministic there. Never read the
    wall clock in a node directly: a fast render would then depend on the machine's speed.
    """
    clock = _LOOP_CLOCK.get()
    return None if clock is None else clock()


@dataclass(frozen=True)
class LiveEvent:
    """One event from a source node: when it arrived (loop seconds), which node, what.

    ``stamped`` says whether the source gave the arrival itself (a ``(t, payload)`` pair from
    its ``poll``: a socket's or port's reader stamps on arrival, a file its file times); else
    ``t`` is the frame that polled it, up to a frame period after it arrived.
    """

    t: float
    source: str
    message: object
    stamped: bool = False


class StopLive(Exception):
    """Raised by a live node to end the loop cleanly (e.g. a file source has played out)."""


@dataclass
class LiveResult:
    """What a live run did."""

    graph: Graph
    batch: RunResult
    fps: float
    #: frames ticked (a real-time run that fell behind skipped `dropped_frames` more)
    frames: int = 0
    dropped_frames: int = 0
    late_frames: int = 0
    seconds: float = 0.0
    stop_reason: str = ""
    error: str | None = None
    traceback: str | None = None
    #: live node -> {port: value}: close()'s return, else the last tick's outputs
    final: dict = field(default_factory=dict)
    #: live node -> tick statistics in ms (median, p99, max, mean, ticks)
    stats: dict = field(default_factory=dict)
    #: the loop's own timing in ms, as `stats`: ``wake_late`` (a frame's start after its due
    #: time, real time only) and ``poll`` (all sources polled)
    pacing: dict = field(default_factory=dict)
    #: after-part node -> NodeRecord
    after: dict = field(default_factory=dict)
    #: after-part node -> {port: value}
    after_values: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return (self.error is None and self.batch.ok and all(r.status == "ran" for r in self.after.values()))

    def __getitem__(self, ref: str):
        """``result["node.port"]`` for a live or after-part node, or a graph output name."""
        if ref in self.graph.outputs:
            r = self.graph.outputs[ref]
            node, port = r.node, r.port
        else:
            node, port = ref.rsplit(".", 1)
        for values in (self.final, self.after_values):
            if node in values:
                return values[node][port]
        return self.batch[f"{node}.{port}"]


def live_parts(graph: Graph) -> tuple[list[str], list[str]]:
    """The live nodes and the after-part nodes of `graph`, each in topological order.

    Raises ValueError when a live node reads an after-part node: that batch node would run
    only once the loop has ended, so it cannot feed a frame.
    """
    live, after = [], []
    downstream = set()
    for n in graph.order():
        inst = graph.nodes[n]
        if inst.type.live:
            between = sorted(u for u in inst.upstream() if u in downstream and not graph.nodes[u].type.live)
            if between:
                raise ValueError(
                    f"{inst.loc.file}:{inst.loc.line}: node '{n}' ({inst.type.name}) reads "
                    f"{', '.join(repr(b) for b in between)}, a batch node downstream of a live node: batch nodes "
                    "after live nodes run once when the loop ends, so they cannot feed a frame (use a live node)")
            live.append(n)
            downstream.add(n)
        elif any(u in downstream for u in inst.upstream()):
            after.append(n)
            downstream.add(n)
    return live, after


def _single_port(inst) -> str | None:
    """The output port of a one-output live node (its tick's return is that port's value)."""
    t = inst.type
    return next(iter(t.outputs)) if t.multi_output is None and len(t.outputs) == 1 else None


@contextlib.contextmanager
def _in_node(graph: Graph, n: str, reporter, keys: dict):
    """Run a live node's __init__ or close() as the runner runs a batch node: `note` and
    `progress` reach the reporter, and writers stamp the node's provenance."""
    inst = graph.nodes[n]
    token = current_node.set((reporter, n))
    info = current_run_info.set({"graph": graph.name, "graph_file": graph.file, "node": n,
                                 "node_type": inst.type.name, "cache_key": keys.get(n, "")})
    try:
        yield
    finally:
        current_node.reset(token)
        current_run_info.reset(info)


def _where(graph: Graph, n: str) -> str:
    inst = graph.nodes[n]
    return f"{inst.loc.file}:{inst.loc.line}: node '{n}' ({inst.type.name})"


def run_live(graph: Graph, cache: Cache, *, fps: float = 60.0, duration: float | None = None,
             frames: int | None = None, realtime: bool = True, jobs: int = 1, force=(),
             reporter: Reporter | None = None, status_every_s: float = 1.0) -> LiveResult:
    """Run `graph`'s batch part, tick its live nodes until a stop, then run its after part.

    Parameters
    ----------
    graph : Graph
        A loaded graph with at least one live node.
    cache : Cache
        The batch part's cache (the live and after parts are never cached: they depend on
        the performance).
    fps : float
        Frames per second (``t`` advances by ``1 / fps`` per frame).
    duration, frames : float or int, optional
        Stop after this many seconds of frame time, or this many frames (the smaller wins).
        Without either, the loop runs until a node raises StopLive or Ctrl-C.
    realtime : bool
        Pace frames by the wall clock; False runs them back to back (same ``t`` values).
    jobs : int
        Parallel branches of the batch part.

    Returns
    -------
    LiveResult
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    reporter = reporter or Reporter(quiet=True)
    live_nodes, after_nodes = live_parts(graph)
    if not live_nodes:
        raise ValueError(f"{graph.file}: graph {graph.name!r} has no live node; run it with `kagura run`")
    limit = frames
    if duration is not None:
        by_time = int(np.ceil(duration * fps - 1e-9))
        limit = by_time if limit is None else min(limit, by_time)

    batch = run_local(graph, cache, jobs=jobs, force=force, reporter=reporter)
    result = LiveResult(graph, batch, float(fps))
    if not batch.ok:
        bad = ", ".join(r.node for r in batch.failed())
        result.error = f"the batch part failed ({bad}); the live loop did not start"
        result.stop_reason = "error"
        return result
    started = _start_live_nodes(graph, live_nodes, batch, result, reporter)
    if started is None:
        return result
    loop = _Loop(graph, live_nodes, *started, result, reporter, limit=limit, realtime=realtime,
                 status_every_s=status_every_s)
    loop.run()
    loop.record_stats()
    _close_all(graph, live_nodes, loop.objects, result, reporter, loop.static, loop.wired)
    _run_after(graph, after_nodes, result, reporter)
    return result


def _start_live_nodes(graph: Graph, live_nodes: list[str], batch: RunResult, result: LiveResult, reporter):
    """Instantiate the live nodes and resolve each input once: a batch value or a live node's port.

    Returns ``(objects, static, wired, sources)``: the node objects, their inputs from the batch
    part, their inputs from live nodes (``port: (refs, is_list)``) and the event sources; or
    None when a node could not start (`result` says why; those started are closed).
    """
    objects, static, wired, sources = {}, {}, {}, []
    for n in live_nodes:
        inst = graph.nodes[n]
        try:
            with _in_node(graph, n, reporter, batch.keys):
                objects[n] = inst.type.func(**dict(inst.params))
        except Exception as e:  # noqa: BLE001 - reported with the node's line, others closed
            result.error = f"{_where(graph, n)}: could not start: {error_text(e)[0]}"
            result.traceback = error_text(e)[1]
            result.stop_reason = "error"
            _close_all(graph, [m for m in live_nodes if m in objects], objects, result, reporter)
            return None
        wired[n] = {}
        for port, ref in inst.inputs.items():
            refs = ref if isinstance(ref, list) else [ref]
            if any(graph.nodes[r.node].type.live for r in refs):
                wired[n][port] = (refs, isinstance(ref, list))
        static[n] = inst.gather_inputs(lambda r: batch.outputs_of(r.node)[r.port],
                                       ports=set(inst.inputs) - set(wired[n]))
        if callable(getattr(objects[n], "poll", None)):
            sources.append(n)
    return objects, static, wired, sources


class Durations:
    """Seconds, many of them, in bounded memory: the summary of a show of any length.

    :attr:`recent` is an ``array('d')`` the loop appends to (as cheap as a list's append, 8
    bytes a value). :meth:`fold` moves it, once it holds ``keep`` values, into a histogram of
    log-spaced bins (1 % wide from 100 ns to 1000 s), so a three-hour show keeps under 30 KB
    per node instead of growing by 1 MB a minute (a list of floats). ``keep`` is the loop's
    fold cadence (1,024 frames, 17 s at 60 fps): a larger buffer is a sawtooth a soak measures
    as growth (16,384 values: 0.27 MB a minute for the 4.5 minutes before each fold). The
    summary is exact until the first fold; after it, percentiles are exact to a bin (1 %),
    the count, mean and max stay exact.
    """

    _EDGES = np.geomspace(1e-7, 1e3, int(np.log(1e10) / np.log(1.01)) + 1)

    def __init__(self, keep: int = 1 << 10):
        self.keep = int(keep)
        self.recent = array("d")
        self._hist = None
        self._n = 0
        self._sum = 0.0
        self._max = -np.inf

    def fold(self, force: bool = False) -> None:
        """Fold :attr:`recent` into the histogram when it holds ``keep`` values (or `force`)."""
        if not self.recent or (len(self.recent) < self.keep and not force):
            return
        x = np.frombuffer(self.recent, dtype=float)
        counts = np.bincount(np.searchsorted(self._EDGES, x), minlength=self._EDGES.size + 1)
        self._hist = counts if self._hist is None else self._hist + counts
        self._n += x.size
        self._sum += float(x.sum())
        self._max = max(self._max, float(x.max()))
        del x
        del self.recent[:]

    def summary(self) -> dict:
        """``{"ticks", "median_ms", "p99_ms", "max_ms", "mean_ms"}`` (``{"ticks": 0}`` when empty)."""
        if self._hist is None:
            ms = np.frombuffer(self.recent, dtype=float) * 1000.0
            if not ms.size:
                return {"ticks": 0}
            return {"ticks": int(ms.size), "median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
                    "max_ms": float(ms.max()), "mean_ms": float(ms.mean())}
        self.fold(force=True)
        cum = np.cumsum(self._hist)
        # a bin's value is its geometric middle (the edges are 1 % apart)
        mids = np.concatenate([[self._EDGES[0]], np.sqrt(self._EDGES[1:] * self._EDGES[:-1]), [self._EDGES[-1]]])

        def pct(q):
            return float(min(mids[np.searchsorted(cum, q / 100.0 * self._n)], self._max) * 1000.0)

        return {"ticks": int(self._n), "median_ms": pct(50), "p99_ms": pct(99), "max_ms": self._max * 1000.0,
                "mean_ms": self._sum / self._n * 1000.0}


class _Loop:
    """The frames of one live run: poll the sources, tick the live nodes, keep to the clock.

    The outcome (frames, stop reason, late and dropped frames, an error naming the node and
    frame) goes into the run's :class:`LiveResult`; the nodes' last outputs stay in `outputs`.
    """

    def __init__(self, graph: Graph, live_nodes, objects, static, wired, sources, result: LiveResult,
                 reporter, *, limit, realtime: bool, status_every_s: float):
        self.graph, self.live_nodes, self.objects, self.static, self.wired = graph, live_nodes, objects, static, wired
        self.sources, self.result, self.reporter = sources, result, reporter
        self.limit, self.realtime, self.status_every_s = limit, realtime, status_every_s
        self.period = 1.0 / result.fps
        self.tick_s = {n: Durations() for n in live_nodes}
        self.wake_late, self.poll_s = Durations(), Durations()
        self.outputs: dict = {}
        # one row per node, resolved once: the per-frame loop does no lookups it can avoid
        self.plan = [(n, objects[n].tick, static[n], [(p, refs, many) for p, (refs, many) in wired[n].items()],
                      _single_port(graph.nodes[n]), self.tick_s[n].recent) for n in live_nodes]
        self.current = None      # the node being polled or ticked, named if it raises
        self.frame_t = 0.0
        self.start = 0.0

    #: how long before a frame's due time the loop stops sleeping and spins on the clock:
    #: a sleep wakes up to a scheduler's tick late on a busy machine, a spin on time
    spin_s = 0.001

    def run(self) -> None:
        """Frames until the limit, a StopLive, Ctrl-C or an error."""
        result, period, limit, realtime = self.result, self.period, self.limit, self.realtime
        n_live = len(self.live_nodes)
        self.reporter.line(f"live: {n_live} live node{'s' * (n_live != 1)} at {result.fps:g} fps"
                           f"{'' if realtime else ' (fast: not paced by the clock)'}"
                           + (f", {limit} frames" if limit is not None else ", Ctrl-C stops"))
        k = 0
        if realtime:
            # what the batch part and the nodes' start made is never garbage: frozen, the
            # collector's full passes skip it (issue 16's breakdown: GC pauses up to 1.9 ms);
            # and a thread that holds the GIL (a browser's stream) hands it back within 0.5 ms
            # instead of Python's 5 ms when a frame is due
            gc.freeze()
            switch = sys.getswitchinterval()
            sys.setswitchinterval(0.0005)
        self.start = start = time.perf_counter()
        clock_token = _LOOP_CLOCK.set((lambda: time.perf_counter() - start) if realtime else (lambda: self.frame_t))
        next_status = start + self.status_every_s
        clock, spin, wake_late, poll_s = time.perf_counter, self.spin_s, self.wake_late.recent, self.poll_s.recent
        try:
            while limit is None or k < limit:
                t = self.frame_t = k * period
                if realtime:
                    due = start + t
                    wait = due - clock()
                    if wait > spin:
                        time.sleep(wait - spin)
                    now = clock()
                    while now < due:
                        now = clock()
                    wake_late.append(now - due)
                p0 = clock()
                events, stop = self._poll(t)
                poll_s.append(clock() - p0)
                stop = self._tick(t, events) or stop
                self.current = None
                k += 1
                result.frames += 1
                if not result.frames & 1023:
                    self._fold()
                if stop is not None:
                    result.stop_reason = f"stopped by {stop}"
                    break
                now = time.perf_counter()
                if realtime:
                    k = self._skip_missed(now, k)
                if now >= next_status:
                    next_status = now + self.status_every_s
                    self.reporter.status(f"live: frame {result.frames} t={t:.1f}s, {result.dropped_frames} dropped")
            else:
                result.stop_reason = f"{limit} frames"
        except KeyboardInterrupt:
            result.stop_reason = "interrupted (Ctrl-C)"
        except Exception as e:  # noqa: BLE001 - one node failed: stop, close everything, report
            msg, tb = error_text(e)
            if self.current:
                msg = f"{_where(self.graph, self.current)}, frame {k} (t={k * period:.3f}s): {msg}"
            result.error, result.traceback = msg, tb
            result.stop_reason = "error"
        result.seconds = time.perf_counter() - start
        _LOOP_CLOCK.reset(clock_token)
        if realtime:
            sys.setswitchinterval(switch)
            gc.unfreeze()

    def _poll(self, t: float):
        """Poll every event source: (the frame's events sorted by time, a source's stop or None)."""
        stop, events = None, []
        for n in self.sources:
            self.current = n
            try:
                got = self.objects[n].poll(t) or []
            except StopLive as s:
                stop, got = str(s) or f"{n} stopped", []
            for item in got:
                # a source may stamp its own arrival time: (t, payload)
                if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], (int, float)):
                    events.append(LiveEvent(float(item[0]), n, item[1], True))
                else:
                    events.append(LiveEvent(t, n, item))
        events.sort(key=lambda e: e.t)
        return events, stop

    def _tick(self, t: float, events: list):
        """Tick every live node in order, each on this frame's upstream outputs; a StopLive's
        reason ends the frame (the nodes after it do not tick), else None."""
        outputs, nodes, reporter = self.outputs, self.graph.nodes, self.reporter
        clock, set_node, reset_node = time.perf_counter, current_node.set, current_node.reset
        for n, tick, fixed, links, single, times in self.plan:
            self.current = n
            ins = dict(fixed)
            for port, refs, many in links:
                vals = [outputs[r.node][r.port] for r in refs]
                ins[port] = vals if many else vals[0]
            t0 = clock()
            token = set_node((reporter, n))      # 0.1 us: `note` and `progress` name the node
            try:
                value = tick(t, events, **ins)
            except StopLive as s:
                return str(s) or f"{n} stopped"
            finally:
                reset_node(token)
                times.append(clock() - t0)
            outputs[n] = {single: value} if single else nodes[n].type.as_outputs(value)
        return None

    def _skip_missed(self, now: float, k: int) -> int:
        """In real time, count a late frame and skip the frames already past due: the next k."""
        behind = now - (self.start + k * self.period)
        if behind > 0:
            self.result.late_frames += 1
            skip = int(behind // self.period)
            if self.limit is not None:
                skip = min(skip, self.limit - k)    # frames past the end were never due
            if skip:
                self.result.dropped_frames += skip
                k += skip
        return k

    def _fold(self) -> None:
        for d in (*self.tick_s.values(), self.wake_late, self.poll_s):
            d.fold()

    def record_stats(self) -> None:
        """Each live node's last outputs and tick times (ms) into the result, and the pacing."""
        for n in self.live_nodes:
            if n in self.outputs:
                self.result.final[n] = self.outputs[n]
            self.result.stats[n] = self.tick_s[n].summary()
        self.result.pacing = {"wake_late": self.wake_late.summary(), "poll": self.poll_s.summary()}


def _close_all(graph, live_nodes, objects, result: LiveResult, reporter, static=None, wired=None):
    """close() every started live node in topological order; errors are collected, not raised.

    Producers close first so that what they still hold reaches their consumers: a close()
    that declares some of the node's input ports receives them, with each upstream live
    node's *final* output (what its own close() returned, else its last tick's). A
    streaming predictor flushes its look-ahead in close(), and the recorder after it gets
    those last frames in its own close() instead of losing them.
    """
    import inspect

    static, wired = static or {}, wired or {}
    for n in live_nodes:
        close = getattr(objects.get(n), "close", None)
        if not callable(close):
            continue
        try:
            wants = set(inspect.signature(close).parameters)
            kwargs = {p: v for p, v in static.get(n, {}).items() if p in wants}
            for port, (refs, many) in wired.get(n, {}).items():
                if port in wants and all(r.node in result.final for r in refs):
                    vals = [result.final[r.node][r.port] for r in refs]
                    kwargs[port] = vals if many else vals[0]
            with _in_node(graph, n, reporter, result.batch.keys):
                value = close(**kwargs)
            if value is not None:
                result.final[n] = graph.nodes[n].type.as_outputs(value)
        except Exception as e:  # noqa: BLE001
            msg, tb = error_text(e)
            text = f"{_where(graph, n)}: close() failed: {msg}"
            result.error = text if result.error is None else f"{result.error}\n{text}"
            result.traceback = result.traceback or tb
            reporter.line(text)


def _run_after(graph, after_nodes, result: LiveResult, reporter):
    """Run the after part once on the live nodes' final outputs (uncached)."""
    from .execute import NodeRecord

    for n in after_nodes:
        inst = graph.nodes[n]
        rec = result.after[n] = NodeRecord(n, inst.type.name, location=f"{inst.loc.file}:{inst.loc.line}")
        missing = []

        def value_of(r):
            if r.node in result.final:
                return result.final[r.node].get(r.port)
            if r.node in result.after_values:
                return result.after_values[r.node][r.port]
            if r.node in result.after or graph.nodes[r.node].type.live:
                missing.append(r.node)
                return None
            return result.batch.outputs_of(r.node)[r.port]

        ins = inst.gather_inputs(value_of)
        if missing:
            rec.status = "skipped"
            rec.error = f"skipped: upstream {', '.join(sorted(set(missing)))} produced no output"
        else:
            t0 = time.perf_counter()
            try:
                result.after_values[n] = run_node(inst, ins)
                rec.status = "ran"
            except Exception as e:  # noqa: BLE001 - reported per node
                rec.status = "failed"
                rec.error, rec.traceback = error_text(e)
            rec.seconds = time.perf_counter() - t0
        reporter.line(f"after: {rec.status:<6} {n} ({rec.type}) {rec.seconds:.2f}s"
                      + (f"\n    {rec.location}: {rec.error}" if rec.error else ""))


def _rounded(stats: dict) -> dict:
    return {n: {k: (round(v, 4) if isinstance(v, float) else v) for k, v in st.items()} for n, st in stats.items()}


def write_live_report(result: LiveResult, out_dir: Path) -> Path:
    """Write ``live.json`` and ``runs/<graph>.live.json`` (and the batch part's ``run.json``)
    under `out_dir`."""
    from .api import report_stem, write_run_report

    write_run_report(result.batch, out_dir)
    doc = {"graph": result.graph.name, "file": result.graph.file, "params": result.graph.params,
           "ok": result.ok, "fps": result.fps, "frames": result.frames, "seconds": round(result.seconds, 4),
           "dropped_frames": result.dropped_frames, "late_frames": result.late_frames,
           "stop_reason": result.stop_reason, "error": result.error,
           "tick_ms": _rounded(result.stats), "pacing_ms": _rounded(result.pacing),
           "after": [r.to_json() for r in result.after.values()]}
    path = Path(out_dir) / "live.json"
    text = json.dumps(doc, indent=1, default=str)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    # as run.json: several graphs may share one output folder, each keeps its own copy
    with atomic_path(Path(out_dir) / "runs" / f"{report_stem(result.graph.name)}.live.json") as tmp:
        tmp.write_text(text)
    return path
