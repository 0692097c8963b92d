"""The Python API: what the CLI does, for pipeline scripts and DCC shelves."""
from __future__ import annotations

import errno
import json
import os
import re
import time
from pathlib import Path

from . import spec as S
from .cache import Cache, default_cache_dir
from .errors import InputError
from .execute import RunResult, check_paths, compute_keys, run_local
from .io import atomic_path
from .progress import Reporter

__all__ = ["load", "validate", "run", "Result", "write_run_report", "report_stem", "writable_out"]

Result = RunResult


def load(path, params: dict | None = None, *, out="out", cwd=None) -> S.Graph:
    """Load and validate a graph file (raises GraphError listing every problem).

    The graph keeps `out` (as ``graph.out_dir``), so :func:`run` holds its output files
    inside that folder."""
    return S.load_graph(path, params, out_dir=out, cwd=cwd)


def validate(path, params: dict | None = None, *, out="out", cwd=None, write_outside=()) -> list:
    """Every problem of a graph file as a list of Diagnostics (empty when valid): what loading
    finds, then the output checks a run would make (:func:`~kagura.runner.execute.check_paths`)."""
    from .errors import Diagnostic, GraphError

    try:
        graph = load(path, params, out=out, cwd=cwd)
        check_paths(graph, graph.out_dir, write_outside)
    except GraphError as e:
        return e.diagnostics
    except InputError as e:
        return [Diagnostic(line) for line in str(e).splitlines()]
    return []


def run(graph, params: dict | None = None, *, out="out", cache="default", jobs: int = 1, force=(),
        executor: str = "local", scheduler: str | None = None, reporter: Reporter | None = None,
        run_report: bool = True, write_outside=()) -> RunResult:
    """Run a graph (a Graph or a path to one) and return its Result.

    Parameters
    ----------
    graph : Graph or str or Path
    params : dict, optional
        Graph parameter overrides (only when `graph` is a path).
    out : str or Path
        Output folder: relative output paths resolve under it; ``run.json`` is written there.
    cache : str, Path, Cache or None
        Cache folder (``"default"``: ``$KAGURA_CACHE`` or the user cache dir); None disables it.
    jobs : int
        Independent branches run in parallel, at most this many at once.
    force : iterable of str
        Node names to rerun even when cached.
    executor : {"local", "dask"}
    write_outside : iterable of str or Path
        Folders outside `out` that output files may be written under. Without them an output
        path that resolves outside `out` (``../x``, an absolute path) is refused, as is one
        onto an input file or the graph file of the same run; checked before anything runs.
        (A Graph without ``out_dir``, not made by :func:`load`, is checked only for overwrites.)

    Raises
    ------
    InputError
        An output path refused as above, `out` not writable, or a cache folder that is not
        kagura's.
    """
    if not isinstance(graph, S.Graph):
        graph = load(graph, params, out=out)
    check_paths(graph, graph.out_dir, write_outside)
    if run_report or any(ps.kind == "output_file" for inst in graph.nodes.values() for ps in inst.type.params.values()):
        writable_out(out)
    cache = open_cache(cache, reporter)
    t0 = time.perf_counter()
    if executor == "local":
        result = run_local(graph, cache, jobs=jobs, force=force, reporter=reporter)
    elif executor == "dask":
        from .dask_executor import run_dask

        result = run_dask(graph, cache, scheduler=scheduler, jobs=jobs, force=force, reporter=reporter)
    else:
        raise ValueError(f"unknown executor {executor!r} (local or dask)")
    result.seconds = time.perf_counter() - t0
    if run_report:
        write_run_report(result, Path(out))
    return result


def open_cache(cache, reporter: Reporter | None = None) -> Cache:
    """A Cache from ``"default"`` (``$KAGURA_CACHE`` or the user cache dir), a path, None
    (disabled) or a Cache; corrupt entries are reported through `reporter` and recomputed."""
    if isinstance(cache, Cache):
        return cache
    say = (reporter or Reporter()).line
    return Cache(default_cache_dir() if cache == "default" else cache, on_warning=say,
                 on_corrupt=lambda key, why: say(f"warning: cache entry {key[:12]} failed verification ({why}); recomputing"))


def writable_out(out) -> Path:
    """Create the output folder `out` if needed and check that it can be written.

    Raises
    ------
    InputError
        One line naming the folder and why (read-only, not a folder, no permission).
    """
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
    except OSError as e:
        raise InputError(f"output folder {out}: cannot write there ({e.strerror or e})") from None
    return out


def report_stem(name) -> str:
    """The graph's name as a file name for ``runs/``: letters, digits, ``_ . -``, no leading
    dot, so ``name: ../../x`` or ``name: /etc/x`` stays inside the output folder."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).lstrip(".")[:120]
    return stem or "graph"


def write_run_report(result: RunResult, out_dir: Path) -> Path:
    """Write ``run.json`` (and ``runs/<graph>.json``, named by :func:`report_stem`): one
    record per node (status, seconds, cache key, peak memory)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "run.json"
    head = {"graph": result.graph.name, "file": result.graph.file, "params": result.graph.params,
            "ok": result.ok, "counts": result.counts(), "seconds": round(getattr(result, "seconds", 0.0), 4),
            "cache": str(result.cache.root) if result.cache.enabled else None}
    # one call of json's C encoder, a node a line: `indent=` falls back to the pure-Python
    # encoder, which made writing this file 40 % of a cached rerun of a 1,000-node graph. The
    # newline goes only between records: inside a JSON string the quotes of '{"node": ' are
    # escaped, so the split cannot land in a value (and whitespace keeps the JSON valid anyway)
    records = json.dumps([r.to_json() for r in result.records.values()], default=str)
    records = records.replace('}, {"node": ', '},\n {"node": ')
    text = f'{json.dumps(head, default=str)[:-1]},\n "nodes": {records}}}\n'
    with atomic_path(path, durable=False) as tmp:
        tmp.write_text(text)
    # several graphs may share one output folder (make demo does): each also keeps its own copy
    with atomic_path(out_dir / "runs" / f"{report_stem(result.graph.name)}.json", durable=False) as tmp:
        tmp.write_text(text)
    return path
