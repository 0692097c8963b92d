import numpy as np
import pytest


@pytest.fixture(scope="session")
def aiko_takes():
    """aiko singing song_a (train) and song_b (test), from the seeded demo generator."""
    from kagura.nodes.face.synthetic import demo_takes

    takes = demo_takes(singers=["aiko"], tempo_test=False)
    return {t.meta["song"]: t for t in takes}


@pytest.fixture(scope="session")
def small_model(aiko_takes):
    """A quickly trained full model (few epochs, small network): for plumbing tests, not accuracy."""
    from kagura.nodes.face.singing import train_singing

    return train_singing([aiko_takes["song_a"]], epochs=2, hidden=16, layers=2, threads=1)
