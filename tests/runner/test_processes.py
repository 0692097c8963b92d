"""Real processes on one cache: SIGKILL mid-write, two concurrent runs, third-party node packages."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest


def kagura_cmd(*args):
    return [sys.executable, "-m", "kagura", *map(str, args)]


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip())
    return p


def test_sigkill_while_writing_the_cache_leaves_nothing_trusted(tmp_path, cache_dir):
    g = write(tmp_path, "g.yaml", """
        kagura: 1
        nodes:
          big: {type: test.big, params: {megabytes: 400}}
          s: {type: test.track_sum, inputs: {track: big.track}}
    """)
    proc = subprocess.Popen(kagura_cmd("run", g, "--cache", cache_dir, "--out", tmp_path / "o"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    tmp = cache_dir / "tmp"
    deadline = time.monotonic() + 120
    # wait until the entry's arrays are being written into tmp/, then kill -9
    while time.monotonic() < deadline and not any(p.stat().st_size > 0 for p in tmp.rglob("*.npz")):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not list((cache_dir / "entries").rglob("manifest.json")), "a partial entry was published"
    # a later run recomputes everything and succeeds
    done = subprocess.run(kagura_cmd("run", g, "--cache", cache_dir, "--out", tmp_path / "o"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "o" / "run.json").read_text())
    assert {r["node"]: r["status"] for r in report["nodes"]} == {"big": "ran", "s": "ran"}
    # and the stale temp dir of the killed run is what `cache gc` cleans (it is never read)
    assert list(tmp.iterdir())


def test_two_concurrent_runs_share_one_cache(tmp_path, cache_dir):
    g = write(tmp_path, "g.yaml", """
        kagura: 1
        nodes:
          big: {type: test.big, params: {megabytes: 40, seed: 3}}
          s: {type: test.track_sum, inputs: {track: big.track}, outputs: [value]}
          c: {type: test.const, params: {value: 2}}
          d: {type: test.add, inputs: {a: c.value, b: s.value}, params: {delay: 0.3}}
    """)
    procs = [subprocess.Popen(kagura_cmd("run", g, "--cache", cache_dir, "--out", tmp_path / f"o{i}"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    reports = [json.loads((tmp_path / f"o{i}" / "run.json").read_text()) for i in range(2)]
    keys = [{r["node"]: r["key"] for r in rep["nodes"]} for rep in reports]
    assert keys[0] == keys[1]
    assert len(list((cache_dir / "entries").rglob("manifest.json"))) == 4
    # a third run finds every entry valid
    third = subprocess.run(kagura_cmd("run", g, "--cache", cache_dir, "--out", tmp_path / "o3"),
                           capture_output=True, text=True, timeout=120)
    assert third.returncode == 0 and "0 ran, 4 cached" in third.stderr


def test_third_party_node_package_registers_through_entry_points(tmp_path):
    site = tmp_path / "site"
    (site / "studio_nodes").mkdir(parents=True)
    (site / "studio_nodes" / "__init__.py").write_text(textwrap.dedent('''
        from kagura.runner import node

        @node("studio.triple", output="value")
        def triple(x: float) -> float:
            """Three times x (a studio's own node)."""
            return 3 * x
    '''))
    dist = site / "studio_nodes-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: studio-nodes\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[kagura.nodes]\nstudio = studio_nodes\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    listing = subprocess.run(kagura_cmd("nodes"), capture_output=True, text=True, env=env)
    assert "studio.triple" in listing.stdout and "Three times x" in listing.stdout
    g = write(tmp_path, "g.yaml", """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          t: {type: studio.triple, inputs: {x: a.value}}
    """)
    run = subprocess.run(kagura_cmd("run", g, "--no-cache", "--out", tmp_path / "o"), capture_output=True,
                         text=True, env=env)
    assert run.returncode == 0, run.stderr
