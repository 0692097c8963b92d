"""The view server without a browser: WebSocket stream contents, cost of publish, slow clients, shutdown."""
import json
import socket
import statistics
import textwrap
import threading
import time
import urllib.request

import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.view.server import ViewServer, check_frame, encode_frame

from .client import Page, stuck_peer
from .frames import DemoSet


def big_frame(j: int = 100, beats: int = 360, seed: int = 0, t: float = 0.0) -> dict:
    """A frame the size of the seed's library: 100 joints, 3-minute clips (360 beats)."""
    rng = np.random.default_rng(seed)
    deck = lambda name: {"positions": rng.normal(0, 0.5, (j, 3)), "clip": f"dance_{name}", "title": "t",
                         "duration_s": 180.0, "bpm": 120.0, "beat": 12.25, "n_beats": beats, "playing": True,
                         "synced": True, "speed": 1.0, "weight": 0.5, "timeline": rng.random(beats).tolist()}
    return {"t": t, "fps": 60.0, "joints": [f"j{i}" for i in range(j)], "parents": [-1] + list(range(j - 1)),
            "mix": rng.normal(0, 0.5, (j, 3)), "decks": {"A": deck("A"), "B": deck("B")}, "crossfader": 0.5,
            "master": {"bpm": 120.0, "beat": 12.3}, "best_cue": {"A": 3, "B": 7}, "actions": [], "errors": []}


def test_stream_sends_skeleton_once_timelines_on_change_and_numbers_per_frame():
    ds = DemoSet()
    with ViewServer(port=0) as view:
        assert view.url.startswith("http://127.0.0.1:")
        c = Page(view.port)
        deadline = time.time() + 5
        while view.clients == 0 and time.time() < deadline:
            time.sleep(0.01)
        frames = []
        for _ in range(40):
            frames.append(ds.frame())
            view.publish(frames[-1])
            c.read_until(lambda ev: sum(e == "frame" for e, _ in ev) >= len(frames))
        kinds = [e for e, _ in c.events]
        assert kinds[0] == "hello" and kinds[1] == "skeleton" and kinds.count("skeleton") == 1
        skel = c.events[1][1]
        assert skel["joints"] == ds.joints and skel["parents"] == ds.parents
        got = [d for e, d in c.events if e == "frame"]
        assert [d["seq"] for d in got] == list(range(1, 41))
        last, f = got[-1], frames[-1]
        # positions: integer millimetres, within rounding of the frame's metres
        assert np.abs(np.array(last["mix"]).reshape(-1, 3) / 1000 - f["mix"]).max() <= 0.0005 + 1e-12
        assert np.abs(np.array(last["decks"]["B"]["pos"]).reshape(-1, 3) / 1000 - f["decks"]["B"]["positions"]).max() <= 0.0005 + 1e-12
        assert last["decks"]["A"]["clip"] == "bounce" and last["decks"]["B"]["clip"] == "wave"
        assert last["x"] == pytest.approx(f["crossfader"], abs=1e-3) and last["best"] == f["best_cue"]
        # no names and no timelines in the per-frame message
        assert "joints" not in last and "timeline" not in json.dumps(last)
        tls = [d for e, d in c.events if e == "timeline"]
        changes = sum(1 for a, b in zip(frames, frames[1:]) for k in "AB"
                      if a["decks"][k]["timeline"] != b["decks"][k]["timeline"])
        assert len(tls) == 2 + changes < 40          # first one per deck, then only on change
        b_last = [d for d in tls if d["deck"] == "B"][-1]
        assert b_last["costs"] == pytest.approx(f["decks"]["B"]["timeline"], abs=5e-4)
        # a new skeleton is sent again
        g = big_frame(j=len(ds.joints))
        view.publish(g)
        c.read_until(lambda ev: any(e == "frame" and d["seq"] == 41 for e, d in ev))
        kinds = [e for e, _ in c.events]
        second = kinds.index("skeleton", kinds.index("skeleton") + 1)
        assert kinds.count("skeleton") == 2 and second < len(kinds) - 1  # before its frame
        assert c.events[second][1]["joints"] == g["joints"]
        c.close()
        # the debugging endpoint shows the latest frame as sent
        state = json.loads(urllib.request.urlopen(view.url + "state.json", timeout=5).read())
        assert state["frame"]["seq"] == 41 and state["skeleton"]["joints"] == g["joints"]


def test_publish_is_cheap_for_a_100_joint_frame_with_browsers_connected():
    frames = [big_frame(seed=i, t=i / 60) for i in range(8)]
    with ViewServer(port=0) as view:
        clients = [Page(view.port) for _ in range(2)]
        while view.clients < 2:
            time.sleep(0.01)
        cost = []
        for i in range(600):
            t0 = time.perf_counter()
            view.publish(frames[i % 8])
            cost.append(time.perf_counter() - t0)
            time.sleep(0.002)  # the loop's other work; the clients' threads send meanwhile
        for c in clients:
            c.read_until(lambda ev: any(e == "frame" and d["seq"] == 600 for e, d in ev), timeout=10)
            c.close()
    med, p99 = statistics.median(cost) * 1e3, float(np.percentile(cost, 99)) * 1e3
    size = len(encode_frame(frames[0], 1))
    print(f"\npublish, 100 joints, 2 WebSocket clients: median {med:.3f} ms, p99 {p99:.3f} ms; frame message {size} bytes")
    assert med < 0.3, (med, p99)
    assert size < 8000


def test_a_client_that_never_reads_never_blocks_publish_and_shutdown_leaves_no_thread():
    before = set(threading.enumerate())
    view = ViewServer(port=0, write_timeout=1.0)
    view.start()
    # a peer that connects and then never reads: its socket buffers fill, its sends stall
    stuck = stuck_peer(view.port)
    good = Page(view.port)
    while view.clients < 2:
        time.sleep(0.01)
    f = big_frame()
    cost = []
    # publish until the stuck peer's socket buffers are full and it starts skipping frames: how
    # many frames fit depends on the kernel's buffer autotuning (up to a few MB), so loop on it
    i = 0
    while i < 400 or (view.stats()["dropped"] == 0 and i < 3000):
        i += 1
        f["t"] = i / 60
        t0 = time.perf_counter()
        view.publish(f)
        cost.append(time.perf_counter() - t0)
        time.sleep(1 / 240)
    good.read_until(lambda ev: any(e == "frame" and d["seq"] == i for e, d in ev), timeout=10)
    st = view.stats()
    # the stuck peer skipped frames (or was dropped after write_timeout); the good one got the last
    assert st["dropped"] > 0
    # no publish waited on the stuck peer: a wait would last write_timeout (1 s); the machine's
    # scheduling alone can hold one call up for tens of ms
    assert max(cost) < 0.5 and float(np.percentile(cost, 99)) < 0.1, (max(cost), np.percentile(cost, 99))
    t0 = time.perf_counter()
    view.close()
    assert time.perf_counter() - t0 < 1.5
    good.close()
    stuck.close()
    time.sleep(0.05)
    assert set(threading.enumerate()) - before == set()


def test_binds_loopback_only_by_default():
    with ViewServer(port=0) as view:
        assert view.bound_address[0] == "127.0.0.1"
        # on any other address of this machine the port is closed
        others = set()
        try:
            for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
                others.add(info[4][0])
        except OSError:
            pass
        others = {a for a in others if not a.startswith("127.")}
        for a in others:
            with pytest.raises(OSError):
                socket.create_connection((a, view.port), timeout=1).close()


def test_clear_errors():
    with ViewServer(port=0) as view:
        with pytest.raises(InputError, match=r"cannot serve on 127.0.0.1:\d+: .*in use"):
            ViewServer(port=view.port).start()
        f = big_frame(j=5)
        del f["mix"]
        with pytest.raises(InputError, match=r"frame at t=0.0 lacks mix"):
            view.publish(f)
        f = big_frame(j=5)
        f["decks"]["B"]["positions"] = np.zeros((4, 3))
        with pytest.raises(InputError, match=r"decks.B.positions has shape \(4, 3\), expected \(5, 3\)"):
            check_frame(f)
    with pytest.raises(InputError, match="port must be in 0..65535"):
        ViewServer(port=70000)


def test_node_through_the_live_loop(tmp_path, cache_dir):
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live
    from kagura.runner.spec import load_graph

    from . import livenodes  # noqa: F401  (registers test_view.demo_frames)

    p = tmp_path / "view.yaml"
    p.write_text(textwrap.dedent("""
        kagura: 1
        nodes:
          mix:  {type: test_view.demo_frames}
          view: {type: view.dance, inputs: {frame: mix.frame}, params: {port: 0}}
    """).lstrip())
    before = set(threading.enumerate())
    r = run_live(load_graph(p, {}, out_dir=tmp_path / "out"), Cache(cache_dir), frames=90, realtime=False)
    assert r.ok, r.error
    assert r.frames == 90 and r.final["view"]["clients"] == 0
    print(f"\nview.dance tick: median {r.stats['view']['median_ms']:.3f} ms, p99 {r.stats['view']['p99_ms']:.3f} ms "
          f"(demo mixer frame: {r.stats['mix']['median_ms']:.2f} ms)")
    assert r.stats["view"]["median_ms"] < 1.0
    time.sleep(0.05)
    assert set(threading.enumerate()) - before == set()
