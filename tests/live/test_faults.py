"""Faults of a live show, each through graphs/dance_live.yaml in real time over a 127.0.0.1
MIDI socket: the controller drops out and comes back, a 50,000-message burst, a fuzzing flood
at full socket speed for 10 s (from its own process), an endless sysex; and a long show
(--fast, without the recorder) whose Python heap holds nothing more frame after frame."""
import io
import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import mido
import pytest
import yaml

from kagura.nodes.live.controller import _unit
from kagura.nodes.usd.stage import validate_stage
from kagura.runner.api import open_cache
from kagura.runner.live import run_live, write_live_report
from kagura.runner.progress import Reporter
from kagura.runner.spec import load_graph
from tests.live.probe import DANCE_LIVE, free_port
from tests.live.probe import cc as _cc
from tests.support.warm import warm_cache

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ready(tmp_path_factory, dance_live_cache):
    """The batch part computed once (the session's, copied), so each show starts at once."""
    d = tmp_path_factory.mktemp("faults")
    return d, open_cache(warm_cache(dance_live_cache, d / "cache"))


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


class Show:
    """One real-time run of dance_live with `client(port)` in a thread: the result, its output
    folder, wall seconds of the loop and after part, RSS samples (MB, every 50 ms), the notes."""

    def __init__(self, ready, name, duration, client, **params):
        d, cache = ready
        port = free_port()
        self.out = d / name
        g = load_graph(DANCE_LIVE, {"midi": f"socket:127.0.0.1:{port}", "view_port": 0, **params}, out_dir=self.out)
        self.rss, stop = [_rss_mb()], threading.Event()

        def sample():
            while not stop.is_set():
                self.rss.append(_rss_mb())
                time.sleep(0.05)

        th = threading.Thread(target=client, args=(port,), daemon=True)
        sampler = threading.Thread(target=sample, daemon=True)
        log = io.StringIO()
        th.start()
        sampler.start()
        t0 = time.perf_counter()
        self.r = run_live(g, cache, duration=duration, realtime=True, reporter=Reporter(log, tty=False))
        self.wall = time.perf_counter() - t0
        stop.set()
        th.join(15)
        sampler.join(1)
        self.log = log.getvalue()
        write_live_report(self.r, self.out)
        self.set_file = self.out / "dance_live" / "live_set.yaml"

    def source(self) -> dict:
        """The MIDI source's counters, from live.midi_in's closing note."""
        m = re.search(r"midi: (\d+) MIDI messages; (\d+) connection\(s\), (\d+) lost(?:; (.*))?", self.log)
        assert m, self.log
        out = {"received": int(m[1]), "connected": int(m[2]), "disconnected": int(m[3])}
        for part in (m[4] or "").split(", "):
            if part:
                k, v = part.rsplit(" ", 1)
                out[k.replace(" ", "_")] = int(v)
        return out

    def actions(self) -> list:
        return yaml.safe_load(self.set_file.read_text())["actions"]


def _connect(port):
    for _ in range(3000):
        try:
            return mido.sockets.connect("127.0.0.1", port)
        except OSError:
            time.sleep(0.01)
    raise AssertionError("the show never listened")


PLAY_A = mido.Message("note_on", channel=0, note=11, velocity=127)


@pytest.mark.timeout(120)
def test_the_controller_drops_out_and_reconnects_mid_set_state_kept(ready):
    def performer(port):
        a = _connect(port)
        time.sleep(0.3)
        for m in (PLAY_A, _cc(31, 100, 6), _cc(0, 127, 0)):
            a.send(m)
        time.sleep(0.5)
        a._socket.shutdown(2)  # the cable is pulled: the connection dies mid-set
        a.close()
        time.sleep(0.7)
        b = _connect(port)     # ... and is plugged back in
        time.sleep(0.2)
        b.send(_cc(33, 70, 0))  # jog +6 frames
        time.sleep(0.5)
        b.close()

    s = Show(ready, "reconnect", 3.0, performer)
    r = s.r
    assert r.ok, (r.error, r.traceback)
    f = r.final["mixer"]["frame"]
    # what the first connection set survived its loss and the second connection's move
    assert f["crossfader"] == pytest.approx(_unit("cc", 100))
    assert f["decks"]["A"]["playing"] and f["decks"]["A"]["speed"] == pytest.approx(1.08)
    assert [(a["do"], a.get("value")) for a in s.actions() if a["do"] != "play"][-4:] == [
        ("toggle", None), ("crossfader", pytest.approx(_unit("cc", 100))), ("speed", pytest.approx(1.08)), ("scrub", 6.0)]
    src = s.source()
    assert (src["received"], src["connected"], src["disconnected"]) == (4, 2, 2)


@pytest.mark.timeout(120)
def test_a_burst_of_50000_messages_costs_a_few_frames_and_ends_at_its_last_value(ready):
    burst = b"".join(_cc(31, 1 + k % 126, 6).bin() for k in range(49999)) + _cc(31, 7, 6).bin()

    def bridge(port):
        c = _connect(port)
        time.sleep(0.5)
        c._socket.sendall(burst)
        time.sleep(0.5)
        c.close()

    s = Show(ready, "burst", 2.5, bridge)
    r = s.r
    assert r.ok, (r.error, r.traceback)
    assert r.final["mixer"]["frame"]["crossfader"] == pytest.approx(_unit("cc", 7))
    st = r.stats
    print(f"\nburst: {r.frames} frames, {r.dropped_frames} dropped; controller p99 {st['control']['p99_ms']:.2f} ms, "
          f"max {st['control']['max_ms']:.2f}; midi max {st['midi']['max_ms']:.2f} ms; mixer max "
          f"{st['mixer']['max_ms']:.2f} ms; source {s.source()}; {len(s.actions())} actions recorded")
    assert r.frames >= 0.9 * 150
    # one crossfader action a frame at most: the burst took a handful of frames
    xf = [a for a in s.actions() if a["do"] == "crossfader"]
    assert 1 <= len(xf) <= 40
    assert st["midi"]["max_ms"] < 50 and st["control"]["max_ms"] < 50


#: runs `kagura live` and prints the process's peak memory (VmHWM, kB) last on stderr
_CLI_PEAK = ("import sys; from kagura.runner.cli import main; rc = main(sys.argv[1:]); "
             "print('VmHWM', next(l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')), "
             "file=sys.stderr); sys.exit(rc)")


@pytest.mark.timeout(300)
def test_a_fuzzing_flood_at_full_socket_speed_for_10_s(ready):
    """`kagura live` in its own process, a client in another flooding as fast as the socket
    takes it, the real controller beside it: the show keeps its frame rate and its memory,
    writes a small set file, ends on time and its stage validates."""
    d, _ = ready
    port, out, duration = free_port(), d / "flood", 14.0  # the flood's 10 s and time around it
    show = subprocess.Popen([sys.executable, "-c", _CLI_PEAK, "live", str(DANCE_LIVE), "--cache", str(d / "cache"),
                             "--out", str(out), "--duration", f"{duration:g}s", "--set", f"midi=socket:127.0.0.1:{port}",
                             "--set", "view_port=0"], cwd=REPO, stderr=subprocess.PIPE, text=True)
    t0 = time.perf_counter()
    c = _connect(port)   # the real controller: in before the flood
    rss, done = [], threading.Event()

    def sample():  # the show's memory while it is flooded, read from outside the process
        status = Path(f"/proc/{show.pid}/status")
        while not done.is_set():
            try:
                rss.append(int(next(l.split()[1] for l in status.read_text().splitlines() if l.startswith("VmRSS"))) / 1024)
            except (OSError, StopIteration):
                break
            time.sleep(0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    flood = subprocess.run([sys.executable, "-m", "tests.live.flood", str(port), "10"], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
    done.set()
    sampler.join(1)
    time.sleep(1.0)         # the flood's last bytes are parsed (its backlog is bounded) ...
    c.send(_cc(13, 64, 6))  # ... then the master tempo knob to the middle (120 BPM)
    _, err = show.communicate(timeout=120)
    wall = time.perf_counter() - t0
    c.close()
    assert show.returncode == 0, err[-3000:]
    live = json.loads((out / "live.json").read_text())
    peak_mb = int(re.findall(r"VmHWM (\d+)", err)[-1]) / 1024
    set_file = out / "dance_live" / "live_set.yaml"
    set_mb = set_file.stat().st_size / 1e6
    frames_due = duration * 60
    note = re.search(r"midi: .*", err)
    print(f"\nflood: {flood.stdout.strip()} bytes sent in 10 s; {live['frames']} frames ticked of {frames_due:.0f} "
          f"({live['dropped_frames']} dropped, {live['late_frames']} late); loop {live['seconds']:.2f} s; "
          f"RSS during the flood {rss[0]:.0f} MB at its start, max {max(rss):.0f}, {rss[-1]:.0f} at its end "
          f"({len(rss)} samples); `kagura live` peak RSS (VmHWM, start-up and after part included) {peak_mb:.0f} MB; set file {set_mb * 1000:.0f} kB "
          f"({set_mb / (duration / 60):.2f} MB/min); tick p99 ms: "
          + ", ".join(f"{n} {v['p99_ms']:.2f}" for n, v in live["tick_ms"].items()) + f"; {note[0] if note else ''}")
    # it really flooded, as fast as the show's socket takes bytes (its kernel buffer is small)
    assert int(flood.stdout.strip()) > 2_000_000
    # at least 90 % of the flood's 600 frames ticked: frames are dropped only when one is late
    assert live["ok"] and live["dropped_frames"] <= 0.1 * 600
    # the process holds 390-490 MB before any client (librosa, numba, pxr, the cached library;
    # its start-up peaks at 540-590 MB): the flood must not grow it
    assert max(rss) - rss[0] < 30
    assert set_mb / (duration / 60) < 1.0
    assert live["seconds"] < duration + 0.5 and live["stop_reason"] == f"{int(frames_due)} frames"
    assert [a["status"] for a in live["after"]] == ["ran"]
    assert validate_stage(out / "dance_live" / "live_set.usda") == []
    actions = yaml.safe_load(set_file.read_text())["actions"]
    # the controller's knob, sent after the flood, is the tempo the show ends on
    assert [a["value"] for a in actions if a["do"] == "master_bpm"][-1] == 120.0
    assert wall < duration + 60


@pytest.mark.timeout(120)
def test_an_endless_sysex_grows_no_memory(ready):
    out = []

    def endless(port):
        p = subprocess.run([sys.executable, "-m", "tests.live.flood", str(port), "6", "sysex"], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
        out.append(p.stdout.strip())

    def both(port):
        th = threading.Thread(target=endless, args=(port,))
        th.start()
        c = _connect(port)
        th.join()
        time.sleep(0.1)
        c.send(_cc(31, 55, 6))  # the controller still works beside it
        time.sleep(0.3)
        c.close()

    s = Show(ready, "sysex", 7.0, both)
    r = s.r
    assert r.ok, (r.error, r.traceback)
    rss = s.rss
    n = len(rss)
    early, late = max(rss[n // 5: 2 * n // 5]), max(rss[3 * n // 5:])
    print(f"\nendless sysex: {out} bytes sent; RSS {rss[0]:.0f} MB at start, {early:.0f} early, {late:.0f} late; "
          f"{r.frames} frames; source {s.source()}")
    assert int(out[0]) > 1_000_000
    assert late - early < 20
    assert r.final["mixer"]["frame"]["crossfader"] == pytest.approx(_unit("cc", 55))
    src = s.source()  # the sysex's bytes were thrown away, as dropped backlog or strays after its lost start
    assert src["bytes_dropped"] + src["stray"] + 4096 * src.get("sysex_dropped", 0) > 0.9 * int(out[0])
    assert r.frames >= 0.9 * 7 * 60


#: the Python heap (tracemalloc) at the frames the heap probe was asked for
HEAP: dict = {}


def _heap_probe():
    from kagura.runner import node
    from kagura.runner.nodes import get_node_type

    if get_node_type("testfaults.heap") is not None:
        return

    @node("testfaults.heap", version=1, output="n")
    class Heap:
        """Test only: the traced Python heap at frames 2,049 and 4,097 (just after the loop's
        bookkeeping folds, every 1,024 frames)."""

        def __init__(self):
            HEAP.clear()
            self.k = 0

        def tick(self, t: float, events: list, frame: dict) -> int:
            import tracemalloc

            self.k += 1
            if self.k in (2049, 4097):
                HEAP[self.k] = tracemalloc.get_traced_memory()[0]
            return self.k


@pytest.mark.timeout(180)
def test_a_long_show_keeps_no_memory_frame_after_frame(ready, tmp_path):
    # the soak's residual growth (bench_live_soak.py) was bookkeeping kept per frame: tick
    # times held 16,384 values before folding, 134 KB over these 2,048 frames. Without the
    # recorder (it keeps every frame by design) nothing of the loop may grow by a float a frame
    import tracemalloc

    d, cache = ready
    _heap_probe()
    doc = yaml.safe_load(DANCE_LIVE.read_text().replace("${graph_dir}", str(DANCE_LIVE.parent)))
    for n in ("record", "check"):
        del doc["nodes"][n]
    doc.pop("outputs")
    doc["nodes"]["heap"] = {"type": "testfaults.heap", "inputs": {"frame": "mixer.frame"}}
    g = tmp_path / "no_record.yaml"
    g.write_text(yaml.safe_dump(doc, sort_keys=False))
    tracemalloc.start()
    try:   # a socket nobody connects to: the loop runs to its frame limit
        r = run_live(load_graph(g, {"midi": "socket:127.0.0.1:0", "view_port": 0}, out_dir=tmp_path / "out"), cache,
                     frames=4100, realtime=False)
    finally:
        tracemalloc.stop()
    assert r.ok, (r.error, r.traceback)
    grown = HEAP[4097] - HEAP[2049]
    print(f"\nPython heap over frames 2,049 -> 4,097: {grown / 1024:+.2f} KB")
    assert grown < 8 * 2048
