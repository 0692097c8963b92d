"""The live loop (`kagura live`): batch part cached, live nodes ticked per frame, after part run once."""
import json
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from kagura.runner.cache import Cache
from kagura.runner.live import live_parts, run_live
from kagura.runner.spec import load_graph

LIVE = """
    kagura: 1
    params: {gain: 3, values: [], every: 1, stop: true, fail_at: -1, slow_ms: 0}
    nodes:
      a:     {type: test.const, params: {value: 2}}
      src:   {type: test.live_source, params: {values: "${values}", every: "${every}", stop_when_done: "${stop}"}}
      g:     {type: test.live_gain, inputs: {value: a.value}, params: {gain: "${gain}"}}
      rec:   {type: test.live_recorder, inputs: {value: g.value}, params: {fail_at: "${fail_at}", slow_ms: "${slow_ms}"}}
      after: {type: test.add, inputs: {a: g.value, b: a.value}}
    outputs: {total: after.value}
"""


def _graph(tmp_path, params=None, text=LIVE):
    p = tmp_path / "live.yaml"
    p.write_text(textwrap.dedent(text).lstrip())
    return load_graph(p, params or {}, out_dir=tmp_path / "out")


def test_parts_batch_live_after(tmp_path):
    g = _graph(tmp_path)
    live, after = live_parts(g)
    assert set(live) == {"src", "g", "rec"} and live.index("g") < live.index("rec") and after == ["after"]


def test_frames_times_inputs_and_after_part(tmp_path, cache_dir):
    g = _graph(tmp_path, {"stop": False})
    r = run_live(g, Cache(cache_dir), frames=5, realtime=False)
    assert r.ok, r.error
    assert r.frames == 5 and r.stop_reason == "5 frames"
    rows = r.final["rec"]["rows"]           # close()'s return is the final output
    assert [row[0] for row in rows] == pytest.approx([k / 60 for k in range(5)])
    assert [row[1] for row in rows] == [6.0] * 5        # batch value 2 x gain 3, every frame
    assert r["total"] == 8.0 and r.after["after"].status == "ran"   # after part: last g.value + a.value
    assert r.batch.records["a"].status == "ran"
    # the batch part comes from the cache the second time
    r2 = run_live(_graph(tmp_path, {"stop": False}), Cache(cache_dir), frames=2, realtime=False)
    assert r2.ok and r2.batch.records["a"].status == "cached"
    assert r.stats["g"]["ticks"] == 5 and r.stats["g"]["median_ms"] < 5


def test_events_reach_every_node_sorted_and_named_and_a_source_stops_the_loop(tmp_path, cache_dir):
    g = _graph(tmp_path, {"values": [0.5, 2.0], "every": 2})
    r = run_live(g, Cache(cache_dir), realtime=False)
    assert r.ok, r.error
    # frames 0 and 2 deliver an event each; the poll of frame 3 finds nothing left and stops
    # the loop after that frame (the frame still runs)
    assert r.frames == 4 and "played out" in r.stop_reason
    rows = r.final["rec"]["rows"]
    assert [row[1] for row in rows] == [1.0, 1.0, 4.0, 4.0]   # gain follows the events
    assert rows[0][2] == [(0.0, "src", 0.5)] and rows[2][2] == [(pytest.approx(2 / 60), "src", 2.0)]
    assert rows[1][2] == [] and rows[3][2] == []


def test_duration_limit_and_fast_mode_runs_the_same_frame_times(tmp_path, cache_dir):
    g = _graph(tmp_path, {"stop": False})
    fast = run_live(g, Cache(cache_dir), duration=0.5, realtime=False)
    t0 = time.perf_counter()
    slow = run_live(_graph(tmp_path, {"stop": False}), Cache(cache_dir), duration=0.5, realtime=True)
    wall = time.perf_counter() - t0
    assert fast.frames == 30 and fast.dropped_frames == 0
    fast_t = [r[0] for r in fast.final["rec"]["rows"]]
    slow_t = [r[0] for r in slow.final["rec"]["rows"]]
    # the same frame times; a loaded machine may make real time skip a few, never add any
    assert slow.frames == len(slow_t) and slow.frames + slow.dropped_frames == 30
    assert set(slow_t) <= set(fast_t) and slow.frames >= 20
    assert wall >= 29 / 60            # real time: paced by the clock
    assert fast.seconds < wall


def test_late_frames_are_dropped_so_time_stays_on_the_wall_clock(tmp_path, cache_dir):
    # each frame takes 40 ms at 60 fps (16.7 ms): the loop must skip frames, not fall behind
    g = _graph(tmp_path, {"stop": False, "slow_ms": 40})
    t0 = time.perf_counter()
    r = run_live(g, Cache(cache_dir), duration=1.0, realtime=True)
    wall = time.perf_counter() - t0
    assert r.ok and r.dropped_frames > 20 and r.late_frames > 10
    ts = [row[0] for row in r.final["rec"]["rows"]]
    assert ts[-1] == pytest.approx(1.0, abs=0.1) and wall < 1.6
    assert len(ts) + r.dropped_frames == 60


def test_a_failing_tick_names_node_frame_and_line_and_close_still_runs(tmp_path, cache_dir):
    g = _graph(tmp_path, {"stop": False, "fail_at": 3})
    r = run_live(g, Cache(cache_dir), frames=10, realtime=False)
    assert not r.ok and r.stop_reason == "error"
    assert "live.yaml:7: node 'rec' (test.live_recorder), frame 3 (t=0.050s)" in r.error
    assert "told to fail" in r.error and r.traceback is None      # an InputError: no traceback
    assert len(r.final["rec"]["rows"]) == 3                        # close() kept what was recorded


def test_close_failure_is_reported(tmp_path, cache_dir):
    text = LIVE.replace('slow_ms: "${slow_ms}"}', 'slow_ms: "${slow_ms}", fail_on_close: true}')
    r = run_live(_graph(tmp_path, {"stop": False}, text), Cache(cache_dir), frames=2, realtime=False)
    assert not r.ok and "node 'rec' (test.live_recorder): close() failed: RuntimeError: close failed on purpose" in r.error
    # the after part still ran on the last tick's output of g
    assert r.after["after"].status == "ran"


def test_a_graph_without_live_nodes_is_refused(tmp_path, cache_dir):
    text = """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
    """
    with pytest.raises(ValueError, match="has no live node"):
        run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=1)


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "kagura", *map(str, args)], capture_output=True, text=True,
                          timeout=120, **kw)


def test_cli_live_runs_writes_the_report_and_exit_codes(tmp_path):
    p = tmp_path / "live.yaml"
    p.write_text(textwrap.dedent(LIVE).lstrip())
    out = tmp_path / "out"
    r = _cli("live", p, "--fast", "--frames", 12, "--set", "stop=false", "--out", out, "--cache", tmp_path / "c")
    assert r.returncode == 0, r.stderr
    assert "12 frames" in r.stderr and "total = 8" in r.stderr
    doc = json.loads((out / "live.json").read_text())
    assert doc["ok"] and doc["frames"] == 12 and set(doc["tick_ms"]) == {"src", "g", "rec"}
    assert json.loads((out / "runs" / "live.live.json").read_text()) == doc
    assert doc["after"][0]["node"] == "after" and doc["after"][0]["status"] == "ran"
    assert json.loads((out / "run.json").read_text())["counts"]["ran"] == 1   # the batch part
    # a failing node: exit 1 and the error on stderr
    r = _cli("live", p, "--fast", "--frames", 12, "--set", "stop=false", "--set", "fail_at=2", "--out", out,
             "--cache", tmp_path / "c")
    assert r.returncode == 1 and "frame 2" in r.stderr and "told to fail" in r.stderr
    # no live node, bad numbers, bad graph: exit 2
    q = tmp_path / "batch.yaml"
    q.write_text("kagura: 1\nnodes:\n  a: {type: test.const}\n")
    r = _cli("live", q, "--out", out)
    assert r.returncode == 2 and "has no live node" in r.stderr
    r = _cli("live", p, "--fps", 0, "--out", out)
    assert r.returncode == 2 and "--fps must be positive" in r.stderr
    q.write_text("kagura: 1\nnodes:\n  a: {type: test.nope}\n")
    r = _cli("live", q, "--out", out)
    assert r.returncode == 2 and "batch.yaml:3" in r.stderr


def test_ctrl_c_is_a_clean_stop(tmp_path):
    p = tmp_path / "live.yaml"
    p.write_text(textwrap.dedent(LIVE).lstrip())
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "kagura", "live", str(p), "--set", "stop=false", "--out",
                             str(out), "--cache", str(tmp_path / "c")], stderr=subprocess.PIPE, text=True)
    # wait until the loop runs (its first line), then interrupt it as a performer would
    seen = []
    while not (seen and seen[-1].startswith("live: 3 live nodes at 60 fps")):
        seen.append(proc.stderr.readline())
        assert seen[-1], seen
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    doc = json.loads((out / "live.json").read_text())
    assert doc["ok"] and doc["stop_reason"] == "interrupted (Ctrl-C)" and doc["frames"] > 20
    assert doc["after"][0]["status"] == "ran"


def test_a_source_may_stamp_its_own_arrival_times(tmp_path, cache_dir):
    text = LIVE.replace('stop_when_done: "${stop}"}', 'stop_when_done: "${stop}", stamped: true}')
    r = run_live(_graph(tmp_path, {"values": [0.5]}, text), Cache(cache_dir), realtime=False)
    assert r.ok and r.final["rec"]["rows"][0][2] == [(pytest.approx(-0.001), "src", 0.5)]


def test_a_batch_node_between_live_nodes_is_refused_with_its_line(tmp_path, cache_dir):
    text = """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          g: {type: test.live_gain, inputs: {value: a.value}}
          mid: {type: test.add, inputs: {a: g.value, b: a.value}}
          rec: {type: test.live_recorder, inputs: {value: mid.value}}
    """
    with pytest.raises(ValueError, match=r"live.yaml:6: node 'rec' \(test.live_recorder\) reads 'mid', a batch node"):
        run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=1)


def test_the_drawing_marks_live_nodes_and_event_sources(tmp_path):
    from kagura.runner.draw import draw_graph

    dot = draw_graph(_graph(tmp_path))
    assert '"src" [label="src\\ntest.live_source\\nevents → every live node", style="rounded,filled"' in dot
    assert '"g" [label="g\\ntest.live_gain", style="rounded,filled"' in dot
    assert '"a" [label="a\\ntest.const"];' in dot
    draw_graph(_graph(tmp_path), tmp_path / "g.png")
    assert (tmp_path / "g.png").stat().st_size > 1000


def test_close_runs_producers_first_and_hands_their_final_outputs_on(tmp_path, cache_dir):
    text = """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          g: {type: test.live_gain, inputs: {value: a.value}}
          hold: {type: test.live_flusher, inputs: {value: g.value}}
          rec: {type: test.live_collector, inputs: {value: hold.value}}
    """
    r = run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=3, realtime=False)
    assert r.ok, r.error
    # ticks gave -1 (nothing held yet), 2, 2; close() flushed 1002 and the collector got it
    assert r.final["rec"]["values"] == [-1.0, 2.0, 2.0, 1002.0]
    assert r.final["hold"]["value"] == 1002.0


def test_live_nodes_talk_through_the_reporter_with_their_name(tmp_path, cache_dir):
    import io

    from kagura.runner.progress import Reporter, note

    text = """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          talk: {type: test.live_talker, inputs: {value: a.value}}
    """
    buf = io.StringIO()
    r = run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=2, realtime=False,
                 reporter=Reporter(buf, tty=False))
    assert r.ok, r.error
    lines = buf.getvalue().splitlines()
    assert "  talk: starting" in lines and "  talk: first tick at t=0.0" in lines
    assert "  talk: closing, provenance node talk" in lines
    quiet = io.StringIO()
    run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=1, realtime=False,
             reporter=Reporter(quiet, tty=False, quiet=True))
    assert quiet.getvalue() == ""
    note("outside a run")      # goes to stderr, no error


def test_loop_time_is_frame_time_when_fast_and_the_wall_clock_in_real_time(tmp_path, cache_dir):
    from kagura.runner import loop_time

    text = """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          lt: {type: test.live_looptime, inputs: {value: a.value}}
    """
    fast = run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=20, realtime=False)
    assert all(w == t for t, w in fast.final["lt"]["pairs"])          # deterministic
    real = run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=20, realtime=True)
    pairs = real.final["lt"]["pairs"]
    assert all(w >= t - 1e-4 for t, w in pairs) and pairs[-1][1] == pytest.approx(19 / 60, abs=0.1)
    assert loop_time() is None                                          # outside a loop


def test_tick_times_keep_bounded_memory_and_their_summary(tmp_path, cache_dir):
    import numpy as np

    from kagura.runner.live import Durations

    rng = np.random.default_rng(0)
    x = rng.lognormal(np.log(1e-3), 0.8, 50_000)        # tick times around 1 ms, a long tail
    d = Durations(keep=4096)
    for v in x:
        d.recent.append(float(v))
        d.fold()
    assert len(d.recent) < 4096                          # folded: memory is the histogram's
    s = d.summary()
    assert s["ticks"] == x.size
    assert s["max_ms"] == pytest.approx(x.max() * 1000, rel=1e-12)
    assert s["mean_ms"] == pytest.approx(x.mean() * 1000, rel=1e-9)
    for q, key in ((50, "median_ms"), (99, "p99_ms")):   # a bin is 1 % wide
        assert s[key] == pytest.approx(np.percentile(x, q) * 1000, rel=0.011)
    # before the first fold the summary is exact
    few = Durations()
    few.recent.extend(x[:100])
    assert few.summary()["p99_ms"] == pytest.approx(np.percentile(x[:100], 99) * 1000, rel=1e-12)
    assert Durations().summary() == {"ticks": 0}


def test_real_time_frames_wake_on_their_deadline_and_the_pacing_is_reported(tmp_path, cache_dir):
    text = """
        kagura: 1
        nodes:
          a: {type: test.const, params: {value: 2}}
          g: {type: test.live_gain, inputs: {value: a.value}}
    """
    r = run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=30, realtime=True)
    assert r.ok, r.error
    late = r.pacing["wake_late"]
    # the loop never starts a frame before its due time; it spins the last 1 ms, so a frame the
    # machine lets run starts within a fraction of a millisecond
    assert late["ticks"] == 30 and late["median_ms"] >= 0.0 and late["median_ms"] < 2.0
    assert r.pacing["poll"]["ticks"] == 30
    fast = run_live(_graph(tmp_path, text=text), Cache(cache_dir), frames=5, realtime=False)
    assert fast.pacing["wake_late"] == {"ticks": 0}
