"""Farm benchmark: throughput of 1 vs 2 dask workers, and the dask executor's per-task overhead.

1. Throughput: a farm of CPU-bound instances (one `farmtest.burn` node each: pure Python that
   holds the GIL) on a LocalCluster of 1 worker process, then of 2, each on a fresh cache.
   The clusters are started before the clock starts (their start-up is reported apart). The
   same function run as bare dask tasks on the same cluster is the baseline: when the farm's
   speed-up falls short of it, kagura is the cause; when both fall short, the machine is busy.
2. Overhead: a 1,000-node graph of trivial nodes (500 `core.number`, 500 `core.sum` of two of
   them) run by the local executor (one thread) and by the dask executor (1 and 2 workers),
   each on a fresh cache; overhead per task = (dask - local) / nodes. Both write the same
   1,000 cache entries, so the difference is what dask adds: submit, schedule, the worker's
   cache reads of inputs, the result's trip back. Baseline in the same run, on the same
   cluster: the graph's shape as bare dask tasks (a number, a sum of two futures), submitted
   one by one as the executor does; ``overhead_over_bare_dask_per_task_ms_1w`` is what kagura
   adds beyond dask's own cost per task.

    .venv/bin/python tests/benchmarks/bench_farm.py [--instances 16] [--burn 6000000] [--nodes 1000] [--repeat 3] [--json out.json]

Timings depend on what else runs on the machine: the 1-minute load average at the start is
printed and stored with the figures.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _setup_env():
    # before any cluster starts: worker processes inherit the environment and sys.path
    sys.path.insert(0, str(REPO))
    os.environ["KAGURA_PLUGINS"] = ",".join(filter(None, [os.environ.get("KAGURA_PLUGINS", ""), "tests.farm.farm_nodes"]))
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH", "")]))
    os.environ.pop("KAGURA_FARMTEST_MARKERS", None)


def _cluster(n: int):
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None)
    client = Client(cluster)
    # first task on every worker imports kagura and the node modules: not what we measure
    client.run(lambda: __import__("tests.farm.farm_nodes"))
    return cluster, client, time.perf_counter() - t0


def _raw_burn(seed, n):
    from tests.farm.farm_nodes import burn

    return burn(seed=seed, n=n)


def bench_throughput(tmp: Path, instances: int, burn: int, repeat: int = 1) -> dict:
    from kagura.runner.farm import MatrixRow, farm

    graph = tmp / "burn.yaml"
    graph.write_text("kagura: 1\nname: burn\nparams: {seed: 0, n: 1000}\n"
                     "nodes:\n  burn: {type: farmtest.burn, params: {seed: \"${seed}\", n: \"${n}\"}}\n"
                     "outputs: {value: burn.value}\n")
    rows = [MatrixRow(f"i{i:03d}", {"seed": i}, f"bench:{i}") for i in range(instances)]
    out = {}
    for n in (1, 2):
        cluster, client, start_s = _cluster(n)
        raw = wall = float("inf")
        try:
            for rep in range(repeat):     # best of `repeat`: other processes only ever add time
                # baseline: the same function as bare dask tasks (no kagura), to tell the
                # machine's contention from kagura's own cost
                t0 = time.perf_counter()
                client.gather(client.map(_raw_burn, range(instances), n=burn, pure=False))
                raw = min(raw, time.perf_counter() - t0)
                t0 = time.perf_counter()
                res = farm(graph, rows, out=tmp / f"farm{n}-{rep}", cache=tmp / f"cache-burn{n}-{rep}",
                           scheduler=cluster.scheduler_address, sets={"n": burn})
                wall = min(wall, time.perf_counter() - t0)
        finally:
            client.close()
            cluster.close()
        assert res.ok, [i.error for i in res.instances if i.error]
        node_s = [i.compute_s() for i in res.instances]
        out[n] = {"wall": wall, "raw": raw, "start": start_s, "node_mean": sum(node_s) / len(node_s)}
    return {
        "instances": instances,
        "burn_iterations": burn,
        "burn_node_s_mean_1w": out[1]["node_mean"],
        "farm_s_1w": out[1]["wall"],
        "farm_s_2w": out[2]["wall"],
        "throughput_inst_per_s_1w": instances / out[1]["wall"],
        "throughput_inst_per_s_2w": instances / out[2]["wall"],
        "speedup_2w_vs_1w_ratio": out[1]["wall"] / out[2]["wall"],
        "raw_dask_s_1w": out[1]["raw"],
        "raw_dask_s_2w": out[2]["raw"],
        "raw_dask_speedup_2w_vs_1w_ratio": out[1]["raw"] / out[2]["raw"],
        "farm_vs_raw_dask_ratio_2w": out[2]["wall"] / out[2]["raw"],
        "cluster_start_s_1w": out[1]["start"],
        "cluster_start_s_2w": out[2]["start"],
    }


def _wide_graph(path: Path, nodes: int):
    half = nodes // 2
    lines = ["kagura: 1", f"name: wide{nodes}", "nodes:"]
    lines += [f"  n{i}: {{type: core.number, params: {{value: {i}}}}}" for i in range(half)]
    lines += [f"  s{i}: {{type: core.sum, inputs: {{values: [n{i}.value, n{(i + 1) % half}.value]}}}}" for i in range(half)]
    path.write_text("\n".join(lines) + "\n")


def _bare_one(i):
    return float(i)


def _bare_sum(a, b):
    return a + b


def _bare_dask(client, nodes: int) -> float:
    """The overhead graph's shape as bare dask tasks (no kagura: no keys, no cache), submitted
    one by one as the executor submits: dask's own cost per task, the floor."""
    half = nodes // 2
    t0 = time.perf_counter()
    nums = [client.submit(_bare_one, i, pure=False) for i in range(half)]
    sums = [client.submit(_bare_sum, nums[i], nums[(i + 1) % half], pure=False) for i in range(half)]
    got = client.gather(sums)
    dt = time.perf_counter() - t0
    assert got[0] == 1.0
    return dt


def bench_overhead(tmp: Path, nodes: int) -> dict:
    from kagura.runner.cache import Cache
    from kagura.runner.dask_executor import run_dask
    from kagura.runner.execute import run_local
    from kagura.runner.spec import load_graph

    gfile = tmp / "wide.yaml"
    _wide_graph(gfile, nodes)
    graph = load_graph(gfile, out_dir=tmp / "o")
    n = len(graph.nodes)
    t0 = time.perf_counter()
    local = run_local(graph, Cache(tmp / "cache-local"), jobs=1)
    local_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_local(graph, Cache(tmp / "cache-local"), jobs=1)
    local_warm_s = time.perf_counter() - t0
    assert local.ok
    out = {"nodes": n, "local_s": local_s, "local_per_node_ms": 1000 * local_s / n, "local_cached_rerun_s": local_warm_s}
    for w in (1, 2):
        cluster, client, _ = _cluster(w)
        try:
            _bare_dask(client, nodes)             # the workers' first tasks: not measured
            bare_s = _bare_dask(client, nodes)
            cache = Cache(tmp / f"cache-dask{w}")
            t0 = time.perf_counter()
            res = run_dask(graph, cache, scheduler=cluster.scheduler_address)
            dask_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            warm = run_dask(graph, cache, scheduler=cluster.scheduler_address)
            warm_s = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
        assert res.ok and warm.counts()["cached"] == n
        assert all(res[f"s{i}.value"] == local[f"s{i}.value"] for i in range(n // 2))
        out[f"dask_s_{w}w"] = dask_s
        out[f"dask_per_node_ms_{w}w"] = 1000 * dask_s / n
        out[f"dask_vs_local_ratio_{w}w"] = dask_s / local_s
        out[f"dask_cached_rerun_s_{w}w"] = warm_s
        out[f"bare_dask_s_{w}w"] = bare_s
        out[f"bare_dask_per_task_ms_{w}w"] = 1000 * bare_s / n
    out["overhead_per_task_ms_1w"] = 1000 * (out["dask_s_1w"] - local_s) / n
    # what kagura adds per task beyond dask's own cost (issue 17's target: <= 1 ms)
    out["overhead_over_bare_dask_per_task_ms_1w"] = out["overhead_per_task_ms_1w"] - out["bare_dask_per_task_ms_1w"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--instances", type=int, default=16, help="farm instances of the throughput run")
    ap.add_argument("--burn", type=int, default=6_000_000, help="loop iterations of each CPU-bound instance")
    ap.add_argument("--nodes", type=int, default=1000, help="nodes of the overhead graph")
    ap.add_argument("--repeat", type=int, default=3,
                    help="throughput runs per configuration; the best is kept (other processes only ever add time)")
    ap.add_argument("--json", default=None, help="write the figures as one flat JSON object")
    args = ap.parse_args(argv)
    _setup_env()
    import tests.farm.farm_nodes  # noqa: F401

    load = os.getloadavg()[0]
    figures = {"loadavg_1min_at_start": load, "cpu_count": os.cpu_count(), "throughput_repeats": args.repeat}
    with tempfile.TemporaryDirectory(prefix="kagura-bench-farm-") as d:
        tp = bench_throughput(Path(d), args.instances, args.burn, args.repeat)
        ov = bench_overhead(Path(d), args.nodes)
    figures["loadavg_1min_at_end"] = os.getloadavg()[0]
    figures.update(tp)
    figures.update({f"overhead_{k}" if not k.startswith("overhead") else k: v for k, v in ov.items()})
    print(f"farm benchmark ({os.cpu_count()} CPUs, 1-minute load average {load:.2f} at start, "
          f"{figures['loadavg_1min_at_end']:.2f} at the end: other processes skew every figure)\n")
    print(f"throughput: {tp['instances']} CPU-bound instances, {tp['burn_node_s_mean_1w']:.2f} s each on 1 worker")
    print(f"  {'workers':<8}{'farm s':>10}{'instances/s':>14}{'bare dask s':>14}{'cluster start s':>18}")
    for w in (1, 2):
        print(f"  {w:<8}{tp[f'farm_s_{w}w']:>10.2f}{tp[f'throughput_inst_per_s_{w}w']:>14.2f}"
              f"{tp[f'raw_dask_s_{w}w']:>14.2f}{tp[f'cluster_start_s_{w}w']:>18.2f}")
    print(f"  speed-up 2 vs 1 workers: {tp['speedup_2w_vs_1w_ratio']:.2f}x (target >= 1.7x); the same function as "
          f"bare dask tasks: {tp['raw_dask_speedup_2w_vs_1w_ratio']:.2f}x\n")
    print(f"overhead: {ov['nodes']}-node graph (500 core.number + 500 core.sum), fresh cache each")
    print(f"  {'executor':<22}{'s':>8}{'ms/node':>10}{'vs local':>10}{'cached rerun s':>16}")
    print(f"  {'local (1 thread)':<22}{ov['local_s']:>8.2f}{ov['local_per_node_ms']:>10.2f}{1.0:>10.2f}{ov['local_cached_rerun_s']:>16.2f}")
    for w in (1, 2):
        label = f"dask ({w} worker{'s' if w > 1 else ''})"
        print(f"  {label:<22}{ov[f'dask_s_{w}w']:>8.2f}{ov[f'dask_per_node_ms_{w}w']:>10.2f}"
              f"{ov[f'dask_vs_local_ratio_{w}w']:>10.2f}{ov[f'dask_cached_rerun_s_{w}w']:>16.2f}")
    print(f"  {'bare dask tasks, 1 worker':<22}{ov['bare_dask_s_1w']:>8.2f}{ov['bare_dask_per_task_ms_1w']:>10.2f}")
    print(f"  {'bare dask tasks, 2 workers':<22}{ov['bare_dask_s_2w']:>8.2f}{ov['bare_dask_per_task_ms_2w']:>10.2f}")
    print(f"  dask overhead per task (1 worker - local) / nodes: {ov['overhead_per_task_ms_1w']:.2f} ms; beyond bare "
          f"dask's own {ov['bare_dask_per_task_ms_1w']:.2f} ms: {ov['overhead_over_bare_dask_per_task_ms_1w']:.2f} ms "
          "(target <= 1 ms)")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
