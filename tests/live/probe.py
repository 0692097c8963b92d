"""A live node for tests and benchmarks: when each frame's applied actions reached the end of the chain."""
from __future__ import annotations

import time

from kagura.runner import node

#: (time.perf_counter(), [action dicts]) per frame that applied actions
PROBE: list = []


@node("testlive.probe", version=1, output="seen")
class Probe:
    """Test only: the wall-clock time each frame's applied actions reached the end of the chain."""

    def __init__(self):
        PROBE.clear()

    def tick(self, t: float, events: list, frame: dict) -> int:
        if frame["actions"]:
            PROBE.append((time.perf_counter(), [dict(a) for a in frame["actions"]]))
        return len(PROBE)
