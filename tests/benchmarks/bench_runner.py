"""Engine overhead on a generated graph of N trivial nodes (default 1,000).

Measures: graph validation (YAML load + type checks), a cold run (every node runs and is
stored), a fully cached rerun (keys + manifest checks only), and the engine's overhead per
node on the cached rerun. The cold run is the baseline the cached rerun is compared with.
``cached_rerun_per_node_ms`` is the engine's cached path alone (``kagura.run`` on the loaded
graph: keys, one stat per node, run.json; median of five), against its floor measured in the
same run, a dictionary lookup and a stat per node (``floor_lookup_and_stat_per_node_ms``).

    python tests/benchmarks/bench_runner.py [--nodes 1000] [--json out/bench/runner.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import kagura
from kagura.runner.spec import load_graph


def make_graph(path: Path, n: int) -> Path:
    # a layered DAG: every node after the first ten sums two earlier nodes
    lines = ["kagura: 1", f"name: bench_{n}", "nodes:"]
    for i in range(n):
        if i < 10:
            lines.append(f"  n{i}: {{type: core.number, params: {{value: {i}}}}}")
        else:
            a, b = i - 1 - (i % 7), i - 1 - (i % 3)
            lines.append(f"  n{i}: {{type: core.sum, inputs: {{values: [n{a}.value, n{b}.value]}}, params: {{scale: 0.5}}}}")
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nodes", type=int, default=1000)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures as one flat JSON object")
    args = ap.parse_args(argv)
    n = args.nodes
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        g = make_graph(tmp / "g.yaml", n)
        load_graph(g, cwd=tmp)                      # import and registry load, not measured
        t0 = time.perf_counter()
        graph = load_graph(g, cwd=tmp)
        validate_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        r1 = kagura.run(graph, out=tmp / "o", cache=tmp / "cache", jobs=1)
        cold_s = time.perf_counter() - t0
        assert r1.counts()["ran"] == n
        t0 = time.perf_counter()
        graph2 = load_graph(g, cwd=tmp)
        r2 = kagura.run(graph2, out=tmp / "o", cache=tmp / "cache", jobs=1)
        cached_s = time.perf_counter() - t0
        assert r2.counts()["cached"] == n, r2.counts()
        # the engine's cached path alone (the graph loaded: validate_s is the load), median of
        # five, and its floor in the same run: a dictionary lookup and a stat per node
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            r3 = kagura.run(graph2, out=tmp / "o", cache=tmp / "cache", jobs=1)
            runs.append(time.perf_counter() - t0)
            assert r3.counts()["cached"] == n, r3.counts()
        run_only_s = sorted(runs)[2]
        entries = {name: str(tmp / "cache" / "entries" / k[:2] / k / "manifest.json") for name, k in r3.keys.items()}
        floors = []
        for _ in range(5):
            t0 = time.perf_counter()
            for name in graph2.nodes:
                os.stat(entries[name])
            floors.append(time.perf_counter() - t0)
        floor_s = sorted(floors)[2]
        # what a user types: the whole CLI process, interpreter start-up included
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "kagura", "run", str(g), "--cache", str(tmp / "cache"),
                               "--out", str(tmp / "o"), "-q"], capture_output=True, text=True)
        cli_cached_s = time.perf_counter() - t0
        assert proc.returncode == 0 and f"0 ran, {n} cached" in proc.stderr, proc.stderr
    figures = {
        "nodes": n,
        "validate_s": round(validate_s, 4),
        "cold_run_s": round(cold_s, 4),
        "cached_rerun_s": round(cached_s, 4),
        "cached_rerun_cli_process_s": round(cli_cached_s, 4),
        "overhead_per_node_ms_cached": round(1000 * cached_s / n, 4),
        "cached_vs_cold_ratio": round(cached_s / cold_s, 4),
        "cached_run_only_s": round(run_only_s, 4),
        "cached_rerun_per_node_ms": round(1000 * run_only_s / n, 4),
        "floor_lookup_and_stat_per_node_ms": round(1000 * floor_s / n, 4),
        "cached_rerun_vs_floor_ratio": round(run_only_s / floor_s, 2),
        "target_cached_rerun_per_node_ms": 0.05,
        "target_validate_s": 1.0,
        "target_cached_rerun_s": 2.0,
    }
    print(f"kagura engine overhead, {n} trivial nodes")
    print(f"{'measure':<34}{'value':>12}")
    for k, v in figures.items():
        print(f"{k:<34}{v:>12}")
    ok = validate_s < 1.0 and cached_s < 2.0 and 1000 * run_only_s / n <= 0.05
    print("targets met" if ok else "TARGETS MISSED")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(figures, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
