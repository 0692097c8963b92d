"""A stdlib web server that pushes live DanceDJ frames to browsers (seed section 5.5).

The performer's screen of the seed (figs. 5.2, 5.6) is a web page here: any browser on the
machine (or, with ``host="0.0.0.0"``, on the projector laptop) opens the URL and draws the
three characters, the deck information, the E_trans timelines and the beat bars from the
frames this server pushes.

Transport: Server-Sent Events (``GET /events``, ``text/event-stream``). The data only flows
from the loop to the page, which is what SSE is; it needs no handshake or framing code on
top of :mod:`http.server`, the browser's ``EventSource`` reconnects by itself when the loop
restarts, and the stream reads in ``curl``. Its one limit: a browser opens at most six
connections to one host, so at most six tabs of one browser on one URL (performer screen
and projector view are two). WebSocket would lift that and carry binary frames; a 100-joint
frame is 4-6 kB of JSON, which SSE on a loopback or LAN carries at 60 Hz with room to spare.

Flow control: :meth:`ViewServer.publish` only stores the latest frame (a few microseconds,
arrays copied) and wakes the client threads. Each browser has its own thread that sends
the newest frame when the previous send has finished, so a slow browser skips frames (and
they are counted as dropped for it) and never delays the loop or the other browsers. A
send that makes no progress for ``write_timeout`` seconds closes that browser's stream.
Frames are JSON-encoded once, by the first client thread that needs them (no browser, no
encoding). The skeleton (joint names, parents) and each deck's timeline go out only when
they change; per frame only numbers are sent: positions as integer millimetres.
"""
from __future__ import annotations

import io
import ipaddress
import json
import socket
import threading
import time
from collections import deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["ViewServer", "FRAME_KEYS", "DECK_KEYS", "STATIC_DIR", "check_frame", "encode_frame"]

#: the page and its scripts
STATIC_DIR = Path(__file__).with_name("static")
#: keys every frame dict must have (the live mixer's output, docs/live_view.md)
FRAME_KEYS = ("t", "joints", "parents", "mix", "decks", "crossfader", "master")
#: per-deck keys the page shows; missing ones are sent as null
DECK_KEYS = ("clip", "title", "duration_s", "bpm", "beat", "n_beats", "playing", "synced", "speed", "weight")
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".png": "image/png", ".svg": "image/svg+xml",
          ".txt": "text/plain; charset=utf-8", ".ico": "image/x-icon"}


def check_frame(frame) -> None:
    """Raise :class:`InputError` naming the frame time and what is missing or mis-shaped.

    Cheap (key and shape checks only, no copies), so it runs on every published frame.
    """
    if not isinstance(frame, dict):
        raise InputError(f"view: a frame must be a dict, got {type(frame).__name__}")
    missing = [k for k in FRAME_KEYS if k not in frame]
    if missing:
        raise InputError(f"view: frame at t={frame.get('t')} lacks {', '.join(missing)}")
    n = len(frame["joints"])
    if len(frame["parents"]) != n:
        raise InputError(f"view: frame at t={frame['t']}: {n} joints but {len(frame['parents'])} parents")
    for name, pos in [("mix", frame["mix"])] + [(f"decks.{d}.positions", (v or {}).get("positions"))
                                                 for d, v in frame["decks"].items()]:
        if pos is None and name != "mix":
            continue
        shape = np.shape(pos)
        if shape != (n, 3):
            raise InputError(f"view: frame at t={frame['t']}: {name} has shape {shape}, expected ({n}, 3)")


def _snapshot(frame: dict) -> dict:
    """Copy what the loop may reuse: position arrays (small) and the top-level dicts."""
    out = dict(frame)
    out["mix"] = np.array(frame["mix"], dtype=float)
    out["decks"] = {k: (None if v is None else {**v, "positions": None if v.get("positions") is None
                                                  else np.array(v["positions"], dtype=float)})
                    for k, v in frame["decks"].items()}
    return out


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def _dumps(obj) -> str:
    return json.dumps(obj, separators=(",", ":"), default=_json_default, allow_nan=False)


def _mm(a) -> list[int]:
    """(J, 3) metres -> flat [x0, y0, z0, x1, ...] integer millimetres (1 mm is far below a pixel)."""
    return np.rint(np.asarray(a, dtype=float).reshape(-1) * 1000.0).astype(np.int64).tolist()


def _num(x, nd: int = 3):
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if np.isfinite(x) else None


def encode_frame(frame: dict, seq: int) -> str:
    """The per-frame message: numbers only (no joint names, no timelines).

    Returns
    -------
    json : str
        ``{"seq", "t", "fps", "x" (crossfader), "master": {"bpm", "beat"}, "mix": [3J ints, mm],
        "decks": {"A": {"pos": [3J ints] or null, clip, title, duration_s, bpm, beat, n_beats,
        playing, synced, speed, weight}, "B": ...}, "best": {"A", "B"}, "actions", "errors"}``.
    """
    decks = {}
    for name, d in frame["decks"].items():
        d = d or {}
        pos = d.get("positions")
        decks[name] = {"pos": None if pos is None else _mm(pos),
                       "clip": d.get("clip"), "title": d.get("title"),
                       "duration_s": _num(d.get("duration_s"), 2), "bpm": _num(d.get("bpm"), 2),
                       "beat": _num(d.get("beat")), "n_beats": d.get("n_beats"),
                       "playing": bool(d.get("playing")), "synced": bool(d.get("synced")),
                       "speed": _num(d.get("speed")), "weight": _num(d.get("weight"))}
    master = frame.get("master") or {}
    return _dumps({"seq": seq, "t": _num(frame["t"], 4), "fps": _num(frame.get("fps"), 2),
                   "x": _num(frame.get("crossfader")),
                   "master": {"bpm": _num(master.get("bpm"), 2), "beat": _num(master.get("beat"))},
                   "mix": _mm(frame["mix"]), "decks": decks, "best": frame.get("best_cue") or {},
                   "actions": list(frame.get("actions") or []), "errors": [str(e) for e in frame.get("errors") or []]})


class _HTTPServer(ThreadingHTTPServer):
    # non-daemon handler threads, joined by server_close(): close() leaves no thread behind
    daemon_threads = False
    block_on_close = True
    request_queue_size = 64  # listen backlog: a burst of connections is accepted, not retried in 1 s
    view = None  # the ViewServer

    def process_request(self, request, client_address):
        # one thread per connection, so a bound on connections is a bound on threads
        if not self.view._track(request):
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def shutdown_request(self, request):
        self.view._untrack(request)
        super().shutdown_request(request)


#: the longest request head (request line and headers) read, in bytes
MAX_HEAD = 16384


class _Handler(BaseHTTPRequestHandler):
    server_version = "kagura-view/1"
    timeout = 2.0  # bounds every send: a stuck peer never hangs a thread

    def log_message(self, *args):  # one line per request would flood a performance's terminal
        pass

    def handle(self):
        """One request: its head must arrive whole within ``request_timeout`` (a client that
        sends a header a byte a second is cut off, not waited for), then the usual parsing."""
        head = self._read_head(self.server.view.request_timeout)
        if head is None:
            self.close_connection = True
            return
        self.rfile = io.BytesIO(head)
        self.handle_one_request()

    def _read_head(self, limit: float) -> bytes | None:
        sock, buf = self.connection, b""
        deadline = time.monotonic() + limit
        while b"\r\n\r\n" not in buf and b"\n\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0 or len(buf) > MAX_HEAD:
                why = (408, "Request Timeout") if left <= 0 else (431, "Request Header Fields Too Large")
                try:
                    sock.settimeout(0.2)
                    sock.sendall(f"HTTP/1.0 {why[0]} {why[1]}\r\nContent-Length: 0\r\n\r\n".encode())
                except OSError:
                    pass
                return None
            try:
                sock.settimeout(left)
                data = sock.recv(4096)
            except OSError:  # timed out, reset, or shut down by close()
                return None
            if not data:
                return None
            buf += data
        sock.settimeout(self.timeout)
        return buf

    def do_GET(self):
        view = self.server.view
        why = view._refuse_host(self.headers.get("Host"))
        if why:
            # DNS rebinding: a page from evil.example whose name now points here sends its own
            # name as Host; only the names this server is reached by are answered
            return self._send(421, "text/plain; charset=utf-8", f"{why}\n".encode())
        path = urlsplit(self.path).path
        if path == "/events":
            view._stream(self)
            return
        if path == "/state.json":
            body = view.state_json().encode()
            return self._send(200, "application/json", body)
        name = "index.html" if path in ("/", "/index.html") else path[len("/static/"):] if path.startswith("/static/") else None
        body = view._files.get(name) if name else None
        if body is None:
            return self._send(404, "text/plain; charset=utf-8", f"not found: {path}\n".encode())
        self._send(200, _TYPES.get(Path(name).suffix, "application/octet-stream"), body)

    def _send(self, code, ctype, body):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.server.view._cors_headers(self)
        self.end_headers()
        self.wfile.write(body)


def _shut(sock) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


class _Client:
    __slots__ = ("addr", "since", "sent", "dropped", "sock")

    def __init__(self, addr, sock):
        self.addr, self.sock, self.since, self.sent, self.dropped = addr, sock, time.time(), 0, 0


class ViewServer:
    """Serve the DanceDJ page and push frames to any number of browsers.

    Parameters
    ----------
    host : str
        Interface to bind: 127.0.0.1 (this machine only) by default; "0.0.0.0" lets a
        projector laptop on the LAN connect.
    port : int
        TCP port; 0 picks a free one (see :attr:`url` after :meth:`start`).
    write_timeout : float
        Seconds a send to one browser may make no progress before its stream is closed.
    keepalive : float
        Seconds between comment lines while no frame comes (detects vanished browsers).
    cors_origin : str or None
        An origin (``"http://host:port"``) whose pages may read the stream and the state
        across origins: it is sent as ``Access-Control-Allow-Origin``. None (the default)
        sends no CORS header, so only the server's own page reads them.
    allowed_hosts : iterable of str
        Host names, besides IP addresses, ``localhost`` and the bound host, that requests may
        name in their ``Host:`` header (a LAN name of the projector laptop's peer). Any other
        name is answered 421: that is what a DNS-rebinding page would send.

    Examples
    --------
    >>> with ViewServer(port=0) as view:          # doctest: +SKIP
    ...     print(view.url)                       # http://127.0.0.1:40123/
    ...     for frame in frames:
    ...         view.publish(frame)
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, write_timeout: float = 2.0,
                 keepalive: float = 1.0, cors_origin: str | None = None, allowed_hosts=(),
                 request_timeout: float = 2.0, max_connections: int = 32):
        if not 0 <= int(port) <= 65535:
            raise InputError(f"view: port must be in 0..65535, got {port}")
        self.host, self.port = str(host), int(port)
        self.request_timeout, self.max_connections = float(request_timeout), int(max_connections)
        self._conns: set = set()      # every open connection, shut down by close()
        self._conn_lock = threading.Lock()
        self.refused = 0
        self.cors_origin = cors_origin
        self.allowed_hosts = {"localhost", self.host.lower(), *(h.lower() for h in allowed_hosts)}
        self.write_timeout, self.keepalive = float(write_timeout), float(keepalive)
        self._files = {p.name: p.read_bytes() for p in STATIC_DIR.iterdir() if p.is_file()}
        self._cond = threading.Condition()
        self._enc_lock = threading.Lock()
        self._stop = False
        self._seq = 0
        self._frame = None
        self._skel = (0, None, None, "")  # version, joints, parents, json
        self._tl = {}  # deck -> (version, costs list or None, clip)
        self._tl_memo = {}  # (deck, version) -> json
        self._memo = (0, "")
        # (seq, json) of recent frames that carried actions or errors: a browser that skips
        # such a frame still gets its log, so no rejected action goes unflashed
        self._log = deque(maxlen=256)
        self._clients: dict[int, _Client] = {}
        self._closed_clients = {"count": 0, "sent": 0, "dropped": 0}
        self._httpd = None
        self._thread = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> str:
        """Bind and serve in a background thread; returns the URL."""
        if self._httpd is not None:
            return self.url
        try:
            httpd = _HTTPServer((self.host, self.port), _Handler)
        except OSError as e:
            hint = " (port 0 picks a free one)" if self.port else ""
            raise InputError(f"view: cannot serve on {self.host}:{self.port}: {e.strerror or e}{hint}") from None
        httpd.view = self
        self._httpd = httpd
        self.port = httpd.server_address[1]
        self._thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.1},
                                        name=f"kagura-view:{self.port}", daemon=True)
        self._thread.start()
        return self.url

    @property
    def url(self) -> str:
        """The performer's page."""
        host = "127.0.0.1" if self.host in ("", "0.0.0.0") else self.host
        return f"http://{host}:{self.port}/"

    @property
    def audience_url(self) -> str:
        """The projector's page: only the mixed character, full screen."""
        return self.url + "?audience=1"

    def close(self) -> None:
        """Stop serving; ends every browser's stream and every request in progress, and joins
        all threads. Waits on no client: each connection is shut down, which ends a send or a
        read in progress at once."""
        if self._httpd is None:
            return
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        with self._conn_lock:
            conns = list(self._conns)
        for c in conns:
            _shut(c)
        self._httpd.shutdown()
        self._httpd.server_close()  # joins the handler threads
        self._thread.join()
        self._httpd = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ requests
    def _track(self, sock) -> bool:
        """Count a new connection in; False (refused) beyond ``max_connections``."""
        with self._conn_lock:
            if len(self._conns) >= self.max_connections:
                self.refused += 1
                return False
            self._conns.add(sock)
        if self._stop:  # accepted while close() ran: it may have missed this one
            _shut(sock)
        return True

    def _untrack(self, sock) -> None:
        with self._conn_lock:
            self._conns.discard(sock)

    def _refuse_host(self, header: str | None) -> str | None:
        """Why a request's ``Host:`` header is refused (None when it names this server: an
        IP address, ``localhost``, the bound host or an allowed name, with our port if any)."""
        if not header:
            return "missing Host header"
        try:
            parts = urlsplit(f"//{header.strip()}")
            name, port = (parts.hostname or "").lower(), parts.port
        except ValueError:
            return f"bad Host header {header!r}"
        if port is not None and port != self.port:
            return f"Host {header!r} names another port (this server: {self.port})"
        try:
            ipaddress.ip_address(name)
            return None
        except ValueError:
            pass
        if name in self.allowed_hosts:
            return None
        return f"Host {header!r} is not a name of this server (use http://127.0.0.1:{self.port}/)"

    def _cors_headers(self, h) -> None:
        if self.cors_origin:
            h.send_header("Access-Control-Allow-Origin", self.cors_origin)
            h.send_header("Vary", "Origin")

    # ------------------------------------------------------------------ the loop's side
    def publish(self, frame: dict) -> int:
        """Hand one frame to every browser; returns at once (the sending is elsewhere).

        Parameters
        ----------
        frame : dict
            The live mixer's frame (keys in :data:`FRAME_KEYS`; see docs/live_view.md).

        Returns
        -------
        seq : int
            The frame's sequence number (1, 2, ...).

        Raises
        ------
        InputError
            A frame without the required keys or with mis-shaped positions.
        """
        check_frame(frame)
        snap = _snapshot(frame)
        with self._cond:
            joints, parents = frame["joints"], frame["parents"]
            v, j0, p0, _ = self._skel
            if not (joints is j0 or joints == j0) or not (parents is p0 or list(parents) == p0):
                self._skel = (v + 1, list(joints), [int(p) for p in parents],
                              _dumps({"joints": list(joints), "parents": [int(p) for p in parents]}))
            for name, d in snap["decks"].items():
                tl = None if d is None else d.get("timeline")
                old = self._tl.get(name)
                if old is None or not (tl is old[1] or tl == old[1]):
                    # encoded lazily by the first browser thread that sends it (see _timeline_json)
                    self._tl[name] = ((old[0] if old else 0) + 1, tl if tl is None else list(tl),
                                      d.get("clip") if d else None)
            self._seq += 1
            self._frame = snap
            if frame.get("actions") or frame.get("errors"):
                self._log.append((self._seq, _dumps({"seq": self._seq, "t": _num(frame["t"], 4),
                                                     "actions": list(frame.get("actions") or []),
                                                     "errors": [str(e) for e in frame.get("errors") or []]})))
            self._cond.notify_all()
            return self._seq

    def stats(self) -> dict:
        """Counts so far: ``published``, ``clients`` (connected now), and per connected browser
        ``sent`` and ``dropped`` frames; ``closed`` sums the browsers that went away."""
        with self._cond:
            return {"published": self._seq, "clients": len(self._clients), "refused": self.refused,
                    "connections": len(self._conns),
                    "per_client": [{"addr": f"{c.addr[0]}:{c.addr[1]}", "sent": c.sent, "dropped": c.dropped,
                                    "seconds": round(time.time() - c.since, 2)} for c in self._clients.values()],
                    "dropped": self._closed_clients["dropped"] + sum(c.dropped for c in self._clients.values()),
                    "closed": dict(self._closed_clients)}

    @property
    def clients(self) -> int:
        """Browsers connected now."""
        return len(self._clients)

    def state_json(self) -> str:
        """The latest frame (as sent) with the skeleton and timelines: ``GET /state.json``."""
        with self._cond:
            seq, frame, skel, tl = self._seq, self._frame, self._skel[3], dict(self._tl)
        tl = {k: self._timeline_json(k, *v) for k, v in tl.items()}
        body = self._encoded(seq, frame) if frame is not None else "null"
        return '{"frame":%s,"skeleton":%s,"timelines":{%s},"stats":%s}' % (
            body, skel or "null", ",".join(f'"{k}":{v}' for k, v in tl.items()), _dumps(self.stats()))

    # ------------------------------------------------------------------ the browsers' side
    def _encoded(self, seq, frame) -> str:
        with self._enc_lock:
            if self._memo[0] != seq:
                self._memo = (seq, encode_frame(frame, seq))
            return self._memo[1]

    def _timeline_json(self, deck, version, costs, clip) -> str:
        with self._enc_lock:
            key = (deck, version)
            if key not in self._tl_memo:
                # rounded to 1/1000: the colour scale has far fewer steps
                vals = None if costs is None else [None if x is None else round(float(x), 3) for x in costs]
                if len(self._tl_memo) > 16:
                    self._tl_memo.clear()
                self._tl_memo[key] = _dumps({"deck": deck, "clip": clip, "costs": vals})
            return self._tl_memo[key]

    def _stream(self, h: _Handler) -> None:
        """Serve one ``/events`` stream until the browser leaves or the server closes."""
        h.connection.settimeout(self.write_timeout)
        h.send_response(200)
        h.send_header("Content-Type", "text/event-stream")
        h.send_header("Cache-Control", "no-store")
        h.send_header("X-Accel-Buffering", "no")
        self._cors_headers(h)
        h.end_headers()
        client = _Client(h.client_address, h.connection)
        with self._cond:
            if self._stop:
                return
            self._clients[id(client)] = client
        last, skel_v, tl_v = None, 0, {}
        try:
            h.wfile.write(b"retry: 1000\n\n")
            while True:
                with self._cond:
                    self._cond.wait_for(lambda: self._stop or self._seq != (last or 0), timeout=self.keepalive)
                    if self._stop:
                        break
                    seq, frame = self._seq, self._frame
                    skel, tls = self._skel, dict(self._tl)
                    logs = [js for s, js in self._log if last is not None and last < s < seq] \
                        if last is not None and seq - last > 1 and self._log else []
                if frame is None or seq == last:
                    h.wfile.write(b": keepalive\n\n")
                    continue
                parts = []
                if skel[0] != skel_v:
                    parts.append(f"event: skeleton\ndata: {skel[3]}\n\n")
                    skel_v = skel[0]
                for name, (v, costs, clip) in tls.items():
                    if tl_v.get(name) != v:
                        parts.append(f"event: timeline\ndata: {self._timeline_json(name, v, costs, clip)}\n\n")
                        tl_v[name] = v
                parts.extend(f"event: log\ndata: {js}\n\n" for js in logs)
                parts.append(f"event: frame\ndata: {self._encoded(seq, frame)}\n\n")
                h.wfile.write("".join(parts).encode())
                # frames published while this browser was still receiving the last one
                if last is not None and seq - last > 1:
                    client.dropped += seq - last - 1
                client.sent += 1
                last = seq
        except OSError:  # the browser went away, or a send timed out
            pass
        finally:
            with self._cond:
                self._clients.pop(id(client), None)
                cc = self._closed_clients
                cc["count"] += 1
                cc["sent"] += client.sent
                cc["dropped"] += client.dropped
            h.close_connection = True
