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
    A MIDI input port through python-rtmidi (mido's default backend). Machines without an
    ALSA sequencer (containers, this build machine) have no ports: the error says so and
    lists what is there.

Messages from sockets and ports are stamped on arrival (the poll that received them), never
with the MIDI delta time the device sends: python-rtmidi reports a first delta of 0 and a
controller's clock is not the loop's.
"""
from __future__ import annotations

import socket
from pathlib import Path

from kagura.runner.errors import InputError

__all__ = ["open_source", "SocketSource", "FileSource", "PortSource", "input_port_names", "SPEC_HELP"]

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


class SocketSource:
    """Listen for MIDI over TCP (mido.sockets' wire format: raw MIDI bytes).

    Parameters
    ----------
    host : str
        Interface to listen on; 127.0.0.1 keeps the show off the network.
    port : int
        0 picks a free port (see :attr:`address`).
    max_clients : int
        Connections beyond this are refused (closed at once).
    max_bytes : int
        Bytes read per client per poll: a flooding client cannot stall a frame (the rest
        is read on the next frames).

    Notes
    -----
    mido's ``PortServer.poll()``/``iter_pending()`` never return in mido 1.3.3 and its
    ``SocketPort`` reads one byte per system call, so this class owns a non-blocking
    listening socket and feeds each connection's bytes to a ``mido.Parser``; clients are
    plain ``mido.sockets.connect(host, port)`` ports.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, max_clients: int = 8, max_bytes: int = 65536):
        import mido

        self._mido = mido
        self.max_clients = int(max_clients)
        self.max_bytes = int(max_bytes)
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._server.bind((host, int(port)))
        except OSError as e:
            self._server.close()
            raise InputError(f"MIDI source socket:{host}:{port}: cannot listen ({e.strerror}); "
                             f"is another show running? pick another port, or port 0 for a free one") from None
        self._server.listen(8)
        self._server.setblocking(False)
        self._clients: list[tuple[socket.socket, object, str]] = []
        self.connected = 0
        self.disconnected = 0
        self.received = 0

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the source listens on (the real port when 0 was asked for)."""
        return self._server.getsockname()[:2]

    @property
    def clients(self) -> int:
        """Connected clients now."""
        return len(self._clients)

    def _accept(self) -> None:
        while True:
            try:
                conn, (h, p) = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(self._clients) >= self.max_clients:
                conn.close()
                continue
            conn.setblocking(False)
            self._clients.append((conn, self._mido.Parser(), f"{h}:{p}"))
            self.connected += 1

    def poll(self, now: float) -> list:
        """Messages received since the last poll, each stamped ``now``.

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
        self._accept()
        out, keep = [], []
        for conn, parser, name in self._clients:
            alive = True
            got = 0
            while got < self.max_bytes:
                try:
                    data = conn.recv(min(4096, self.max_bytes - got))
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # reset by the peer
                    alive = False
                    break
                if not data:  # orderly disconnect
                    alive = False
                    break
                got += len(data)
                parser.feed(data)
            for msg in parser:
                out.append((now, msg))
            if alive:
                keep.append((conn, parser, name))
            else:
                conn.close()
                self.disconnected += 1
        self._clients = keep
        self.received += len(out)
        return out

    def close(self) -> None:
        """Close every connection and stop listening (idempotent)."""
        for conn, _, _ in self._clients:
            conn.close()
        self._clients = []
        if self._server is not None:
            self._server.close()
            self._server = None

    def __repr__(self):
        return f"SocketSource({self.address if self._server else 'closed'}, {self.clients} clients)"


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
    """A MIDI input port (python-rtmidi through mido), read without blocking.

    Parameters
    ----------
    name : str
        The port name as ``mido.get_input_names()`` lists it; a unique prefix is enough.
    """

    def __init__(self, name: str):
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
            self._port = mido.open_input(match[0])
        except Exception as e:  # noqa: BLE001 - rtmidi errors are SystemError/OSError
            raise InputError(f"MIDI port {match[0]!r}: cannot open ({e}); {hint}") from None
        self.name = match[0]

    def poll(self, now: float) -> list:
        """Pending messages, stamped ``now``."""
        return [(now, m) for m in self._port.iter_pending()]

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None
