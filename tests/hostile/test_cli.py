"""The newcomer's path: `make bench` from a fresh clone, one cache for make and the CLI,
progress a user can read."""
import os
import re
import shutil
import subprocess
import sys

import pytest

from .conftest import REPO, kagura, write_graph

pytestmark = pytest.mark.timeout(120)


def _fresh_clone(tmp_path):
    """The Makefile in a folder as a clone has it (no out/, no .cache/), with a built venv
    whose python is this one and a benchmark standing in for the real ones."""
    clone = tmp_path / "clone"
    (clone / "tests" / "benchmarks").mkdir(parents=True)
    for f in ("Makefile", "pyproject.toml", "setup.py"):
        shutil.copy(REPO / f, clone / f)
    (clone / ".deps-stamp").touch()
    (clone / ".venv" / "bin").mkdir(parents=True)
    (clone / ".venv" / "bin" / "python").symlink_to(sys.executable)
    (clone / ".venv" / ".installed").touch()
    (clone / "tests" / "benchmarks" / "bench_tiny.py").write_text(
        "import json, sys\njson.dump({'ok': 1}, open(sys.argv[sys.argv.index('--json') + 1], 'w'))\n")
    # a stand-in CLI that says which cache it was given
    kag = clone / ".venv" / "bin" / "kagura"
    kag.write_text('#!/bin/sh\necho "KAGURA_CACHE=${KAGURA_CACHE:-unset}"\n')
    kag.chmod(0o755)
    return clone


def test_make_bench_works_from_a_fresh_clone(tmp_path):
    clone = _fresh_clone(tmp_path)
    r = subprocess.run(["make", "bench"], cwd=clone, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (clone / "out" / "bench" / "bench_tiny.json").read_text() == '{"ok": 1}'


def test_make_demo_uses_the_clis_own_cache(tmp_path):
    clone = _fresh_clone(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "KAGURA_CACHE"}
    r = subprocess.run(["make", "demo", "DEMO_GRAPHS=graphs/hello.yaml", "DEMO_LIVE_GRAPHS="], cwd=clone,
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "KAGURA_CACHE=unset" in r.stdout           # the default cache, as a plain `kagura run`
    # and `kagura cache info` names the one in use and where it comes from
    home = tmp_path / "home"
    info = kagura("cache", "info", env={"HOME": str(home), "XDG_CACHE_HOME": "", "KAGURA_CACHE": ""})
    assert info.returncode == 0, info.stderr
    assert f"cache: {home / '.cache' / 'kagura'} (from the user cache dir)" in info.stdout
    info = kagura("cache", "info", env={"KAGURA_CACHE": str(tmp_path / "kc")})
    assert f"cache: {tmp_path / 'kc'} (from $KAGURA_CACHE)" in info.stdout


def test_progress_shows_at_the_first_step_and_counts_the_nodes_own_time(tmp_path):
    # a 2 s node first, then one whose first step takes 1 s: its lines appear at once (0/2)
    # and show its own time (about 1 s), not the run's (3 s)
    g = write_graph(tmp_path / "g.yaml", """\
        kagura: 1
        nodes:
          a: {type: test.const}
          b: {type: test.add, inputs: {a: a.value, b: a.value}, params: {delay: 2.0}}
          c: {type: hostile.slow_start, inputs: {a: b.value}, params: {first_step_s: 1.0}}
        """)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o", "-j", "1",
               env={"KAGURA_PLUGINS": "tests.runner.testnodes,tests.hostile.progressnodes"})
    assert r.returncode == 0, r.stderr
    lines = re.findall(r"  c: epochs (\d)/2 \((\d+\.\d)s\)", r.stderr)
    assert lines[0] == ("0", "0.0"), r.stderr
    assert lines[-1][0] == "2" and 0.9 <= float(lines[-1][1]) < 1.9, r.stderr
