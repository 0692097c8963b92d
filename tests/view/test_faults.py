"""The view server under abuse: a client that sends its header a byte at a time (during a
request, and at the end of a show), idle connections beyond the limit, garbage requests."""
import socket
import textwrap
import threading
import time
import urllib.request

import pytest

from kagura.nodes.view.server import ViewServer

pytestmark = pytest.mark.timeout(60)


class SlowHeader(threading.Thread):
    """Sends ``GET / HTTP/1.1`` and its headers one byte every `gap` seconds, forever."""

    def __init__(self, port, gap=0.3):
        super().__init__(daemon=True)
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        self.gap, self.reply, self.closed_after = gap, b"", None
        self.start()

    def run(self):
        t0 = time.monotonic()
        msg = b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 10000
        try:
            for b in msg:
                self.sock.sendall(bytes([b]))
                time.sleep(self.gap)
        except OSError:
            pass
        try:
            self.sock.settimeout(5)
            while chunk := self.sock.recv(4096):
                self.reply += chunk
        except OSError:
            pass
        self.closed_after = time.monotonic() - t0


def test_a_slow_header_is_cut_off_at_the_request_deadline_and_others_are_served():
    with ViewServer(port=0, request_timeout=1.0) as view:
        slow = SlowHeader(view.port)
        t0 = time.monotonic()
        body = urllib.request.urlopen(view.url, timeout=5).read()
        assert b"<html" in body.lower() and time.monotonic() - t0 < 0.9  # served while the slow one trickles
        slow.join(5)
        # a 408, unless the client's next byte met the closed socket first (a reset drops the reply)
        assert slow.reply.startswith(b"HTTP/1.0 408") or slow.reply == b""
        assert 0.9 < slow.closed_after < 2.5, slow.closed_after


def test_close_waits_on_no_client():
    before = set(threading.enumerate())
    view = ViewServer(port=0, request_timeout=30.0)
    view.start()
    slow = [SlowHeader(view.port, gap=1.0) for _ in range(3)]
    idle = [socket.create_connection(("127.0.0.1", view.port)) for _ in range(3)]
    time.sleep(0.3)
    t0 = time.perf_counter()
    view.close()
    took = time.perf_counter() - t0
    print(f"\nclose() with 3 slow-header and 3 idle clients: {took * 1000:.0f} ms")
    assert took < 0.5
    for s in idle:
        s.close()
    time.sleep(0.05)
    assert set(threading.enumerate()) - before - set(slow) == set()


def test_connections_beyond_the_limit_are_refused_and_freed_by_the_deadline():
    with ViewServer(port=0, request_timeout=1.0, max_connections=8) as view:
        idle = [socket.create_connection(("127.0.0.1", view.port)) for _ in range(8)]
        end = time.monotonic() + 5
        while view.stats()["connections"] < 8 and time.monotonic() < end:
            time.sleep(0.01)
        extra = socket.create_connection(("127.0.0.1", view.port), timeout=2)
        assert extra.recv(100) == b""  # closed at once: no thread for it
        assert view.refused == 1
        time.sleep(1.3)  # the idle ones reached their request deadline
        assert b"<html" in urllib.request.urlopen(view.url, timeout=5).read().lower()
        for s in idle + [extra]:
            s.close()


def test_garbage_requests_get_errors_not_hangs():
    with ViewServer(port=0, request_timeout=1.0) as view:
        for junk in (b"\x00\xff" * 100 + b"\r\n\r\n", b"GET /" + b"a" * 20000, b"\r\n\r\n"):
            s = socket.create_connection(("127.0.0.1", view.port), timeout=5)
            t0 = time.monotonic()
            s.sendall(junk)
            reply = s.recv(4096)
            # a status line, an HTTP/0.9 error page (no status line) for a request line that
            # names no version, or a closed connection
            assert reply.startswith((b"HTTP/1.", b"<!DOCTYPE HTML>")) or reply == b"", reply
            assert time.monotonic() - t0 < 2.0
            s.close()
        assert b"<html" in urllib.request.urlopen(view.url, timeout=5).read().lower()


def test_a_slow_header_client_at_the_end_of_a_show_does_not_hold_it(tmp_path, cache_dir):
    from kagura.runner.cache import Cache
    from kagura.runner.live import run_live, write_live_report
    from kagura.runner.spec import load_graph
    from tests.live.probe import free_port

    from . import livenodes  # noqa: F401  (registers test_view.demo_frames)

    port = free_port()
    p = tmp_path / "view.yaml"
    p.write_text(textwrap.dedent(f"""
        kagura: 1
        nodes:
          mix:  {{type: test_view.demo_frames}}
          view: {{type: view.dance, inputs: {{frame: mix.frame}}, params: {{port: {port}}}}}
    """).lstrip())
    slow = []

    def attacker():
        for _ in range(500):
            try:
                slow.append(SlowHeader(port, gap=1.0))
                return
            except OSError:
                time.sleep(0.01)

    th = threading.Thread(target=attacker)
    th.start()
    t0 = time.perf_counter()
    r = run_live(load_graph(p, {}, out_dir=tmp_path / "out"), Cache(cache_dir), duration=1.5, realtime=True)
    took = time.perf_counter() - t0
    th.join()
    assert r.ok, r.error
    assert slow and slow[0].is_alive()  # still trickling its header when the show ended
    report = write_live_report(r, tmp_path / "out")
    closing = took - r.seconds
    print(f"\nshow of 1.5 s with a slow-header client: run_live returned after {took:.2f} s "
          f"(loop {r.seconds:.2f} s; start-up and closing {closing:.2f} s)")
    assert report.is_file() and r.stop_reason == "90 frames"
    assert r.seconds < 1.5 + 0.5 and closing < 4.0


@pytest.mark.parametrize("host, origin, status", [
    ("127.0.0.1:{port}", None, 101),                         # a tool without an Origin
    ("127.0.0.1:{port}", "http://127.0.0.1:{port}", 101),    # the server's own page
    ("localhost:{port}", "http://localhost:{port}", 101),
    ("evil.example:{port}", "http://evil.example:{port}", 421),   # DNS rebinding: the Host says so
    ("127.0.0.1:{port}", "http://evil.example", 403),        # another site's page opening the socket
    ("127.0.0.1:{port}", "null", 403),
])
def test_the_websocket_answers_only_this_servers_names_and_pages(host, origin, status):
    from .client import raw_upgrade

    with ViewServer(port=0) as view:
        req = raw_upgrade(view.port).decode().replace(f"Host: 127.0.0.1:{view.port}", f"Host: {host.format(port=view.port)}")
        if origin:
            req = req.replace("\r\n\r\n", f"\r\nOrigin: {origin.format(port=view.port)}\r\n\r\n")
        s = socket.create_connection(("127.0.0.1", view.port), timeout=5)
        s.sendall(req.encode())
        reply = s.recv(4096)
        s.close()
        assert reply.startswith(f"HTTP/1.1 {status} ".encode()), reply[:80]


def test_a_page_message_over_the_bound_closes_that_page_only():
    from websockets.exceptions import ConnectionClosed

    from kagura.nodes.view.mic import MicInput, encode_block
    from kagura.nodes.view.server import MAX_MESSAGE

    from .client import Page

    with ViewServer(port=0) as view:
        view.mic = MicInput(24000)
        big, good = Page(view.port), Page(view.port)
        big.read_until(lambda ev: ev and ev[0][0] == "hello")
        assert big.events[0][1]["mic_sr"] == 24000 and big.events[0][1]["max_message"] == MAX_MESSAGE
        big.send('{"mic": "on", "sr": 24000}')
        big.send(encode_block(0, 0.0, [0.1] * 256))
        big.send(b"\0" * (MAX_MESSAGE + 1))
        with pytest.raises(ConnectionClosed) as e:
            for _ in range(50):
                big.ws.recv(timeout=2)
        assert e.value.rcvd.code == 1009            # message too big
        end = time.monotonic() + 5
        while view.clients > 1 and time.monotonic() < end:
            time.sleep(0.01)
        st = view.stats()
        # the page that sent it is gone and its microphone with it; the block before it arrived
        assert st["clients"] == 1 and st["mic"]["blocks"] == 1 and not st["mic"]["on"]
        good.send("not json")                        # junk from a page: counted, not fatal
        time.sleep(0.1)
        assert view.stats()["mic"]["bad"] == 1 and view.clients == 1
        good.close()
