"""Content-addressed cache of node outputs.

Layout (a plain directory; on a farm, a shared filesystem path)::

    CACHE/
      entries/ab/abcdef.../manifest.json   node type, version, key, outputs, file digests
                          /out-<port>.json  the port value's JSON document
                          /out-<port>.npz   its arrays (np.savez, loaded with allow_pickle=False)
      tmp/                                  entries being written
      corrupt/                              entries that failed verification, kept for a look

Writes are atomic: an entry is written to ``tmp/`` and renamed into place in one
``os.rename`` of a directory, which either happens whole or not at all, also when two
processes race to write the same key (the loser's copy is discarded; both results are the
same by construction). A reader verifies the manifest and every file's digest; an entry that
fails is moved to ``corrupt/``, reported, and recomputed: never trusted.
"""
from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import types as T
from .errors import CacheCorrupt

__all__ = ["Cache", "default_cache_dir", "CacheEntryInfo"]

_MANIFEST = "manifest.json"
_SCHEMA = 1


def default_cache_dir() -> Path:
    """``$KAGURA_CACHE``, else the user cache dir (``~/.cache/kagura`` on Linux)."""
    env = os.environ.get("KAGURA_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("kagura"))


@dataclass
class CacheEntryInfo:
    key: str
    node_type: str
    created: float
    size: int


def _fsync_dir(path: Path):
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Cache:
    """A cache directory. ``Cache(None)`` is a disabled cache that stores nothing."""

    def __init__(self, root, *, on_corrupt=None):
        self.root = Path(root) if root is not None else None
        self.on_corrupt = on_corrupt or (lambda key, why: None)
        if self.root is not None:
            for sub in ("entries", "tmp", "corrupt"):
                (self.root / sub).mkdir(parents=True, exist_ok=True)

    @property
    def enabled(self) -> bool:
        return self.root is not None

    def _dir(self, key: str) -> Path:
        return self.root / "entries" / key[:2] / key

    def has(self, key: str) -> bool:
        return self.enabled and (self._dir(key) / _MANIFEST).is_file()

    # ------------------------------------------------------------------ write
    def put(self, key: str, node_type: str, outputs: dict, extra: dict | None = None) -> None:
        """Store {port: value} under `key` atomically (no-op if the key is already stored)."""
        if not self.enabled or self.has(key):
            return
        tmp = self.root / "tmp" / f"{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        tmp.mkdir(parents=True)
        try:
            files = {}
            ports = {}
            for port, value in outputs.items():
                doc, arrays = T.encode(value)
                jpath = tmp / f"out-{port}.json"
                jpath.write_text(json.dumps(doc, separators=(",", ":")))
                names = [jpath.name]
                if arrays:
                    npath = tmp / f"out-{port}.npz"
                    with open(npath, "wb") as f:
                        np.savez(f, **arrays)
                        f.flush()
                        os.fsync(f.fileno())
                    names.append(npath.name)
                ports[port] = {"type": type(value).__name__, "files": names}
                for n in names:
                    files[n] = T.hash_file(tmp / n)
            manifest = {"schema": _SCHEMA, "key": key, "node_type": node_type, "created": time.time(),
                        "ports": ports, "files": files, **(extra or {})}
            mpath = tmp / _MANIFEST
            with open(mpath, "w") as f:
                json.dump(manifest, f, indent=1)
                f.flush()
                os.fsync(f.fileno())
            _fsync_dir(tmp)
            final = self._dir(key)
            final.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.rename(tmp, final)
            except OSError:
                # another process stored the same key first; its copy is as good as ours
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                _fsync_dir(final.parent)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    # ------------------------------------------------------------------ read
    def get(self, key: str, verify: bool = True) -> dict | None:
        """{port: value} stored under `key`, or None when absent or corrupt (then moved aside)."""
        if not self.has(key):
            return None
        d = self._dir(key)
        try:
            return self._read(d, key, verify)
        except (CacheCorrupt, OSError, ValueError, KeyError, TypeError, json.JSONDecodeError) as e:
            why = str(e) or type(e).__name__
            self._quarantine(d, key)
            self.on_corrupt(key, why)
            return None

    def manifest(self, key: str) -> dict | None:
        try:
            return json.loads((self._dir(key) / _MANIFEST).read_text())
        except (OSError, ValueError):
            return None

    def _read(self, d: Path, key: str, verify: bool) -> dict:
        manifest = json.loads((d / _MANIFEST).read_text())
        if manifest.get("schema") != _SCHEMA or manifest.get("key") != key:
            raise CacheCorrupt("manifest does not match its key")
        if verify:
            for name, digest in manifest["files"].items():
                path = d / name
                if not path.is_file():
                    raise CacheCorrupt(f"{name} is missing")
                if T.hash_file(path) != digest:
                    raise CacheCorrupt(f"{name} does not match its digest")
        out = {}
        for port, info in manifest["ports"].items():
            doc = json.loads((d / f"out-{port}.json").read_text())
            npz = d / f"out-{port}.npz"
            if npz.name in info["files"]:
                with np.load(npz, allow_pickle=False) as arrays:
                    out[port] = T.decode(doc, {k: arrays[k] for k in arrays.files})
            else:
                out[port] = T.decode(doc, {})
        return out

    def _quarantine(self, d: Path, key: str):
        dest = self.root / "corrupt" / f"{key}.{uuid.uuid4().hex[:8]}"
        try:
            os.rename(d, dest)
        except OSError:
            shutil.rmtree(d, ignore_errors=True)

    def invalidate(self, key: str):
        if self.has(key):
            self._quarantine(self._dir(key), key)
            shutil.rmtree(self.root / "corrupt", ignore_errors=True)
            (self.root / "corrupt").mkdir(exist_ok=True)

    # ------------------------------------------------------------------ maintenance
    def entries(self) -> list[CacheEntryInfo]:
        out = []
        if not self.enabled:
            return out
        for m in (self.root / "entries").glob("*/*/" + _MANIFEST):
            try:
                info = json.loads(m.read_text())
            except (OSError, ValueError):
                info = {"key": m.parent.name, "node_type": "?", "created": m.stat().st_mtime}
            size = sum(f.stat().st_size for f in m.parent.iterdir() if f.is_file())
            out.append(CacheEntryInfo(info.get("key", m.parent.name), info.get("node_type", "?"),
                                      info.get("created", 0.0), size))
        return out

    def gc(self, older_than_s: float) -> tuple[int, int]:
        """Remove entries created more than `older_than_s` ago, stale temp dirs and
        quarantined entries. Returns (entries removed, bytes freed)."""
        now = time.time()
        n = freed = 0
        for e in self.entries():
            if now - e.created > older_than_s:
                shutil.rmtree(self._dir(e.key), ignore_errors=True)
                n += 1
                freed += e.size
        for sub in ("tmp", "corrupt"):
            for p in (self.root / sub).iterdir():
                # a temp dir younger than an hour may belong to a run in progress
                if sub == "corrupt" or now - p.stat().st_mtime > 3600:
                    shutil.rmtree(p, ignore_errors=True)
        return n, freed

    def clear(self) -> int:
        n = len(self.entries())
        for sub in ("entries", "tmp", "corrupt"):
            shutil.rmtree(self.root / sub, ignore_errors=True)
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        return n
