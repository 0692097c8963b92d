"""Fixtures of the farm tests: the farmtest node types everywhere, markers, a shared LocalCluster."""
import os
import shutil
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
TOY = REPO / "tests" / "farm" / "graphs" / "toy.yaml"
# set before any cluster starts: worker processes inherit the environment when spawned
os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.farm.farm_nodes"]))
MARKERS = Path(tempfile.mkdtemp(prefix="kagura-farm-markers-"))
os.environ["KAGURA_FARMTEST_MARKERS"] = str(MARKERS)
import tests.farm.farm_nodes  # noqa: E402,F401


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(MARKERS, ignore_errors=True)


@pytest.fixture
def markers():
    """The marker folder, emptied: `<cache key>.<pid>.start|end` per train/predict run."""
    for p in MARKERS.iterdir():
        p.unlink()
    return MARKERS


def marker_index(folder: Path) -> dict:
    """{cache key: {"start": [pid, ...], "end": [pid, ...]}}"""
    out = {}
    for p in folder.iterdir():
        key, pid, what = p.name.split(".")
        out.setdefault(key, {"start": [], "end": []})[what].append(int(pid))
    return out


def number_files(folder: Path, n: int, start: float = 0.0) -> list[Path]:
    """`n` text files, each holding one number: the per-instance inputs of the toy graph."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = folder / f"song{i:02d}.txt"
        p.write_text(f"{start + 0.25 * i}\n")
        paths.append(p)
    return paths


def wait_for(cond, timeout: float, what: str, poll: float = 0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:.0f}s waiting for {what}")


@pytest.fixture(scope="module")
def scheduler():
    """The address of a LocalCluster (2 worker processes) shared by one test module."""
    import warnings

    from distributed import LocalCluster

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()
