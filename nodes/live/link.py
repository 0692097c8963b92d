"""Ableton Link as the master clock: a session's tempo and beat, through the aalink binding.

Link (https://ableton.github.io/link/) is the tempo sync DJ software and the seed use (section
5.3): peers on a network find each other by multicast, agree on one tempo, and on the beat's
phase within a quantum (4 beats: a bar). Any peer may change the tempo; the others follow.
aalink (PyPI, pybind11 over Ableton's C++ library) is an optional extra: ``pip install
'kagura[link]'``. It runs offline: two processes on one machine join over the loopback.

aalink's ``Link`` wants an asyncio event loop for its awaitable ``sync()`` and its callbacks;
kagura reads the session synchronously once a frame, so it hands it a private loop that never
runs.
"""
from __future__ import annotations

import asyncio
import warnings

from kagura.runner.errors import InputError

__all__ = ["LinkSession", "open_link"]


class LinkSession:
    """One Link peer: read the session's tempo and beat, set its tempo.

    Parameters
    ----------
    bpm : float
        Tempo this peer offers; a session it joins keeps its own tempo.
    quantum : float
        Beats over which phases agree (4: beats of a bar line up).
    """

    def __init__(self, bpm: float, quantum: float = 4.0):
        try:
            import aalink
        except ImportError:
            raise InputError("Ableton Link needs the optional extra: pip install 'kagura[link]' (aalink)") from None
        self._loop = asyncio.new_event_loop()
        with warnings.catch_warnings():
            # aalink 0.2 deprecates the loop argument but still needs one outside a running loop
            warnings.simplefilter("ignore", DeprecationWarning)
            self.link = aalink.Link(float(bpm), self._loop)
        self.link.quantum = float(quantum)
        self.link.enabled = True

    def state(self) -> dict:
        """The session now: {time_s (Link's clock, the host's monotonic clock), beat, phase, bpm, peers}."""
        lk = self.link
        return {"time_s": lk.time.total_seconds(), "beat": float(lk.beat), "phase": float(lk.phase),
                "bpm": float(lk.tempo), "peers": int(lk.num_peers)}

    def set_tempo(self, bpm: float) -> None:
        """Propose a tempo to the session (every peer follows)."""
        self.link.tempo = float(bpm)

    def close(self) -> None:
        self.link.enabled = False
        self._loop.close()


def open_link(bpm: float = 120.0, quantum: float = 4.0) -> LinkSession:
    """Join (or start) the Link session on this machine's networks."""
    return LinkSession(bpm, quantum)


def _peer(argv=None) -> None:
    """``python -m kagura.nodes.live.link BPM SECONDS [SET_BPM_AT SET_BPM]``: a peer printing its
    samples as JSON lines (time_s, beat, bpm, peers) every 5 ms; the tests' second process."""
    import json
    import sys
    import time

    args = [float(a) for a in (argv if argv is not None else sys.argv[1:])]
    s = open_link(args[0])
    t0 = time.monotonic()
    try:
        while (el := time.monotonic() - t0) < args[1]:
            if len(args) >= 4 and el >= args[2]:
                s.set_tempo(args[3])
                args = args[:2]
            st = s.state()
            print(json.dumps([st["time_s"], st["beat"], st["bpm"], st["peers"]]), flush=True)
            time.sleep(0.005)
    finally:
        s.close()


if __name__ == "__main__":
    _peer()
