"""A page's side of the view server's WebSocket without a browser (websockets' own sync client)."""
from __future__ import annotations

import json
import socket
import time

from websockets.sync.client import connect

EVENT_KEYS = ("hello", "skeleton", "face_meta", "timelines", "log", "frame", "face")


class Page:
    """What the page's script receives, as (event, data) pairs in order: one message carries
    ``skeleton``, ``face_meta``, each timeline, each log entry, the ``frame`` and the newest
    ``face``, in that order."""

    def __init__(self, port: int, host: str = "127.0.0.1", **kw):
        # max_queue=None: the connection's thread takes every message off the socket as it
        # comes, as a browser does (websockets' default stops reading after 16 unread ones)
        kw.setdefault("max_queue", None)
        self.ws = connect(f"ws://{host}:{port}/ws", open_timeout=5, **kw).__enter__()
        self.events = []

    def read_until(self, pred, timeout=5.0):
        end = time.time() + timeout
        while not pred(self.events):
            left = end - time.time()
            if left <= 0:
                raise AssertionError(f"stream condition not met; got {[e for e, _ in self.events]}")
            try:
                msg = self.ws.recv(timeout=left)
            except TimeoutError:
                continue
            d = json.loads(msg)
            for k in EVENT_KEYS:
                if k not in d:
                    continue
                if k in ("timelines", "log"):
                    self.events += [(k[:-1] if k == "timelines" else k, x) for x in d[k]]
                else:
                    self.events.append((k, d[k]))
        return self.events

    def frames(self):
        return [d for e, d in self.events if e == "frame"]

    def send(self, msg):
        self.ws.send(msg)

    def close(self):
        self.ws.close()


def raw_upgrade(port: int) -> bytes:
    """A WebSocket upgrade request as bytes (for a peer that then never reads)."""
    return (f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n").encode()


def stuck_peer(port: int) -> socket.socket:
    """A browser that opens the WebSocket and then never reads: its socket buffers fill."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", port))
    s.sendall(raw_upgrade(port))
    return s
