"""Cache keys and the local executor.

Keys are Merkle hashes, as in Bazel, Nix and DVC: a node's key hashes its type, version, the
digest of the code it runs, its canonical parameters (the *content* of files it reads) and its
inputs' keys. The code digest (``NodeType.code_digest``, runner/nodes.py) covers the module
defining the node and the kagura modules it imports, transitively and module by module, each
hashed as its syntax tree without docstrings: a comment, a docstring or a blank line changes no
key, an edited helper two imports down reruns its nodes, and code of domains the node does not
import (MIDI code, for a Character Transfer) is not in it. The engine (kagura.runner) is not
either, but for the modules named in ``CODE_KEY_MODULES``, whose results flow into node outputs.
All keys of a graph are known before anything runs, so a fully cached graph costs a key
computation and a manifest check per node (plus, once per process and node module, parsing
the modules its code key covers).

The local executor runs independent branches in a thread pool (numpy, scipy and torch release
the GIL in their kernels), stops the dependants of a failed node and finishes the rest.
"""
from __future__ import annotations

import contextvars
import hashlib
import json
import os
import stat
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from . import types as T
from .cache import Cache
from .errors import InputError
from .io import regular_file
from .nodes import preload_for_threads
from .progress import Reporter, current_node, current_run_info
from .spec import Graph, NodeInstance, Ref

__all__ = ["compute_keys", "forced_nodes", "NodeRecord", "RunResult", "run_local", "run_node", "FileDigests", "new_records",
           "cached_outputs", "file_outputs_intact", "error_text", "RSS_SAMPLER", "check_paths", "regular_file"]

STATUSES = ("ran", "cached", "failed", "skipped")


class FileDigests:
    """Content digests of input files, memoised on (size, mtime) within a process.

    Special files are refused (:func:`regular_file`); inside a folder only regular files count."""

    def __init__(self):
        self._memo: dict = {}
        self._lock = threading.Lock()

    def __call__(self, path: str) -> str:
        st = regular_file(path)
        if stat.S_ISDIR(st.st_mode):
            parts = []
            for p in sorted(Path(path).rglob("*")):
                if p.is_file():
                    parts.append(f"{p.relative_to(path)}={self(str(p))}")
            return hashlib.blake2b("\n".join(parts).encode(), digest_size=20).hexdigest()
        sig = (path, st.st_size, st.st_mtime_ns)
        with self._lock:
            if sig in self._memo:
                return self._memo[sig]
        d = T.hash_file(path)
        with self._lock:
            self._memo[sig] = d
        return d


_DIGESTS = FileDigests()


def _canonical_params(inst: NodeInstance, digests) -> dict:
    out = {}
    for name, value in sorted(inst.params.items()):
        spec = inst.type.params[name]
        if spec.kind == "input_file" and value is not None:
            # content, not name: a moved or touched file does not rerun, an edited one does
            def digest(v):
                return {"file_digest": digests(v) if os.path.exists(v) else f"missing:{v}"}

            try:
                out[name] = [digest(v) for v in value] if isinstance(value, list) else digest(value)
            except InputError as e:
                raise InputError(f"{inst.loc.file}:{inst.loc.line}: node {inst.name!r}, {name}: {e}") from None
        else:
            out[name] = value
    return out


#: the canonical JSON of a key's document: json.dumps's, with the encoder made once instead
#: of per call (a third of a key's cost)
_KEY_JSON = json.JSONEncoder(sort_keys=True, separators=(",", ":"), default=str).encode


def compute_keys(graph: Graph, digests=_DIGESTS, order: list | None = None) -> dict[str, str]:
    """Cache key of every node of `graph` (hex), in topological order (`order`, when the
    caller has it: a topological sort of 1,000 nodes costs 7 ms)."""
    keys: dict[str, str] = {}
    for name in order or graph.order():
        inst = graph.nodes[name]
        ins = {}
        for port, ref in sorted(inst.inputs.items()):
            refs = ref if isinstance(ref, list) else [ref]
            texts = [f"{keys[r.node]}:{r.port}" for r in refs]
            ins[port] = texts if isinstance(ref, list) else texts[0]
        doc = {"type": inst.type.name, "version": inst.type.version, "code": inst.type.code_digest,
               "params": _canonical_params(inst, digests), "inputs": ins}
        keys[name] = hashlib.blake2b(_KEY_JSON(doc).encode(), digest_size=20).hexdigest()
    return keys


@dataclass
class NodeRecord:
    node: str
    type: str
    status: str = "pending"
    seconds: float = 0.0
    key: str = ""
    peak_rss_mb: float | None = None
    error: str | None = None
    traceback: str | None = None
    location: str = ""
    live: bool | None = None
    worker: str | None = None

    @property
    def completed(self) -> bool:
        """Ran, cached, or (in a batch run) a live node left for the live loop."""
        return self.status in ("ran", "cached") or bool(self.live)

    def to_json(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if v is not None}
        return d


@dataclass
class RunResult:
    graph: Graph
    records: dict
    keys: dict
    cache: Cache
    values: dict = field(default_factory=dict)   # node -> {port: value} loaded or computed

    @property
    def ok(self) -> bool:
        return all(r.completed for r in self.records.values())

    def counts(self) -> dict:
        c = {s: 0 for s in STATUSES}
        for r in self.records.values():
            c[r.status] = c.get(r.status, 0) + 1
        return c

    def outputs_of(self, node: str) -> dict:
        """{port: value} of `node`: kept from the run, else loaded from the cache, else (an
        entry found corrupt, or removed since) computed again from its inputs and stored."""
        if node not in self.values:
            rec = self.records[node]
            if rec.status not in ("ran", "cached"):
                raise KeyError(f"node {node!r} did not produce outputs (status: {rec.status})")
            got = self.cache.get(self.keys[node])
            if got is None:
                inst = self.graph.nodes[node]
                got = run_node(inst, inst.gather_inputs(lambda r: self.outputs_of(r.node)[r.port]))
                if inst.type.cache:
                    self.cache.put(self.keys[node], inst.type.name, got, {"node": node, "graph": self.graph.name})
            self.values[node] = got
        return self.values[node]

    def __getitem__(self, ref: str):
        """``result["node.port"]`` or a graph output name."""
        if ref in self.graph.outputs:
            r = self.graph.outputs[ref]
            return self.outputs_of(r.node)[r.port]
        node, port = ref.rsplit(".", 1)
        return self.outputs_of(node)[port]

    def __contains__(self, ref) -> bool:
        """``"node.port" in result`` or a graph output name (not only a KeyError on lookup)."""
        if not isinstance(ref, str):
            return False
        if ref in self.graph.outputs:
            return True
        node, _, port = ref.rpartition(".")
        return node in self.graph.nodes and port in self.graph.nodes[node].type.outputs

    def failed(self) -> list[NodeRecord]:
        return [r for r in self.records.values() if r.status == "failed"]


class _RssSampler:
    """Samples the process's resident memory so each node can report the peak while it ran.

    With parallel branches this is the process-wide peak during the node's run, which is what
    a farm operator sizes machines by."""

    def __init__(self, interval=0.02):
        self.interval = interval
        self.active: dict[int, list] = {}
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = None

    @staticmethod
    def rss_mb() -> float:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
        except OSError:
            return 0.0

    def begin(self) -> list:
        slot = [self.rss_mb()]
        with self.lock:
            self.active[id(slot)] = slot
            if self.thread is None:
                self.thread = threading.Thread(target=self._loop, daemon=True)
                self.thread.start()
        return slot

    def end(self, slot) -> float:
        with self.lock:
            self.active.pop(id(slot), None)
        return max(slot[0], self.rss_mb())

    def _loop(self):
        while not self.stop.wait(self.interval):
            rss = self.rss_mb()
            with self.lock:
                for slot in self.active.values():
                    if rss > slot[0]:
                        slot[0] = rss


RSS_SAMPLER = _RssSampler()


def file_outputs_intact(outputs: dict) -> bool:
    for v in outputs.values():
        for f in (v if isinstance(v, list) else [v]):
            if isinstance(f, T.File):
                if not f.exists or (f.digest and T.hash_file(f.path) != f.digest):
                    return False
    return True


def _stamp_files(outputs: dict):
    for v in outputs.values():
        for f in (v if isinstance(v, list) else [v]):
            if isinstance(f, T.File):
                if not f.exists:
                    raise FileNotFoundError(f"the node returned {type(f).__name__}({f.path!r}) but did not write it")
                f.digest = T.hash_file(f.path)


def new_records(graph: Graph, keys: dict, order: list | None = None) -> dict:
    """One pending NodeRecord per node of `graph`, in topological order."""
    nodes = graph.nodes
    return {n: NodeRecord(n, nodes[n].type.name, key=keys[n], location=f"{nodes[n].loc.file}:{nodes[n].loc.line}")
            for n in order or graph.order()}


def cached_outputs(inst: NodeInstance, key: str, cache: Cache) -> tuple[bool, dict | None]:
    """Whether node `inst` with `key` is a cache hit, and its outputs when they had to be
    loaded to decide (nodes that write files are hits only while those files are intact)."""
    if not inst.type.cache or not cache.has(key):
        return False, None
    if not inst.type.writes_files:
        return True, None
    got = cache.get(key)
    if got is None or not file_outputs_intact(got):
        return False, None
    return True, got


def check_paths(graph: Graph, out_dir=None, write_outside=()) -> None:
    """Refuse, before anything runs, output files that would land outside `out_dir` (unless
    under one of the `write_outside` folders) or onto an input of the same run.

    Paths are compared resolved (symlinks followed), so ``out/../../x``, an absolute path
    and a link into an input folder are all seen for what they are.

    Parameters
    ----------
    graph : Graph
    out_dir : str or Path, optional
        The run's output folder; None skips the outside check (only overwrites are refused).
    write_outside : iterable of str or Path
        Folders outside `out_dir` that output files may be written under (the explicit opt-in).

    Raises
    ------
    InputError
        One line per offending output, naming its node, parameter and graph line (and, for an
        overwrite, the input's).
    """
    def files(kind):
        for inst in graph.nodes.values():
            for pname, ps in inst.type.params.items():
                value = inst.params.get(pname)
                for v in value if isinstance(value, list) else [value]:
                    if ps.kind == kind and isinstance(v, str):
                        yield inst, pname, v

    inputs = {os.path.realpath(graph.file): f"the graph file {graph.file}"} if graph.file else {}
    for inst, pname, value in files("input_file"):
        inputs.setdefault(os.path.realpath(value),
                          f"the input {value} of node {inst.name!r}, {pname} ({inst.loc.file}:{inst.loc.line})")
    allowed = [Path(os.path.realpath(d)) for d in ([out_dir] if out_dir is not None else []) + list(write_outside)]
    problems = []
    for inst, pname, value in files("output_file"):
        real = os.path.realpath(value)
        where = f"{inst.loc.file}:{inst.loc.line}: node {inst.name!r}, {pname}"
        if real in inputs:
            problems.append(f"{where}: output {value} would overwrite {inputs[real]}")
        elif out_dir is not None and not any(Path(real).is_relative_to(d) for d in allowed):
            problems.append(f"{where}: output {value} is outside the output folder {out_dir} "
                            "(--write-outside DIR allows writing under DIR)")
    if problems:
        raise InputError("\n".join(problems))


def run_node(inst: NodeInstance, inputs: dict) -> dict:
    """Call one node and check its outputs against its declared types."""
    outputs = inst.type.call(inputs, dict(inst.params))
    for port, spec in inst.type.outputs.items():
        why = T.check_value(outputs[port], spec.type)
        if why:
            raise TypeError(f"output {port!r}: {why} (declared {spec.type_name})")
    _stamp_files(outputs)
    return outputs


def error_text(e: BaseException) -> tuple[str, str | None]:
    """(message, traceback): a user's mistake (InputError, a missing or unreadable file) is
    reported as its message alone, anything else as a bug with its traceback."""
    if isinstance(e, (InputError, FileNotFoundError, PermissionError)):
        return str(e), None
    return f"{type(e).__name__}: {e}", traceback.format_exc()


def forced_nodes(graph: Graph, force, order: list | None = None) -> set[str]:
    """The nodes `force` names and everything downstream of them: a forced node's new outputs
    would not change its dependants' keys (keys hash the inputs' keys, not their values), so
    they are forced too, or they would serve results made from the old outputs."""
    force = set(force)
    if not force:
        return force
    order = order or graph.order()
    unknown = force - set(order)
    if unknown:
        raise KeyError(f"--force: no node named {', '.join(sorted(unknown))}")
    for n in order:             # topological: a node's upstream is decided before it
        if any(u in force for u in graph.nodes[n].upstream()):
            force.add(n)
    return force


def run_local(graph: Graph, cache: Cache, *, jobs: int = 1, force=(), reporter: Reporter | None = None,
              keys: dict | None = None) -> RunResult:
    """Run `graph` on this machine; returns a RunResult with one record per node."""
    reporter = reporter or Reporter(quiet=True)
    order = graph.order()
    keys = keys or compute_keys(graph, order=order)
    records = new_records(graph, keys, order)
    result = RunResult(graph, records, keys, cache)
    force = forced_nodes(graph, force, order)
    # which nodes must run: not stored, forced, uncached type, or a written file gone/changed
    to_run = []
    live = set()
    for n in order:
        inst = graph.nodes[n]
        if inst.type.live or (live and any(u in live for u in inst.upstream())):
            # live nodes tick under `kagura live`; the batch part of a live graph runs here
            live.add(n)
            records[n].status = "skipped"
            records[n].live = True
            records[n].error = "live node: it runs under `kagura live`" if inst.type.live else "downstream of a live node"
            continue
        hit, got = (False, None) if n in force else cached_outputs(inst, keys[n], cache)
        if not hit:
            to_run.append(n)
            continue
        if got is not None:
            result.values[n] = got
        records[n].status = "cached"
    # a node that runs needs its cached inputs: load (and so verify) them now, and rerun any
    # upstream whose entry turns out corrupt, transitively; the graph's outputs are loaded too,
    # so a corrupt one is recomputed in this run rather than found missing after it
    run_set = set(to_run)
    work = list(to_run)

    def need(u: str):
        if u in run_set or u in result.values or u in live:
            return
        got = cache.get(keys[u])
        if got is None:
            run_set.add(u)
            records[u].status = "pending"
            work.append(u)
        else:
            result.values[u] = got

    for ref in graph.outputs.values():
        need(ref.node)
    while work:
        for u in graph.nodes[work.pop()].upstream():
            need(u)
    total = len(order)
    done_count = [total - len(run_set)]
    n_cached = sum(r.status == "cached" for r in records.values())
    if n_cached:
        reporter.line(f"{n_cached} of {total} nodes cached" + (f", {len(live)} left to the live loop" if live else ""))

    def load_inputs(inst: NodeInstance) -> dict:
        return inst.gather_inputs(lambda r: result.outputs_of(r.node)[r.port])

    def task(n: str):
        inst = graph.nodes[n]
        rec = records[n]
        slot = RSS_SAMPLER.begin()
        t0 = time.perf_counter()
        reporter.node_started(n)
        token = current_node.set((reporter, n))
        info_token = current_run_info.set({"graph": graph.name, "graph_file": graph.file, "node": n,
                                           "node_type": inst.type.name, "cache_key": keys[n]})
        try:
            outputs = run_node(inst, load_inputs(inst))
            if inst.type.cache:
                cache.put(keys[n], inst.type.name, outputs, {"node": n, "graph": graph.name})
            result.values[n] = outputs
            rec.status = "ran"
        except BaseException as e:  # noqa: BLE001 - reported per node, the rest goes on
            rec.status = "failed"
            rec.error, rec.traceback = error_text(e)
            if isinstance(e, KeyboardInterrupt):
                raise
        finally:
            current_node.reset(token)
            current_run_info.reset(info_token)
            rec.seconds = time.perf_counter() - t0
            rec.peak_rss_mb = round(RSS_SAMPLER.end(slot), 1)
        return n

    pending = [n for n in order if n in run_set]
    waiting_on = {n: {u for u in graph.nodes[n].upstream() if u in run_set} for n in pending}
    running = {}
    if pending:
        for problem in preload_for_threads():   # before the pool's threads import lazily
            reporter.line(f"warning: {problem}")
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        while pending or running:
            for n in list(pending):
                if any(records[u].status in ("failed", "skipped") for u in graph.nodes[n].upstream()):
                    records[n].status = "skipped"
                    bad = [u for u in graph.nodes[n].upstream() if records[u].status in ("failed", "skipped")]
                    records[n].error = f"skipped: upstream {', '.join(bad)} did not complete"
                    pending.remove(n)
                    done_count[0] += 1
                    reporter.line(f"[{done_count[0]}/{total}] skipped {n}")
                elif not waiting_on[n] and len(running) < max(1, jobs):
                    pending.remove(n)
                    ctx = contextvars.copy_context()
                    running[pool.submit(ctx.run, task, n)] = n
            if not running:
                continue
            finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for fut in finished:
                n = running.pop(fut)
                fut.result()
                done_count[0] += 1
                rec = records[n]
                mem = f", peak {rec.peak_rss_mb:.0f} MB" if rec.peak_rss_mb else ""
                reporter.line(f"[{done_count[0]}/{total}] {rec.status:<6} {n} ({rec.type}) {rec.seconds:.2f}s{mem}"
                              + (f"\n    {rec.location}: {rec.error}" if rec.error else ""))
                for m in pending:
                    waiting_on[m].discard(n)
    return result
