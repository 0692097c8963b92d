"""`kagura farm` on real dask clusters: a SIGKILLed worker, a killed client, Ctrl-C, bad rows,
and a scheduler and two workers started by hand."""
import csv
import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from kagura.runner.cache import Cache
from kagura.runner.execute import compute_keys, run_local
from kagura.runner.farm import MatrixRow, farm, read_matrix
from kagura.runner.progress import Reporter
from kagura.runner.spec import load_graph

from .conftest import REPO, TOY, marker_index, number_files, wait_for


def kagura_cmd(*args):
    return [sys.executable, "-m", "kagura", *map(str, args)]


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    # zombies of the group still count for killpg; they are gone once reaped, which only the
    # group's dead leader's parent (us, via Popen.wait) or init does
    out = subprocess.run(["ps", "-o", "stat=", "-g", str(pgid)], capture_output=True, text=True).stdout.split()
    return any(not s.startswith("Z") for s in out)


def instance_graphs(rows, out, cwd, **sets):
    return {r.id: load_graph(TOY, {**sets, **r.params}, out_dir=out / r.id, cwd=cwd) for r in rows}


def local_reference(rows, tmp_path, **sets):
    """Predictions and result files of every instance computed by the local executor."""
    from concurrent.futures import ThreadPoolExecutor

    cache = Cache(tmp_path / "local-cache")
    graphs = instance_graphs(rows, tmp_path / "local-out", tmp_path, **sets)
    run_local(next(iter(graphs.values())), cache)     # the shared model first, as the farm does

    def one(graph):
        res = run_local(graph, cache)
        assert res.ok, res.failed()
        return res["prediction"], json.loads(Path(res["file"].path).read_text())

    with ThreadPoolExecutor(8) as pool:               # the nodes sleep: threads overlap them
        return dict(zip(graphs, pool.map(one, graphs.values())))


def test_farm_survives_a_sigkilled_worker_with_the_local_outputs(tmp_path, markers):
    """22 instances on 2 worker processes; one worker is SIGKILLed while it runs a prediction."""
    from distributed import Client, LocalCluster

    number_files(tmp_path / "in", 22)
    rows = read_matrix("input=in/*.txt", cwd=tmp_path)
    sets = {"seed": 101, "train_s": 0.1, "predict_s": 0.3}
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None)
    client = Client(cluster)
    try:
        pids_before = set(client.run(os.getpid).values())
        box = {}
        thread = threading.Thread(target=lambda: box.update(res=farm(
            TOY, rows, out=tmp_path / "farm", cache=tmp_path / "cache", scheduler=cluster.scheduler_address,
            sets=sets, cwd=tmp_path)))
        thread.start()

        def victim():
            idx = marker_index(markers)
            done = sum(1 for m in idx.values() if m["end"])
            now = time.time()
            # a prediction (0.3 s) that began less than 0.1 s ago: it is still running when the kill lands
            busy = [(k, pid) for k, m in idx.items() for pid in m["start"] if pid not in m["end"] and pid in pids_before
                    and now - (markers / f"{k}.{pid}.start").stat().st_mtime < 0.1]
            return busy[0] if done >= 4 and busy else None

        killed_key, killed_pid = wait_for(victim, 60, "a worker in the middle of a prediction")
        os.kill(killed_pid, signal.SIGKILL)
        thread.join(120)
        assert not thread.is_alive(), "the farm did not finish after a worker was killed"
        pids_after = set(client.run(os.getpid).values())
    finally:
        client.close()
        cluster.close()
    res = box["res"]
    assert killed_pid not in pids_after and len(pids_after) == 2, "the nanny did not replace the killed worker"
    assert res.counts() == {"ok": 22, "failed": 0, "invalid": 0, "cancelled": 0}, [i.error for i in res.instances if i.error]
    idx = marker_index(markers)
    # the killed task never finished in the dead process and was run again by another one
    assert killed_pid not in idx[killed_key]["end"] and len(idx[killed_key]["end"]) == 1
    assert idx[killed_key]["end"][0] != killed_pid
    # the shared model (one key for every instance) was trained once
    model_key = compute_keys(instance_graphs(rows[:1], tmp_path / "farm", tmp_path, **sets)[rows[0].id])["model"]
    assert len(idx[model_key]["start"]) == 1
    assert res.tasks["shared"] == 21
    # same outputs as a local run, instance by instance
    ref = local_reference(rows, tmp_path, **sets)
    manifest = json.loads(res.manifest.read_text())
    assert manifest["counts"]["ok"] == 22 and manifest["ok"] is True
    for inst in manifest["instances"]:
        pred, doc = ref[inst["id"]]
        assert inst["outputs"]["prediction"] == pred
        assert json.loads(Path(inst["outputs"]["file"]).read_text()) == doc
        assert Path(inst["out"], "run.json").is_file()
    with open(res.manifest_csv) as f:
        table = list(csv.DictReader(f))
    assert [r["id"] for r in table] == [r.id for r in rows] and {r["status"] for r in table} == {"ok"}


def test_bad_rows_fail_alone_with_clear_errors(tmp_path, scheduler, markers):
    (tmp_path / "in").mkdir()
    for name, text in (("a.txt", "1.0"), ("b.txt", "2.0"), ("garbled.txt", "1.0 2.0")):
        (tmp_path / "in" / name).write_text(text)
    (tmp_path / "m.yaml").write_text(
        "- {id: a, input: in/a.txt}\n"
        "- {id: gone, input: in/missing.txt}\n"
        "- {id: garbled, input: in/garbled.txt}\n"
        "- {id: b, input: in/b.txt}\n"
        "- {id: typo, inptu: in/b.txt}\n")
    rows = read_matrix("m.yaml", cwd=tmp_path)
    res = farm(TOY, rows, out=tmp_path / "farm", cache=tmp_path / "cache", scheduler=scheduler, cwd=tmp_path,
               sets={"seed": 5, "train_s": 0.0, "predict_s": 0.0})
    by_id = {i.row.id: i for i in res.instances}
    assert {k: i.status for k, i in by_id.items()} == {"a": "ok", "gone": "invalid", "garbled": "failed",
                                                       "b": "ok", "typo": "invalid"}
    assert by_id["gone"].error.startswith("row m.yaml:2: 1 error in graph:")
    assert "toy.yaml:11: node 'value'" in by_id["gone"].error
    assert "'path': file not found: in/missing.txt" in by_id["gone"].error
    assert "unknown graph parameter 'inptu'" in by_id["typo"].error and "m.yaml:5" in by_id["typo"].error
    assert by_id["garbled"].error.startswith("node 'value' (farmtest.read_value) at ")
    assert by_id["garbled"].error.endswith(f"toy.yaml:11: {tmp_path}/in/garbled.txt:1: expected one number, got '1.0 2.0'")
    with open(res.manifest_csv) as f:
        table = {r["id"]: r for r in csv.DictReader(f)}
    assert table["garbled"]["error"] == by_id["garbled"].error and table["garbled"]["failed"] == "1"
    assert table["a"]["output.prediction"] and not table["gone"]["output.prediction"]
    # the CLI: exit code 1, failures printed
    proc = subprocess.run(kagura_cmd("farm", TOY, "--matrix", "m.yaml", "--out", "farm", "--cache", "cache",
                                     "--scheduler", scheduler, "--set", "seed=5", "--set", "train_s=0",
                                     "--set", "predict_s=0", "-q"), cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "2 ok, 1 failed, 2 invalid" in proc.stderr and "FAILED garbled (failed): node 'value'" in proc.stderr
    # a matrix that cannot be read is exit code 2, with the line
    (tmp_path / "broken.csv").write_text("input,seed\nin/a.txt\n")
    proc = subprocess.run(kagura_cmd("farm", TOY, "--matrix", "broken.csv"), cwd=tmp_path, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "broken.csv:2: 1 cells, the header has 2" in proc.stderr


def test_rerun_of_a_farm_whose_client_was_killed_computes_only_the_missing(tmp_path, scheduler, markers):
    number_files(tmp_path / "in", 12, start=3.0)
    sets = ["--set", "seed=202", "--set", "train_s=0.1", "--set", "predict_s=0.4"]
    proc = subprocess.Popen(kagura_cmd("farm", TOY, "--matrix", "input=in/*.txt", "--out", "farm", "--cache", "cache",
                                       "--workers", "2", *sets), cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        wait_for(lambda: len(list(tmp_path.glob("farm/*/result.json"))) >= 3 or proc.poll() is not None,
                 120, "three finished instances")
        assert proc.poll() is None, proc.communicate()[1].decode()
        os.killpg(proc.pid, signal.SIGKILL)      # the client and its LocalCluster, at once
        proc.wait()
        wait_for(lambda: not group_alive(proc.pid), 30, "the killed farm's processes to exit")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    rows = read_matrix("input=in/*.txt", cwd=tmp_path)
    graphs = instance_graphs(rows, tmp_path / "farm", tmp_path, seed=202, train_s=0.1, predict_s=0.4)
    cache = Cache(tmp_path / "cache")
    all_keys = {k for g in graphs.values() for k in compute_keys(g).values()}
    missing = {k for k in all_keys if not cache.has(k)}
    complete = [rid for rid, g in graphs.items() if all(cache.has(k) for k in compute_keys(g).values())]
    assert complete and missing, "the kill came too early or too late to test a rerun"
    # the killed client's manifest is whole (written atomically) and says what it knew
    killed = json.loads((tmp_path / "farm" / "manifest.json").read_text())
    assert {i["status"] for i in killed["instances"]} <= {"ok", "pending", "running"}

    for p in markers.iterdir():
        p.unlink()
    res = farm(TOY, rows, out=tmp_path / "farm", cache=cache, scheduler=scheduler, cwd=tmp_path,
               sets={"seed": 202, "train_s": 0.1, "predict_s": 0.4})
    assert res.ok
    ran = {r.key for i in res.instances for r in i.result.records.values() if r.status == "ran"}
    assert ran == missing
    assert res.tasks["submitted"] == len(missing)
    for i in res.instances:
        if i.row.id in complete:
            assert i.counts()["ran"] == 0
    # what ran again, ran once: the train/predict markers are exactly the missing ones of those types
    assert set(marker_index(markers)) == {k for g in graphs.values() for n, k in compute_keys(g).items()
                                          if n in ("model", "pred") and k in missing}


def test_ctrl_c_cancels_cleanly_and_writes_the_manifest(tmp_path, markers):
    number_files(tmp_path / "in", 16, start=-2.0)
    proc = subprocess.Popen(kagura_cmd("farm", TOY, "--matrix", "input=in/*.txt", "--out", "farm", "--cache", "cache",
                                       "--workers", "2", "--set", "seed=303", "--set", "predict_s=0.5"),
                            cwd=tmp_path, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        def oks():
            try:
                return json.loads((tmp_path / "farm" / "manifest.json").read_text())["counts"]["ok"] >= 2
            except (OSError, ValueError):
                return False

        wait_for(lambda: oks() or proc.poll() is not None, 120, "two finished instances in the manifest")
        assert proc.poll() is None, proc.communicate()[1].decode()
        os.killpg(proc.pid, signal.SIGINT)       # what a terminal's Ctrl-C does: the whole foreground group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = err.decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "kagura farm: interrupted; manifest in farm/manifest.json" in err
    wait_for(lambda: not group_alive(proc.pid), 30, "the cluster's processes to exit")
    manifest = json.loads((tmp_path / "farm" / "manifest.json").read_text())
    statuses = [i["status"] for i in manifest["instances"]]
    assert "ok" in statuses and "cancelled" in statuses and set(statuses) <= {"ok", "cancelled"}
    for i in manifest["instances"]:
        if i["status"] == "cancelled":
            assert i["error"] == "cancelled: the farm was interrupted"
    # nothing half-written is trusted: every published entry verifies
    cache = Cache(tmp_path / "cache")
    assert all(cache.get(e.key) is not None for e in cache.entries())


def test_by_hand_scheduler_and_two_workers(tmp_path, markers):
    """`dask scheduler` + two `dask worker` processes on 127.0.0.1, then `kagura farm` and `kagura run`."""
    dask = Path(sys.executable).with_name("dask")
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", sched_file], start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        wait_for(lambda: sched_file.is_file() and sched_file.stat().st_size > 0, 60, "the scheduler file")
        for name in ("w1", "w2"):
            procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", sched_file, "--nthreads", "1",
                                           "--nworkers", "1", "--no-dashboard", "--name", name,
                                           "--preload", "kagura.runner.dask_executor"],
                                          start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(scheduler_file=str(sched_file), timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
            address = json.loads(sched_file.read_text())["address"]
            workers = set(c.scheduler_info()["workers"])
        number_files(tmp_path / "in", 6, start=1.0)
        done = subprocess.run(kagura_cmd("farm", TOY, "--matrix", "input=in/*.txt", "--out", "farm", "--cache", "cache",
                                         "--scheduler", sched_file, "--set", "seed=404", "--set", "predict_s=0.2",
                                         "--retries", "1"),
                              cwd=tmp_path, capture_output=True, text=True, timeout=180)
        assert done.returncode == 0, done.stderr
        manifest = json.loads((tmp_path / "farm" / "manifest.json").read_text())
        assert manifest["counts"]["ok"] == 6 and manifest["scheduler"] == str(sched_file)
        ran_on = {r["worker"] for i in manifest["instances"]
                  for r in json.loads(Path(i["out"], "run.json").read_text())["nodes"] if r["status"] == "ran"}
        assert ran_on == workers, "both hand-started workers should have run tasks"
        done = subprocess.run(kagura_cmd("run", REPO / "graphs" / "hello.yaml", "--executor", "dask", "--scheduler",
                                         address, "--cache", "cache", "--out", "o", "--set", "a=7"),
                              cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        report = json.loads((tmp_path / "o" / "run.json").read_text())
        assert {r["worker"] for r in report["nodes"]} <= workers and report["ok"]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_an_unreachable_scheduler_is_a_clear_error_and_a_cached_farm_needs_none(tmp_path, scheduler):
    number_files(tmp_path / "in", 3)
    args = ["farm", TOY, "--matrix", "input=in/*.txt", "--out", "farm", "--cache", "cache", "--set", "seed=505",
            "--set", "train_s=0", "--set", "predict_s=0"]
    env = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s")
    proc = subprocess.run(kagura_cmd(*args, "--scheduler", "tcp://127.0.0.1:9"), cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "cannot reach the dask scheduler tcp://127.0.0.1:9" in proc.stderr, proc.stderr
    proc = subprocess.run(kagura_cmd(*args, "--scheduler", scheduler), cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    # not a terminal: plain progress lines, one per instance and the status line
    lines = proc.stderr.splitlines()
    assert "\r" not in proc.stderr and any(ln.startswith("  farm: ") and ln.endswith("s)") for ln in lines)
    assert sorted(ln.split()[2] for ln in lines if ln.startswith("[")) == ["song00", "song01", "song02"]
    assert all(re.match(r"\[\d/3\] ok +song0\d +[34] ran, [01] cached +\d+\.\d\ds$", ln)
               for ln in lines if ln.startswith("[")), lines
    # everything is cached now: the farm is answered from the cache without any scheduler
    proc = subprocess.run(kagura_cmd(*args, "--scheduler", "tcp://127.0.0.1:9"), cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "3 ok, 0 failed, 0 invalid, 0 cancelled of 3 instances" in proc.stderr
    assert "(0 tasks, 0 shared, 12 nodes cached)" in proc.stderr


def test_set_applies_to_every_instance_and_a_row_wins(tmp_path, scheduler):
    number_files(tmp_path / "in", 2)
    rows = [MatrixRow("x", {"input": "in/song00.txt"}, "t:1"),
            MatrixRow("y", {"input": "in/song01.txt", "seed": 9}, "t:2")]
    term = io.StringIO()
    res = farm(TOY, rows, out=tmp_path / "farm", cache=tmp_path / "cache", scheduler=scheduler, cwd=tmp_path,
               sets={"seed": 8, "train_s": 0.0, "predict_s": 0.3}, reporter=Reporter(term, tty=True))
    seeds = {i.row.id: i.graph.params["seed"] for i in res.instances}
    assert seeds == {"x": 8, "y": 9} and res.tasks["shared"] == 0 and res.ok
    # a terminal gets a live bar, redrawn in place and cleared for each finished instance's line
    text = term.getvalue()
    assert "\r\033[K  farm: " in text and "running, 0 failed [" in text
    assert re.search(r"\[2/2\] ok +[xy] +4 ran, 0 cached", text)


def test_a_node_that_keeps_killing_its_worker_fails_after_bounded_retries(tmp_path, markers):
    """retries=1: the crashing task is tried twice, then reported KilledWorker; the other rows finish.

    Dask also counts each death against the tasks queued on that worker (without kagura's
    bystander resubmission, 2 of 3 runs of this test lost one or two innocent rows)."""
    rows = [MatrixRow(f"r{i:02d}", {"x": float(i), "crash": i == 2}, f"t:{i}") for i in range(16)]
    graph = REPO / "tests" / "farm" / "graphs" / "crash.yaml"
    res = farm(graph, rows, out=tmp_path / "farm", cache=tmp_path / "cache", workers=2, retries=1, cwd=tmp_path)
    by_id = {i.row.id: i for i in res.instances}
    assert by_id["r02"].status == "failed"
    assert "KilledWorker: every worker that ran this task died" in by_id["r02"].error
    assert "allowed failures 1" in by_id["r02"].error
    crash_key = by_id["r02"].result.keys["c"]
    starts = marker_index(markers)[crash_key]["start"]
    assert len(starts) == 2 and len(set(starts)) == 2, "tried once on each of two worker processes, then given up"
    others = [i for i in res.instances if i.row.id != "r02"]
    assert [i.status for i in others] == ["ok"] * 15, [i.error for i in others if i.error]
    assert [i.outputs["value"] for i in others] == [2.0 * i for i in range(16) if i != 2]
