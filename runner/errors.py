"""Errors of the graph engine.

Validation collects every problem of a graph before any node runs and raises them together
as one :class:`GraphError`; each :class:`Diagnostic` names the file and line, the node and the
port or parameter it is about.
"""
from __future__ import annotations

from dataclasses import dataclass, field


class KaguraError(Exception):
    """Base class of every error kagura raises on purpose."""


@dataclass(frozen=True)
class Diagnostic:
    """One problem found in a graph file."""

    message: str
    file: str | None = None
    line: int | None = None
    node: str | None = None
    port: str | None = None
    #: chain of (file, line, node) of the subgraph nodes that include `file`, outermost first
    via: tuple = field(default=())

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else (self.file or "<graph>")
        what = []
        if self.node:
            what.append(f"node '{self.node}'")
        if self.port:
            what.append(f"'{self.port}'")
        head = f"{where}: " + (", ".join(what) + ": " if what else "")
        chain = "".join(f"\n    included from {f}:{ln} (node '{n}')" for f, ln, n in self.via)
        return head + self.message + chain


class GraphError(KaguraError):
    """A graph file is invalid; `diagnostics` lists every problem found."""

    def __init__(self, diagnostics: list[Diagnostic]):
        self.diagnostics = list(diagnostics)
        n = len(self.diagnostics)
        lines = [f"{n} error{'s' if n != 1 else ''} in graph:"]
        lines += [f"  {d}" for d in self.diagnostics]
        super().__init__("\n".join(lines))


class InputError(KaguraError, ValueError):
    """Bad user input found by a domain function: the message names the file, line or frame and
    what is wrong. The executor reports it as the user's mistake (no traceback); any other
    exception from a node is reported as a bug. A ValueError too, so code that catches
    ValueError around numeric work keeps working."""


class NodeFailed(KaguraError):
    """A node raised while running (carried in the run report, not raised to the caller)."""


class CacheCorrupt(KaguraError):
    """A cache entry failed verification; it is moved aside and recomputed."""
