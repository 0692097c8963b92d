"""How much source each built-in node's cache key covers, with the old rule and the new one.

Old rule (up to ddd286b): every file of the node's *package* and of every kagura package those
files import, raw bytes. New rule (runner/nodes.py, source_closure): the node's module and the
kagura modules it imports, transitively, as syntax trees without docstrings. Per domain the
table gives min/median/max over its node types of the lines (and files) covered, and the time
to compute one key from cold (every file parsed; a process computes it once per node module).

    .venv/bin/python tests/benchmarks/bench_code_key.py [--json out/bench/code_key.json]
"""
from __future__ import annotations

import argparse
import ast
import importlib.util
import json
import statistics
import sys
import time
from pathlib import Path

import kagura.runner.nodes as N
from kagura.nodes import LAYERS


# --------------------------------------------------------------------------- the old rule, as it was
def _old_package_dirs(name: str):
    parts = name.split(".")
    top = sys.modules.get(parts[0])
    if top is None or not hasattr(top, "__path__"):
        return None
    found = (parts[0], [Path(p) for p in top.__path__])
    for i in range(2, len(parts) + 1):
        prefix = ".".join(parts[:i])
        mod = sys.modules.get(prefix)
        if mod is not None:
            sub = [Path(p) for p in getattr(mod, "__path__", [])]
        else:
            try:
                spec = importlib.util.find_spec(prefix)
            except (ImportError, ValueError):
                spec = None
            sub = [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
        if not sub:
            break
        found = (prefix, sub)
    return found


def _old_imported_names(path: Path, package: str) -> set[str]:
    found = set()
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.Import):
            found.update(a.name for a in n.names)
        elif isinstance(n, ast.ImportFrom):
            base = package.split(".")
            base = base[: len(base) - (n.level - 1)] if n.level > 1 else base
            target = ".".join(base + ([n.module] if n.module else [])) if n.level else n.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in n.names)
    return found


def old_closure(module: str) -> list[Path]:
    mod = sys.modules.get(module)
    package = module if hasattr(mod, "__path__") else module.rpartition(".")[0] or module
    seen, todo, files = set(), [package], []
    while todo:
        pkg = todo.pop()
        if pkg in seen or pkg.startswith("kagura.runner"):
            continue
        seen.add(pkg)
        located = _old_package_dirs(pkg)
        if located is None or located[0] != pkg:
            continue
        pfiles = sorted(f for d in located[1] for f in d.glob("*.py"))
        files += pfiles
        for f in pfiles:
            for name in _old_imported_names(f, pkg):
                if name.split(".")[0] != "kagura" or name.startswith("kagura.runner"):
                    continue
                hit = _old_package_dirs(name)
                if hit is not None and hit[0] not in seen:
                    todo.append(hit[0])
    return sorted(set(files))


# --------------------------------------------------------------------------- measuring
def lines(files) -> int:
    return sum(len(Path(f).read_text().splitlines()) for f in files)


def measure() -> dict[str, list[dict]]:
    """{domain: [{node, files/lines before and after, key_ms}, ...]} over the built-in node types."""
    per_domain: dict[str, list[dict]] = {}
    cold_ms: dict[str, float] = {}
    for nt in N.all_node_types():
        module = nt.func.__module__
        if not module.startswith("kagura.nodes."):
            continue
        if module not in cold_ms:
            N._PARSED.clear()
            N._CLOSURES.pop(module, None)
            t0 = time.perf_counter()
            N._closure_digest(module)
            cold_ms[module] = (time.perf_counter() - t0) * 1e3
        before, after = old_closure(module), N.source_closure(module)
        per_domain.setdefault(module.split(".")[2], []).append(
            {"node": nt.name, "files_before": len(before), "lines_before": lines(before),
             "files_after": len(after), "lines_after": lines(after), "key_ms": cold_ms[module]})
    return per_domain


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, default=None, help="also write the figures as one flat JSON object")
    args = ap.parse_args(argv)
    per_domain = measure()
    figures: dict[str, float] = {}
    print(f"{'domain':8} {'nodes':>5}  {'lines before (min/med/max)':>28} {'files':>5}  "
          f"{'lines after (min/med/max)':>27} {'files':>5}  {'key ms':>6}")
    for domain in sorted(per_domain, key=lambda d: (LAYERS.get(d, 99), d)):
        rows = per_domain[domain]
        cols = {}
        for k in ("lines_before", "lines_after", "files_before", "files_after", "key_ms"):
            v = [r[k] for r in rows]
            cols[k] = (min(v), statistics.median(v), max(v))
            figures[f"{domain}_{k}"] = statistics.median(v)
            if k.startswith("lines"):
                figures[f"{domain}_{k}_min"], figures[f"{domain}_{k}_max"] = min(v), max(v)
        figures[f"{domain}_nodes"] = len(rows)
        lb, la = cols["lines_before"], cols["lines_after"]
        print(f"{domain:8} {len(rows):5}  {'/'.join(f'{x:g}' for x in lb):>28} {cols['files_before'][1]:5g}  "
              f"{'/'.join(f'{x:g}' for x in la):>27} {cols['files_after'][1]:5g}  {cols['key_ms'][1]:6.0f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=1))
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
