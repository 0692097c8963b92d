"""Ableton Link, run for real but kept on 127.0.0.1.

Link peers find each other by UDP multicast on every network interface the machine has; run
in the test process they would announce themselves to the whole network (the project's tests
talk only to 127.0.0.1). So the cases in ``link_cases.py`` run in a fresh network namespace
(``unshare --net``, as root or through a user namespace) that holds only the loopback, with
multicast routed over it: the peers, the node and the session are real, and no packet can leave
the machine. aalink is part of the ``test`` extra."""
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("aalink")

CASES = Path(__file__).with_name("link_cases.py")
LOOPBACK_ONLY = ("ip link set lo up && ip link set lo multicast on && "
                 "ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\"")


def _namespace_command():
    unshare, ip = shutil.which("unshare"), shutil.which("ip") or "/usr/sbin/ip"
    if unshare is None or not os.path.exists(ip):
        return None
    base = [unshare, "--net"] if os.geteuid() == 0 else [unshare, "--map-root-user", "--net"]
    probe = subprocess.run(base + ["true"], capture_output=True, text=True)
    return base if probe.returncode == 0 else None


def test_link_peers_agree_inside_a_loopback_only_network():
    base = _namespace_command()
    if base is None:
        pytest.skip("no network namespace here (unshare --net refused): Link's multicast would "
                    "leave 127.0.0.1, so its cases are not run")
    env = dict(os.environ, PATH=os.environ.get("PATH", "") + ":/usr/sbin:/sbin")
    cmd = base + ["sh", "-c", LOOPBACK_ONLY, sys.executable, "-m", "pytest", "-q",
                  "-p", "no:cacheprovider", "-s", str(CASES)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env,
                         cwd=Path(__file__).parents[2])
    print(run.stdout[-4000:], run.stderr[-2000:])
    assert run.returncode == 0, f"Link cases failed inside the loopback namespace:\n{run.stdout[-3000:]}"
    assert re.search(r"^3 passed", run.stdout, re.M), run.stdout[-1000:]
