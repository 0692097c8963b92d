"""A live source of demo DanceDJ frames, for the view's graph test (registered on import)."""
from __future__ import annotations

import threading
from typing import Annotated

from kagura.runner import Param, StopLive, node


@node("test_view.demo_frames", version=1, output="frame")
class DemoFrames:
    """Frames of the engine-driven demo set (tests/view/frames.py), one per tick."""

    def __init__(self, *, fps: Annotated[float, Param("frame rate of the set")] = 60.0):
        from .frames import DemoSet

        self.set = DemoSet(fps=fps)

    def tick(self, t: float, events: list) -> dict:
        return self.set.frame()



#: set by a test to end a real-time show at a moment it chooses (a page under load takes its time)
STOP = threading.Event()


@node("test_view.until_stopped", version=1, output="frames")
class UntilStopped:
    """Ends the loop (StopLive) once :data:`STOP` is set; outputs the frames ticked so far."""

    def __init__(self):
        self.n = 0

    def tick(self, t: float, events: list) -> int:
        if STOP.is_set():
            raise StopLive("the test ended the show")
        self.n += 1
        return self.n
