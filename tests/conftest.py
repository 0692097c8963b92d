import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
# node types used only by the engine's tests, also in subprocesses and dask workers
os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.runner.testnodes"]))
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH", "")]))
import tests.runner.testnodes  # noqa: E402,F401


@pytest.fixture
def cache_dir(tmp_path):
    d = tmp_path / "cache"
    d.mkdir()
    return d


@pytest.fixture(scope="session")
def dance_live_cache(tmp_path_factory):
    """A template cache holding graphs/dance_live.yaml's batch part (tests/support/warm.py),
    computed once per session; a test copies it with ``warm_cache(dance_live_cache, dest)``."""
    from tests.support.warm import build_dance_live_cache

    return build_dance_live_cache(tmp_path_factory.mktemp("dance_live_warm"))


@pytest.fixture(scope="session")
def aiko_takes():
    """{song: take} of aiko singing song_a (train) and song_b, from the seeded demo generator
    (several seconds to make): shared by the tests that only read them (tests/face has its own)."""
    from kagura.nodes.face.synthetic import demo_takes

    return {t.meta["song"]: t for t in demo_takes(singers=["aiko"], tempo_test=False)}


@pytest.fixture(scope="session")
def causal_model(aiko_takes):
    """Plumbing, not accuracy: a short training on song_a of the causal model kind the live
    graphs use (no look-ahead); the tests only read it."""
    from kagura.nodes.face.singing import train_singing

    return train_singing([aiko_takes["song_a"]], epochs=2, hidden=16, layers=2, threads=1, look_ahead_s=0.0)
