"""The command line, as a user types it."""
import json
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HELLO = REPO / "graphs" / "hello.yaml"


def kagura(*args, **kw):
    return subprocess.run([sys.executable, "-m", "kagura", *map(str, args)], capture_output=True, text=True, **kw)


def test_help_and_version():
    h = kagura("--help")
    assert h.returncode == 0
    for cmd in ("run", "validate", "nodes", "describe", "graph", "cache", "farm"):
        assert f"   {cmd}" in h.stdout
    v = kagura("--version")
    assert v.stdout.startswith("kagura 0.")


def test_nodes_and_describe():
    n = kagura("nodes")
    assert "core.sum" in n.stdout
    d = kagura("describe", "core.sum")
    assert "values: list[float]" in d.stdout and "scale: float (default 1.0)" in d.stdout
    bad = kagura("describe", "core.summ")
    assert bad.returncode == 2 and "did you mean core.sum" in bad.stderr


def test_run_set_override_cache_commands_and_drawing(tmp_path):
    cache = tmp_path / "c"
    r = kagura("run", HELLO, "--cache", cache, "--out", tmp_path / "o", "--set", "a=10")
    assert r.returncode == 0, r.stderr
    assert "3 ran, 0 cached" in r.stderr
    report = json.loads((tmp_path / "o" / "run.json").read_text())
    assert report["params"]["a"] == 10 and report["ok"]
    again = kagura("run", HELLO, "--cache", cache, "--out", tmp_path / "o", "--set", "a=10")
    assert "0 ran, 3 cached" in again.stderr
    info = kagura("cache", "info", "--cache", cache)
    assert "entries: 3" in info.stdout and "core.number" in info.stdout
    gc = kagura("cache", "gc", "--older-than", "30d", "--cache", cache)
    assert "removed 0 entries" in gc.stdout
    gc = kagura("cache", "gc", "--older-than", "0s", "--cache", cache)
    assert "removed 3 entries" in gc.stdout
    assert "removed 0 entries" in kagura("cache", "clear", "--cache", cache).stdout
    for ext in ("png", "svg", "dot"):
        g = kagura("graph", HELLO, "-o", tmp_path / f"g.{ext}")
        assert g.returncode == 0 and (tmp_path / f"g.{ext}").stat().st_size > 100
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"


def test_failed_node_exit_code_and_message(tmp_path):
    g = tmp_path / "g.yaml"
    g.write_text(textwrap.dedent("""\
        kagura: 1
        nodes:
          a: {type: test.const}
          bad: {type: test.fail, inputs: {a: a.value}, params: {message: "take.csv line 12: timecode goes backwards"}}
    """))
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o")
    assert r.returncode == 1
    assert "FAILED bad (test.fail) at " in r.stderr and "g.yaml:4: take.csv line 12: timecode goes backwards" in r.stderr
    assert "Traceback" not in r.stderr
