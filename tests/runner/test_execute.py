"""Execution and caching: reruns, parallel branches, failures, run.json, file inputs/outputs."""
import json
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import kagura
from kagura.runner.cache import Cache
from kagura.runner.types import decode, encode, fingerprint
from kagura.nodes.core.types import Track


def graph(tmp_path, text, name="g.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip())
    return p


CHAIN = """
    kagura: 1
    params: {x: 1, y: 2}
    nodes:
      a: {type: test.const, params: {value: "${x}"}}
      b: {type: test.const, params: {value: "${y}"}}
      ab: {type: test.add, inputs: {a: a.value, b: b.value}}
      c: {type: test.const, params: {value: 10}}
      abc: {type: test.add, inputs: {a: ab.value, b: c.value}}
      lone: {type: test.const, params: {value: 7}}
"""


def statuses(result):
    return {n: r.status for n, r in result.records.items()}


def test_second_run_executes_zero_nodes_and_one_param_reruns_its_descendants(tmp_path, cache_dir):
    p = graph(tmp_path, CHAIN)
    out = tmp_path / "out"
    r1 = kagura.run(p, out=out, cache=cache_dir)
    assert set(statuses(r1).values()) == {"ran"} and r1["abc.value"] == 13
    r2 = kagura.run(p, out=out, cache=cache_dir)
    assert set(statuses(r2).values()) == {"cached"} and r2["abc.value"] == 13
    r3 = kagura.run(p, {"y": 5}, out=out, cache=cache_dir)
    ran = {n for n, s in statuses(r3).items() if s == "ran"}
    assert ran == {"b", "ab", "abc"} and r3["abc.value"] == 16
    report = json.loads((out / "run.json").read_text())
    assert {r["node"]: r["status"] for r in report["nodes"]}["b"] == "ran"
    assert all({"status", "seconds", "key"} <= set(r) for r in report["nodes"])


def test_force_reruns_the_node_and_everything_downstream(tmp_path, cache_dir):
    p = graph(tmp_path, CHAIN)
    kagura.run(p, out=tmp_path / "o", cache=cache_dir)
    r = kagura.run(p, out=tmp_path / "o", cache=cache_dir, force=["ab"])
    # keys hash inputs' keys, not values: a dependant left cached would serve the old result
    assert {n for n, s in statuses(r).items() if s == "ran"} == {"ab", "abc"}
    assert "abc.value" in r and "ab.value" in r and "nope.value" not in r and "ab.nope" not in r and 0 not in r


def test_failure_skips_dependants_and_finishes_the_rest(tmp_path, cache_dir):
    p = graph(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.const}
          bad: {type: test.fail, inputs: {a: a.value}}
          after: {type: test.add, inputs: {a: bad.value, b: a.value}}
          other: {type: test.add, inputs: {a: a.value, b: a.value}}
    """)
    r = kagura.run(p, out=tmp_path / "o", cache=cache_dir, jobs=2)
    assert statuses(r) == {"a": "ran", "bad": "failed", "after": "skipped", "other": "ran"}
    assert r.records["bad"].error == "bad frame 3 in input.csv"
    assert r.records["bad"].location.endswith("g.yaml:4")
    assert not r.ok
    # nothing of the failed node was cached: a second run tries again
    r2 = kagura.run(p, out=tmp_path / "o", cache=cache_dir)
    assert statuses(r2)["bad"] == "failed" and statuses(r2)["other"] == "cached"


def test_independent_branches_run_in_parallel(tmp_path):
    p = graph(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.const}
          s1: {type: test.add, inputs: {a: a.value, b: a.value}, params: {delay: 0.6}}
          s2: {type: test.add, inputs: {a: a.value, b: a.value}, params: {delay: 0.6}}
          s3: {type: test.add, inputs: {a: a.value, b: a.value}, params: {delay: 0.6}}
    """)
    t0 = time.perf_counter()
    kagura.run(p, out=tmp_path / "o", cache=None, jobs=3)
    parallel = time.perf_counter() - t0
    t0 = time.perf_counter()
    kagura.run(p, out=tmp_path / "o", cache=None, jobs=1)
    serial = time.perf_counter() - t0
    assert serial > 1.7 and parallel < 1.2, (serial, parallel)


def test_input_file_content_is_the_key_not_its_mtime(tmp_path, cache_dir):
    data = tmp_path / "n.txt"
    data.write_text("4")
    p = graph(tmp_path, f"""
        kagura: 1
        nodes:
          r: {{type: test.read_text, params: {{path: {data}}}}}
    """)
    assert kagura.run(p, out=tmp_path / "o", cache=cache_dir)["r.value"] == 4
    data.write_text("4")          # touched, same content
    assert statuses(kagura.run(p, out=tmp_path / "o", cache=cache_dir)) == {"r": "cached"}
    data.write_text("5")
    r = kagura.run(p, out=tmp_path / "o", cache=cache_dir)
    assert statuses(r) == {"r": "ran"} and r["r.value"] == 5


def test_deleted_or_edited_output_file_is_rewritten(tmp_path, cache_dir):
    p = graph(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 3}}
          w: {type: test.write_text, inputs: {value: a.value}, params: {path: three.txt}}
    """)
    out = tmp_path / "o"
    r = kagura.run(p, out=out, cache=cache_dir)
    f = r["w.file"]
    assert f.path == str(out / "three.txt") and (out / "three.txt").read_text() == "3.0\n" and f.digest
    assert statuses(kagura.run(p, out=out, cache=cache_dir))["w"] == "cached"
    (out / "three.txt").unlink()
    assert statuses(kagura.run(p, out=out, cache=cache_dir))["w"] == "ran"
    (out / "three.txt").write_text("tampered")
    assert statuses(kagura.run(p, out=out, cache=cache_dir))["w"] == "ran"
    assert (out / "three.txt").read_text() == "3.0\n"


def test_corrupt_entry_is_reported_and_recomputed(tmp_path, cache_dir):
    p = graph(tmp_path, """
        kagura: 1
        nodes:
          big: {type: test.big, params: {megabytes: 1}}
          s: {type: test.track_sum, inputs: {track: big.track}}
    """)
    r = kagura.run(p, out=tmp_path / "o", cache=cache_dir)
    expected = r["s.value"]
    (npz,) = list(cache_dir.glob(f"entries/*/{r.keys['big']}/out-track.npz"))
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])          # truncated
    warnings = []
    cache = Cache(cache_dir, on_corrupt=lambda key, why: warnings.append((key, why)))
    r2 = kagura.run(p, out=tmp_path / "o", cache=cache, force=["s"])
    assert warnings and warnings[0][0] == r.keys["big"] and "digest" in warnings[0][1]
    assert r2["s.value"] == expected
    assert statuses(r2)["s"] == "ran"
    assert cache.get(r.keys["big"]) is not None       # rewritten whole


def test_fingerprint_includes_dtype_and_shape_and_roundtrips():
    a = np.arange(6, dtype=np.float32)
    t1 = Track(30.0, ["a", "b"], a.reshape(2, 3))
    t2 = Track(30.0, ["a", "b"], a.reshape(3, 2))
    t3 = Track(30.0, ["a", "b"], a.view(np.int32).reshape(2, 3))
    assert len({fingerprint(t1), fingerprint(t2), fingerprint(t3)}) == 3
    doc, arrays = encode(t1)
    back = decode(doc, arrays)
    assert isinstance(back, Track) and back.channels == ["a", "b"] and np.array_equal(back.values, t1.values)
    with pytest.raises(TypeError, match="pickle"):
        encode(Track(1.0, [], np.array([object()])))


def test_python_api_reads_results_and_graph_outputs(tmp_path, cache_dir):
    g = kagura.load(kagura.__file__.replace("kagura/__init__.py", "graphs/hello.yaml"), {"a": 1.0})
    r = kagura.run(g, out=tmp_path / "o", cache=cache_dir)
    assert r["total"] == 7.0 and r["sum.value"] == 7.0
    assert kagura.validate(kagura.__file__.replace("kagura/__init__.py", "graphs/hello.yaml")) == []


def test_live_nodes_are_declared_like_batch_nodes_and_left_to_the_live_loop(tmp_path, cache_dir):
    from kagura.runner import LiveEvent
    from kagura.runner.nodes import get_node_type

    nt = get_node_type("test.live_gain")
    assert nt.live and list(nt.inputs) == ["value"] and list(nt.params) == ["gain"] and list(nt.outputs) == ["value"]
    p = graph(tmp_path, """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          g: {type: test.live_gain, inputs: {value: a.value}, params: {gain: 3}}
          after: {type: test.add, inputs: {a: g.value, b: a.value}}
    """)
    r = kagura.run(p, out=tmp_path / "o", cache=cache_dir)
    assert statuses(r) == {"a": "ran", "g": "skipped", "after": "skipped"}
    assert r.ok and "kagura live" in r.records["g"].error
    # the same class ticks in a live loop
    inst = nt.func(gain=3.0)
    assert inst.tick(0.0, [], 2.0) == 6.0 and inst.tick(1 / 60, [LiveEvent(0.01, "midi", 0.5)], 2.0) == 1.0


def test_progress_plain_lines_when_not_a_tty_and_a_bar_on_a_terminal(tmp_path):
    import io

    from kagura.runner.progress import Reporter

    p = graph(tmp_path, """
        kagura: 1
        nodes:
          l: {type: test.loop, params: {steps: 4}}
    """)
    plain = io.StringIO()
    kagura.run(p, out=tmp_path / "o", cache=None, reporter=Reporter(plain, tty=False))
    text = plain.getvalue()
    assert "l: counting 4/4" in text and "\r" not in text
    assert "[1/1] ran    l (test.loop)" in text
    term = io.StringIO()
    kagura.run(p, out=tmp_path / "o", cache=None, reporter=Reporter(term, tty=True))
    assert "\r\033[K  l: counting [" in term.getvalue() and "4/4" in term.getvalue()


def test_gc_removes_stale_temp_dirs_of_killed_runs(tmp_path, cache_dir):
    import os

    cache = Cache(cache_dir)
    stale = cache_dir / "tmp" / "deadbeef.123.abcd"
    stale.mkdir()
    (stale / "out-x.npz").write_bytes(b"partial")
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    fresh = cache_dir / "tmp" / "cafe.456.ef01"
    fresh.mkdir()
    cache.gc(older_than_s=30 * 86400)
    assert not stale.exists() and fresh.exists()


def test_gc_removes_running_markers_a_dead_run_left_and_keeps_a_live_ones(tmp_path, cache_dir):
    """The dask executor's running markers are empty files under tmp/: a day-old one belongs
    to a run that died, a fresh one maybe to a node running now; neither makes the cache look
    foreign, and `clear` removes them with the rest."""
    import os

    from kagura.runner.cache import RUNNING_MARKER_MAX_AGE_S, running_marker

    cache = Cache(cache_dir)
    dead = Path(running_marker(cache_dir, "ab12" * 8))
    live = Path(running_marker(cache_dir, "cd34" * 8))
    dead.touch()
    live.touch()
    old = time.time() - RUNNING_MARKER_MAX_AGE_S - 60
    os.utime(dead, (old, old))
    os.utime(live, (time.time() - 7200,) * 2)      # older than a temp dir may be, younger than a day
    (cache_dir / "CACHEDIR.TAG").unlink()           # an unmarked cache holding markers is still kagura's
    cache = Cache(cache_dir, adopt=True)
    cache.gc(older_than_s=30 * 86400)
    assert not dead.exists() and live.exists()
    cache.clear()
    assert not live.exists()


def test_cache_key_covers_the_domain_modules_a_node_imports_without_importing_them(tmp_path, monkeypatch):
    import importlib
    import sys

    from kagura.runner.nodes import source_closure

    pkg = tmp_path / "studio_pkg"
    (pkg / "algo").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "algo" / "__init__.py").write_text("")
    (pkg / "algo" / "solve.py").write_text("def solve(x):\n    return 2 * x\n")
    (pkg / "algo" / "loud.py").write_text("import os\nos.environ['STUDIO_LOUD_IMPORTED'] = '1'\nVALUE = 1\n")
    (pkg / "nodes.py").write_text(
        "from kagura.runner import node\n\n"
        "@node('studio_pkg.double', output='value')\n"
        "def double(x: float) -> float:\n"
        "    from .algo.solve import solve          # imported lazily, as heavy domains do\n"
        "    from .algo.loud import VALUE\n"
        "    return solve(x) * VALUE\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("STUDIO_LOUD_IMPORTED", raising=False)
    mod = importlib.import_module("studio_pkg.nodes")
    nt = mod.double.__kagura_node__
    files = {p.name for p in source_closure("studio_pkg.nodes")}
    assert {"solve.py", "loud.py", "nodes.py"} <= files
    assert "STUDIO_LOUD_IMPORTED" not in __import__("os").environ, "finding sources must not import modules"
    before = nt.code_digest
    (pkg / "algo" / "solve.py").write_text("def solve(x):\n    return 3 * x\n")
    import kagura.runner.nodes as N

    N._CLOSURES.clear()
    nt._code_digest = None
    assert nt.code_digest != before
    for name in [m for m in sys.modules if m.startswith("studio_pkg")]:
        del sys.modules[name]


def test_a_list_of_input_files_is_keyed_by_every_files_content(tmp_path, cache_dir):
    """face.read_takes-style parameters: list[str] with InputFile; each file is checked at load
    and its content goes into the key."""
    from kagura.runner import InputFile, node
    from kagura.runner.spec import load_graph
    from kagura.runner.execute import compute_keys
    from typing import Annotated

    @node("test.read_many", version=1, output="value")
    def read_many(*, paths: Annotated[list[str], InputFile("files")]) -> float:
        return float(sum(len(open(p).read()) for p in paths))

    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("one")
    b.write_text("two")
    g = tmp_path / "g.yaml"
    g.write_text(f"kagura: 1\nnodes:\n  r: {{type: test.read_many, params: {{paths: [{a}, {b}]}}}}\n")
    k1 = compute_keys(load_graph(g, {}, out_dir=tmp_path / "o"))["r"]
    b.write_text("three")
    k2 = compute_keys(load_graph(g, {}, out_dir=tmp_path / "o"))["r"]
    assert k1 != k2
    g.write_text(f"kagura: 1\nnodes:\n  r: {{type: test.read_many, params: {{paths: [{a}, {tmp_path / 'gone.txt'}]}}}}\n")
    with pytest.raises(kagura.GraphError, match=r"g\.yaml:3: node 'r', 'paths': file not found: .*gone\.txt"):
        load_graph(g, {}, out_dir=tmp_path / "o")
