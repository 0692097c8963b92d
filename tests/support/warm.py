"""graphs/dance_live.yaml's batch part computed once per test session (tests only).

Every live DanceDJ test starts its show from the same batch part: the six demo dances, their
beat tracking, the library analysis and the transition table. Computed afresh per test module
that is 4-5 s of the suite each (11 s in a new process, with librosa's import). The session's
fixture ``dance_live_cache`` (tests/conftest.py) computes it once, by the real graph through
the real runner, into a template cache; :func:`warm_cache` gives a test module its own copy,
so what one module's shows add to its cache never reaches another's.

The nodes whose parameters name an output file (the set's music, the demo performance, the
music's beat grid) are keyed by that path and so still run in each module's own output folder.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from kagura.runner.api import open_cache
from kagura.runner.live import run_live
from kagura.runner.spec import load_graph

DANCE_LIVE = Path(__file__).resolve().parents[2] / "graphs" / "dance_live.yaml"


def build_dance_live_cache(folder: Path) -> Path:
    """Run dance_live's batch part (and one frame) into the cache ``folder / "cache"``; return it."""
    cache = folder / "cache"
    r = run_live(load_graph(DANCE_LIVE, {"view_port": 0}, out_dir=folder / "out"), open_cache(cache), frames=1,
                 realtime=False)
    assert r.ok, (r.error, r.traceback)
    assert {n: r.batch.records[n].status for n in ("dances", "beats", "library", "table")} == \
        dict.fromkeys(("dances", "beats", "library", "table"), "ran")
    return cache


def warm_cache(template: Path, dest: Path) -> Path:
    """A copy of the cache `template` at `dest` (which must not exist yet); returns `dest`."""
    shutil.copytree(template, dest, symlinks=True)
    return dest
