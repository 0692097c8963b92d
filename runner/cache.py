"""Content-addressed cache of node outputs.

Layout (a plain directory; on a farm, a shared filesystem path)::

    CACHE/
      entries/ab/abcdef.../manifest.json   node type, version, key, outputs, file digests
                          /out-<port>.json  the port value's JSON document
                          /out-<port>.npz   its arrays (np.savez, loaded with allow_pickle=False)
      tmp/                                  entries being written
      corrupt/                              entries that failed verification, kept for a look
      CACHEDIR.TAG                          the marker: this folder is a kagura cache

The cache owns only what it made. The marker (a `CACHEDIR.TAG <https://bford.info/cachedir/>`_,
which backup tools also skip) is written when kagura creates the folder, or finds it empty;
``clear`` and ``gc`` refuse a folder without it and remove only kagura-named entries inside,
never following a symlink. A folder made before the marker existed is *adopted* (the marker
written) when a run or ``kagura cache info`` opens it and everything in it has kagura's
layout and names; a folder holding anything else is refused by every command, so
``--cache ~`` or ``--cache my_project`` never becomes a cache that ``clear`` could empty.

A cache that cannot be written (a read-only mount, another user's folder) is used read-only:
hits are served, misses computed and not stored, and ``on_warning`` is told once.

Writes are atomic: an entry is written to ``tmp/`` and renamed into place in one
``os.rename`` of a directory, which either happens whole or not at all, also when two
processes race to write the same key (the loser's copy is discarded; both results are the
same by construction). A reader verifies the manifest and every file's digest; an entry that
fails is moved to ``corrupt/``, reported, and recomputed: never trusted.
"""
from __future__ import annotations

import errno
import json
import os
import re
import shutil
import stat
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import types as T
from .errors import CacheCorrupt, InputError

__all__ = ["Cache", "default_cache_dir", "CacheEntryInfo", "MARKER"]

_MANIFEST = "manifest.json"
_SCHEMA = 1
MARKER = "CACHEDIR.TAG"
_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"
_MARKER_TEXT = (f"{_SIGNATURE}\n# This folder is a kagura cache, made by kagura (a content-addressed store of\n"
                "# node outputs). `kagura cache clear` empties it; kagura deletes only in folders with this file.\n")
_SUBDIRS = ("entries", "tmp", "corrupt")
# the names kagura gives what it writes (keys are hex digests): anything else is not ours
_NAMES = {"entries": re.compile(r"[0-9a-f]{2}"), "tmp": re.compile(r"[0-9a-f]{2,}\.\d+\.[0-9a-f]+"),
          "corrupt": re.compile(r"[0-9a-f]{2,}\.[0-9a-f]+")}
_ENTRY = re.compile(r"[0-9a-f]{2,}")
# a node's running marker (the dask executor's): an empty file, not a folder, under tmp/
_RUNNING = re.compile(r"running-[0-9a-f]{2,}")
#: a running marker older than this is left by a run that died (a node may run for hours, and
#: markers are empty files, so there is no hurry)
RUNNING_MARKER_MAX_AGE_S = 86400.0
_ENTRY_FILE = re.compile(r"manifest\.json|out-[\w.-]+\.(json|npz)")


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


def _is_real_dir(p: Path) -> bool:
    return p.is_dir() and not p.is_symlink()


def _is_running_marker(p: Path) -> bool:
    return p.parent.name == "tmp" and bool(_RUNNING.fullmatch(p.name)) and p.is_file() and not p.is_symlink()


def running_marker(root: str | os.PathLike, key: str) -> str:
    """The path of the empty file that exists under the cache's tmp/ while node `key` runs.

    A file, not a folder: on ext4 under a farm's write load a mkdir and rmdir pair waits on
    the journal (9.6 ms measured, against 0.05 ms to create and unlink a file), which was
    most of the dask executor's cost per task. `Cache.gc` removes those a dead run left."""
    return os.path.join(root, "tmp", f"running-{key}")


def _foreign(root: Path) -> str | None:
    """The first thing under `root` that kagura would not have written (a path relative to
    `root`), or None when all of it has the cache's layout and names. Symlinks are foreign."""
    for child in sorted(root.iterdir()):
        if child.name == MARKER:
            continue
        if child.name not in _SUBDIRS or not _is_real_dir(child):
            return child.name
        for item in sorted(child.iterdir()):
            rel = f"{child.name}/{item.name}"
            if _is_running_marker(item):
                continue
            if not _NAMES[child.name].fullmatch(item.name) or not _is_real_dir(item):
                return rel
            for sub in sorted(item.iterdir()):
                if child.name == "entries":
                    if not (_ENTRY.fullmatch(sub.name) and sub.name.startswith(item.name) and _is_real_dir(sub)):
                        return f"{rel}/{sub.name}"
                    files = sub.iterdir()
                else:
                    files = [sub]
                for f in files:
                    if not _ENTRY_FILE.fullmatch(f.name) or f.is_symlink() or not f.is_file():
                        return str(f.relative_to(root))
    return None


def _has_marker(root: Path) -> bool:
    """Whether `root` holds kagura's marker (other tools write CACHEDIR.TAG too)."""
    try:
        text = (root / MARKER).read_text(errors="replace")[:4096] if (root / MARKER).is_file() else ""
    except OSError:
        return False
    return text.startswith(_SIGNATURE) and "kagura cache" in text


def _remove_tree(p: Path) -> None:
    """Remove a directory kagura wrote; a symlink is unlinked, never followed."""
    if p.is_symlink() or not p.is_dir():
        p.unlink(missing_ok=True)
    else:
        shutil.rmtree(p, ignore_errors=True)


class Cache:
    """A cache directory. ``Cache(None)`` is a disabled cache that stores nothing.

    Parameters
    ----------
    root : str or Path or None
    on_corrupt : callable(key, why), optional
        Told about each entry that failed verification (it is recomputed).
    on_warning : callable(text), optional
        Told once when the cache turns out read-only.
    adopt : bool
        Write the marker into a folder without one whose content all has the cache's layout
        (a cache made by an older kagura). ``clear`` and ``gc`` open with False.

    Raises
    ------
    InputError
        `root` exists and holds files kagura did not write (or, with ``adopt=False``, has no
        marker).
    """

    def __init__(self, root, *, on_corrupt=None, on_warning=None, adopt: bool = True):
        self.root = Path(root) if root is not None else None
        self.on_corrupt = on_corrupt or (lambda key, why: None)
        self.on_warning = on_warning or (lambda text: None)
        self.read_only = False
        self._entries = None    # the entries folder as text, for has()
        if self.root is not None:
            self._claim(adopt)

    def _claim(self, adopt: bool):
        root = self.root
        if root.exists() and not root.is_dir():
            raise InputError(f"cache {root}: not a folder")
        marked = _has_marker(root)
        if not marked and root.is_dir() and any(root.iterdir()):
            bad = _foreign(root)
            if bad is not None:
                raise InputError(f"cache {root}: not a kagura cache (no {MARKER}, and it holds {bad}, which kagura "
                                 "did not write); name a new or empty folder, or a kagura cache")
            if not adopt:
                raise InputError(f"cache {root}: no {MARKER} (made by an older kagura?); `kagura cache info "
                                 f"--cache {root}` adopts it when everything in it is kagura's")
        try:
            root.mkdir(parents=True, exist_ok=True)
            if not marked:
                (root / MARKER).write_text(_MARKER_TEXT)
            for sub in _SUBDIRS:
                (root / sub).mkdir(exist_ok=True)
            if not os.access(root / "tmp", os.W_OK | os.X_OK):
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
        except OSError as e:
            if e.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise
            self._go_read_only(e)

    def _go_read_only(self, e: OSError):
        if not self.read_only:
            self.read_only = True
            self.on_warning(f"warning: cache {self.root} is read-only ({e.strerror}): cached results are used, "
                            "new ones are not stored")

    @property
    def enabled(self) -> bool:
        return self.root is not None

    def _dir(self, key: str) -> Path:
        return self.root / "entries" / key[:2] / key

    def has(self, key: str) -> bool:
        """Whether `key` is stored: one stat (a fully cached graph makes one per node, so
        the path is joined as text, not through pathlib's 20 us of parsing)."""
        if self.root is None:
            return False
        if self._entries is None:
            self._entries = os.path.join(os.fspath(self.root), "entries")
        try:
            return stat.S_ISREG(os.stat(os.path.join(self._entries, key[:2], key, _MANIFEST)).st_mode)
        except (OSError, ValueError):
            return False

    # ------------------------------------------------------------------ write
    def put(self, key: str, node_type: str, outputs: dict, extra: dict | None = None) -> None:
        """Store {port: value} under `key` atomically (no-op if the key is already stored)."""
        if not self.enabled or self.read_only or self.has(key):
            return
        tmp = self.root / "tmp" / f"{key}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        try:
            tmp.mkdir(parents=True)
        except OSError as e:
            # made read-only while we run (or never writable to this user): keep computing
            if e.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
                raise
            self._go_read_only(e)
            return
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
        for d in self._owned("entries"):
            m = d / _MANIFEST
            if not m.is_file():
                continue
            try:
                info = json.loads(m.read_text())
            except (OSError, ValueError):
                info = {}
            info = info if isinstance(info, dict) else {}
            created = info.get("created")
            created = created if isinstance(created, (int, float)) else m.lstat().st_mtime
            size = sum(f.lstat().st_size for f in d.iterdir() if f.is_file() and not f.is_symlink())
            out.append(CacheEntryInfo(d.name, str(info.get("node_type", "?")), created, size))
        return out

    def _owned(self, sub: str) -> list[Path]:
        """What kagura wrote directly under `sub` (an entry's folder for ``entries``): only
        real folders with kagura's names, so a symlink or a stranger's file is never touched."""
        top = self.root / sub
        if not _is_real_dir(top):
            return []
        if sub != "entries":
            return [p for p in top.iterdir()
                    if (_NAMES[sub].fullmatch(p.name) and _is_real_dir(p)) or _is_running_marker(p)]
        return [e for d in top.iterdir() if _NAMES["entries"].fullmatch(d.name) and _is_real_dir(d)
                for e in d.iterdir() if _ENTRY.fullmatch(e.name) and _is_real_dir(e)]

    def gc(self, older_than_s: float) -> tuple[int, int]:
        """Remove entries created more than `older_than_s` ago, stale temp dirs and
        quarantined entries. Returns (entries removed, bytes freed)."""
        now = time.time()
        n = freed = 0
        owned = {e.name for e in self._owned("entries")}
        for e in self.entries():
            if e.key in owned and now - e.created > older_than_s:
                _remove_tree(self._dir(e.key))
                n += 1
                freed += e.size
        for sub in ("tmp", "corrupt"):
            for p in self._owned(sub):
                # a temp dir younger than an hour (a running marker than a day) may belong to a
                # run in progress
                age = RUNNING_MARKER_MAX_AGE_S if _is_running_marker(p) else 3600
                if sub == "corrupt" or now - p.lstat().st_mtime > age:
                    _remove_tree(p)
        return n, freed

    def clear(self) -> int:
        """Remove every entry, temp dir and quarantined entry; returns the entries removed."""
        n = 0
        for sub in _SUBDIRS:
            for p in self._owned(sub):
                _remove_tree(p)
                n += sub == "entries"
        return n
