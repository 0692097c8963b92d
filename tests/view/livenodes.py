"""A live source of demo DanceDJ frames, for the view's graph test (registered on import)."""
from __future__ import annotations

from typing import Annotated

from kagura.runner import Param, node


@node("test_view.demo_frames", version=1, output="frame")
class DemoFrames:
    """Frames of the engine-driven demo set (tests/view/frames.py), one per tick."""

    def __init__(self, *, fps: Annotated[float, Param("frame rate of the set")] = 60.0):
        from .frames import DemoSet

        self.set = DemoSet(fps=fps)

    def tick(self, t: float, events: list) -> dict:
        return self.set.frame()

