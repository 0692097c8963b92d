"""The dask executor against the local one: same keys, shared cache entries, same failures."""
import json
import textwrap

import pytest

from kagura.runner import api
from kagura.runner.cache import Cache
from kagura.runner.dask_executor import _execute, plan_graphs, run_dask
from kagura.runner.execute import compute_keys, run_local
from kagura.runner.spec import load_graph

from .conftest import REPO, TOY

HELLO = REPO / "graphs" / "hello.yaml"


def write(path, text):
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def entries(cache_dir):
    return {p.parent.name for p in (cache_dir / "entries").glob("*/*/manifest.json")}


def test_dask_and_local_runs_share_cache_entries(tmp_path, scheduler):
    cache = Cache(tmp_path / "cache")
    graph = load_graph(HELLO, {"a": 3.0}, out_dir=tmp_path / "o")
    first = run_dask(graph, cache, scheduler=scheduler)
    assert first.ok and first.counts()["ran"] == 3
    assert first.keys == compute_keys(graph)
    assert entries(tmp_path / "cache") == set(first.keys.values())
    assert not list((tmp_path / "cache" / "tmp").iterdir()), "a running marker or temp entry was left behind"
    assert first["total"] == pytest.approx(2 * (3.0 + 2.5))
    # every node ran on a worker process of the cluster, not in this one
    assert all(r.worker.startswith("tcp://127.0.0.1:") for r in first.records.values())
    again = run_local(graph, cache)
    assert again.counts()["cached"] == 3 and again["total"] == first["total"]

    # the other way round: a local run's entries make a dask run submit nothing
    graph2 = load_graph(HELLO, {"a": -1.0}, out_dir=tmp_path / "o")
    local = run_local(graph2, cache)
    assert plan_graphs([graph2], cache).tasks == {}
    cached = run_dask(graph2, cache, scheduler="tcp://127.0.0.1:9")  # unreachable: never contacted
    assert cached.counts()["cached"] == 3 and cached["total"] == local["total"]


def test_a_failed_node_skips_its_dependants_only(tmp_path, scheduler, markers):
    bad = tmp_path / "bad.txt"
    bad.write_text("not a number\n")
    graph = load_graph(TOY, {"input": str(bad), "seed": 11, "train_s": 0.0, "predict_s": 0.0}, out_dir=tmp_path / "o")
    result = run_dask(graph, Cache(tmp_path / "cache"), scheduler=scheduler)
    status = {n: r.status for n, r in result.records.items()}
    assert status == {"model": "ran", "value": "failed", "pred": "skipped", "write": "skipped"}
    rec = result.records["value"]
    assert rec.error == f"{bad}:1: expected one number, got 'not a number'" and rec.traceback is None
    assert result.records["pred"].error == "skipped: upstream value did not complete"
    assert rec.location.endswith("toy.yaml:11")
    # and the same as the local executor reports
    local = run_local(graph, Cache(tmp_path / "cache2"))
    assert {n: r.status for n, r in local.records.items()} == status
    assert local.records["value"].error == rec.error


def test_forced_node_reruns_alone(tmp_path, scheduler):
    cache = Cache(tmp_path / "cache")
    graph = load_graph(HELLO, {"a": 10.0}, out_dir=tmp_path / "o")
    run_dask(graph, cache, scheduler=scheduler)
    forced = run_dask(graph, cache, scheduler=scheduler, force=["sum"])
    assert {n: r.status for n, r in forced.records.items()} == {"a": "cached", "b": "cached", "sum": "ran"}
    with pytest.raises(KeyError, match="no node named nope"):
        run_dask(graph, cache, scheduler=scheduler, force=["nope"])


def test_uncached_nodes_and_a_disabled_cache_pass_values_through_dask(tmp_path, scheduler):
    g = write(tmp_path / "g.yaml", """
        kagura: 1
        nodes:
          a: {type: core.number, params: {value: 4.0}}
          v: {type: farmtest.volatile, inputs: {x: a.value}, params: {offset: 0.5}}
          s: {type: core.sum, inputs: {values: [v.value, a.value]}, params: {scale: 3}}
        outputs: {total: s.value}
    """)
    graph = load_graph(g, out_dir=tmp_path / "o")
    cache = Cache(tmp_path / "cache")
    result = run_dask(graph, cache, scheduler=scheduler)
    assert result.ok and result["total"] == pytest.approx(3 * (4.5 + 4.0))
    assert result.keys["v"] not in entries(tmp_path / "cache")          # never stored ...
    assert {result.keys["a"], result.keys["s"]} <= entries(tmp_path / "cache")
    # ... and rerun each time, as locally
    assert run_dask(graph, cache, scheduler=scheduler).records["v"].status == "ran"
    nocache = run_dask(graph, Cache(None), scheduler=scheduler)
    assert nocache.ok and nocache.counts()["ran"] == 3 and nocache["total"] == result["total"]


def test_a_worker_with_other_code_refuses_to_run_the_node(tmp_path):
    graph = load_graph(HELLO, out_dir=tmp_path / "o")
    plan = plan_graphs([graph], Cache(tmp_path / "cache"))
    desc = dict(next(iter(plan.tasks.values())).desc, code="0" * 24)
    out = _execute(desc, str(tmp_path / "cache"))
    assert out["status"] == "failed"
    assert "this worker's code for node type 'core.number' differs from the client's" in out["error"]
    desc = dict(desc, type="studio.missing", module="studio_nodes", qualname="missing")
    out = _execute(desc, str(tmp_path / "cache"))
    assert "node type 'studio.missing' (module studio_nodes) is not installed on this worker" in out["error"]


def test_api_run_with_the_dask_executor_starts_a_local_cluster(tmp_path):
    result = api.run(HELLO, {"b": 0.25}, out=tmp_path / "o", cache=tmp_path / "cache", executor="dask", jobs=2)
    assert result.ok and result["total"] == pytest.approx(2 * (1.5 + 0.25))
    report = json.loads((tmp_path / "o" / "run.json").read_text())
    assert {r["status"] for r in report["nodes"]} == {"ran"}
    assert len({r["worker"] for r in report["nodes"]}) >= 1
