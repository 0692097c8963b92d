"""MIDI sources for the live loop: a TCP socket, a recorded MIDI file, a hardware port.

Every source is a plain class with ``poll(now) -> list[(t, mido.Message)]`` (everything that
arrived, or became due, by loop time ``now`` seconds) and ``close()``. None of them ever
blocks: a live frame at 60 Hz has 16.7 ms, and a source that waits stalls the show.

A source is named by a spec string (:func:`open_source`):

``socket:HOST:PORT``
    kagura listens on HOST:PORT (``socket:9080`` means 127.0.0.1:9080; port 0 picks a free
    one, see :attr:`SocketSource.address`) and a controller bridge connects to it, e.g.
    ``mido.sockets.connect("127.0.0.1", 9080)`` (raw MIDI bytes over TCP, mido's wire
    format). Several clients may connect; one that disconnects is dropped and the others
    go on.
``file:PATH.mid``
    A recorded performance: each message is delivered at its time in the file (tempo map
    applied), counted from the loop's start, stamped with that time. :attr:`FileSource.exhausted`
    says when all of it has played.
``port:NAME``
    A MIDI input port through python-rtmidi (mido's default backend), each message stamped
    as it arrives (rtmidi's callback). Machines without an ALSA sequencer (containers, this
    build machine) have no ports: the error says so and lists what is there.

Messages from sockets are stamped on arrival: a reader thread per socket source waits on the
connections and stamps each chunk as it comes (parsing stays in ``poll``, within the frame's
budget), and ``poll`` puts the stamp on the loop's clock, between the previous poll's ``now``
and its own. Ports are stamped on arrival too, in rtmidi's callback (or on a reader thread for
a mido port without one), and put on the loop's clock the same way. The MIDI delta time a device
sends is never used: python-rtmidi reports a first delta of 0 and a controller's clock is not
the loop's.
"""
from __future__ import annotations

import re
import socket
import threading
import time
from pathlib import Path

from kagura.runner.errors import InputError
from kagura.runner.live import loop_time

__all__ = ["open_source", "MidiStream", "SocketSource", "FileSource", "PortSource", "input_port_names", "on_loop_clock",
           "SPEC_HELP"]

#: how a source is named, for error messages
SPEC_HELP = "use socket:HOST:PORT (a controller bridge connects), file:PATH.mid (a recording) or port:NAME"


def open_source(spec: str, base_dir=None):
    """Open the MIDI source named by ``spec`` (see the module docs).

    Parameters
    ----------
    spec : str
        ``socket:HOST:PORT``, ``socket:PORT``, ``file:PATH`` or ``port:NAME``.
    base_dir : str or Path or None
        Folder a relative ``file:`` path is relative to (default: the working directory).

    Returns
    -------
    source : SocketSource or FileSource or PortSource

    Raises
    ------
    InputError
        A malformed spec, a port in use, a missing or unreadable file, no such MIDI port.
    """
    if not isinstance(spec, str) or ":" not in spec:
        raise InputError(f"bad MIDI source {spec!r}: {SPEC_HELP}")
    kind, _, rest = spec.partition(":")
    if kind == "socket":
        host, sep, port = rest.rpartition(":")
        host = host if sep else "127.0.0.1"
        try:
            portno = int(port)
        except ValueError:
            raise InputError(f"bad MIDI source {spec!r}: the port {port!r} is not a number; "
                             f"e.g. socket:127.0.0.1:9080") from None
        if not 0 <= portno < 65536:
            raise InputError(f"bad MIDI source {spec!r}: port {portno} is outside 0..65535")
        return SocketSource(host or "127.0.0.1", portno)
    if kind == "file":
        if not rest:
            raise InputError(f"bad MIDI source {spec!r}: file: needs a path, e.g. file:performance.mid")
        p = Path(rest)
        if base_dir is not None and not p.is_absolute():
            p = Path(base_dir) / p
        return FileSource(p)
    if kind == "port":
        return PortSource(rest)
    raise InputError(f"bad MIDI source {spec!r}: unknown kind {kind!r}; {SPEC_HELP}")


#: bytes of a MIDI message after its status byte, by status (0x80..0xEF: by the high nibble)
_DATA_LEN = {0x8: 2, 0x9: 2, 0xA: 2, 0xB: 2, 0xC: 1, 0xD: 1, 0xE: 2, 0xF1: 1, 0xF2: 2, 0xF3: 1, 0xF6: 0}
_CHANNEL_TYPES = {0x8: ("note_off", "note", "velocity"), 0x9: ("note_on", "note", "velocity"),
                  0xA: ("polytouch", "note", "value"), 0xB: ("control_change", "control", "value"),
                  0xC: ("program_change", "program", None), 0xD: ("aftertouch", "value", None)}
_STATUS = re.compile(rb"[\x80-\xff]")
_REALTIME = {0xF8: "clock", 0xFA: "start", 0xFB: "continue", 0xFC: "stop", 0xFE: "active_sensing", 0xFF: "reset"}


class MidiStream:
    """A MIDI byte stream -> mido messages, with the work per call and the memory bounded.

    Parameters
    ----------
    max_sysex : int
        Longest system-exclusive message kept (bytes, F0 and F7 included); a longer one
        is skipped to its end and counted in ``sysex_dropped``: an unterminated sysex costs
        no memory.
    max_backlog : int
        Unparsed bytes kept; when more arrive the oldest are dropped (``bytes_dropped``)
        and parsing picks up at the next status byte. Under a flood the newest moves win:
        a fader's stale positions are worth nothing to a show.

    Notes
    -----
    Follows MIDI 1.0: running status, real-time bytes (clock, start, stop ...) anywhere,
    even inside another message, stray data bytes dropped (``stray``). mido's own Parser
    does not read running status, resets on a clock byte inside a message and costs
    about 5 us a message (15 us on a loaded machine), which is why this parser exists; it
    shares mido's immutable ``Message`` objects for repeated messages (a fader sends the same
    few hundred over and over), so a message costs a dictionary look-up.
    """

    _cache: dict = {}
    _CACHE_MAX = 8192

    def __init__(self, max_sysex: int = 4096, max_backlog: int = 16384):
        self.max_sysex, self.max_backlog = int(max_sysex), int(max_backlog)
        self._buf = bytearray()
        # arrival marks of the queued bytes: [end, t] per fed chunk, end counted from buf[0]
        # (at most one per queued byte, so bounded by max_backlog)
        self._marks: list = []
        self._status = 0        # running status (a channel message's status byte), 0: none
        self._data: list = []   # data bytes of the message in progress
        self._need = 0          # data bytes that message takes
        self._sysex = None      # bytearray of the sysex in progress, or False while one is skipped
        self.stray = self.sysex_dropped = self.bytes_dropped = 0

    @property
    def backlog(self) -> int:
        """Bytes received and not yet parsed."""
        return len(self._buf)

    def feed(self, data, t: float | None = None) -> None:
        """Queue received bytes (parsed by :meth:`parse`); drops the oldest beyond ``max_backlog``.

        ``t`` is when they arrived (any clock); :meth:`parse_stamped` gives each message the
        arrival of the chunk that completed it."""
        buf = self._buf
        buf += data
        if t is not None and data:
            self._marks.append([len(buf), t])
        over = len(buf) - self.max_backlog
        if over > 0:
            del buf[:over]
            self._shift_marks(over)
            self.bytes_dropped += over
            # the message in progress lost its bytes: wait for the next status byte
            self._status, self._data, self._need = 0, [], 0
            if self._sysex:  # a sysex in progress lost its middle
                self.sysex_dropped += 1
            self._sysex = None

    def _shift_marks(self, n: int) -> None:
        """The first n queued bytes are gone: marks move down, those wholly consumed go."""
        marks = self._marks
        if not marks:
            return
        k = 0
        while k < len(marks) and marks[k][0] <= n:
            k += 1
        del marks[:k]
        for m in marks:
            m[0] -= n

    def parse_stamped(self, max_messages: int, max_bytes: int, default: float = 0.0) -> list:
        """As :meth:`parse`, each message with its arrival: ``[(t, message)]``.

        ``t`` is the arrival given to :meth:`feed` with the chunk that completed the message
        (``default`` for bytes fed without one).
        """
        stamps: list = []
        out = self.parse(max_messages, max_bytes, stamps, default)
        return list(zip(stamps, out))

    def parse(self, max_messages: int, max_bytes: int, stamps: list | None = None, default: float = 0.0) -> list:
        """Up to ``max_messages`` messages from at most ``max_bytes`` queued bytes (the rest waits).

        Parameters
        ----------
        stamps : list, optional
            Gets each message's arrival (see :meth:`parse_stamped`).

        Returns
        -------
        messages : list of mido.Message
        """
        buf = self._buf
        n = min(len(buf), int(max_bytes))
        out = []
        ends = [] if stamps is not None else None
        i = 0
        status, data, need, sysex = self._status, self._data, self._need, self._sysex
        while i < n and len(out) < max_messages:
            b = buf[i]
            i += 1
            if b >= 0xF8:  # real time: anywhere, even inside another message
                if b in _REALTIME:
                    out.append(self._message((b,)))
                    if ends is not None:
                        ends.append(i)
                continue
            if sysex is not None:
                if b == 0xF7:
                    if sysex is not False:
                        sysex.append(b)
                        out.append(self._sysex_message(sysex))
                        if ends is not None:
                            ends.append(i)
                    sysex = None
                    continue
                if b < 0x80:
                    # the run of data bytes up to the next status byte, found in C: a long
                    # sysex costs a search, not a Python step per byte
                    m = _STATUS.search(buf, i, n)
                    j = m.start() if m else n
                    if sysex is not False:
                        if len(sysex) + (j - i + 1) + 1 > self.max_sysex:  # no room for it and F7: skip the rest
                            sysex = False
                            self.sysex_dropped += 1
                        else:
                            sysex += buf[i - 1:j]
                    i = j
                    continue
                if sysex is not False:  # a status byte ends an unterminated sysex: it is lost
                    self.sysex_dropped += 1
                sysex = None
            if b >= 0x80:
                if b == 0xF0:
                    sysex, status, data = bytearray((b,)), 0, []
                    continue
                if b == 0xF7:
                    self.stray += 1
                    continue
                key = b >> 4 if b < 0xF0 else b
                need = _DATA_LEN.get(key)
                if need is None:  # undefined (F4, F5, F9, FD): ignored, as mido does
                    status, data = 0, []
                    continue
                if need == 0:
                    out.append(self._message((b,)))
                    if ends is not None:
                        ends.append(i)
                    status, data = 0, []
                    continue
                status, data = b, []
                continue
            if not status:
                m = _STATUS.search(buf, i, n)
                j = m.start() if m else n
                self.stray += j - i + 1
                i = j
                continue
            data.append(b)
            if len(data) == need:
                out.append(self._message((status, *data)))
                if ends is not None:
                    ends.append(i)
                # running status: channel messages only; system common messages cancel it
                data = []
                if status >= 0xF0:
                    status = 0
        if stamps is not None:
            # ends holds each message's end (the index after its last byte): the first
            # chunk reaching past it completed the message
            marks, k = self._marks, 0
            for e in ends:
                while k < len(marks) and marks[k][0] < e:
                    k += 1
                stamps.append(marks[k][1] if k < len(marks) else default)
        del buf[:i]
        self._shift_marks(i)
        self._status, self._data, self._need, self._sysex = status, data, need, sysex
        return out

    @classmethod
    def _message(cls, key: tuple):
        msg = cls._cache.get(key)
        if msg is None:
            if len(cls._cache) >= cls._CACHE_MAX:
                cls._cache.clear()
            msg = cls._cache[key] = _decode(key)
        return msg

    @staticmethod
    def _sysex_message(data: bytearray):
        import mido

        return mido.Message.from_bytes(bytes(data))


def _decode(key: tuple):
    """One complete MIDI message (status byte and data bytes) as a mido Message, built the
    way mido's own from_bytes builds it but without re-checking bytes this parser framed."""
    global _Message
    if _Message is None:
        import mido

        _Message = mido.Message
    status = key[0]
    hi = status >> 4
    if hi in _CHANNEL_TYPES:
        typ, a, b = _CHANNEL_TYPES[hi]
        d = {"type": typ, "time": 0, "channel": status & 0x0F, a: key[1]}
        if b is not None:
            d[b] = key[2]
    elif hi == 0xE:
        d = {"type": "pitchwheel", "time": 0, "channel": status & 0x0F, "pitch": (key[1] | key[2] << 7) - 8192}
    elif status in _REALTIME:
        d = {"type": _REALTIME[status], "time": 0}
    else:  # system common: songpos, song select, quarter frame, tune request
        return _Message.from_bytes(list(key))
    msg = object.__new__(_Message)
    msg.__dict__.update(d)
    return msg


_Message = None  # mido.Message, imported on first use (mido costs 0.1 s to import)


class SocketSource:
    """Listen for MIDI over TCP (mido.sockets' wire format: raw MIDI bytes), bounded.

    Parameters
    ----------
    host : str
        Interface to listen on; 127.0.0.1 keeps the show off the network.
    port : int
        0 picks a free port (see :attr:`address`).
    max_clients : int
        Connections at once. When all are taken, a newcomer takes the place of the client
        that has been silent longest if it has been silent ``idle_s`` or more (``evicted``);
        else the newcomer is refused (``refused``). Idle connections never lock the real
        controller out.
    max_messages, max_bytes : int
        Parse budget per poll, over all clients (each client with bytes waiting gets its
        share): the work of a frame is bounded whatever the clients send. Bytes beyond the
        budget wait for the next frames; beyond ``max_backlog`` per client the oldest are
        dropped (``bytes_dropped``).
    max_read : int
        Bytes read from one client between two polls (1 MiB: a copy in C, 0.1-0.3 ms). A
        flood is drained this fast and all but its newest ``max_backlog`` bytes dropped, so
        what it queues in the kernel reaches the show a fraction of a second late at most; a
        sender faster than 60 MiB/s is slowed by TCP itself.
    max_sysex : int
        Longest sysex kept (longer ones are dropped and counted).
    idle_s : float
        How long a client must have been silent before a newcomer may replace it.
    clock : callable
        Seconds, for the idle times (default ``time.monotonic``).
    reader : bool
        Accept and read on a thread of the source's own, which stamps each chunk when it
        arrives (default). False reads in :meth:`poll`, as the frame starts, stamping the
        poll's time: what the thread saves a frame is the system calls, and the stamps say
        when a message really came (the breakdown of ``bench_midi_latency.py``).

    Notes
    -----
    mido's ``PortServer.poll()``/``iter_pending()`` never return in mido 1.3.3 and its
    ``SocketPort`` reads one byte per system call, so this class owns a non-blocking
    listening socket and feeds each connection's bytes to a :class:`MidiStream`; clients are
    plain ``mido.sockets.connect(host, port)`` ports. Parsing stays in :meth:`poll`, within
    the frame's budget, so a flood costs the reader thread only copies in C (its reads wait
    for the next poll once a client has sent ``max_read``). Counters (``stats()``):
    ``received`` messages, ``connected``, ``disconnected``, ``evicted``, ``refused``,
    ``bytes_dropped``, ``sysex_dropped``, ``stray`` bytes.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, max_clients: int = 8, max_messages: int = 256,
                 max_bytes: int = 4096, max_backlog: int = 4096, max_read: int = 1 << 20, max_sysex: int = 4096,
                 idle_s: float = 2.0, clock=None, reader: bool = True):
        self.max_clients = int(max_clients)
        self.max_messages, self.max_bytes = int(max_messages), int(max_bytes)
        self.max_backlog, self.max_read, self.max_sysex = int(max_backlog), int(max_read), int(max_sysex)
        self.idle_s = float(idle_s)
        self._clock = clock or time.monotonic
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((host, int(port)))
        except OSError as e:
            self._server.close()
            raise InputError(f"MIDI source socket:{host}:{port}: cannot listen ({e.strerror}); "
                             f"is another show running? pick another port, or port 0 for a free one") from None
        self._server.listen(16)
        self._server.setblocking(False)
        self._clients: list[_SocketClient] = []
        self._turn = 0
        self.connected = self.disconnected = self.evicted = self.refused = 0
        self.received = 0
        self._gone = {"bytes_dropped": 0, "sysex_dropped": 0, "stray": 0}
        self._last_now = None
        self._lock = threading.Lock()
        self._thread = None
        if reader:
            # a byte on this pair wakes the thread's select: to close, or to read again a
            # client that had used its max_read
            self._wake_r, self._wake_w = socket.socketpair()
            self._wake_r.setblocking(False)
            self._wake_w.setblocking(False)
            self._closing = False
            self._thread = threading.Thread(target=self._run, name=f"kagura-midi-{self.address[1]}", daemon=True)
            self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the source listens on (the real port when 0 was asked for)."""
        return self._server.getsockname()[:2]

    @property
    def clients(self) -> int:
        """Connected clients now."""
        return sum(c.sock is not None for c in list(self._clients))

    def stats(self) -> dict:
        """The counters (see the class notes), the departed clients' included."""
        with self._lock:
            out = {"received": self.received, "clients": self.clients, "connected": self.connected,
                   "disconnected": self.disconnected, "evicted": self.evicted, "refused": self.refused}
            for k, v in self._gone.items():
                out[k] = v + sum(getattr(c.stream, k) for c in self._clients)
        return out

    def _drop(self, c, counter: str | None) -> None:
        if c.sock is not None:
            c.sock.close()
        for k in self._gone:
            self._gone[k] += getattr(c.stream, k)
        self._clients.remove(c)
        if counter:
            setattr(self, counter, getattr(self, counter) + 1)

    def _accept(self, now_s: float) -> None:
        while True:
            try:
                conn, (h, p) = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(self._clients) >= self.max_clients:
                quiet = min(self._clients, key=lambda c: (c.sock is not None, c.last_rx))
                if now_s - quiet.last_rx < self.idle_s:
                    conn.close()
                    self.refused += 1
                    continue
                self._drop(quiet, "evicted")
            conn.setblocking(False)
            self._clients.append(_SocketClient(conn, f"{h}:{p}", MidiStream(self.max_sysex, self.max_backlog), now_s))
            self.connected += 1

    def _read(self, c, now_s: float, arrived: float) -> bool:
        """Read what `c` sent (up to its ``max_read`` between polls), stamped `arrived`
        (perf_counter seconds); False when it went away."""
        got = 0
        while c.read < self.max_read:
            try:
                data = c.sock.recv(min(65536, self.max_read - c.read))
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # reset by the peer
                return False
            if not data:  # orderly disconnect
                return False
            got += len(data)
            c.read += len(data)
            c.stream.feed(data, arrived)
        if got:
            c.last_rx = now_s
        return True

    def _pump(self, ready=None) -> None:
        """Accept newcomers and read the clients (those in `ready`, or all); the lock is held."""
        now_s, arrived = self._clock(), time.perf_counter()
        if ready is None or self._server in ready:
            self._accept(now_s)
        for c in list(self._clients):
            if c.sock is not None and (ready is None or c.sock in ready) and not self._read(c, now_s, arrived):
                # gone: its socket closes now, what it sent last is still parsed (its final
                # fader positions) before it leaves the list
                c.sock.close()
                c.sock = None

    def _run(self) -> None:
        """The reader thread: wait on the sockets (without the GIL), read and stamp on arrival."""
        import select

        server, wake = self._server, self._wake_r
        while not self._closing:
            with self._lock:
                socks = [c.sock for c in self._clients if c.sock is not None and c.read < self.max_read]
            try:
                ready, _, _ = select.select([server, wake, *socks], [], [], 1.0)
            except (OSError, ValueError):  # a socket closed meanwhile: look again
                continue
            if self._closing:
                break
            if wake in ready:
                try:
                    while wake.recv(4096):
                        pass
                except (BlockingIOError, InterruptedError):
                    pass
            with self._lock:
                self._pump(set(ready))

    def poll(self, now: float) -> list:
        """Messages received since the last poll (within the parse budget), each stamped with
        its arrival in loop seconds, between the previous poll's ``now`` and this one's.

        Parameters
        ----------
        now : float
            Loop time in seconds.

        Returns
        -------
        messages : list of (float, mido.Message)
        """
        if self._server is None:
            return []
        out, rearm = [], False
        with self._lock:
            # also with the thread: what came in the last moments (while the frame loop held
            # the GIL, the thread could not take it) is read now rather than a frame later;
            # it is stamped with this poll's time
            connected = self.connected
            self._pump()
            rearm = self.connected != connected  # the thread's select must watch a newcomer
            perf = time.perf_counter()
            for c in list(self._clients):
                if c.sock is None and not c.stream.backlog:
                    self._drop(c, "disconnected")
                elif c.read:
                    rearm = rearm or c.read >= self.max_read
                    c.read = 0
            waiting = [c for c in self._clients if c.stream.backlog]
            if waiting:
                # the budget in equal shares, starting with a different client each poll
                k = self._turn = (self._turn + 1) % len(waiting)
                share_m = max(1, self.max_messages // len(waiting))
                share_b = max(3, self.max_bytes // len(waiting))
                for c in waiting[k:] + waiting[:k]:
                    out += c.stream.parse_stamped(share_m, share_b, perf)
        if rearm:
            self._wake()
        if out:
            out = on_loop_clock(out, perf, now, self._last_now)
            self.received += len(out)
        self._last_now = now
        return out

    def _wake(self) -> None:
        if self._thread is None:
            return
        try:
            self._wake_w.send(b"x")
        except OSError:  # full (the thread is awake anyway) or closing
            pass

    def close(self) -> None:
        """Close every connection and stop listening (idempotent)."""
        if self._server is None:
            return
        if self._thread is not None:
            self._closing = True
            self._wake()
            self._thread.join(5.0)
        with self._lock:
            for c in list(self._clients):
                self._drop(c, None)
            self._server.close()
            self._server = None
        if self._thread is not None:
            self._wake_r.close()
            self._wake_w.close()

    def __repr__(self):
        return f"SocketSource({self.address if self._server else 'closed'}, {self.clients} clients)"


class _SocketClient:
    __slots__ = ("sock", "name", "stream", "last_rx", "read")

    def __init__(self, sock, name, stream, last_rx):
        self.sock, self.name, self.stream, self.last_rx = sock, name, stream, last_rx
        self.read = 0  # bytes read since the last poll


class FileSource:
    """Play a recorded MIDI file: messages become due at their time in the file.

    Parameters
    ----------
    path : str or Path
        A standard MIDI file (type 0 or 1; all tracks merged, tempo map applied).

    Attributes
    ----------
    messages : list of (float, mido.Message)
        Every channel message with its time in seconds (meta messages dropped).
    end_time : float
        Time of the last message (0 for a file with none).
    """

    def __init__(self, path):
        import mido

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"MIDI source file:{self.path}: no such file")
        try:
            mid = mido.MidiFile(str(self.path))
            msgs, t = [], 0.0
            for msg in mid:  # time in seconds, tempo map applied
                t += msg.time
                if not msg.is_meta:
                    msgs.append((t, msg.copy(time=0)))
        except (OSError, EOFError, ValueError, KeyError, IndexError, TypeError) as e:
            raise InputError(f"MIDI source file:{self.path}: not a readable MIDI file ({e})") from None
        self.messages = msgs
        self.end_time = msgs[-1][0] if msgs else 0.0
        self._k = 0

    @property
    def exhausted(self) -> bool:
        """True once every message has been delivered."""
        return self._k >= len(self.messages)

    def poll(self, now: float) -> list:
        """Messages due by ``now`` (loop seconds), stamped with their file time."""
        k0 = self._k
        n = len(self.messages)
        while self._k < n and self.messages[self._k][0] <= now + 1e-9:
            self._k += 1
        return self.messages[k0:self._k]

    def close(self) -> None:
        self._k = len(self.messages)

    def __repr__(self):
        return f"FileSource({str(self.path)!r}, {len(self.messages)} messages, {self.end_time:.2f} s)"


def input_port_names() -> tuple[list[str], str]:
    """MIDI input port names through mido's backend, and why there are none when empty.

    Returns
    -------
    names : list of str
    reason : str
        "" when listing worked; otherwise what failed (no ALSA sequencer, no backend).
    """
    import mido

    try:
        return list(mido.get_input_names()), ""
    except Exception as e:  # noqa: BLE001 - rtmidi raises SystemError without a sequencer
        reason = str(e).strip() or type(e).__name__
        if not Path("/dev/snd/seq").exists():
            reason = "no ALSA sequencer on this machine (/dev/snd/seq is missing)"
        return [], reason


class PortSource:
    """A MIDI input port (python-rtmidi through mido), its messages stamped on arrival.

    Parameters
    ----------
    name : str
        The port name as ``mido.get_input_names()`` lists it; a unique prefix is enough.
    port : mido input port, optional
        An input port already open (any mido backend; ``name`` is then only its label).
        The source closes it.
    max_queue : int
        Messages kept between two polls; beyond it the oldest go (``dropped``): a flood
        costs bounded memory and the newest moves win, as for sockets.
    max_messages : int
        Messages a poll returns at most; the rest wait for the next frames.

    Notes
    -----
    Each message is stamped with ``time.perf_counter()`` the moment it reaches Python: in
    python-rtmidi's callback (mido's ``port.callback``, run on rtmidi's own thread as the
    message comes in) when the port takes one, else on a reader thread of the source's own
    blocked in ``port.receive()``. :meth:`poll` puts the stamp on the loop's clock as
    :class:`SocketSource` does (between the previous poll's ``now`` and its own), so a
    message that came mid-frame carries that time, not the poll's.
    """

    def __init__(self, name: str = "", port=None, max_queue: int = 4096, max_messages: int = 256):
        import collections

        if port is None:
            port, name = _open_input(name)
        self._port, self.name = port, name or getattr(port, "name", "") or ""
        self.max_messages = int(max_messages)
        self._queue = collections.deque(maxlen=int(max_queue))
        self.received = self.dropped = 0
        self._last_now = None
        self._thread = None
        if hasattr(type(port), "callback"):  # rtmidi's (and portmidi's) input ports
            port.callback = self._arrived
        else:
            self._thread = threading.Thread(target=self._run, name=f"kagura-midi-port-{self.name}", daemon=True)
            self._thread.start()

    def _arrived(self, msg) -> None:
        """One message, now: the callback's or the reader thread's (deque appends are atomic)."""
        q = self._queue
        if len(q) == q.maxlen:
            self.dropped += 1
        q.append((time.perf_counter(), msg))

    def _run(self) -> None:
        port = self._port
        while port is not None and not port.closed:
            try:
                msg = port.receive()
            except (OSError, ValueError, EOFError):  # closed under it: the source is closing
                return
            if msg is not None:
                self._arrived(msg)

    def poll(self, now: float) -> list:
        """Messages that arrived since the last poll (at most ``max_messages``), each stamped
        with its arrival in loop seconds, between the previous poll's ``now`` and this one's."""
        q, got = self._queue, []
        for _ in range(min(len(q), self.max_messages)):
            got.append(q.popleft())
        if got:
            got = on_loop_clock(got, time.perf_counter(), now, self._last_now)
            self.received += len(got)
        self._last_now = now
        return got

    def stats(self) -> dict:
        """``received`` and ``dropped`` messages (the queue was full)."""
        return {"received": self.received, "dropped": self.dropped}

    def close(self) -> None:
        """Stop the callback or the reader thread and close the port (idempotent)."""
        port, self._port = self._port, None
        if port is None:
            return
        if self._thread is None:
            port.callback = None
        port.close()
        if self._thread is not None:
            self._thread.join(2.0)

    def __repr__(self):
        return f"PortSource({self.name!r}{'' if self._port else ', closed'})"


def _open_input(name: str):
    """Open the mido input port named `name` (or a unique prefix): (port, its full name)."""
    import mido

    names, reason = input_port_names()
    hint = f"available: {', '.join(names) if names else 'none'}" + (f" ({reason})" if reason else "")
    if not names:
        raise InputError(f"no MIDI input ports on this machine; {hint}; "
                         f"use socket:HOST:PORT or file:PATH")
    match = [n for n in names if n == name] or [n for n in names if n.startswith(name)]
    if len(match) != 1:
        what = "no" if not match else "more than one"
        raise InputError(f"{what} MIDI input port matches {name!r}; {hint}")
    try:
        return mido.open_input(match[0]), match[0]
    except Exception as e:  # noqa: BLE001 - rtmidi errors are SystemError/OSError
        raise InputError(f"MIDI port {match[0]!r}: cannot open ({e}); {hint}") from None


def on_loop_clock(stamped: list, perf: float, now: float, last_now: float | None) -> list:
    """``[(perf_counter arrival, message)]`` -> ``[(loop seconds, message)]``.

    The loop's clock now (:func:`kagura.runner.live.loop_time`; ``now`` outside a loop) less
    each message's age at ``perf``, kept between the previous poll's time ``last_now`` and
    this poll's ``now``: a message the budget held back counts from the last poll.
    """
    wall = loop_time()
    wall = now if wall is None else wall
    lo = last_now if last_now is not None else -float("inf")
    return [(min(now, max(lo, wall - (perf - a))), m) for a, m in stamped]
