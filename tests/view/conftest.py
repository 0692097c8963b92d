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

