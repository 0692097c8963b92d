"""The dask executor: every node is one dask.distributed task that passes cache keys, not data.

A task reads its inputs from the cache by key and writes its outputs to the cache (a shared
filesystem path on a farm), under the same keys the local executor computes, so a local run and
a dask run share entries. Keys are computed on the client before anything is submitted; nodes
already cached are not submitted at all, and identical nodes (the same key, e.g. one trained
model shared by 200 farm instances) are submitted once.

What travels to a worker is plain data: the node type's name, version and module, its
resolved parameters and its inputs' ``(key, port)`` pairs. The worker resolves the node type
from its own installed code and refuses to run it when that code differs from the client's
(the code digest is part of the key: a worker with other code would store a wrong result under
a right-looking key). Values travel through dask only for nodes that are not cached (node types
declared ``cache=False``, or a disabled cache).

A node that raises is reported as ``failed`` by its task's *result*, not by a task exception,
so its dependants are ``skipped`` and everything else finishes, as in the local executor. A
task whose worker dies is rescheduled by dask on another worker, at most
``distributed.scheduler.allowed-failures`` times (``retries`` for a LocalCluster we start);
then it is reported as failed with a KilledWorker error.
"""
from __future__ import annotations

import contextlib
import importlib
import logging
import os
import shutil
import signal
import sys
import time
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from . import types as T
from .cache import Cache, running_marker
from .errors import KaguraError
from .execute import (RSS_SAMPLER, NodeRecord, RunResult, cached_outputs, compute_keys, error_text, forced_nodes,
                      file_outputs_intact, new_records, run_node)
from .progress import Reporter, current_node, current_run_info
from .spec import Graph, Loc, NodeInstance

__all__ = ["run_dask", "connect", "Task", "Plan", "plan_graphs", "execute_plan", "SchedulerError",
           "dask_setup"]

_FINAL = ("ran", "cached", "failed", "skipped")


class SchedulerError(KaguraError):
    """The dask scheduler cannot be reached or refused what kagura needs from it."""


# --------------------------------------------------------------------------- cluster
def dask_setup(worker):  # noqa: ARG001 - dask's preload hook signature
    """Worker preload (``--preload kagura.runner.dask_executor``): Ctrl-C belongs to the client.

    A terminal's Ctrl-C reaches every process of the foreground group, LocalCluster workers
    included; they would die printing tracebacks while the client is still cancelling. The
    client cancels the work and closes the cluster, which ends them cleanly.
    """
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:
        pass  # not the main thread of the worker process: nothing to protect
    # a task the client cancelled is logged as a warning with a stack; the client reports it
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
    # the worker's task threads import node libraries lazily (see kagura.runner.nodes._preload)
    from .nodes import preload_for_threads
    preload_for_threads()


@contextlib.contextmanager
def connect(scheduler: str | None = None, *, workers: int | None = None, retries: int | None = None):
    """A dask Client: to `scheduler`, or to a LocalCluster on 127.0.0.1 that is closed on exit.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://HOST:PORT``, or the path of a scheduler file (``dask scheduler --scheduler-file``,
        what dask-jobqueue and SLURM scripts share). None starts a LocalCluster.
    workers : int, optional
        LocalCluster worker processes (default: the CPU count), one thread each: nodes are
        CPU-bound Python, so processes, not threads, give parallelism.
    retries : int, optional
        How many times a task may be rescheduled after its worker died (dask's
        ``allowed-failures``): 2 for a LocalCluster when None; a given scheduler's is changed
        only when set (it is a scheduler-wide setting that other clients share).
    """
    import dask
    from distributed import Client, LocalCluster

    retries = None if retries is None else int(retries)
    if scheduler:
        is_file = scheduler.endswith(".json") or (Path(scheduler).is_file() and "://" not in scheduler)
        try:
            # the wait is dask's distributed.comm.timeouts.connect (30 s; env DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT)
            client = Client(scheduler_file=scheduler) if is_file else Client(scheduler)
        except (OSError, TimeoutError, ValueError) as e:
            raise SchedulerError(f"cannot reach the dask scheduler {scheduler}: {e}") from None
        try:
            if retries is not None:
                try:
                    # a lambda travels by value: the scheduler need not have kagura installed
                    client.run_on_scheduler(lambda dask_scheduler, n=retries: setattr(dask_scheduler, "allowed_failures", n))
                except Exception as e:  # noqa: BLE001 - a locked-down scheduler keeps its own setting
                    print(f"warning: could not set allowed-failures={retries} on {scheduler}: {e}", file=sys.stderr)
            yield client
        finally:
            client.close()
        return
    n = max(1, int(workers or os.cpu_count() or 1))
    with dask.config.set({"distributed.scheduler.allowed-failures": 2 if retries is None else retries}), \
            warnings.catch_warnings():
        # the scheduler's HTTP endpoint (health checks; no dashboard) falls back to a free port
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, preload=[__name__])
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


# --------------------------------------------------------------------------- plan
@dataclass
class Task:
    """One dask task: a node run, shared by every (graph, node) with its cache key."""

    key: str
    desc: dict
    deps: list                                   # cache keys of upstream tasks in the plan
    users: list = field(default_factory=list)    # (graph index, node name), first one owns it
    outcome: dict | None = None


@dataclass
class Plan:
    """The tasks of one or more graphs, deduplicated by cache key, in topological order."""

    tasks: dict                                  # cache key -> Task (insertion order is topological)
    results: list                                # one RunResult per graph, records pending/cached

    @property
    def n_nodes(self) -> int:
        return sum(len(r.records) for r in self.results)


def _node_desc(graph: Graph, inst: NodeInstance, keys: dict, forced: bool) -> dict:
    nt = inst.type
    inputs = {}
    for port, ref in inst.inputs.items():
        refs = ref if isinstance(ref, list) else [ref]
        inputs[port] = {"list": isinstance(ref, list), "refs": [(keys[r.node], r.port, r.node) for r in refs]}
    return {"key": keys[inst.name], "node": inst.name, "type": nt.name, "version": nt.version,
            "code": nt.code_digest, "module": getattr(nt.func, "__module__", ""),
            "qualname": getattr(nt.func, "__qualname__", ""), "params": dict(inst.params), "inputs": inputs,
            "cache": nt.cache, "force": forced, "graph": graph.name, "graph_file": graph.file,
            "location": f"{inst.loc.file}:{inst.loc.line}"}


def plan_graphs(graphs: list[Graph], cache: Cache, *, force=()) -> Plan:
    """Keys, cache check and deduplicated tasks of `graphs` (`force`: node names to rerun).

    Nodes found in the cache are recorded ``cached`` and get no task; as in the local executor,
    a cached node whose written files are gone or changed runs again.
    """
    tasks: dict[str, Task] = {}
    task_of: dict[tuple, str] = {}        # (graph index, node) -> key of the task that runs it
    results = []
    for gi, graph in enumerate(graphs):
        order = graph.order()
        forced = forced_nodes(graph, force, order)      # the named nodes and their dependants
        keys = compute_keys(graph, order=order)
        records = new_records(graph, keys, order)
        result = RunResult(graph, records, keys, cache)
        results.append(result)
        for n in order:
            inst = graph.nodes[n]
            key = keys[n]
            if n not in forced and key not in tasks:
                hit, got = cached_outputs(inst, key, cache)
                if hit:
                    if got is not None:
                        result.values[n] = got
                    records[n].status = "cached"
                    continue
            # a forced node gets a task of its own: dask would hand back a result it still holds
            task_key = key if n not in forced else f"{key}-force-{uuid.uuid4().hex[:8]}"
            task_of[(gi, n)] = task_key
            if task_key in tasks:
                tasks[task_key].users.append((gi, n))
                continue
            deps = list(dict.fromkeys(task_of[(gi, u)] for u in inst.upstream() if (gi, u) in task_of))
            tasks[task_key] = Task(task_key, _node_desc(graph, inst, keys, n in forced), deps, [(gi, n)])
    return Plan(tasks, results)


# --------------------------------------------------------------------------- worker side
_WORKER_CACHES: dict = {}


def _worker_cache(root) -> Cache:
    if root not in _WORKER_CACHES:
        _WORKER_CACHES[root] = Cache(root)
    return _WORKER_CACHES[root]


def _resolve_type(desc: dict):
    """The worker's own declaration of the node type in `desc` (its module imported)."""
    from . import nodes as N

    nt = None
    try:
        obj = importlib.import_module(desc["module"])
        for part in desc["qualname"].split("."):
            obj = getattr(obj, part)
        nt = getattr(obj, "__kagura_node__", None)
    except (ImportError, AttributeError):
        nt = None
    if nt is None or nt.name != desc["type"]:
        nt = N.get_node_type(desc["type"])
    if nt is None:
        raise KaguraError(f"node type {desc['type']!r} (module {desc['module']}) is not installed on this worker: "
                          "install the same node packages on every worker (or set KAGURA_PLUGINS there)")
    if nt.version != desc["version"] or nt.code_digest != desc["code"]:
        raise KaguraError(f"this worker's code for node type {desc['type']!r} differs from the client's "
                          f"(version {nt.version} vs {desc['version']}, module digest {nt.code_digest} vs "
                          f"{desc['code']}): install the same kagura and node packages on every worker")
    return nt


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


def _execute(desc: dict, cache_root, *deps) -> dict:
    """Run one node on a worker; returns a small outcome dict (values only for uncached nodes)."""
    t0 = time.perf_counter()
    out = {"status": "failed", "seconds": 0.0, "worker": _worker_name(), "node": desc["node"], "key": desc["key"]}
    bad = [d["node"] for d in deps if d["status"] not in ("ran", "cached")]
    if bad:
        out.update(status="skipped", error=f"skipped: upstream {', '.join(bad)} did not complete")
        return out
    cache = _worker_cache(cache_root)
    key = desc["key"]
    slot = RSS_SAMPLER.begin()
    marker = None
    try:
        nt = _resolve_type(desc)
        in_band = not (nt.cache and cache.enabled)
        if not desc["force"] and not in_band and cache.has(key):
            # stored meanwhile (another farm, or an earlier attempt whose worker died after writing)
            got = cache.get(key)
            if got is not None and file_outputs_intact(got):
                out["status"] = "cached"
                return out
        upstream = {d["key"]: d for d in deps}
        inputs = {}
        for port, spec in desc["inputs"].items():
            vals = []
            for ukey, uport, unode in spec["refs"]:
                band = upstream.get(ukey, {}).get("values")
                if band is not None:
                    vals.append(band[uport])
                    continue
                got = cache.get(ukey)
                if got is None:
                    raise KaguraError(f"input {port!r}: the cache entry {ukey[:12]} of upstream node {unode!r} is "
                                      f"missing or failed verification in {cache_root} (is the cache on a "
                                      "filesystem every worker shares?)")
                vals.append(got[uport])
            inputs[port] = vals if spec["list"] else vals[0]
        inst = NodeInstance(desc["node"], nt, dict(desc["params"]), {}, [], Loc(desc["location"], None))
        if cache_root is not None:
            marker = running_marker(cache_root, key)
            os.close(os.open(marker, os.O_CREAT | os.O_WRONLY, 0o644))
        token = current_node.set((Reporter(tty=False), desc["node"]))
        info = current_run_info.set({"graph": desc["graph"], "graph_file": desc["graph_file"], "node": desc["node"],
                                     "node_type": nt.name, "cache_key": key})
        try:
            outputs = run_node(inst, inputs)
        finally:
            current_node.reset(token)
            current_run_info.reset(info)
        if in_band:
            out["values"] = outputs
        else:
            cache.put(key, nt.name, outputs, {"node": desc["node"], "graph": desc["graph"]})
        out["status"] = "ran"
    except Exception as e:  # noqa: BLE001 - a node's failure is its result; dask retries are for dead workers
        out["error"], out["traceback"] = error_text(e)
    finally:
        if marker is not None:
            _remove_marker(marker)
        out["seconds"] = time.perf_counter() - t0
        out["peak_rss_mb"] = round(RSS_SAMPLER.end(slot), 1)
    return out


# --------------------------------------------------------------------------- client side
def _error_outcome(exc: BaseException, blamed: bool) -> dict:
    from distributed import KilledWorker

    if blamed:
        return {"status": "skipped", "error": "skipped: an upstream task did not complete"}
    if isinstance(exc, KilledWorker):
        text = (f"KilledWorker: every worker that ran this task died (last: {exc.last_worker.address}, "
                f"allowed failures {exc.allowed_failures})")
    else:
        text = f"{type(exc).__name__}: {exc}"
    return {"status": "failed", "error": text}


def _apply(plan: Plan, task: Task, outcome: dict):
    """Copy a task's outcome into the record of every (graph, node) that shares it."""
    task.outcome = outcome
    for i, (gi, n) in enumerate(task.users):
        rec = plan.results[gi].records[n]
        status = outcome["status"]
        owner = i == 0
        # a shared node ran once; for every other instance its result came from that run
        rec.status = "cached" if (status == "ran" and not owner) else status
        rec.seconds = outcome.get("seconds", 0.0) if owner else 0.0
        rec.peak_rss_mb = outcome.get("peak_rss_mb")
        rec.error = outcome.get("error")
        rec.traceback = outcome.get("traceback")
        if "worker" in outcome:
            rec.worker = outcome["worker"]
        if "values" in outcome:
            plan.results[gi].values[n] = outcome["values"]


#: times a task is resubmitted after dask gave it up as KilledWorker although it never started
#: (a bystander queued on workers that something else killed)
BYSTANDER_RESUBMITS = 8


def _remove_marker(marker: str) -> None:
    try:
        os.unlink(marker)
    except FileNotFoundError:
        pass
    except (IsADirectoryError, PermissionError):  # a folder left by an older kagura
        shutil.rmtree(marker, ignore_errors=True)
    except OSError:
        pass


def execute_plan(client, plan: Plan, *, retries: int = 2, on_done=None, on_tick=None, poll: float = 0.05,
                 tick_every: float = 0.5) -> None:
    """Submit the plan's tasks to `client` and fill its results' records as they finish.

    Parameters
    ----------
    on_done : callable(Task), optional
        Called on the client for every finished task (after its records are filled).
    on_tick : callable(running_keys: set), optional
        Called about every `tick_every` seconds with the cache keys being processed now.

    Dask counts a worker's death against every task *assigned* to it, queued ones included, so
    a node that keeps killing its workers would take innocent tasks down with it. A task that
    dask reports as KilledWorker is therefore failed only if it had started (its running marker
    is in the cache's tmp/); otherwise it and its dependants are submitted again, at most
    BYSTANDER_RESUBMITS times.

    Ctrl-C (KeyboardInterrupt) cancels every unfinished task, marks its nodes ``skipped``
    ("cancelled") and re-raises.
    """
    from distributed import KilledWorker, as_completed

    if not plan.tasks:
        return
    root = str(plan.results[0].cache.root.resolve()) if plan.results[0].cache.enabled else None
    futures = {}
    by_future = {}
    order = {k: i for i, k in enumerate(plan.tasks)}
    children: dict[str, list] = {}
    for key, task in plan.tasks.items():
        for d in task.deps:
            children.setdefault(d, []).append(key)
    resubmits: dict[str, int] = {}

    def submit(task: Task, suffix: str = ""):
        if root is not None:
            _remove_marker(running_marker(root, task.desc["key"]))
        fut = client.submit(_execute, task.desc, root, *[futures[d] for d in task.deps],
                            key=f"{task.desc['type']}-{task.key}{suffix}", retries=retries)
        old = futures.get(task.key)
        if old is not None:
            by_future.pop(old.key, None)      # its late error, if any, is ignored
        futures[task.key] = fut
        by_future[fut.key] = task
        return fut

    def bystander(task: Task, exc) -> bool:
        return (isinstance(exc, KilledWorker) and root is not None
                and resubmits.get(task.key, 0) < BYSTANDER_RESUBMITS
                and not os.path.lexists(running_marker(root, task.desc["key"])))

    try:
        for task in plan.tasks.values():
            submit(task)
        pending = as_completed(list(futures.values()))
        last_tick = 0.0
        while not pending.is_empty():
            batch = pending.next_batch(block=False) if pending.has_ready() else []
            batch = [f for f in batch if f.key in by_future]
            # a result held only by a worker that died is "lost" until dask has recomputed it
            for f in [f for f in batch if f.status in ("lost", "pending")]:
                pending.add(f)
            batch = [f for f in batch if f.status not in ("lost", "pending")]
            ok = [f for f in batch if f.status == "finished"]
            for f, outcome in zip(ok, client.gather(ok) if ok else []):
                _apply(plan, by_future[f.key], outcome)
                on_done and on_done(by_future[f.key])
            # in plan order, so an upstream's error is known before its dependants' (which dask
            # errs with the same exception) are told apart from it
            for f in sorted((f for f in batch if f.status != "finished"), key=lambda f: order[by_future[f.key].key]):
                if f.key not in by_future:
                    continue                  # replaced by a resubmission meanwhile
                task = by_future[f.key]
                exc = f.exception() if f.status == "error" else KaguraError(f"task {f.status}")
                blamed = any(futures[d].status in ("error", "cancelled")
                             or (plan.tasks[d].outcome or {}).get("status") in ("failed", "skipped") for d in task.deps)
                if not blamed and bystander(task, exc):
                    n = resubmits[task.key] = resubmits.get(task.key, 0) + 1
                    again = [task.key]
                    for k in plan.tasks:      # its unfinished dependants, in plan order
                        if order[k] > order[task.key] and plan.tasks[k].outcome is None and any(
                                d in again for d in plan.tasks[k].deps):
                            again.append(k)
                    for k in again:
                        pending.add(submit(plan.tasks[k], f"-again{n}"))
                    continue
                _apply(plan, task, _error_outcome(exc, blamed))
                on_done and on_done(task)
            now = time.monotonic()
            if on_tick and now - last_tick >= tick_every:
                last_tick = now
                on_tick(_running_keys(client, by_future))
            if not batch:
                time.sleep(poll)
    except KeyboardInterrupt:
        # not force=True: a task another client also wants (same key, another farm) goes on for it
        client.cancel([f for f in futures.values() if not f.done()])
        for task in plan.tasks.values():
            if task.outcome is None:
                _apply(plan, task, {"status": "skipped", "error": "cancelled: the run was interrupted"})
        raise
    finally:
        futures.clear()
        by_future.clear()


def _running_keys(client, by_future: dict) -> set:
    """Cache keys of the tasks executing now, as the scheduler last heard from the workers.

    One call to the scheduler (workers report what they execute in their heartbeats), not to
    every worker: a worker busy in a GIL-holding node answers slowly. The scheduler's
    ``processing`` would also count tasks merely queued on a worker; it is the fallback when
    the scheduler refuses to run a function.
    """
    try:
        keys = client.run_on_scheduler(
            lambda dask_scheduler: [ts.key for ws in dask_scheduler.workers.values() for ts in ws.executing])
    except Exception:  # noqa: BLE001 - progress is best effort; the run goes on
        try:
            keys = [k for ks in client.processing().values() for k in ks]
        except Exception:  # noqa: BLE001
            return set()
    return {by_future[k].key for k in keys if k in by_future}


def run_dask(graph: Graph, cache: Cache, *, scheduler: str | None = None, jobs: int = 1, force=(),
             reporter: Reporter | None = None, retries: int | None = None) -> RunResult:
    """Run `graph` on dask.distributed; returns a RunResult like :func:`run_local`'s.

    Parameters
    ----------
    graph : Graph
    cache : Cache
        On a cluster, a path every worker can read and write at the same location.
    scheduler : str, optional
        Scheduler address or scheduler file; None starts a LocalCluster of `jobs` workers.
    jobs : int
        LocalCluster worker processes (ignored with a scheduler).
    force : iterable of str
        Node names to rerun even when cached.
    retries : int, optional
        Reschedules of a task after its worker died (default: 2 for a LocalCluster; a given
        scheduler's own setting).
    """
    reporter = reporter or Reporter(quiet=True)
    plan = plan_graphs([graph], cache, force=force)
    result = plan.results[0]
    total = len(result.records)
    done = [total - sum(len(t.users) for t in plan.tasks.values())]
    if done[0]:
        reporter.line(f"{done[0]} of {total} nodes cached")
    if not plan.tasks:
        return result

    def on_done(task: Task):
        for _, n in task.users:
            done[0] += 1
            rec = result.records[n]
            mem = f", peak {rec.peak_rss_mb:.0f} MB" if rec.peak_rss_mb else ""
            where = f" on {rec.worker}" if rec.worker else ""
            reporter.line(f"[{done[0]}/{total}] {rec.status:<6} {n} ({rec.type}) {rec.seconds:.2f}s{mem}{where}"
                          + (f"\n    {rec.location}: {rec.error}" if rec.error else ""))

    with connect(scheduler, workers=jobs, retries=retries) as client:
        execute_plan(client, plan, retries=2 if retries is None else retries, on_done=on_done)
    return result
