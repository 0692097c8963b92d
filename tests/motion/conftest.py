"""Shared fixtures of the motion tests: the demo library and its transition table, built once."""
from pathlib import Path

import pytest

from kagura.nodes.core.types import MotionClip

SHARED_BVH = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "bvh"


def shared_bvh(name: str) -> Path:
    """A CMU dance from ../shared/data/bvh, or skip the test that needs it."""
    p = SHARED_BVH / name
    if not p.is_file():
        pytest.skip(f"needs ../shared/data/bvh/{name} (the project's real-data folder)")
    return p


@pytest.fixture(scope="session")
def demo_clips():
    from kagura.nodes.motion.demo import demo_library

    return [MotionClip(**d) for d in demo_library()]


@pytest.fixture(scope="session")
def demo_lib(demo_clips):
    from kagura.nodes.motion.library import build_library
    from kagura.nodes.motion.types import MotionLibrary

    return MotionLibrary(**build_library(demo_clips, name="demo"))


@pytest.fixture(scope="session")
def demo_table(demo_lib):
    from kagura.nodes.motion.library import transition_table
    from kagura.nodes.motion.types import TransitionTable

    return TransitionTable(**transition_table(demo_lib))
