"""MIDI clock following: the follower on frame-stamped pulses (deterministic), start / stop /
song position, the live.midi_clock node's actions on a real MasterClock, pass-through with no
clock, and the DJ's clock over a real 127.0.0.1 socket driving graphs/dance_live.yaml's mixer
in real time (tempo 120 -> 126 BPM, a synced deck following)."""
import time
from pathlib import Path

import mido
import numpy as np
import pytest

from kagura.nodes.live.clock import PPQ, MidiClockFollower
from kagura.nodes.live.nodes import MidiClock
from kagura.nodes.motion.mixer import MasterClock
from kagura.runner import LiveEvent, node
from kagura.runner.api import open_cache
from kagura.runner.live import run_live
from kagura.runner.spec import load_graph
from tests.live.probe import dance_live_with, free_port
from tests.support.warm import warm_cache

REPO = Path(__file__).resolve().parents[2]
GRAPH = REPO / "graphs" / "dance_live.yaml"
MAPPING = REPO / "graphs" / "controllers" / "ddj.yaml"
FPS = 60.0
CLOCK, START, STOP, CONT = (mido.Message(k) for k in ("clock", "start", "stop", "continue"))


def _pulses(segments, t0=0.2, jitter_s=0.0, seed=0):
    """Send times of a clock playing `segments` [(bpm, seconds)], with optional sender jitter."""
    out, t = [], t0
    for bpm, sec in segments:
        period, end = 60.0 / bpm / PPQ, t + sec
        while t < end - 1e-12:
            out.append(t)
            t += period
    sent = np.array(out)
    return sent + np.random.default_rng(seed).uniform(0.0, jitter_s, len(sent))


def _truth_beat(sent, t):
    """The sender's beat at time t (pulse 0 = beat 0), interpolated between its pulses."""
    return np.interp(t, sent, np.arange(len(sent))) / PPQ


def _framed(sent, fps=FPS, late=None):
    """What the live loop does to a socket's messages: each pulse is stamped with the first
    frame polled after it arrived; frames in `late` ({frame: seconds}) poll that much later."""
    frames, late = {}, late or {}
    for s in sent:
        f = int(np.ceil(s * fps - 1e-9))
        while f / fps + late.get(f, 0.0) < s:
            f += 1
        frames.setdefault(f, []).append(s)
    return frames


def _follow(segments, late=(), t0=0.2, jitter_s=0.0):
    """Feed a follower frame by frame (half-frame stamp correction, as the node does);
    rows (t, bpm, spread, beat error) per frame that has an estimate."""
    sent = _pulses(segments, t0=t0, jitter_s=jitter_s)
    frames = _framed(sent, late=dict(late))
    f = MidiClockFollower(change_s=1 / FPS)
    f.feed(0.1, START)
    rows = []
    for k in range(int(sent[-1] * FPS)):
        t = k / FPS
        for _ in frames.get(k, []):
            f.feed(t - 0.5 / FPS, CLOCK)
        if f.bpm is not None and sent[0] < t < sent[-1]:
            rows.append((t, f.bpm, f.spread_bpm, f.beat(t) - _truth_beat(sent, t)))
    return np.array(rows), sent, f


@pytest.mark.parametrize("t0", [0.2, 0.2031, 0.2077])
def test_tempo_and_beat_from_frame_stamped_pulses_follow_a_tempo_change(t0):
    # 120 BPM for 4 s, then 126: pulses every 20.8 / 19.8 ms, stamped on a 16.7 ms frame
    # grid; t0 = 0.2 puts pulses exactly on frame boundaries (the worst case measured)
    rows, sent, f = _follow([(120.0, 4.0), (126.0, 4.0)], t0=t0)
    t, bpm, spread, err = rows.T
    change = t0 + 4.0
    first = (t > sent[0] + 2 * 0.5) & (t < change)          # 2 beats after the start
    after2 = t > change + 2 * 60.0 / 126                    # 2 beats after the change
    after3 = t > change + 3 * 60.0 / 126
    assert np.abs(bpm[first] - 120.0).max() < 0.75          # measured 0.06-0.55
    assert np.abs(bpm[after2] - 126.0).max() < 0.6          # measured 0.27-0.38
    assert np.abs(bpm[after3] - 126.0).max() < 0.25         # measured 0.10-0.15
    assert f.changes == 1                                   # the change, detected once
    assert np.median(spread[after3]) < 0.3                  # the fit says how sure it is
    # the beat position between pulses: within 1/48 beat when steady, within 1/24 beat
    # while the tempo changes (measured 0.027-0.030)
    assert np.abs(err[first | after3]).max() < 1 / 48
    assert np.abs(err).max() < 1 / 24


def test_tempo_and_beat_error_after_a_change_table():
    # docs/live.md's table: 120 -> 126 BPM at three pulse/frame phases, frame-stamped at 60 fps
    edges = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0]   # beats after the change
    worst = np.zeros((len(edges) - 1, 2))
    for t0 in (0.2, 0.2031, 0.2077):
        rows, sent, _ = _follow([(120.0, 4.0), (126.0, 4.0)], t0=t0)
        t, bpm, _, err = rows.T
        after = (t - (t0 + 4.0)) * 126 / 60
        for i, (lo, hi) in enumerate(zip(edges, edges[1:])):
            m = (after >= lo) & (after < hi)
            worst[i] = np.maximum(worst[i], [np.abs(bpm[m] - 126).max(), np.abs(err[m]).max()])
    print("\nbeats after 120 -> 126 BPM | tempo error max (BPM) | beat error max (beats)")
    for (lo, hi), (e_bpm, e_beat) in zip(zip(edges, edges[1:]), worst):
        print(f"{lo:g}-{hi:g} | {e_bpm:.2f} | {e_beat:.3f}")
    assert worst[0, 0] > 3.0                      # the old tempo is still in the window...
    assert worst[-2:, 0].max() < 0.2              # ...and gone 3 beats after the change
    assert worst[:, 1].max() < 1 / 24


def test_an_hour_long_set_keeps_its_digits():
    f = MidiClockFollower()
    p = 60.0 / 128 / PPQ
    f.feed(0.0, START)
    for i in range(3600 * 128 // 60 * PPQ):       # an hour at 128 BPM: 184,320 pulses
        f.feed(1.0 + i * p, CLOCK)
    t = 1.0 + i * p
    assert f.bpm == pytest.approx(128.0, abs=1e-6) and f.spread_bpm < 1e-6
    assert f.beat(t) == pytest.approx(i / PPQ, abs=1e-6) and f.changes == 0


@pytest.mark.parametrize("fps", [60.0, 30.0])
def test_stamping_alone_never_looks_like_a_tempo_change(fps):
    # 20 tempi from 80 to 170 BPM, late frames, sender jitter: no false tempo change. Near
    # 150 BPM the pulses (60 Hz) alias with 60 or 30 fps frames: the stamp error ramps over a
    # whole window, looks like a tempo change of about a frame per window, and the tempo can
    # be off by up to 2 %
    rng = np.random.default_rng(1)
    late = {k: 0.045 for k in range(30, 1200, 30)}
    for i, bpm in enumerate(list(rng.uniform(80, 170, 18)) + [147.53, 150.0]):
        sent = _pulses([(bpm, 12.0)], t0=0.2 + 0.001 * i, jitter_s=0.002 * (i % 3), seed=i)
        frames = _framed(sent, fps=fps, late=late if i % 2 else {})
        f = MidiClockFollower(change_s=1 / fps)
        f.feed(0.1, START)
        worst_bpm = worst_beat = 0.0
        for k in range(int(sent[-1] * fps)):
            t = k / fps
            for _ in frames.get(k, []):
                f.feed(t - 0.5 / fps, CLOCK)
            if t > sent[0] + 2.0:
                worst_bpm = max(worst_bpm, abs(f.bpm - bpm))
                worst_beat = max(worst_beat, abs(f.beat(t) - _truth_beat(sent, t)))
        rate = bpm * PPQ / 60 / fps                    # pulses per frame
        aliased = abs(rate - round(rate)) * fps < 2.0  # within 2 Hz of a multiple of the frame rate
        # measured (60 and 30 fps): 0.04-0.43 BPM, 0.001-0.010 beat, no change seen; aliased:
        # up to 2.5 BPM and 0.022 beat, 147.53 BPM at 60 fps restarts its line 3 times in 12 s
        assert aliased or f.changes == 0, bpm
        assert worst_bpm < (3.0 if aliased else 0.5), bpm
        assert worst_beat < (1 / 24 if aliased else 1 / 48), bpm


def test_late_frames_and_sender_jitter_do_not_bend_the_tempo():
    # every 30th frame polls 45 ms late (a loaded machine): 2-3 pulses stamped late at once
    late = {k: 0.045 for k in range(30, 600, 30)}
    rows, sent, f = _follow([(124.0, 8.0)], late=late, jitter_s=0.002)
    t, bpm, _, err = rows.T
    ok = t > sent[0] + 1.0
    assert f.changes == 0
    assert np.abs(bpm[ok] - 124.0).max() < 0.5
    assert np.abs(err[ok]).max() < 1 / 48


def test_start_stop_song_position_and_continue():
    f = MidiClockFollower()
    p = 60.0 / 120 / PPQ
    for i in range(24):                      # clock while stopped: tempo, but no beat
        f.feed(i * p, CLOCK)
    assert f.bpm == pytest.approx(120.0, abs=1e-6) and f.beat(0.5) is None and not f.running
    f.feed(24 * p - 0.001, START)            # the first clock after start is beat 0
    for i in range(24, 72):
        f.feed(i * p, CLOCK)
    assert f.running and f.beat(24 * p) == pytest.approx(0.0, abs=1e-9)
    assert f.beat(71 * p) == pytest.approx(47 / 24, abs=1e-9)
    assert f.beat(80 * p) == pytest.approx(56 / 24, abs=1e-9)     # between pulses: the fitted line
    f.feed(72 * p, STOP)
    assert not f.running and f.beat(72 * p) is None
    f.feed(72 * p, mido.Message("songpos", pos=32))   # 32 sixteenths = beat 8
    for i in range(72, 80):
        f.feed(i * p, CLOCK)                           # clock goes on while stopped: no beat
    f.feed(80 * p - 0.001, CONT)
    for i in range(80, 90):
        f.feed(i * p, CLOCK)
    assert f.beat(80 * p) == pytest.approx(8.0, abs=1e-9)
    assert f.beat(89 * p) == pytest.approx(8.0 + 9 / 24, abs=1e-9)
    f.feed(90 * p, mido.Message("note_on"))           # other messages are ignored
    assert f.pulses == 90


def test_a_silence_restarts_the_fit():
    f = MidiClockFollower(min_pulses=12)
    for i in range(48):
        f.feed(i * 60.0 / 100 / PPQ, CLOCK)
    assert f.bpm == pytest.approx(100.0)
    t = 10.0                                          # the DJ swapped software: 140 BPM now
    for i in range(11):
        f.feed(t + i * 60.0 / 140 / PPQ, CLOCK)
    assert f.bpm is None                              # not enough new pulses yet, no mixed fit
    f.feed(t + 11 * 60.0 / 140 / PPQ, CLOCK)
    assert f.bpm == pytest.approx(140.0)
    with pytest.raises(ValueError):
        MidiClockFollower(window_beats=0)


def test_master_phase_sets_the_beat_and_keeps_the_tempo():
    c = MasterClock(120.0, np.arange(0.0, 10.0, 0.5))
    c.set_phase(7.25, 2.0)
    assert c.beat(2.0) == pytest.approx(7.25) and c.bpm == 120.0 and c.beat_times is None
    assert c.beat(3.0) == pytest.approx(9.25)


def _events(msgs):
    return [LiveEvent(t, "midi", m) for t, m in msgs]


def test_no_clock_passes_the_actions_through_unchanged():
    n = MidiClock(source="midi")
    acts = [{"do": "crossfader", "value": 0.5}]
    notes = [(0.0, mido.Message("note_on", note=11)), (0.0, mido.Message("control_change", control=31))]
    for k in range(200):
        out = n.tick(k / FPS, _events(notes) if k % 7 == 0 else [], acts)
        assert out["actions"] is acts and acts == [{"do": "crossfader", "value": 0.5}]
        assert out["clock"]["bpm"] is None and not out["clock"]["running"]
    # a clock from another source is not ours
    n2 = MidiClock(source="midi")
    other = [LiveEvent(k / FPS, "other", CLOCK) for k in range(3)]
    assert all(n2.tick(k / FPS, other, [])["actions"] == [] for k in range(100))


def test_the_node_drives_a_master_clock_to_the_djs_beat_without_spamming():
    # frame-stamped clock at 120 then 126 BPM; the node's actions applied to a real
    # MasterClock as Mixer.apply does; the master's beat compared with the sender's
    sent = _pulses([(120.0, 5.0), (126.0, 5.0)], jitter_s=0.002)
    frames = _framed(sent)
    node = MidiClock(source="midi")
    clock = MasterClock(120.0, np.arange(0.0, 30.0, 0.5) + 0.123)     # the demo's grid, off phase
    emitted, errs, cost = [], [], []
    for k in range(int(sent[-1] * FPS)):
        t = k / FPS
        ev = ([LiveEvent(t, "midi", START)] if k == 12 else []) + [LiveEvent(t, "midi", CLOCK) for _ in frames.get(k, [])]
        t0 = time.perf_counter()
        out = node.tick(t, ev, [])["actions"]
        cost.append(time.perf_counter() - t0)
        for a in out:
            emitted.append((t, a))
            if a["do"] == "master_bpm":
                clock.set_bpm(a["value"], t - 1 / FPS)    # the mixer applies at its previous step
            else:
                clock.set_phase(a["beat"], a["at"])
        if t > sent[0] + 1.0:
            errs.append((t, clock.beat(t) - _truth_beat(sent, t), clock.bpm))
    t, err, bpm = np.array(errs).T
    n_bpm = sum(a["do"] == "master_bpm" for _, a in emitted)
    n_phase = sum(a["do"] == "master_phase" for _, a in emitted)
    print(f"\nnode over 10 s: {n_bpm} master_bpm, {n_phase} master_phase; |beat error| max "
          f"{np.abs(err).max():.4f}, median {np.median(np.abs(err)):.4f} beat; tick median "
          f"{np.median(cost) * 1e6:.1f} us, p99 {np.percentile(cost, 99) * 1e6:.1f} us")
    assert 2 <= n_bpm <= 10 and n_phase <= 20           # hysteresis: no action per frame (measured 6, 7)
    assert np.abs(err).max() < 1 / 24 + 0.02             # phase_tol plus the fit's error (measured 0.038)
    # the master's tempo is the hysteresis' (min_change_bpm, twice the spread): within 1 BPM
    # 2 beats after the change, 0.6 BPM 4 beats after it (measured 0.83 and 0.05)
    change = 0.2 + 5.0
    assert np.abs(bpm[t > change + 2 * 60 / 126] - 126.0).max() < 1.0
    assert np.abs(bpm[t > change + 4 * 60 / 126] - 126.0).max() < 0.6
    assert np.median(cost) < 1e-4                        # well under 0.1 ms (measured 5-7 us)


def test_phase_off_follows_the_tempo_only_and_a_performers_tempo_is_respected():
    sent = _pulses([(124.0, 4.0)])
    frames = _framed(sent)
    n = MidiClock(source="midi", phase=False)
    got = []
    for k in range(int(sent[-1] * FPS)):
        t = k / FPS
        ev = ([LiveEvent(t, "midi", START)] if k == 0 else []) + [LiveEvent(t, "midi", CLOCK) for _ in frames.get(k, [])]
        got += n.tick(t, ev, [])["actions"]
    assert got and {a["do"] for a in got} == {"master_bpm"}
    assert got[-1]["value"] == pytest.approx(124.0, abs=0.5)
    # with phase on, a performer's own master_bpm passes through first, and the node takes
    # it as the master's new tempo: it sends the clock's tempo again at once
    m = MidiClock(source="midi")
    for k in range(int(sent[-1] * FPS)):
        t = k / FPS
        ev = ([LiveEvent(t, "midi", START)] if k == 0 else []) + [LiveEvent(t, "midi", CLOCK) for _ in frames.get(k, [])]
        out = m.tick(t, ev, [{"do": "master_bpm", "value": 100.0}] if k == 180 else [])["actions"]
        if k == 180:
            assert out[0] == {"do": "master_bpm", "value": 100.0}
            assert [a["do"] for a in out[1:]] == ["master_bpm", "master_phase"]
            assert out[1]["value"] == pytest.approx(124.0, abs=0.5)


@node("testlive.clock_probe", version=1, output="n")
class ClockProbe:
    """Test only: each frame's wall time, the master's tempo and beat, deck A's beat and the
    follower's own tempo and beat (live.midi_clock's `clock` output)."""
    ROWS: list = []

    def __init__(self):
        ClockProbe.ROWS.clear()

    def tick(self, t: float, events: list, frame: dict, clock: dict) -> int:
        nan = float("nan")
        ClockProbe.ROWS.append((t, time.perf_counter(), frame["master"]["bpm"], frame["master"]["beat"],
                                frame["decks"]["A"]["beat"], frame["decks"]["A"]["synced"],
                                nan if clock["bpm"] is None else clock["bpm"],
                                nan if clock["beat"] is None else clock["beat"], frame["n_errors"]))
        return len(ClockProbe.ROWS)


#: the DJ's software, in its own process (a thread spinning to its pulse deadlines would
#: hold the GIL that the live loop needs): connects, PLAY + SYNC deck A (ddj.yaml), start,
#: clock at 120 then 126 BPM, stop; prints each pulse's time.perf_counter() (CLOCK_MONOTONIC,
#: the same clock in every process)
DJ = """
import sys, time, mido
port, segments = int(sys.argv[1]), [(120.0, 3.0), (126.0, 3.0)]
for _ in range(1500):                       # the graph's batch part runs first (cold: 10-20 s)
    try:
        c = mido.sockets.connect("127.0.0.1", port)
        break
    except OSError:
        time.sleep(0.02)
else:
    sys.exit("no show to connect to")
c.send(mido.Message("note_on", note=11, velocity=127))
c.send(mido.Message("note_on", note=88, velocity=127))
time.sleep(0.2)
c.send(mido.Message("start"))
sent, t = [], time.perf_counter() + 0.05
for bpm, sec in segments:
    end, period = t + sec, 60.0 / bpm / 24
    while t < end:
        while time.perf_counter() < t:      # sleep to the deadline, spin the last half ms
            time.sleep(max(t - time.perf_counter() - 0.0005, 0))
        sent.append(time.perf_counter())
        c.send(mido.Message("clock"))
        t += period
c.send(mido.Message("stop"))
time.sleep(0.3)
c.close()
print(" ".join(repr(x) for x in sent))
"""


@pytest.fixture(scope="module")
def cache_path(tmp_path_factory, dance_live_cache):
    """One cache for this module's graph runs: the batch part is computed once (the session's, copied)."""
    return warm_cache(dance_live_cache, tmp_path_factory.mktemp("clock") / "cache")


def test_the_demo_show_is_bit_identical_with_the_clock_node(tmp_path, cache_path):
    # graphs/dance_live.yaml with live.midi_clock, and the same graph with the controller
    # wired straight to the mixer (as before the clock node): the demo sends no clock
    bypass = GRAPH.read_text().replace("actions: clock.actions}", "actions: control.actions}")
    assert bypass != GRAPH.read_text()
    (tmp_path / "bypass.yaml").write_text(bypass)
    (tmp_path / "controllers").symlink_to(GRAPH.parent / "controllers")
    written = {}
    for name, path in (("clock", GRAPH), ("bypass", tmp_path / "bypass.yaml")):
        g = load_graph(path, {"view_port": 0}, out_dir=tmp_path / name)
        r = run_live(g, open_cache(cache_path), realtime=False)
        assert r.ok, (r.error, r.traceback)
        # every byte but the provenance that names the graph file and its hash
        written[name] = {p.name: b"\n".join(line for line in p.read_bytes().split(b"\n")
                                            if b"kagura:provenance:" not in line)
                         for p in (tmp_path / name / "dance_live").glob("live_set.*")}
    assert sorted(written["clock"]) == ["live_set.usda", "live_set.yaml"]
    assert written["clock"]["live_set.usda"].count(b"\n") > 1000
    assert written["clock"] == written["bypass"]


def test_the_djs_clock_over_a_socket_drives_the_live_mixer_in_real_time(tmp_path, cache_path):
    import subprocess
    import sys

    port = free_port()
    g_path = dance_live_with("{type: testlive.clock_probe, inputs: {frame: mixer.frame, clock: clock.clock}}",
                             tmp_path / "dance_live_clock.yaml")
    g = load_graph(g_path, {"midi": f"socket:127.0.0.1:{port}", "mapping": str(MAPPING), "view_port": 0},
                   out_dir=tmp_path / "out")
    dj = subprocess.Popen([sys.executable, "-c", DJ, str(port)], stdout=subprocess.PIPE, text=True)
    try:
        # the show stops on its own after 8 s of frames (a real one runs until Ctrl-C)
        r = run_live(g, open_cache(cache_path), duration=8.0, realtime=True)
        out, _ = dj.communicate(timeout=10)
    finally:
        dj.kill()
    assert r.ok, (r.error, r.traceback)
    assert dj.returncode == 0
    rows = np.array(ClockProbe.ROWS, dtype=float)
    t, wall, bpm, beat, deck_beat, synced, f_bpm, f_beat, n_errors = rows.T
    assert n_errors[-1] == 0                     # every master_bpm / master_phase applied
    start = float(np.min(wall - t))              # the loop's start on the wall clock (first frame)
    sent = np.array([float(x) for x in out.split()]) - start    # the pulses in loop time
    assert len(sent) > 250
    in_show = (t > sent[0] + 1.0) & (t < sent[-1] - 0.1)   # the STOP comes with the last pulse
    change = sent[0] + 3.0
    truth_bpm = np.where(t < change, 120.0, 126.0)
    truth_beat = _truth_beat(sent, t)
    # the follower: from 2 beats after the start, and from 3 beats after the change
    steady = in_show & ~((t > change) & (t < change + 3 * 60 / 126))
    f_tempo = np.abs(f_bpm - truth_bpm)[steady]
    f_err = np.abs(f_beat - truth_beat)[in_show]
    # the mixer's master: the follower through the node's hysteresis and phase tolerance
    m_tempo = np.abs(bpm - truth_bpm)[steady]
    m_err = np.abs(beat - truth_beat)[in_show]
    locked = in_show & (t > sent[0] + 2)
    deck_phase = np.abs((deck_beat - beat + 0.5) % 1.0 - 0.5)[locked]
    st = r.stats["clock"]
    print(f"\nreal time over a socket ({r.late_frames} late frames, {r.dropped_frames} dropped):\n"
          f"  follower tempo error max {f_tempo.max():.3f} BPM (2 beats after the start, 3 after the change), "
          f"beat error median {np.median(f_err):.4f} p95 {np.percentile(f_err, 95):.4f} max {f_err.max():.4f} beat\n"
          f"  master tempo error max {m_tempo.max():.3f} BPM, beat error median {np.median(m_err):.4f} "
          f"p95 {np.percentile(m_err, 95):.4f} max {m_err.max():.4f} beat; synced deck A phase error median "
          f"{np.median(deck_phase):.4f} beat\n"
          f"  live.midi_clock tick median {st['median_ms'] * 1000:.1f} us, p99 {st['p99_ms'] * 1000:.1f} us")
    after = (t - change) * 126 / 60
    for lo, hi in ((0, 1), (1, 2), (2, 3), (3, 6)):
        m = in_show & (after >= lo) & (after < hi)
        print(f"  {lo}-{hi} beats after the change: follower tempo error max {np.abs(f_bpm - 126)[m].max():.2f} BPM, "
              f"master beat error max {np.abs(beat - truth_beat)[m].max():.3f} beat")
    assert synced[in_show].all()
    assert f_tempo.max() < 1.5      # measured 0.16-1.08: the DJ process and the loop stall 50-170 ms here
    assert np.median(f_err) < 1 / 48 and np.percentile(f_err, 95) < 1 / 24
    assert m_tempo.max() < 2.0      # measured 0.14-1.08: the follower plus the hysteresis
    assert np.median(m_err) < 1 / 48 and np.percentile(m_err, 95) < 1 / 24
    assert np.median(deck_phase) < 0.05


def test_a_window_of_no_beats_is_an_input_error():
    from kagura.runner.errors import InputError

    with pytest.raises(InputError, match=r"MIDI clock: window_beats must be positive, got 0"):
        MidiClockFollower(window_beats=0)


def _node_over(sent, stamped, fps=FPS):
    """live.midi_clock fed a clock frame by frame: each pulse with its arrival (``stamped``,
    as a socket's or port's reader stamps it) or only with the frame that polled it; the
    worst tempo and beat error from 2 s after the first pulse, and the tempo changes seen."""
    frames = _framed(sent, fps=fps)
    node = MidiClock(source="midi")
    worst_bpm = worst_beat = 0.0
    for k in range(int(sent[-1] * fps)):
        t = k / fps
        ev = [LiveEvent(t, "midi", START)] if k == 3 else []
        ev += [LiveEvent(s if stamped else t, "midi", CLOCK, stamped) for s in frames.get(k, [])]
        clock = node.tick(t, ev, [])["clock"]
        if t > sent[0] + 2.0:
            worst_bpm = max(worst_bpm, abs(clock["bpm"] - BPM_OF[id(sent)]))
            worst_beat = max(worst_beat, abs(clock["beat"] - _truth_beat(sent, t)))
    return worst_bpm, worst_beat, node.follower.changes


BPM_OF = {}


@pytest.mark.parametrize("bpm", [97.3, 128.0, 147.53, 151.2])
def test_arrival_stamps_give_the_tempo_where_frame_stamps_alias(bpm):
    # 150 BPM pulses at 60 Hz alias with 60 fps frames: frame stamps leave the tempo up to
    # 2.5 BPM off (test above); a source that stamps on arrival gives each pulse its time
    sent = _pulses([(bpm, 8.0)], t0=0.2031, jitter_s=0.0005, seed=3)
    BPM_OF[id(sent)] = bpm
    framed = _node_over(sent, stamped=False)
    timed = _node_over(sent, stamped=True)
    print(f"\n{bpm} BPM, 0.5 ms jitter: frame-stamped {framed[0]:.3f} BPM / {framed[1]:.4f} beat, "
          f"arrival-stamped {timed[0]:.4f} BPM / {timed[1]:.5f} beat")
    assert timed[2] == 0
    assert timed[0] < 0.05 and timed[1] < 0.002       # sub-millisecond stamps: a 0.03 % tempo
    assert timed[0] < framed[0] / 3
