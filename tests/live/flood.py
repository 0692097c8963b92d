"""A misbehaving MIDI client, run as its own process: `python -m tests.live.flood PORT SECONDS [KIND]`.

KIND ``fuzz`` (default) sends, as fast as the socket takes it, a mix of what a broken
controller or a fuzzer sends: random channel messages on every channel (the mapped faders,
jog wheels, buttons and pads among them), unterminated sysex runs, clock bytes, stray data
bytes and text; ``sysex`` sends one system-exclusive message that never ends. Prints the
bytes it sent.
"""
from __future__ import annotations

import random
import socket
import sys
import time


def fuzz_bytes(n_messages: int, seed: int = 0) -> bytes:
    rng = random.Random(seed)
    out = bytearray()
    for _ in range(n_messages):
        k = rng.random()
        if k < 0.80:
            status = rng.choice((0x80, 0x90, 0xB0, 0xB0, 0xB0, 0xE0)) | rng.randrange(16)
            out += bytes((status, rng.randrange(128), rng.randrange(128)))
        elif k < 0.90:
            out += bytes((0xB6, 31, rng.randrange(128)))        # the crossfader, hammered
        elif k < 0.93:
            out += bytes([0xF0] + [rng.randrange(128) for _ in range(rng.randrange(1, 300))])  # no F7
        elif k < 0.96:
            out += bytes((0xF8,))
        elif k < 0.98:
            out += bytes(rng.randrange(128) for _ in range(rng.randrange(1, 20)))  # stray data
        else:
            out += b"GET / HTTP/1.1\r\nHost: x\r\n\r\n"
    return bytes(out)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    port, seconds = int(argv[0]), float(argv[1])
    kind = argv[2] if len(argv) > 2 else "fuzz"
    chunk = fuzz_bytes(20000) if kind == "fuzz" else bytes(range(0, 128)) * 512
    for _ in range(3000):  # the show may take a while to start listening
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=5)
            break
        except OSError:
            time.sleep(0.02)
    else:
        print("no listener", flush=True)
        return 1
    sent = 0
    if kind == "sysex":
        s.sendall(b"\xf0")
        sent = 1
    t_end = time.monotonic() + seconds
    try:
        while time.monotonic() < t_end:
            s.sendall(chunk)
            sent += len(chunk)
    except OSError:
        pass
    s.close()
    print(sent, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
