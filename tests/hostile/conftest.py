"""Helpers for the hostile-input tests: the real CLI in a subprocess, under a timeout.

Each test feeds kagura one hostile input and asserts what a user must see: a one-line error
naming the file or setting, the exit code, no traceback, and nothing written or deleted
where it must not be.
"""
from __future__ import annotations

import os
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
HELLO = REPO / "graphs" / "hello.yaml"


def kagura(*args, cwd=None, timeout=60, read_only=(), env=None, **kw) -> subprocess.CompletedProcess:
    """``kagura ARGS`` as a user types it. The folders in `read_only` are read-only to it: a
    read-only bind mount in a private mount namespace when run as root (whom permissions do
    not stop: this is the read-only filesystem itself), else their write bits cleared."""
    cmd = [sys.executable, "-m", "kagura", *map(str, args)]
    full_env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(REPO), **(env or {})}
    restore = []
    if read_only and os.geteuid() == 0:
        mounts = " && ".join(f"mount --bind {shlex.quote(str(d))} {shlex.quote(str(d))} && "
                             f"mount -o remount,ro,bind {shlex.quote(str(d))}" for d in read_only)
        cmd = ["unshare", "-m", "sh", "-c", f"{mounts} && exec {shlex.join(cmd)}"]
    else:
        for d in read_only:
            for p in [Path(d), *Path(d).rglob("*")]:
                if not p.is_symlink():
                    restore.append((p, p.stat().st_mode))
                    p.chmod(p.stat().st_mode & ~0o222)
    try:
        return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=timeout, env=full_env, **kw)
    finally:
        for p, mode in reversed(restore):
            p.chmod(mode)


def one_line_error(r: subprocess.CompletedProcess, code: int, *needles: str) -> str:
    """Assert `r` failed with exit `code`, no traceback, and an error line holding every needle."""
    assert r.returncode == code, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if all(n in ln for n in needles)]
    assert lines, f"no line with {needles} in:\n{r.stderr}"
    return lines[0]


def write_graph(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def tree(root: Path) -> dict:
    """{relative path: bytes or 'dir' or 'link->target'} of everything under `root`."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = f"link->{os.readlink(p)}" if p.is_symlink() else "dir" if p.is_dir() else p.read_bytes()
    return out
