"""A domain's PRELOAD modules are imported when the registry loads, on the loading thread.

pxr's first import deadlocks a concurrent first import of scipy on another thread (about half
the tries here); the executor's threads import both lazily, so the usd domain preloads pxr.
"""
import subprocess
import sys

import pytest

SCRIPT = r"""
import faulthandler, sys, threading
faulthandler.dump_traceback_later(60, exit=True)
from kagura.runner.nodes import load_problems
problems = load_problems()
assert not problems, problems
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
