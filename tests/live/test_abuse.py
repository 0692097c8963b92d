"""Bounded under abuse, without the live loop: the MIDI parser's budget, sysex and backlog
bounds, idle clients giving way to the controller, garbage, and the controller's coalescing."""
import os
import random
import socket
import time
from pathlib import Path

import mido
import pytest

from kagura.nodes.live.controller import _unit, read_mapping
from tests.live.probe import cc as _cc, press as _note
from kagura.nodes.live.midi import MidiStream, SocketSource
from tests.live.flood import fuzz_bytes

DDJ = Path(__file__).resolve().parents[2] / "graphs" / "controllers" / "ddj.yaml"
pytestmark = pytest.mark.timeout(120)


def _random_messages(n, seed=0):
    rng = random.Random(seed)
    kinds = [lambda ch: mido.Message("control_change", channel=ch, control=rng.randrange(128), value=rng.randrange(128)),
             lambda ch: mido.Message("note_on", channel=ch, note=rng.randrange(128), velocity=rng.randrange(128)),
             lambda ch: mido.Message("note_off", channel=ch, note=rng.randrange(128), velocity=rng.randrange(128)),
             lambda ch: mido.Message("pitchwheel", channel=ch, pitch=rng.randrange(-8192, 8192)),
             lambda ch: mido.Message("program_change", channel=ch, program=rng.randrange(128)),
             lambda ch: mido.Message("aftertouch", channel=ch, value=rng.randrange(128)),
             lambda ch: mido.Message("polytouch", channel=ch, note=rng.randrange(128), value=rng.randrange(128)),
             lambda ch: mido.Message("clock"), lambda ch: mido.Message("start"),
             lambda ch: mido.Message("songpos", pos=rng.randrange(16384)),
             lambda ch: mido.Message("sysex", data=[rng.randrange(128) for _ in range(rng.randrange(30))])]
    return [rng.choice(kinds)(rng.randrange(16)) for _ in range(n)]


def _parse_all(stream, per_call=512):
    out = []
    while stream.backlog:
        out += stream.parse(per_call, 8192)
    return out


def test_the_parser_reads_what_mido_writes_and_keeps_to_its_budget():
    msgs = _random_messages(5000)
    data = b"".join(bytes(m.bin()) for m in msgs)
    s = MidiStream(max_backlog=len(data))
    s.feed(data)
    first = s.parse(100, 10 ** 6)
    assert len(first) == 100  # the message budget holds; the rest waits
    got = first + _parse_all(s)
    assert got == msgs and s.stray == s.sysex_dropped == s.bytes_dropped == 0
    # the byte budget holds too: 30 bytes hold at most 10 three-byte messages
    s.feed(bytes([0xB0, 7, 1]) * 100)
    assert len(s.parse(1000, 30)) == 10 and s.backlog == 270


def test_running_status_and_clock_bytes_inside_a_message():
    s = MidiStream()
    # cc 7 = 1, clock, (running status) cc 7 = 2, cc 8 with a clock between its two data bytes
    s.feed(bytes([0xB0, 7, 1, 0xF8, 7, 2, 8, 0xF8, 3]))
    got = s.parse(100, 100)
    assert [(m.type, getattr(m, "value", None)) for m in got] == [
        ("control_change", 1), ("clock", None), ("control_change", 2), ("clock", None), ("control_change", 3)]
    assert got[4].control == 8


def test_an_endless_sysex_costs_no_memory_and_the_stream_recovers():
    s = MidiStream(max_sysex=256, max_backlog=4096)
    s.feed(b"\xf0")
    for _ in range(2000):  # 2 MB of sysex data that never ends
        s.feed(bytes(1000))
        s.parse(512, 8192)
        assert s.backlog <= 4096 and (s._sysex is False or len(s._sysex) <= 256)
    assert s.sysex_dropped == 1
    s.feed(bytes([0xF7, 0xB6, 31, 99, 0xF0, 1, 2, 0xF7]))
    got = s.parse(10, 100)
    assert got[0] == mido.Message("control_change", channel=6, control=31, value=99)
    assert got[1] == mido.Message("sysex", data=[1, 2])


def test_a_backlog_beyond_its_bound_drops_the_oldest_and_keeps_the_newest():
    s = MidiStream(max_backlog=3000)
    s.feed(b"".join(bytes([0xB6, 31, v % 128]) for v in range(50000)))  # a 150 kB burst
    assert s.bytes_dropped == 150000 - 3000 and s.backlog == 3000
    got = _parse_all(s)
    assert got[-1].value == 49999 % 128 and len(got) == 1000


def test_garbage_is_counted_and_costs_bounded_work():
    s = MidiStream()
    s.feed(os.urandom(16384))
    t0 = time.thread_time()
    s.parse(512, 8192)
    dt = time.thread_time() - t0
    assert s.backlog == 16384 - 8192 or s.backlog < 16384 - 512  # stopped at a budget
    assert dt < 0.05, dt
    _parse_all(s)
    s.feed(b"GET / HTTP/1.1\r\nHost: kagura\r\n\r\n" + bytes([0x80, 0xB6, 31, 5]))
    got = _parse_all(s)
    assert got[-1] == mido.Message("control_change", channel=6, control=31, value=5) and s.stray > 20


def _connect(src):
    c = socket.create_connection(src.address, timeout=2)
    return c


def _poll_until(src, pred, now, timeout=3.0):
    got, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        got += src.poll(now)
        if pred(got):
            return got
        time.sleep(0.005)
    return got


def test_eight_idle_clients_then_the_controller_gets_in():
    clock = [0.0]
    src = SocketSource("127.0.0.1", 0, max_clients=8, idle_s=2.0, clock=lambda: clock[0])
    idle = []
    try:
        for _ in range(8):
            idle.append(_connect(src))
        _poll_until(src, lambda g: src.clients == 8, 0.0)
        assert src.clients == 8
        # all eight have just connected: a ninth is refused for now ...
        early = _connect(src)
        _poll_until(src, lambda g: src.refused == 1, 0.0)
        assert src.refused == 1 and src.clients == 8
        early.close()
        # ... one of them speaks; the other seven stay silent past idle_s
        idle[3].sendall(bytes([0xB0, 1, 1]))
        clock[0] = 1.0
        _poll_until(src, lambda g: g, 1.0)
        clock[0] = 5.0
        ctl = _connect(src)
        ctl.sendall(mido.Message("control_change", channel=6, control=31, value=77).bin())
        got = _poll_until(src, lambda g: any(m.type == "control_change" and m.value == 77 for _, m in g), 5.0)
        assert any(m.value == 77 for _, m in got)
        assert src.evicted == 1 and src.clients == 8
        # the one evicted was a silent one, not the one that spoke
        idle[3].sendall(bytes([0xB0, 1, 2]))
        got = _poll_until(src, lambda g: any(m.value == 2 for _, m in g), 5.0)
        assert any(m.value == 2 for _, m in got)
    finally:
        for c in idle:
            c.close()
        src.close()


def test_garbage_over_the_socket_and_a_fuzzing_client_leave_the_controller_working():
    src = SocketSource("127.0.0.1", 0)
    try:
        bad = _connect(src)
        good = _connect(src)
        bad.sendall(os.urandom(20000) + fuzz_bytes(3000, seed=1))
        cpu = []  # CPU time, not wall time: on a shared machine a poll may wait for a core
        for k in range(40):
            t0 = time.thread_time()
            src.poll(k / 60)
            cpu.append(time.thread_time() - t0)
            time.sleep(0.002)
        t_max = max(cpu[1:])  # the first poll also warms the message cache
        good.sendall(mido.Message("note_on", channel=0, note=11, velocity=127).bin())
        got = _poll_until(src, lambda g: any(m.type == "note_on" and m.note == 11 and m.channel == 0 and m.velocity == 127
                                             for _, m in g), 1.0)
        assert got, "the controller's press was lost behind the garbage"
        st = src.stats()
        # all was read: the newest 4 KiB parsed (random bytes mostly parse as messages: any
        # byte >= 0x80 starts one), the older dropped
        assert st["received"] > 500 and st["bytes_dropped"] > 20000 and st["clients"] == 2
        print(f"\ngarbage: poll CPU first {cpu[0] * 1000:.2f} ms, then max {t_max * 1000:.2f} ms; {st}")
        assert t_max < 0.01 and cpu[0] < 0.05
        bad.close()
        good.close()
    finally:
        src.close()


def test_faders_coalesce_jog_wheels_sum_buttons_keep_their_order():
    m = read_mapping(DDJ)
    msgs = [_cc(31, v, 6) for v in range(0, 100)]          # the crossfader moved 100 times
    msgs += [_note(11, 0), _cc(0, 10, 0), _cc(33, 66, 0), _note(88, 0), _cc(33, 61, 0), _cc(0, 90, 0)]
    msgs += [_cc(31, 120, 6), _cc(99, 5, 15), "not midi", _note(12, 0, velocity=0)]
    acts, dropped = m.frame_actions(msgs)
    assert dropped == 0
    assert [(a["do"], a.get("value")) for a in acts] == [
        ("toggle", None), ("sync", True), ("scrub", -1.0), ("speed", pytest.approx(0.92 + 0.16 * _unit("cc", 90))),
        ("crossfader", _unit("cc", 120))]
    # the same messages one by one leave the same state: last fader values, summed jog moves
    one = read_mapping(DDJ)
    seq = [a for msg in msgs if not isinstance(msg, str) for a in one.actions(msg)]
    last = {a["do"]: a for a in seq}
    assert last["crossfader"]["value"] == acts[-1]["value"] and last["speed"]["value"] == acts[3]["value"]
    assert sum(a["value"] for a in seq if a["do"] == "scrub") == acts[2]["value"]
    # a flood of presses: at most max_buttons per frame, the rest counted
    acts, dropped = m.frame_actions([_note(11, 0)] * 50 + [_cc(31, 3, 6)], max_buttons=8)
    assert len(acts) == 9 and dropped == 42 and acts[-1]["do"] == "crossfader"


def test_coalescing_keeps_the_work_of_a_frame_bounded():
    m = read_mapping(DDJ)
    rng = random.Random(3)
    flood = [_cc(31, rng.randrange(128), 6) for _ in range(20000)] + [_cc(rng.randrange(128), 1, rng.randrange(16))
                                                                      for _ in range(20000)]
    t0 = time.perf_counter()
    acts, _ = m.frame_actions(flood)
    dt = time.perf_counter() - t0
    assert len(acts) <= 8 + len(m.controls)
    print(f"\n40,000 messages coalesced in {dt * 1000:.1f} ms into {len(acts)} actions")
