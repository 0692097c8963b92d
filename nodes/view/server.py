"""The view server: the DanceDJ pages over HTTP, live frames down and the microphone up over WebSocket.

The performer's screen of the seed (figs. 5.2, 5.6) is a web page here: any browser on the
machine (or, with ``host="0.0.0.0"``, on the projector laptop) opens the URL and draws the
three characters, the face, the deck information, the E_trans timelines and the beat bars
from the frames this server pushes; the performer's page also sends the singer's microphone
back up the same connection (:mod:`kagura.nodes.view.mic`).

Transport: the ``websockets`` package's asyncio server, on one event-loop thread. Plain HTTP
(``/``, ``/static/...``, ``/state.json``) is answered from its ``process_request`` hook;
``GET /ws`` becomes the WebSocket. The package brings what a show under abuse needs: the
request head and the handshake are bounded by one deadline (``open_timeout``: a header sent
a byte a second is cut off), request lines and headers by size, every incoming message by
``max_size``, pings find vanished browsers, and no connection costs a thread. Around it this
module adds the Host check (DNS rebinding), a bound on open connections (a newcomer beyond
it is closed at once; idle ones reach the deadline and make room, so the performer always
gets in), and flow control.

Flow control: :meth:`ViewServer.publish` only stores the latest frame (a few microseconds,
arrays copied) and wakes the event loop. Each browser has its own sender coroutine that
sends the newest frame when the previous send has drained, so a slow browser skips frames
(counted as dropped for it) and never delays the loop or the other browsers; a send that
makes no progress for ``write_timeout`` seconds aborts that browser's connection. Frames are
JSON-encoded once, by the first sender that needs them. The skeleton, the face's channel
names and rig, and each deck's timeline go out only when they change; per frame only
numbers are sent: positions as integer millimetres. One message per frame, a JSON object
whose keys say what it carries (``skeleton``, ``timelines``, ``log``, ``face_meta``, ``frame``,
``face``: the newest face, sent when it changes, between frames too).

:meth:`ViewServer.close` waits on no client: every transport is aborted (nothing is
flushed to a peer that does not read), then the loop thread is joined.
"""
from __future__ import annotations

import asyncio
import ipaddress
import json
import threading
import time
from collections import deque
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["ViewServer", "FRAME_KEYS", "DECK_KEYS", "STATIC_DIR", "check_frame", "encode_frame", "glb_joint_names",
           "shared_server", "release_server"]

#: the page and its scripts
STATIC_DIR = Path(__file__).with_name("static")
#: keys every frame dict must have (the live mixer's output, docs/live_view.md)
FRAME_KEYS = ("t", "joints", "parents", "mix", "decks", "crossfader", "master")
#: per-deck keys the page shows; missing ones are sent as null
DECK_KEYS = ("clip", "title", "duration_s", "bpm", "beat", "n_beats", "playing", "synced", "speed", "weight")
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".mjs": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8", ".png": "image/png",
          ".svg": "image/svg+xml", ".txt": "text/plain; charset=utf-8", ".ico": "image/x-icon",
          ".json": "application/json", ".glb": "model/gltf-binary", ".wasm": "application/wasm"}
#: the longest request line or header line, and the most headers (websockets' own bounds)
MAX_LINE, MAX_HEADERS = 8192, 128
#: the largest message a page may send (a microphone block is 2-4 KiB)
MAX_MESSAGE = 65536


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


def glb_joint_names(path) -> list[str]:
    """The joint names of a binary glTF's first skin, read from its JSON chunk (glTF 2.0
    specification, section 4.4 "Binary glTF Layout": a 12-byte header, then the JSON chunk).

    Raises
    ------
    InputError
        Not a readable .glb, or no skin, naming the file.
    """
    import struct

    p = Path(path)
    try:
        with open(p, "rb") as f:
            head = f.read(20)
            magic, _, _, length, kind = struct.unpack("<4sIIII", head) if len(head) == 20 else (b"", 0, 0, 0, 0)
            if magic != b"glTF" or kind != 0x4E4F534A:
                raise InputError(f"{p}: not a binary glTF (.glb) file: the character must be one")
            doc = json.loads(f.read(length))
    except OSError as e:
        raise InputError(f"{p}: cannot read the character: {e.strerror or e}") from None
    except ValueError as e:
        raise InputError(f"{p}: the glTF JSON chunk does not parse: {e}") from None
    skins, nodes = doc.get("skins") or [], doc.get("nodes") or []
    if not skins:
        raise InputError(f"{p}: the glTF has no skin: the 3D stage draws a skinned character")
    return [str(nodes[j].get("name", f"node_{j}")) for j in skins[0]["joints"]]


def _roles(joint_names) -> dict | None:
    """{"name", "joints": {role: joint name}} of the skeleton profile that fits, or None."""
    from kagura.nodes.motion.retarget import detect_profile

    prof = detect_profile(joint_names)
    return None if prof is None else {"name": prof["name"], "joints": prof["joints"]}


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
    """The per-frame message: numbers only (no joint names, no timelines, no face channel names).

    Returns
    -------
    json : str
        ``{"seq", "t", "fps", "x" (crossfader), "master": {"bpm", "beat"}, "mix": [3J ints, mm],
        "decks": {"A": {"pos": [3J ints] or null, clip, title, duration_s, bpm, beat, n_beats,
        playing, synced, speed, weight}, "B": ...}, "best": {"A", "B"}, "actions", "errors"}``.
        The face is not in it: it travels in the message's own ``face`` key (:meth:`ViewServer.publish_face`).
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


class _Client:
    __slots__ = ("addr", "since", "sent", "dropped", "ws", "mic")

    def __init__(self, addr, ws):
        self.addr, self.ws, self.since, self.sent, self.dropped, self.mic = addr, ws, time.time(), 0, 0, False


# --------------------------------------------------------------------------- shared servers
_SHARED: dict = {}
_SHARED_LOCK = threading.Lock()


def shared_server(host: str, port: int, **options) -> "ViewServer":
    """The started server on (host, port) that the live nodes of one show share, made by the
    first caller (the page node, the microphone node); :func:`release_server` once per call.

    Port 0 is a key like any other: the nodes of one graph asking for port 0 share the one
    server that picked a free port.
    """
    key = (str(host), int(port))
    with _SHARED_LOCK:
        entry = _SHARED.get(key)
        if entry is None:
            server = ViewServer(host, port, **options)
            server.start()
            entry = _SHARED[key] = [server, 0]
        entry[1] += 1
        return entry[0]


def release_server(server: "ViewServer") -> bool:
    """Give back one :func:`shared_server` reference; the last one closes it (returns True)."""
    with _SHARED_LOCK:
        for key, entry in list(_SHARED.items()):
            if entry[0] is server:
                entry[1] -= 1
                if entry[1] > 0:
                    return False
                del _SHARED[key]
                break
    server.close()
    return True


class ViewServer:
    """Serve the DanceDJ pages, push frames to any number of browsers, take the microphone.

    Parameters
    ----------
    host : str
        Interface to bind: 127.0.0.1 (this machine only) by default; "0.0.0.0" lets a
        projector laptop on the LAN connect.
    port : int
        TCP port; 0 picks a free one (see :attr:`url` after :meth:`start`).
    write_timeout : float
        Seconds a send to one browser may make no progress before its connection is aborted.
    keepalive : float
        Seconds between WebSocket pings; a browser that answers none for 20 s is closed (a
        vanished browser while no frames flow; while they flow, `write_timeout` finds it first).
        Not shorter: a page busy elsewhere reads its socket late, and that is only skipped frames.
    cors_origin : str or None
        An origin (``"http://host:port"``) whose pages may read ``/state.json`` across
        origins (sent as ``Access-Control-Allow-Origin``), and whose pages may open the
        WebSocket. None (the default): only the server's own pages.
    allowed_hosts : iterable of str
        Host names, besides IP addresses, ``localhost`` and the bound host, that requests may
        name in their ``Host:`` header (a LAN name of the projector laptop's peer). Any other
        name is answered 421: that is what a DNS-rebinding page would send.
    request_timeout : float
        Seconds a request's head (and a WebSocket's handshake) may take to arrive whole.
    max_connections : int
        Open connections at most; one more is closed at once.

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
        self.refused = 0
        self.cors_origin = cors_origin
        self.allowed_hosts = {"localhost", self.host.lower(), *(h.lower() for h in allowed_hosts)}
        self.write_timeout, self.keepalive = float(write_timeout), float(keepalive)
        self._files = {p.relative_to(STATIC_DIR).as_posix(): p.read_bytes()
                       for p in sorted(STATIC_DIR.rglob("*")) if p.is_file()}
        self._lock = threading.Lock()     # the loop's side and the server's side
        self._enc_lock = threading.Lock()
        self._stop = False
        self._seq = 0
        self._frame = None
        self._skel = (0, None, None, "")  # version, joints, parents, json
        self._tl = {}  # deck -> (version, costs list or None, clip)
        self._tl_memo = {}  # (deck, version) -> json
        self._memo = (0, "")
        self._face_meta = (0, None, "null")  # version, (channels, rig id), json
        self._face = (0, None, None)         # version, frame index, json of the newest face
        self._character = None            # (path, glb bytes, {"url", "name", "profile"})
        # (seq, json) of recent frames that carried actions or errors: a browser that skips
        # such a frame still gets its log, so no rejected action goes unflashed
        self._log = deque(maxlen=256)
        self._clients: dict[int, _Client] = {}
        self._closed_clients = {"count": 0, "sent": 0, "dropped": 0}
        self._conns: set = set()          # every open connection (asyncio protocols)
        self.mic = None                   # a MicInput (kagura.nodes.view.mic), set by the microphone node
        self._loop = None
        self._thread = None
        self._wake_ev = None
        self._started = threading.Event()
        self._start_error = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> str:
        """Bind and serve on a background event-loop thread; returns the URL."""
        if self._thread is not None:
            return self.url
        self._thread = threading.Thread(target=self._run, name=f"kagura-view:{self.port}", daemon=True)
        self._thread.start()
        self._started.wait()
        if self._start_error is not None:
            self._thread.join()
            self._thread = None
            e = self._start_error
            hint = " (port 0 picks a free one)" if self.port else ""
            raise InputError(f"view: cannot serve on {self.host}:{self.port}: {e.strerror or e}{hint}") from None
        return self.url

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        from websockets.asyncio.server import ServerConnection, serve

        view = self

        class _Connection(ServerConnection):
            # counted from accept to close: the bound on connections is checked before any
            # byte of a request is read, so a newcomer beyond it costs nothing
            def connection_made(self, transport):
                super().connection_made(transport)
                if len(view._conns) >= view.max_connections or view._stop:
                    view.refused += not view._stop
                    transport.abort()
                    return
                view._conns.add(self)

            def connection_lost(self, exc):
                view._conns.discard(self)
                super().connection_lost(exc)

        self._loop = asyncio.get_running_loop()
        self._wake_ev = asyncio.Event()
        self._stop_ev = asyncio.Event()
        try:
            server = await serve(self._handler, self.host, self.port, process_request=self._process_request,
                                 open_timeout=self.request_timeout, ping_interval=self.keepalive,
                                 ping_timeout=max(20.0, 2 * self.keepalive), close_timeout=0.2,
                                 max_size=MAX_MESSAGE, max_queue=64, create_connection=_Connection,
                                 server_header="kagura-view/2", backlog=64,
                                 origins=None, compression=None)
        except OSError as e:
            self._start_error = e
            self._started.set()
            return
        self._server = server
        self.port = server.sockets[0].getsockname()[1]
        self._started.set()
        await self._stop_ev.wait()
        server.close(close_connections=False)
        for c in list(self._conns):
            c.transport.abort()  # nothing flushed, nothing waited on
        tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    @property
    def url(self) -> str:
        """The performer's page."""
        host = "127.0.0.1" if self.host in ("", "0.0.0.0") else self.host
        return f"http://{host}:{self.port}/"

    @property
    def ws_url(self) -> str:
        """The WebSocket the pages connect to."""
        return "ws" + self.url[4:] + "ws"

    @property
    def audience_url(self) -> str:
        """The projector's page: only the mixed character (and the face), full screen."""
        return self.url + "?audience=1"

    @property
    def bound_address(self) -> tuple:
        """(address, port) the listening socket is bound to."""
        return self._server.sockets[0].getsockname()[:2]

    def close(self) -> None:
        """Stop serving; ends every browser's connection and every request in progress, and
        joins the server's thread. Waits on no client: every transport is aborted."""
        if self._thread is None:
            return
        self._stop = True
        if self._loop is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(self._stop_ev.set)
            except RuntimeError:  # the loop has just ended
                pass
        self._thread.join()
        self._thread = None
        if self.mic is not None:
            self.mic.detach_all()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ requests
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

    def _refuse_origin(self, origin: str | None) -> str | None:
        """Why a WebSocket's ``Origin`` is refused: a page from another site (cross-site
        WebSocket hijacking) may not drive the show or send audio; tools without an Origin may."""
        if origin is None:
            return None
        try:
            parts = urlsplit(origin)
        except ValueError:
            return f"bad Origin {origin!r}"
        if self.cors_origin and origin == self.cors_origin:
            return None
        why = self._refuse_host(parts.netloc)
        return None if why is None else f"Origin {origin!r} is not this server's page"

    def _response(self, code: int, ctype: str, body: bytes):
        from websockets.datastructures import Headers
        from websockets.http11 import Response
        from http import HTTPStatus

        h = Headers()
        h["Content-Type"] = ctype
        h["Content-Length"] = str(len(body))
        h["Cache-Control"] = "no-store"
        h["Connection"] = "close"
        if self.cors_origin:
            h["Access-Control-Allow-Origin"] = self.cors_origin
            h["Vary"] = "Origin"
        return Response(code, HTTPStatus(code).phrase, h, body)

    def _process_request(self, connection, request):
        why = self._refuse_host(request.headers.get("Host"))
        if why:
            # DNS rebinding: a page from evil.example whose name now points here sends its own
            # name as Host; only the names this server is reached by are answered
            return self._response(421, "text/plain; charset=utf-8", f"{why}\n".encode())
        path = urlsplit(request.path).path
        if path == "/ws":
            why = self._refuse_origin(request.headers.get("Origin"))
            if why:
                return self._response(403, "text/plain; charset=utf-8", f"{why}\n".encode())
            return None  # the WebSocket handshake
        if path == "/state.json":
            return self._response(200, "application/json", self.state_json().encode())
        if path == "/character.glb" and self._character is not None:
            return self._response(200, _TYPES[".glb"], self._character[1])
        name = "index.html" if path in ("/", "/index.html") else path[len("/static/"):] if path.startswith("/static/") else None
        body = self._files.get(name) if name else None
        if body is None:
            return self._response(404, "text/plain; charset=utf-8", f"not found: {path}\n".encode())
        return self._response(200, _TYPES.get(Path(name).suffix, "application/octet-stream"), body)

    # ------------------------------------------------------------------ the loop's side
    def publish(self, frame: dict, face: dict | None = None) -> int:
        """Hand one frame to every browser; returns at once (the sending is elsewhere).

        Parameters
        ----------
        frame : dict
            The live mixer's frame (keys in :data:`FRAME_KEYS`; see docs/live_view.md).
        face : dict or None
            The face as :func:`kagura.nodes.view.face.face_message` encodes it (weights in the
            order of :meth:`set_face` channels), or None for no face: :meth:`publish_face`.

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
        if face is not None:
            self.publish_face(face)
        with self._lock:
            joints, parents = frame["joints"], frame["parents"]
            v, j0, p0, _ = self._skel
            if not (joints is j0 or joints == j0) or not (parents is p0 or list(parents) == p0):
                self._skel = (v + 1, list(joints), [int(p) for p in parents],
                              self._skel_json(list(joints), [int(p) for p in parents]))
            for name, d in snap["decks"].items():
                tl = None if d is None else d.get("timeline")
                old = self._tl.get(name)
                if old is None or not (tl is old[1] or tl == old[1]):
                    # encoded lazily by the first sender that needs it (see _timeline_json)
                    self._tl[name] = ((old[0] if old else 0) + 1, tl if tl is None else list(tl),
                                      d.get("clip") if d else None)
            self._seq += 1
            self._frame = snap
            if frame.get("actions") or frame.get("errors"):
                self._log.append((self._seq, _dumps({"seq": self._seq, "t": _num(frame["t"], 4),
                                                     "actions": list(frame.get("actions") or []),
                                                     "errors": [str(e) for e in frame.get("errors") or []]})))
            seq = self._seq
        if self._clients:
            self._wake()
        return seq

    def publish_face(self, face: dict) -> bool:
        """Hand the newest face (:func:`kagura.nodes.view.face.face_message`) to every browser at
        once, frame or no frame: a predictor that runs as the microphone's audio arrives
        publishes from the server's thread. A face older (lower ``i``) than the one published
        is ignored, so a tick's face never undoes a newer one; the same face again sends
        nothing. Returns whether it was taken."""
        js = _dumps(face)
        i = face.get("i")
        with self._lock:
            v, i0, js0 = self._face
            if js == js0 or (i is not None and i0 is not None and i < i0):
                return False
            self._face = (v + 1, i, js)
        if self._clients:
            self._wake()
        return True

    def _skel_json(self, joints, parents) -> str:
        # the roles (skeleton profiles) let the page pose a skinned character by bone directions
        from kagura.nodes.motion.retarget import BONES

        ch = self._character
        return _dumps({"joints": joints, "parents": parents, "profile": _roles(joints), "role_bones": BONES,
                       "character": None if ch is None else ch[2]})

    def set_character(self, path) -> None:
        """Serve the skinned glTF at `path` as ``/character.glb`` (read once, that file only) for
        the 3D stage, with its skeleton profile in the skeleton message; None: the mannequin.

        Raises
        ------
        InputError
            Not a .glb with a skin (see :func:`glb_joint_names`).
        """
        if path is None:
            character = None
        else:
            names = glb_joint_names(path)
            character = (str(path), Path(path).read_bytes(),
                         {"url": "/character.glb", "name": Path(path).name, "profile": _roles(names)})
        with self._lock:
            self._character = character
            v, joints, parents, _ = self._skel
            if joints is not None:
                self._skel = (v + 1, joints, parents, self._skel_json(joints, parents))
        if self._clients:
            self._wake()

    def set_face(self, channels, rig_json: str | None = None) -> None:
        """The face's channel names (weights, in the order frames send them) and, optionally, the
        rig's front projection (:func:`kagura.nodes.view.face.rig_message`); sent to each page
        once, and again when they change."""
        key = (tuple(channels), id(rig_json) if rig_json else None)
        with self._lock:
            v, old, _ = self._face_meta
            if old == key:
                return
            self._face_meta = (v + 1, key, '{"channels":%s,"rig":%s}' % (_dumps(list(channels)), rig_json or "null"))
        if self._clients:
            self._wake()

    def _wake(self):
        loop = self._loop
        if loop is None or self._stop:
            return
        try:
            loop.call_soon_threadsafe(self._wake_all)
        except RuntimeError:  # closed meanwhile
            pass

    def _wake_all(self):
        ev, self._wake_ev = self._wake_ev, asyncio.Event()
        ev.set()

    def stats(self) -> dict:
        """Counts so far: ``published``, ``clients`` (connected now), and per connected browser
        ``sent`` and ``dropped`` frames; ``closed`` sums the browsers that went away."""
        with self._lock:
            clients = list(self._clients.values())
            closed = dict(self._closed_clients)
        return {"published": self._seq, "clients": len(clients), "refused": self.refused,
                "connections": len(self._conns),
                "per_client": [{"addr": f"{c.addr[0]}:{c.addr[1]}", "sent": c.sent, "dropped": c.dropped,
                                "mic": c.mic, "seconds": round(time.time() - c.since, 2)} for c in clients],
                "dropped": closed["dropped"] + sum(c.dropped for c in clients),
                "closed": closed, "mic": None if self.mic is None else self.mic.stats()}

    @property
    def clients(self) -> int:
        """Browsers connected now."""
        return len(self._clients)

    def state_json(self) -> str:
        """The latest frame (as sent) with the skeleton and timelines: ``GET /state.json``."""
        with self._lock:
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

    async def _handler(self, ws) -> None:
        """One browser's WebSocket: a sender of the newest frames and a reader of its messages."""
        client = _Client(ws.remote_address or ("?", 0), ws)
        with self._lock:
            if self._stop:
                return
            self._clients[id(client)] = client
        mic = self.mic
        hello = {"hello": {"mic_sr": None if mic is None else mic.sr, "max_message": MAX_MESSAGE,
                           "max_mic_bytes_per_s": None if mic is None else mic.max_bytes_per_s}}
        sender = asyncio.ensure_future(self._send_frames(client, _dumps(hello)))
        try:
            async for msg in ws:
                if self.mic is not None:
                    client.mic = self.mic.receive(id(client), msg)
        except Exception:  # noqa: BLE001 - a closed, aborted or misbehaving browser: just leave
            pass
        finally:
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)
            if self.mic is not None:
                self.mic.detach(id(client))
            with self._lock:
                self._clients.pop(id(client), None)
                cc = self._closed_clients
                cc["count"] += 1
                cc["sent"] += client.sent
                cc["dropped"] += client.dropped

    async def _send_frames(self, client: _Client, hello: str) -> None:
        ws, last, skel_v, face_v, tl_v, fv = client.ws, None, 0, 0, {}, 0
        try:
            await asyncio.wait_for(ws.send(hello), self.write_timeout)
            while not self._stop:
                if self._seq == (last or 0) and self._face_meta[0] == face_v and self._face[0] == fv:
                    await self._wake_ev.wait()
                    continue
                with self._lock:
                    seq, frame = self._seq, self._frame
                    skel, tls, face, newest = self._skel, dict(self._tl), self._face_meta, self._face
                    logs = [js for s, js in self._log if last is not None and last < s < seq] \
                        if last is not None and seq - last > 1 and self._log else []
                parts = []
                if skel[0] != skel_v and skel[3]:
                    parts.append(f'"skeleton":{skel[3]}')
                    skel_v = skel[0]
                if face[0] != face_v:
                    parts.append(f'"face_meta":{face[2]}')
                    face_v = face[0]
                tl_parts = []
                for name, (v, costs, clip) in tls.items():
                    if tl_v.get(name) != v:
                        tl_parts.append(self._timeline_json(name, v, costs, clip))
                        tl_v[name] = v
                if tl_parts:
                    parts.append('"timelines":[%s]' % ",".join(tl_parts))
                if logs:
                    parts.append('"log":[%s]' % ",".join(logs))
                if frame is not None and seq != last:
                    parts.append(f'"frame":{self._encoded(seq, frame)}')
                    # frames published while this browser was still receiving the last one
                    if last is not None and seq - last > 1:
                        client.dropped += seq - last - 1
                    client.sent += 1
                    last = seq
                if newest[0] != fv:
                    parts.append(f'"face":{newest[2]}')
                    fv = newest[0]
                if parts:
                    # waits while the connection's write buffer is full: that is when this
                    # browser skips frames; no progress for write_timeout drops the browser
                    await asyncio.wait_for(ws.send("{" + ",".join(parts) + "}"), self.write_timeout)
        except asyncio.CancelledError:
            raise
        except Exception:  # noqa: BLE001 - timed out or closed: end this browser's connection
            # the frames published while the stalled send waited never reached this browser
            with self._lock:
                client.dropped += max(self._seq - (last or 0), 0)
            ws.transport.abort()
