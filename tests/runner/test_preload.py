"""A domain's PRELOAD modules are imported before an executor starts its threads, on the
calling thread; loading the registry alone (``kagura nodes``, ``validate``) does not pay for them.

pxr's first import deadlocks a concurrent first import of scipy on another thread (about half
the tries here); the executor's threads import both lazily, so the usd domain preloads pxr.
"""
import subprocess
import sys

import pytest

SCRIPT = r"""
import faulthandler, sys, threading
faulthandler.dump_traceback_later(60, exit=True)
from kagura.runner.nodes import load_problems, preload_for_threads, registry
registry()
assert "pxr.Usd" not in sys.modules, "the registry alone imported pxr"
assert not preload_for_threads() and not load_problems()
assert "pxr.Usd" in sys.modules
def usd():
    from pxr import UsdGeom, UsdSkel, Sdf
def sci():
    import scipy.sparse.linalg, scipy.spatial, scipy.optimize
threads = [threading.Thread(target=usd), threading.Thread(target=sci)]
[t.start() for t in threads]
[t.join() for t in threads]
print("ok")
"""


@pytest.mark.timeout(400)
def test_pxr_is_preloaded_so_executor_threads_never_deadlock_importing():
    for _ in range(4):
        r = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=90)
        assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


RUN_SCRIPT = r"""
import sys, tempfile
from pathlib import Path
import kagura
d = Path(tempfile.mkdtemp())
(d / "g.yaml").write_text("kagura: 1\nname: one\nnodes:\n  a: {type: core.number, params: {value: 1}}\n")
from kagura.runner.spec import load_graph
graph = load_graph(d / "g.yaml")
assert "pxr.Usd" not in sys.modules
r = kagura.run(graph, out=d / "o", cache=None, jobs=2)
assert r.ok and "pxr.Usd" in sys.modules, "the executor started its threads before the preload"
print("ok")
"""


def test_the_local_executor_preloads_before_its_threads_start():
    r = subprocess.run([sys.executable, "-c", RUN_SCRIPT], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
