"""Progress reporting: a bar on a terminal, plain lines when not a TTY (CI, farm logs).

Nodes call :func:`progress` around long loops; the runner routes it to the current node's
reporter (a context variable, so parallel branches do not mix their bars).
"""
from __future__ import annotations

import contextvars
import sys
import threading
import time

__all__ = ["progress", "note", "provenance", "Reporter", "current_node", "current_run_info"]

current_node: contextvars.ContextVar = contextvars.ContextVar("kagura_current_node", default=None)
#: facts about the node run in progress (graph, node, node type, cache key), for provenance
current_run_info: contextvars.ContextVar = contextvars.ContextVar("kagura_run_info", default=None)


def provenance() -> dict:
    """Graph name and file, node name and type, cache key of the node now running (empty
    strings outside a run), plus the kagura version: what writers stamp on their outputs."""
    from kagura import __version__

    info = dict(current_run_info.get() or {})
    for k in ("graph", "graph_file", "node", "node_type", "cache_key"):
        info.setdefault(k, "")
    info["version"] = __version__
    return info


class Reporter:
    """Prints node events and in-node progress to a stream."""

    def __init__(self, stream=None, *, tty: bool | None = None, quiet: bool = False):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.quiet = quiet
        self.lock = threading.Lock()
        self._last_plain: dict = {}
        self._bar_shown = False
        self._node_t0: dict = {}

    def node_started(self, node: str) -> None:
        """Mark `node`'s start: its progress lines show time since then, not since the run's."""
        self._node_t0[node] = time.monotonic()

    def _write(self, text: str):
        with self.lock:
            if self._bar_shown:
                self.stream.write("\r\033[K")
                self._bar_shown = False
            self.stream.write(text + "\n")
            self.stream.flush()

    def line(self, text: str):
        if not self.quiet:
            self._write(text)

    def status(self, text: str, *, plain_every_s: float = 10.0):
        """A status line that replaces itself on a terminal (the live loop's frame counter);
        when not a TTY, a plain line at most every `plain_every_s` seconds."""
        if self.quiet:
            return
        if self.tty:
            with self.lock:
                self.stream.write("\r\033[K" + text[:200])
                self.stream.flush()
                self._bar_shown = True
            return
        now = time.monotonic()
        if now - self._last_plain.get(("status",), -1e9) >= plain_every_s:
            self._last_plain[("status",)] = now
            self._write(text)

    def update(self, node: str, desc: str, done: int, total: int | None, started: float):
        """`done` of `total` steps of `desc` in `node`, whose steps began at `started`
        (monotonic): the time shown is the node's own, the ETA the steps' rate."""
        if self.quiet:
            return
        now = time.monotonic()
        elapsed = now - self._node_t0.get(node, started)
        if self.tty:
            if total:
                frac = min(done / total, 1.0)
                bar = "#" * int(frac * 24) + "-" * (24 - int(frac * 24))
                eta = (now - started) * (1 / frac - 1) if frac > 0 else 0
                text = f"  {node}: {desc} [{bar}] {done}/{total} {elapsed:.0f}s eta {eta:.0f}s"
            else:
                text = f"  {node}: {desc} {done} {elapsed:.0f}s"
            with self.lock:
                self.stream.write("\r\033[K" + text[:200])
                self.stream.flush()
                self._bar_shown = True
        else:
            # plain lines: the first (0 steps: the node is at work), then at most one every
            # 5 s per node, plus the last step
            key = (node, desc)
            last = self._last_plain.get(key, -1e9)
            if now - last >= 5 or (total and done >= total):
                self._last_plain[key] = now
                tot = f"/{total}" if total else ""
                self._write(f"  {node}: {desc} {done}{tot} ({elapsed:.1f}s)")


class _Progress:
    def __call__(self, iterable, total: int | None = None, desc: str = "working"):
        """Iterate `iterable`, reporting progress to the current node's reporter."""
        if total is None:
            try:
                total = len(iterable)
            except TypeError:
                total = None
        cb = self.callback(desc, total)
        done = 0
        for item in iterable:
            yield item
            done += 1
            cb(done)

    def callback(self, desc: str, total: int | None = None):
        """A ``callable(done)`` reporting `done` of `total` steps (for domain functions)."""
        ctx = current_node.get()
        started = time.monotonic()
        if ctx is None:
            return lambda done: None
        reporter, node = ctx
        reporter.update(node, desc, 0, total, started)
        return lambda done: reporter.update(node, desc, done, total, started)


progress = _Progress()


def note(text: str) -> None:
    """Tell the user something from inside a node (a URL to open, a count worth knowing).

    The line goes through the run's reporter, prefixed with the node's name, so it does not
    tear a progress bar apart and ``--quiet`` silences it; outside a run it goes to stderr.
    """
    ctx = current_node.get()
    if ctx is None:
        print(text, file=sys.stderr, flush=True)
        return
    reporter, node = ctx
    reporter.line(f"  {node}: {text}")
