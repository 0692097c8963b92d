"""MIDI sources: a real mido socket client over 127.0.0.1, recorded files, ports; errors."""
import os
import socket
import threading
import time

import mido
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.live.midi import FileSource, SocketSource, open_source


def _drain(src, want, timeout=2.0):
    """Poll until `want` messages arrived (the bytes cross the loopback asynchronously)."""
    got, t_end = [], time.monotonic() + timeout
    while len(got) < want and time.monotonic() < t_end:
        got += src.poll(time.monotonic())
        time.sleep(0.002)
    return got


def test_socket_source_receives_from_mido_clients_and_survives_disconnects():
    src = open_source("socket:127.0.0.1:0")
    host, port = src.address
    try:
        assert src.poll(0.0) == []  # nobody connected: returns at once
        # a bridge process: raw MIDI bytes over TCP, as mido.sockets sends them (a mido
        # SocketPort's close() leaves its file objects holding the connection open)
        a = socket.create_connection((host, port), timeout=2)
        b = mido.sockets.connect(host, port)
        a.sendall(mido.Message("control_change", control=31, value=100, channel=6).bin())
        b.send(mido.Message("note_on", note=11, velocity=127))
        got = _drain(src, 2)
        assert sorted(m.type for _, m in got) == ["control_change", "note_on"]
        assert src.clients == 2
        cc = next(m for _, m in got if m.type == "control_change")
        assert (cc.control, cc.value, cc.channel) == (31, 100, 6)
        a.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        a.close()  # one bridge dies (a reset, not a polite close) ...
        b.send(mido.Message("note_on", note=12, velocity=1))
        got = _drain(src, 1)
        assert [m.note for _, m in got] == [12]
        for _ in range(20):
            src.poll(1.0)
            if src.clients == 1:
                break
            time.sleep(0.005)
        assert src.clients == 1 and src.disconnected == 1
        c = mido.sockets.connect(host, port)  # ... and another comes back
        c.send(mido.Message("pitchwheel", pitch=-300))
        assert [m.pitch for _, m in _drain(src, 1)] == [-300]
        b.close()
        c.close()
    finally:
        src.close()


def test_socket_messages_are_stamped_on_arrival_and_poll_never_blocks():
    src = SocketSource("127.0.0.1", 0)
    try:
        c = mido.sockets.connect(*src.address)
        # half a message (status byte only) must not make poll wait for the rest
        c._wfile.write(bytes([0xB0]))
        c._wfile.flush()
        time.sleep(0.05)
        # a poll that waited for the rest would never return (the rest is sent only after it):
        # poll in a thread and give it 2 s; its CPU time tells a busy wait apart
        got_first, cpu = [], []

        def first_poll():
            c0 = time.thread_time()
            got_first.append(src.poll(3.25))
            cpu.append(time.thread_time() - c0)

        th = threading.Thread(target=first_poll)
        th.start()
        th.join(2.0)
        assert not th.is_alive(), "poll blocked on half a message"
        assert got_first == [[]] and cpu[0] < 0.01
        c._wfile.write(bytes([7, 99]))
        c._wfile.flush()
        got = _drain(src, 1)
        assert got[0][1].value == 99 and got[0][0] > 3.25  # the arrival poll's time, not the device's
        c.close()
    finally:
        src.close()


@pytest.mark.parametrize("spec,pattern", [
    ("9080", r"bad MIDI source '9080': use socket:HOST:PORT"),
    ("socket:127.0.0.1:abc", r"port 'abc' is not a number"),
    ("socket:127.0.0.1:70000", r"outside 0..65535"),
    ("osc:1234", r"unknown kind 'osc'"),
    ("file:", r"file: needs a path"),
])
def test_bad_specs_say_what_to_write(spec, pattern):
    with pytest.raises(InputError, match=pattern):
        open_source(spec)


def test_a_busy_port_is_a_clear_error():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    try:
        with pytest.raises(InputError, match=r"cannot listen .*another show running"):
            open_source(f"socket:127.0.0.1:{s.getsockname()[1]}")
    finally:
        s.close()


def test_no_midi_ports_is_a_clear_error():
    names = []
    try:
        names = mido.get_input_names()
    except Exception:  # noqa: BLE001 - no ALSA sequencer here
        pass
    if names:
        pytest.skip("this machine has MIDI ports")
    with pytest.raises(InputError, match=r"no MIDI input ports on this machine; available: none.*"
                                         r"use socket:HOST:PORT or file:PATH"):
        open_source("port:DDJ-400")


def _write_mid(path, events, bpm=120.0, tpb=480):
    mid = mido.MidiFile(ticks_per_beat=tpb)
    tr = mido.MidiTrack()
    mid.tracks.append(tr)
    tempo = mido.bpm2tempo(bpm)
    tr.append(mido.MetaMessage("set_tempo", tempo=tempo))
    prev = 0
    for t, msg in events:
        tick = int(round(mido.second2tick(t, tpb, tempo)))
        tr.append(msg.copy(time=tick - prev))
        prev = tick
    mid.save(str(path))


def test_file_source_delivers_each_message_at_its_time(tmp_path):
    p = tmp_path / "perf.mid"
    _write_mid(p, [(0.0, mido.Message("note_on", note=1)), (0.5, mido.Message("control_change", control=7, value=3)),
                   (1.25, mido.Message("note_on", note=2))])
    src = open_source(f"file:{p}")
    assert [t for t, _ in src.messages] == pytest.approx([0.0, 0.5, 1.25], abs=1e-9)
    assert src.end_time == pytest.approx(1.25)
    frames = {}
    for f in range(0, 91):  # 60 fps for 1.5 s
        for t, m in src.poll(f / 60.0):
            frames[f] = frames.get(f, []) + [(t, m)]
    assert sorted(frames) == [0, 30, 75]  # 0.5 s = frame 30, 1.25 s = frame 75
    assert frames[75][0][0] == pytest.approx(1.25)  # stamped with the file's time
    assert src.exhausted


def test_missing_and_corrupt_files_are_named(tmp_path):
    with pytest.raises(InputError, match=r"file:.*nope\.mid: no such file"):
        open_source(f"file:{tmp_path / 'nope.mid'}")
    bad = tmp_path / "bad.mid"
    bad.write_bytes(b"MThd\x00\x00\x00\x06\x00\x01")  # a truncated header
    with pytest.raises(InputError, match=r"bad\.mid: not a readable MIDI file"):
        FileSource(bad)


def test_the_parser_stamps_each_message_with_the_chunk_that_completed_it():
    from kagura.nodes.live.midi import MidiStream

    s = MidiStream(max_backlog=64)
    s.feed(bytes([0xB6, 31, 10, 0xB6]), t=1.0)          # a whole cc and the status of the next
    s.feed(bytes([31, 20]), t=2.0)                        # ... completed by the second chunk
    s.feed(bytes([0xF8]), t=3.0)                          # a clock byte
    got = s.parse_stamped(10, 100)
    assert [(t, m.type, getattr(m, "value", None)) for t, m in got] == [
        (1.0, "control_change", 10), (2.0, "control_change", 20), (3.0, "clock", None)]
    # over the backlog bound the oldest bytes go, and their marks with them
    s.feed(bytes([0xB6, 31, 1]) * 30, t=4.0)
    s.feed(bytes([0xB6, 31, 2]) * 10, t=5.0)
    got = s.parse_stamped(100, 1000)
    assert s.bytes_dropped > 0 and got[-1] == (5.0, mido.Message("control_change", channel=6, control=31, value=2))
    assert {t for t, _ in got} <= {4.0, 5.0} and s._marks == []
    # within a budget the rest waits with its marks
    s.feed(bytes([0xB6, 31, 3]) * 4, t=6.0)
    assert [t for t, _ in s.parse_stamped(2, 100)] == [6.0, 6.0] and len(s.parse_stamped(10, 100)) == 2


@pytest.mark.parametrize("reader", [True, False])
def test_socket_stamps_are_the_arrival_between_two_polls(reader):
    src = SocketSource("127.0.0.1", 0, reader=reader)
    try:
        c = mido.sockets.connect(*src.address)
        assert src.poll(9.0) == []
        c.send(mido.Message("control_change", control=31, value=5, channel=6))
        time.sleep(0.3)
        got = src.poll(10.0)
        assert [m.value for _, m in got] == [5]
        t = got[0][0]
        assert 9.0 <= t <= 10.0
        if reader:   # its own thread read it on arrival, about 0.3 s before this poll
            assert t < 9.9
        else:        # read by this poll: stamped with its time
            assert t > 9.99
        c.close()
    finally:
        src.close()
    assert not any(th.name.startswith("kagura-midi") and th.is_alive() for th in threading.enumerate())


@pytest.mark.parametrize("reader", [True, False])
def test_a_client_is_read_at_most_max_read_bytes_between_polls(reader):
    src = SocketSource("127.0.0.1", 0, reader=reader, max_read=30, max_backlog=4096)
    try:
        c = socket.create_connection(src.address, timeout=2)
        c.sendall(bytes([0xB6, 31, 9]) * 100)                 # 300 bytes at once
        time.sleep(0.2)
        counts = [len(src.poll(k / 60)) for k in range(1, 6)]
        assert all(n <= 10 for n in counts) and sum(counts) >= 10   # 30 bytes: 10 messages a poll
        got = _drain(src, 100 - sum(counts))
        assert sum(counts) + len(got) == 100
        c.close()
    finally:
        src.close()


def _tcp_input_port():
    """A real mido input port without ALSA: mido.sockets' server side of a TCP connection
    (a SocketPort, read by mido's own receive loop), and the client that writes to it."""
    server = mido.sockets.PortServer("127.0.0.1", 0)
    client = mido.sockets.connect("127.0.0.1", server._socket.getsockname()[1])
    port = server.accept()
    return server, client, port


def test_a_port_message_that_arrives_mid_frame_carries_its_arrival_time():
    # This machine has no ALSA sequencer (/dev/snd/seq), so rtmidi can open no port, virtual
    # or not: the closest real part is a mido input port over TCP, which PortSource reads on
    # its reader thread (an rtmidi port calls the same stamping from its callback)
    from kagura.nodes.live.midi import PortSource

    server, client, port = _tcp_input_port()
    src = PortSource("tcp", port=port)
    try:
        frame = 0.05
        p0 = time.perf_counter()
        assert src.poll(0.0) == []
        sent = []
        for k in range(3):   # one message a frame, at a fifth of it
            while time.perf_counter() < p0 + (k + 0.2) * frame:
                time.sleep(0.001)
            sent.append(time.perf_counter() - p0)
            client.send(mido.Message("control_change", control=31, value=k + 1, channel=6))
            while time.perf_counter() < p0 + (k + 1) * frame:
                time.sleep(0.001)
            got = src.poll(time.perf_counter() - p0)
            assert [m.value for _, m in got] == [k + 1]
            t = got[0][0]
            # stamped when it came, a fifth into the frame, not when the frame polled
            assert sent[k] <= t <= sent[k] + 0.4 * frame, (k, t, sent[k])
        assert src.stats() == {"received": 3, "dropped": 0}
    finally:
        src.close()
        client.close()
        server.close()
    assert port.closed
    assert not any(th.name.startswith("kagura-midi-port") and th.is_alive() for th in threading.enumerate())


def test_a_port_flood_keeps_the_newest_messages_in_bounded_memory():
    from kagura.nodes.live.midi import PortSource

    server, client, port = _tcp_input_port()
    src = PortSource("tcp", port=port, max_queue=100, max_messages=40)
    try:
        for k in range(1000):
            client.send(mido.Message("control_change", control=31, value=k % 128, channel=6))
        t_end = time.monotonic() + 10.0
        while src.dropped + len(src._queue) < 1000 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert src.dropped == 900
        polls = [src.poll(k / 60) for k in range(1, 5)]
        assert [len(p) for p in polls] == [40, 40, 20, 0]       # the budget per poll, then the rest
        assert [m.value for p in polls for _, m in p] == [k % 128 for k in range(900, 1000)]
    finally:
        src.close()
        client.close()
        server.close()


@pytest.fixture
def jack_backend(monkeypatch, tmp_path):
    """mido's rtmidi backend on a JACK server of the test's own (the dummy driver: no sound
    card), where rtmidi makes virtual ports; skipped without jackd. ALSA's sequencer, rtmidi's
    default, needs /dev/snd/seq, which containers lack."""
    import shutil
    import subprocess

    jackd = shutil.which("jackd")
    if jackd is None:
        pytest.skip("no jackd (Debian: jackd2) for a virtual MIDI port")
    name = f"kagura-test-{os.getpid()}"
    monkeypatch.setenv("JACK_DEFAULT_SERVER", name)
    monkeypatch.setenv("JACK_NO_AUDIO_RESERVATION", "1")
    log = open(tmp_path / "jackd.log", "w")
    server = subprocess.Popen([jackd, "-n", name, "-r", "-d", "dummy", "-r", "48000", "-p", "64"],
                              stdout=log, stderr=subprocess.STDOUT)
    backend = mido.Backend("mido.backends.rtmidi/UNIX_JACK", load=True)
    try:
        t_end = time.monotonic() + 10.0
        while True:   # the server is up once a client can open
            try:
                backend.get_input_names()
                break
            except Exception:  # noqa: BLE001 - rtmidi's SystemError while the server starts
                if server.poll() is not None or time.monotonic() > t_end:
                    pytest.skip(f"jackd did not start: {(tmp_path / 'jackd.log').read_text()[-300:]}")
                time.sleep(0.1)
        previous = mido.backend
        mido.set_backend(backend)
        yield backend
        mido.set_backend(previous)
    finally:
        server.terminate()
        server.wait(10)
        log.close()


def test_a_virtual_port_message_is_stamped_when_it_arrives_mid_frame(jack_backend):
    # the whole path a hardware controller takes: port:NAME through mido's default backend
    # (here rtmidi on JACK), rtmidi's callback stamping each message as it comes
    out = jack_backend.open_output("kagura-controller", virtual=True)
    src = open_source("port:" + next(n for n in mido.get_input_names() if "kagura-controller" in n))
    try:
        assert src._thread is None        # rtmidi's callback, not a reader thread
        frame = 0.05
        p0 = time.perf_counter()
        assert src.poll(0.0) == []
        for k in range(3):   # one message a frame, at a fifth of it
            while time.perf_counter() < p0 + (k + 0.2) * frame:
                time.sleep(0.001)
            sent = time.perf_counter() - p0
            out.send(mido.Message("control_change", control=31, value=k + 1, channel=6))
            while time.perf_counter() < p0 + (k + 1) * frame:
                time.sleep(0.001)
            got = src.poll(time.perf_counter() - p0)
            assert [m.value for _, m in got] == [k + 1]
            # JACK hands MIDI over once a period (64 frames at 48 kHz: 1.3 ms)
            assert sent <= got[0][0] <= sent + 0.4 * frame, (k, got[0][0], sent)
    finally:
        src.close()
        out.close()
