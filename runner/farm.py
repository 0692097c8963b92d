"""`kagura farm`: one graph, many parameter rows, on dask.distributed.

A *farm instance* is the graph loaded with one row of the matrix as ``--set`` overrides and its
own output folder ``OUT/<instance id>/`` (with its ``run.json``). All instances are planned
together: every node gets its cache key, nodes already cached are skipped, and nodes with the
same key in several instances (a model trained once for 200 songs) are one task. Each task
reads and writes the cache, which on a cluster is a filesystem every worker shares.

Failures stay local: a row whose graph does not load (a missing file) is ``invalid``, a node
that raises fails its instance alone; the rest run. The manifest (``OUT/manifest.json`` and
``OUT/manifest.csv``) is rewritten as instances finish, so an interrupted farm leaves a
truthful one behind, and a rerun computes only what the cache lacks.

Matrix forms
------------
``rows.yaml``
    a YAML list of mappings, one per instance (``- {song: a.wav, bpm: 120}``).
``rows.csv``
    a CSV file with a header row; cells are parsed like ``--set`` values (``120`` is a number),
    an empty cell keeps the graph's default.
``NAME=GLOB``
    one row per file matching GLOB (sorted), with graph parameter NAME set to its path:
    ``song=songs/*.wav``.

A row may carry an ``id`` (a YAML key or CSV column) naming its folder; otherwise a glob row is
named after its file's stem and a listed row after its position (``000``, ``001``, ...).
"""
from __future__ import annotations

import csv
import glob as _glob
import io
import json
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .api import open_cache
from .errors import GraphError, InputError, KaguraError
from .execute import check_paths
from .io import atomic_path, regular_file
from .progress import Reporter
from .spec import load_graph, parse_overrides, parse_value
from .yamlines import YamlError, read_text, read_yaml

__all__ = ["MatrixError", "MatrixRow", "Instance", "FarmResult", "read_matrix", "farm", "farm_main"]

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
_DONE = ("ok", "failed", "invalid", "cancelled")


class MatrixError(KaguraError, ValueError):
    """The farm's matrix cannot be read: the message names the file, the line and what is wrong."""


@dataclass
class MatrixRow:
    """One row of a farm matrix: its instance id, graph parameter overrides and where it came from."""

    id: str
    params: dict
    source: str


@dataclass
class Instance:
    """One farm instance and, once run, its outcome."""

    row: MatrixRow
    index: int
    out: Path
    status: str = "pending"           # pending, running, ok, failed, invalid, cancelled
    error: str | None = None
    graph: object = None              # the loaded Graph (None when invalid)
    result: object = None             # its RunResult
    outputs: dict = field(default_factory=dict)
    finished_s: float | None = None

    def counts(self) -> dict:
        c = {"ran": 0, "cached": 0, "failed": 0, "skipped": 0}
        if self.result is not None:
            for r in self.result.records.values():
                if r.status in c:
                    c[r.status] += 1
        return c

    def compute_s(self) -> float:
        return sum(r.seconds for r in self.result.records.values()) if self.result is not None else 0.0

    def to_json(self) -> dict:
        c = self.counts()
        return {"id": self.row.id, "index": self.index, "source": self.row.source, "status": self.status,
                "params": self.row.params, "out": str(self.out), **c,
                "seconds": round(self.compute_s(), 4),
                "finished_s": None if self.finished_s is None else round(self.finished_s, 3),
                "outputs": self.outputs, "error": self.error}


@dataclass
class FarmResult:
    """What :func:`farm` did: the instances, the manifest paths and the task counts."""

    graph: str
    instances: list
    manifest: Path
    manifest_csv: Path
    seconds: float
    tasks: dict

    @property
    def ok(self) -> bool:
        return all(i.status == "ok" for i in self.instances)

    def counts(self) -> dict:
        return _counts(self.instances)


def _counts(instances) -> dict:
    c = {s: 0 for s in _DONE + ("pending", "running")}
    for i in instances:
        c[i.status] += 1
    return {k: v for k, v in c.items() if v or k in _DONE}


# --------------------------------------------------------------------------- matrix
def _check_ids(rows: list[MatrixRow]):
    seen = {}
    for r in rows:
        if not _ID.match(r.id):
            raise MatrixError(f"{r.source}: instance id {r.id!r} must start with a letter or digit and use only "
                              "letters, digits, '_', '-' and '.' (it names the instance's folder)")
        if r.id in seen:
            raise MatrixError(f"{r.source}: instance id {r.id!r} is used twice (first at {seen[r.id]})")
        seen[r.id] = r.source


def _row_id(explicit, index: int, n: int) -> str:
    return str(explicit) if explicit not in (None, "") else f"{index:0{max(3, len(str(n - 1)))}d}"


def _read_yaml_rows(path: Path, shown: str) -> list[MatrixRow]:
    try:
        doc = read_yaml(path, shown=shown, what="matrix")
    except YamlError as e:
        raise MatrixError(str(e)) from None
    if not isinstance(doc.data, list):
        raise MatrixError(f"{doc.where()}: a YAML matrix must be a list of mappings, one per instance "
                          "(- {param: value, ...})")
    rows = []
    n = len(doc.data)
    for i, value in enumerate(doc.data):
        if not isinstance(value, dict):
            raise MatrixError(f"{doc.where(i)}: row {i} must be a mapping of graph parameter: value, "
                              f"got {type(value).__name__} {value!r}")
        explicit = value.pop("id", None)
        rows.append(MatrixRow(_row_id(explicit, i, n), value, doc.where(i)))
    return rows


def _read_csv_rows(path: Path, shown: str) -> list[MatrixRow]:
    try:
        text = read_text(path, shown=shown, what="matrix")
    except YamlError as e:
        raise MatrixError(str(e)) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise MatrixError(f"{shown}:1: empty CSV matrix (expected a header row of graph parameter names)") from None
    header = [h.strip() for h in header]
    if not all(header) or len(set(header)) != len(header):
        raise MatrixError(f"{shown}:1: the header row must name each column once, got {header}")
    raw = []
    for cells in reader:
        line = reader.line_num
        if not any(c.strip() for c in cells):
            continue
        if len(cells) != len(header):
            raise MatrixError(f"{shown}:{line}: {len(cells)} cells, the header has {len(header)} ({', '.join(header)})")
        raw.append((line, dict(zip(header, (c.strip() for c in cells)))))
    rows = []
    for i, (line, cells) in enumerate(raw):
        explicit = cells.pop("id", None)
        params = {}
        for k, v in cells.items():
            if v != "":
                try:
                    params[k] = parse_value(v, f"{shown}:{line}: column {k!r}")
                except YamlError as e:
                    raise MatrixError(f"{e.file}: {e.problem}") from None
        rows.append(MatrixRow(_row_id(explicit, i, len(raw)), params, f"{shown}:{line}"))
    return rows


def _read_glob_rows(spec: str, cwd: Path) -> list[MatrixRow]:
    name, pattern = spec.split("=", 1)
    name = name.strip()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise MatrixError(f"--matrix {spec!r}: {name!r} is not a graph parameter name (expected NAME=GLOB)")
    full = pattern if os.path.isabs(pattern) else str(cwd / pattern)
    files = sorted(p for p in _glob.glob(full, recursive=True) if os.path.isfile(p))
    if not files:
        raise MatrixError(f"--matrix {spec!r}: no file matches {pattern!r} (relative to {cwd})")
    rows, used = [], {}
    for f in files:
        stem = re.sub(r"[^A-Za-z0-9_.\-]", "_", Path(f).stem).lstrip("_.-") or "file"
        used[stem] = used.get(stem, 0) + 1
        rid = stem if used[stem] == 1 else f"{stem}-{used[stem]}"
        shown = os.path.relpath(f, cwd) if not os.path.isabs(pattern) else f
        rows.append(MatrixRow(rid, {name: shown}, f"{spec} -> {shown}"))
    return rows


def _not_a_file(path) -> str | None:
    """Why `path` cannot be read as a file ("file not found", "a FIFO, not a regular file
    ..."), found without opening it; None for a regular file."""
    if Path(path).is_file():
        return None
    try:
        regular_file(path)
    except InputError as e:
        return str(e).removeprefix(f"{path}: ")
    except OSError:
        pass
    return "file not found"


def read_matrix(spec: str, *, cwd=None) -> list[MatrixRow]:
    """Rows of a farm matrix: a ``.yaml``/``.yml`` or ``.csv`` file, or ``NAME=GLOB``.

    Raises
    ------
    MatrixError
        naming the file and line (or the glob) and what is wrong.
    """
    cwd = Path(cwd or os.getcwd()).resolve()
    path = Path(spec) if os.path.isabs(spec) else cwd / spec
    if not path.exists() and "=" in spec:
        rows = _read_glob_rows(spec, cwd)
    elif path.suffix.lower() in (".yaml", ".yml", ".csv"):
        if (why := _not_a_file(path)) is not None:
            raise MatrixError(f"--matrix {spec}: {why}")
        rows = (_read_csv_rows if path.suffix.lower() == ".csv" else _read_yaml_rows)(path, spec)
    else:
        raise MatrixError(f"--matrix {spec!r}: expected a .yaml, .yml or .csv file of rows, or NAME=GLOB")
    if not rows:
        raise MatrixError(f"--matrix {spec}: no rows")
    _check_ids(rows)
    return rows


# --------------------------------------------------------------------------- outputs & manifest
def _summarise(value):
    """A manifest cell for an output value: scalars as they are, files by path, the rest by type."""
    from . import types as T

    if isinstance(value, T.File):
        return value.path
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, dict)):
        text = json.dumps(value, default=str)
        return value if len(text) <= 200 else f"{type(value).__name__} of {len(value)}"
    return type(value).__name__


def _write_manifest(path: Path, doc: dict, instances: list[Instance]):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, default=str))
    pnames = list(dict.fromkeys(k for i in instances for k in i.row.params))
    onames = list(dict.fromkeys(k for i in instances for k in i.outputs))
    cols = ["id", "status", "ran", "cached", "failed", "skipped", "seconds", "out", "error"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols + [f"param.{p}" for p in pnames] + [f"output.{o}" for o in onames])
    for inst in instances:
        d = inst.to_json()
        w.writerow([d[c] if d[c] is not None else "" for c in cols]
                   + [inst.row.params.get(p, "") for p in pnames] + [inst.outputs.get(o, "") for o in onames])
    with atomic_path(path.with_suffix(".csv")) as tmp:
        tmp.write_text(buf.getvalue())


# --------------------------------------------------------------------------- farm
def farm(graph, rows: list[MatrixRow], *, out="out/farm", cache="default", scheduler: str | None = None,
         workers: int | None = None, retries: int | None = None, sets: dict | None = None,
         reporter: Reporter | None = None, cwd=None, matrix: str = "", write_outside=()) -> FarmResult:
    """Run `graph` once per row of `rows` on dask.distributed; returns a FarmResult.

    Parameters
    ----------
    graph : str or Path
        The graph file.
    rows : list of MatrixRow
        From :func:`read_matrix`.
    out : str or Path
        Farm folder: ``OUT/<id>/`` per instance, ``OUT/manifest.json`` and ``.csv``.
    cache : str, Path, Cache or None
        The cache, on a filesystem every worker shares (``"default"``: ``$KAGURA_CACHE`` or
        the user cache dir).
    scheduler : str, optional
        Scheduler address or scheduler file; None starts a LocalCluster of `workers` processes.
    retries : int, optional
        Reschedules of a task after its worker died (LocalCluster default 2).
    sets : dict, optional
        Overrides applied to every instance before its row's.
    write_outside : iterable of str or Path
        Folders outside an instance's folder that its output files may be written under; any
        other output path outside it, or onto an input, makes the instance ``invalid``
        (the checks of ``kagura run``, :func:`~kagura.runner.execute.check_paths`).

    Ctrl-C cancels the running tasks, writes the manifest (unfinished instances
    ``cancelled``) and re-raises KeyboardInterrupt.
    """
    from .dask_executor import connect, execute_plan, plan_graphs

    t0 = time.perf_counter()
    reporter = reporter or Reporter(quiet=True)
    cwd = Path(cwd or os.getcwd()).resolve()
    out = Path(out)
    out = out if out.is_absolute() else cwd / out
    cache = open_cache(cache, reporter)
    instances = [Instance(r, i, out / r.id) for i, r in enumerate(rows)]
    for inst in instances:
        try:
            loaded = load_graph(graph, {**(sets or {}), **inst.row.params}, out_dir=inst.out, cwd=cwd)
            check_paths(loaded, loaded.out_dir, write_outside)
            inst.graph = loaded
        except (GraphError, InputError) as e:
            inst.status, inst.error = "invalid", f"row {inst.row.source}: {e}"
    valid = [i for i in instances if i.graph is not None]
    plan = plan_graphs([i.graph for i in valid], cache)
    for inst, res in zip(valid, plan.results):
        inst.result = res
    run = _FarmRun(instances, valid, plan, reporter, out / "manifest.json", t0,
                   {"graph": str(graph), "matrix": matrix, "out": str(out),
                    "cache": str(cache.root) if cache.enabled else None,
                    "scheduler": scheduler or f"LocalCluster({workers or os.cpu_count()} workers)"})
    run.start(Path(graph).name)
    try:
        if plan.tasks:
            with connect(scheduler, workers=workers, retries=retries) as client:
                execute_plan(client, plan, retries=2 if retries is None else retries,
                             on_done=run.on_done, on_tick=run.on_tick)
    except KeyboardInterrupt:
        for inst in valid:
            if inst.status in ("pending", "running"):
                run.finish(inst)
        run.write(force=True)
        raise
    run.write(force=True)
    return FarmResult(str(graph), instances, run.manifest, run.manifest.with_suffix(".csv"),
                      time.perf_counter() - t0, run.tasks)


class _FarmRun:
    """The client's view of a farm in progress: instance states, progress lines, the manifest."""

    def __init__(self, instances, valid, plan, reporter, manifest: Path, t0: float, header: dict):
        self.instances, self.valid, self.plan = instances, valid, plan
        self.reporter, self.manifest, self.t0, self.header = reporter, manifest, t0, header
        self.started = time.monotonic()
        self.last_write = 0.0
        self.done = 0
        self.tasks = {"nodes": plan.n_nodes,
                      "cached": sum(r.status == "cached" for res in plan.results for r in res.records.values()),
                      "submitted": len(plan.tasks), "shared": sum(len(t.users) - 1 for t in plan.tasks.values())}
        #: task key -> indices (into `valid`) of the instances it serves
        self.users_of = {}
        for task in plan.tasks.values():
            for gi, _ in task.users:
                self.users_of.setdefault(task.key, set()).add(gi)
        # an instance is running once a task of its own (not one it shares) is executing
        self.own_of = {key: next(iter(gis)) for key, gis in self.users_of.items() if len(gis) == 1}

    def start(self, graph_name: str):
        invalid = [i for i in self.instances if i.status == "invalid"]
        t = self.tasks
        self.reporter.line(f"farm {graph_name}: {len(self.instances)} instances ({len(invalid)} invalid), "
                           f"{t['nodes']} nodes, {t['cached']} cached, {t['submitted']} tasks to run "
                           f"({t['shared']} shared between instances)")
        for inst in invalid:
            self.finish(inst)
        for inst in self.valid:
            if self._remaining(inst) == 0:
                self.finish(inst)
        self.write(force=True)

    def doc(self) -> dict:
        return {**self.header, "seconds": round(time.perf_counter() - self.t0, 3),
                "ok": all(i.status == "ok" for i in self.instances), "counts": _counts(self.instances),
                "tasks": self.tasks, "instances": [i.to_json() for i in self.instances]}

    def write(self, force=False):
        """Rewrite the manifest (atomically; at most once a second unless forced)."""
        now = time.monotonic()
        if force or now - self.last_write >= 1.0:
            self.last_write = now
            _write_manifest(self.manifest, self.doc(), self.instances)

    @staticmethod
    def _remaining(inst: Instance) -> int:
        return sum(r.status not in ("ran", "cached", "failed", "skipped") for r in inst.result.records.values())

    def finish(self, inst: Instance):
        """Settle an instance whose nodes are all done: status, outputs, run.json, a progress line."""
        from .api import write_run_report

        res = inst.result
        if inst.status != "invalid":
            records = list(res.records.values())
            if all(r.status in ("ran", "cached") for r in records):
                inst.status = "ok"
                for oname in inst.graph.outputs:
                    try:
                        inst.outputs[oname] = _summarise(res[oname])
                    except KeyError as e:
                        inst.outputs[oname] = f"unavailable: {e}"
            elif not any(r.status == "failed" for r in records) and any(
                    r.error and r.error.startswith("cancelled") for r in records):
                inst.status, inst.error = "cancelled", "cancelled: the farm was interrupted"
            else:
                inst.status = "failed"
                bad = next(r for r in records if r.status == "failed")
                inst.error = f"node {bad.node!r} ({bad.type}) at {bad.location}: {bad.error}"
            res.seconds = inst.compute_s()
            write_run_report(res, inst.out)
        inst.finished_s = time.monotonic() - self.started
        self.done += 1
        c = inst.counts()
        tail = f"  {c['ran']} ran, {c['cached']} cached  {inst.compute_s():.2f}s" if inst.result else ""
        self.reporter.line(f"[{self.done}/{len(self.instances)}] {inst.status:<9} {inst.row.id}{tail}"
                           + (f"\n    {inst.error}" if inst.error else ""))
        self.write()

    def on_done(self, task):
        for gi in sorted(self.users_of[task.key]):
            inst = self.valid[gi]
            if inst.status in ("pending", "running") and self._remaining(inst) == 0:
                self.finish(inst)

    def on_tick(self, running: set):
        for key in running:
            gi = self.own_of.get(key)
            if gi is not None and self.valid[gi].status == "pending":
                self.valid[gi].status = "running"
        n_run = sum(i.status == "running" for i in self.instances)
        n_fail = sum(i.status in ("failed", "invalid") for i in self.instances)
        self.reporter.update("farm", f"{n_run} running, {n_fail} failed", self.done, len(self.instances), self.started)
        self.write()


def farm_main(args) -> int:
    """`kagura farm` (see runner/cli.py): exit 0 when every instance is ok, 1 when one failed,
    2 when the matrix cannot be read or no row gives a valid graph."""
    from .dask_executor import SchedulerError

    reporter = Reporter(quiet=getattr(args, "quiet", False))
    try:
        rows = read_matrix(args.matrix)
        sets = parse_overrides(args.sets)
    except (MatrixError, GraphError) as e:
        print(f"kagura farm: {e}", file=sys.stderr)
        return 2
    if (why := _not_a_file(args.graph)) is not None:
        print(f"kagura farm: graph {args.graph}: {why}", file=sys.stderr)
        return 2
    try:
        res = farm(args.graph, rows, out=args.out, cache=args.cache or "default", scheduler=args.scheduler,
                   workers=args.workers, retries=args.retries, sets=sets, reporter=reporter, matrix=args.matrix,
                   write_outside=getattr(args, "write_outside", ()))
    except SchedulerError as e:
        print(f"kagura farm: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"kagura farm: interrupted; manifest in {Path(args.out) / 'manifest.json'}", file=sys.stderr)
        raise
    c = res.counts()
    print(f"farm {Path(args.graph).name}: " + ", ".join(f"{v} {k}" for k, v in c.items())
          + f" of {len(res.instances)} instances in {res.seconds:.2f}s ({res.tasks['submitted']} tasks, "
          f"{res.tasks['shared']} shared, {res.tasks['cached']} nodes cached); manifest in {res.manifest}",
          file=sys.stderr)
    for inst in res.instances:
        if inst.status in ("failed", "invalid"):
            print(f"FAILED {inst.row.id} ({inst.status}): {inst.error}", file=sys.stderr)
    if all(i.status == "invalid" for i in res.instances):
        return 2
    return 0 if res.ok else 1
