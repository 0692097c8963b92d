"""Node types for the engine's own tests (loaded with KAGURA_PLUGINS=tests.runner.testnodes)."""
from __future__ import annotations

import time
from typing import Annotated, Literal, NamedTuple

import numpy as np

from kagura.runner.errors import InputError
from kagura.runner import InputFile, OutputFile, Param, atomic_path, node
from kagura.runner.types import File
from kagura.nodes.core.types import Track


@node("test.const", output="value")
def const(*, value: Annotated[float, Param("a number", ge=-100, le=100)] = 1.0) -> float:
    """Emit a number."""
    return float(value)


@node("test.add", output="value")
def add(a: float, b: float, *, delay: Annotated[float, Param("seconds to sleep", ge=0)] = 0.0) -> float:
    """a + b, after an optional sleep (to observe parallel branches)."""
    time.sleep(delay)
    return a + b


class Stats(NamedTuple):
    mean: float
    track: Track


@node("test.stats")
def stats(values: list[float], *, mode: Annotated[Literal["plain", "squared"], Param("how")] = "plain") -> Stats:
    """Mean of numbers and a one-channel track of them."""
    v = np.asarray(values, float) ** (2 if mode == "squared" else 1)
    return Stats(float(v.mean()), Track(30.0, ["v"], v[:, None]))


@node("test.fail", output="value")
def fail(a: float, *, message: str = "bad frame 3 in input.csv") -> float:
    """Always raises InputError."""
    raise InputError(message)


@node("test.big", output="track")
def big(*, megabytes: Annotated[int, Param("size of the output", ge=1)] = 1, seed: int = 0) -> Track:
    """A large random track (to make cache writes take time)."""
    n = megabytes * 2**20 // 8
    return Track(60.0, ["x"], np.random.default_rng(seed).random((n, 1)))


@node("test.read_text", output="value")
def read_text(*, path: Annotated[str, InputFile("a text file holding a number")]) -> float:
    """The number in a text file."""
    return float(open(path).read())


@node("test.write_text", output="file")
def write_text(value: float, *, path: Annotated[str, OutputFile("where to write")]) -> File:
    """Write a number to a text file."""
    with atomic_path(path) as tmp:
        tmp.write_text(f"{value}\n")
    return File(path)


@node("test.track_sum", output="value")
def track_sum(track: Track) -> float:
    """Sum of a track's values."""
    return float(track.values.sum())


@node("test.live_gain", output="value")
class LiveGain:
    """A live node: multiplies its input by a gain that MIDI events change."""

    def __init__(self, *, gain: Annotated[float, Param("initial gain")] = 1.0):
        self.gain = gain

    def tick(self, t: float, events: list, value: float) -> float:
        for e in events:
            self.gain = e.message
        return value * self.gain


@node("test.loop", output="value")
def loop(*, steps: int = 3, step_s: float = 0.0) -> float:
    """Count with progress reporting."""
    from kagura.runner import progress

    n = 0
    for _ in progress(range(steps), desc="counting"):
        time.sleep(step_s)
        n += 1
    return float(n)


@node("test.live_source", output="count")
class LiveSource:
    """An event source: delivers `values` one per `every` frames, then stops the loop (if asked)."""

    def __init__(self, *, values: list = (), every: int = 1, stop_when_done: bool = True,
                 stamped: bool = False):
        self.pending = list(values)
        self.every = max(1, int(every))
        self.stop_when_done = stop_when_done
        self.stamped = stamped
        self.polls = 0
        self.sent = 0

    def poll(self, now: float) -> list:
        from kagura.runner import StopLive

        self.polls += 1
        if not self.pending:
            if self.stop_when_done:
                raise StopLive("the test source played out")
            return []
        if (self.polls - 1) % self.every:
            return []
        self.sent += 1
        v = self.pending.pop(0)
        return [(now - 0.001, v)] if self.stamped else [v]

    def tick(self, t: float, events: list) -> int:
        return self.sent


@node("test.live_recorder", output="rows")
class LiveRecorder:
    """A sink: keeps (t, value, events seen) per frame; close() returns the list as its final output."""

    def __init__(self, *, fail_at: Annotated[int, Param("raise on this frame (-1: never)")] = -1,
                 fail_on_close: bool = False, slow_ms: float = 0.0):
        self.rows = []
        self.fail_at = fail_at
        self.fail_on_close = fail_on_close
        self.slow_ms = slow_ms
        self.closed = False

    def tick(self, t: float, events: list, value: float) -> list:
        if len(self.rows) == self.fail_at:
            raise InputError(f"frame {len(self.rows)}: the recorder was told to fail")
        if self.slow_ms:
            time.sleep(self.slow_ms / 1000)
        self.rows.append([t, value, [(e.t, e.source, e.message) for e in events]])
        return self.rows

    def close(self):
        self.closed = True
        if self.fail_on_close:
            raise RuntimeError("close failed on purpose")
        return [list(r) for r in self.rows]


@node("test.live_clock", output="stamps")
class LiveClock:
    """A live node that notes the wall clock (time.perf_counter) at each tick: frame pacing."""

    def __init__(self):
        self.stamps = []

    def tick(self, t: float, events: list, value: float) -> list:
        self.stamps.append(time.perf_counter())
        return self.stamps


@node("test.live_flusher", output="value")
class LiveFlusher:
    """Holds back its last input (a look-ahead) and releases it only in close()."""

    def __init__(self):
        self.held = None

    def tick(self, t: float, events: list, value: float) -> float:
        out, self.held = self.held, value
        return -1.0 if out is None else out

    def close(self):
        return self.held + 1000.0     # the flushed value


@node("test.live_collector", output="values")
class LiveCollector:
    """Collects its input every tick, and in close() also the upstream's final value."""

    def __init__(self):
        self.values = []

    def tick(self, t: float, events: list, value: float) -> list:
        self.values.append(value)
        return self.values

    def close(self, value: float | None = None):
        if value is not None:
            self.values.append(value)
        return list(self.values)


@node("test.live_talker", output="value")
class LiveTalker:
    """Says something through `note` when it starts, on its first tick and when it closes."""

    def __init__(self):
        from kagura.runner import note

        note("starting")
        self.said = False

    def tick(self, t: float, events: list, value: float) -> float:
        from kagura.runner import note

        if not self.said:
            note(f"first tick at t={t}")
            self.said = True
        return value

    def close(self):
        from kagura.runner import note, provenance

        note(f"closing, provenance node {provenance()['node']}")


@node("test.live_looptime", output="pairs")
class LiveLoopTime:
    """Notes (t, kagura.runner.loop_time()) at each tick."""

    def __init__(self):
        self.pairs = []

    def tick(self, t: float, events: list, value: float) -> list:
        from kagura.runner import loop_time

        self.pairs.append((t, loop_time()))
        return self.pairs
