"""The headless Chromium the browser tests share (Debian's chromium driven by playwright; never
`playwright install`, which downloads a browser)."""
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")


def launch(p, args):
    """A headless Debian chromium from playwright `p` with command-line `args`."""
    return p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=args)


@pytest.fixture(scope="module")
def playwright():
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="needs the playwright package (pip install playwright)")
    with sync_api.sync_playwright() as p:
        yield p


@pytest.fixture(scope="session")
def aiko_takes():
    """{song: take} of aiko singing song_a (train) and song_b, from the seeded demo generator
    (several seconds to make): shared by the view tests, which only read them."""
    from kagura.nodes.face.synthetic import demo_takes

    return {t.meta["song"]: t for t in demo_takes(singers=["aiko"], tempo_test=False)}


@pytest.fixture(scope="session")
def causal_model(aiko_takes):
    """Plumbing, not accuracy: a short training on song_a of the causal model kind the live
    graphs use (no look-ahead); the tests only read it."""
    from kagura.nodes.face.singing import train_singing

    return train_singing([aiko_takes["song_a"]], epochs=2, hidden=16, layers=2, threads=1, look_ahead_s=0.0)
