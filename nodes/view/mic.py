"""The singer's microphone at the performer's page: PCM blocks up the page's WebSocket into audio blocks.

The performer page (static/mic.js) captures the microphone with ``getUserMedia`` and an
AudioWorklet, asks its AudioContext for the model's sample rate (Chromium resamples the
device for it; a browser that cannot sends its own rate and this module resamples with
soxr), and sends, over the page's WebSocket:

- a text message ``{"mic": "on", "sr": RATE}`` when capture starts, ``{"mic": "off"}`` when
  the track ends or the performer stops it (a closed page says the same by closing);
- binary messages: a 12-byte header, ``<I`` block number and ``<d`` page time (ms, the
  ``performance.now()`` at which the page had the block's last sample), then mono int16
  little-endian samples.

:class:`MicInput` turns them into the audio-block dicts of :mod:`kagura.nodes.audio.stream`
for the live loop (the ``view.microphone`` node): one block per loop frame with what has
arrived. The block stream is continuous on one sample clock, so the live singing predictor
never sees a gap: while no microphone is on (none yet, the track ended, the page closed, or
no samples for ``stall_s``), silence fills the clock up to the loop's time, and a microphone
that comes back continues from there.

At once: a consumer (the live singing predictor) attached with :meth:`MicInput.attach` gets
every sample as a block of its own the moment it is on the clock (a page's message on the
server's thread, silence in the loop's :meth:`MicInput.take`), instead of waiting for the next
loop frame: a face frame then leaves as soon as its audio is complete (docs/live_view.md,
"Latency"). Each sample reaches the consumer once, in clock order: the loop's blocks after
the attach carry the index of the last block the consumer had, which the consumer skips.

Bounds (a page is a client like any other): a message is at most
:data:`kagura.nodes.view.server.MAX_MESSAGE` bytes (the server's ``max_size``); one page is
the microphone at a time (the last to say "on"); the bytes accepted per second are bounded
by a token bucket of ``max_rate`` times real time at the announced rate (the rest is
dropped and counted); the samples waiting for the loop are bounded by ``max_buffer_s`` (the
oldest dropped and counted: a loop that stalls does not grow memory).
"""
from __future__ import annotations

import json
import struct
import threading
import time
from collections import deque

import numpy as np

__all__ = ["MicInput", "HEADER", "encode_block"]

#: binary message header: block number (uint32), page time of the block's last sample (float64 ms)
HEADER = struct.Struct("<Id")
#: the sample rates a page may announce
RATES = (8000, 192000)


def encode_block(seq: int, page_ms: float, samples) -> bytes:
    """One binary microphone message as the page sends it (tests and tools speak it with this).

    Parameters
    ----------
    seq : int
    page_ms : float
        page time (ms) of the block's last sample.
    samples : np.ndarray [shape=(n,)]
        float samples in [-1, 1].
    """
    pcm = np.clip(np.rint(np.asarray(samples, dtype=np.float64) * 32767.0), -32768, 32767).astype("<i2")
    return HEADER.pack(int(seq) & 0xFFFFFFFF, float(page_ms)) + pcm.tobytes()


class MicInput:
    """The microphone's samples from the page, as a continuous stream of audio blocks.

    Parameters
    ----------
    sr : int
        rate of the blocks (the singing model's, 24 kHz by default).
    max_buffer_s : float
        seconds of samples kept for the loop at most.
    stall_s : float
        a microphone that sends nothing for this long counts as off (silence fills in). Long
        enough to ride out a busy machine's hiccups (a page's audio thread or the network
        held up for half a second): silence filled in while the samples are only late would
        push them later on the clock. A page that stops says so at once.
    max_rate : float
        bytes accepted per second, as a multiple of real time at the announced rate.
    at_once : bool
        offer :meth:`attach` in the blocks (``"attach"``), so the consumer takes the samples as
        they arrive; False: the blocks of :meth:`take` alone, at the loop's frames.
    """

    def __init__(self, sr: int = 24000, *, max_buffer_s: float = 2.0, stall_s: float = 1.0, max_rate: float = 2.0,
                 at_once: bool = True):
        self.sr, self.max_buffer_s, self.stall_s, self.max_rate = int(sr), float(max_buffer_s), float(stall_s), float(max_rate)
        self.at_once = bool(at_once)
        self._lock = threading.Lock()
        self._owner = None          # the client id that is the microphone now
        self._in_sr = None
        self._resampler = None
        self._pending: deque = deque()  # float32 arrays at self.sr, oldest first
        self._n_pending = 0
        self._last_rx = 0.0         # monotonic time of the last accepted samples
        self._tokens = 0.0
        self._tokens_t = 0.0
        self._sent = 0              # samples handed to the loop (the stream's sample clock)
        self._marks: deque = deque(maxlen=2048)  # (first, end sample on the clock, page ms) per received block
        self._index = 0
        self._consumers: list = []  # attach(): fed every sample as it reaches the clock
        self._feed = threading.Lock()  # the consumer's blocks in clock order, across threads
        self._loop_offset = 0.0     # perf_counter() - loop time, as of the last take
        self.counts = {"blocks": 0, "bytes": 0, "dropped_rate": 0, "dropped_buffer": 0, "bad": 0,
                       "silence_samples": 0, "starts": 0, "stops": 0}

    @property
    def max_bytes_per_s(self) -> int:
        """Bytes per second one page may send at the most common top rate (48 kHz int16)."""
        return int(self.max_rate * 48000 * 2)

    @property
    def on(self) -> bool:
        """A page is the microphone and its samples are flowing."""
        with self._lock:
            return self._live(time.monotonic())

    def _live(self, now: float) -> bool:
        return self._owner is not None and (now - self._last_rx) < self.stall_s

    def stats(self) -> dict:
        with self._lock:
            return {**self.counts, "on": self._live(time.monotonic()), "sr_in": self._in_sr,
                    "pending_s": round(self._n_pending / self.sr, 3)}

    # ------------------------------------------------------------------ the server's side
    def receive(self, client, msg) -> bool:
        """Take one WebSocket message from a page; returns whether that page is the microphone."""
        with self._feed:
            ours, block = self._receive(client, msg)
            if block is not None:
                for fn in self._consumers:
                    fn(block)
        return ours

    def _receive(self, client, msg):
        now = time.monotonic()
        with self._lock:
            if isinstance(msg, str):
                try:
                    d = json.loads(msg)
                    state = d.get("mic") if isinstance(d, dict) else None
                except ValueError:
                    state = None
                if state == "on":
                    sr = d.get("sr")
                    if not isinstance(sr, (int, float)) or not RATES[0] <= sr <= RATES[1]:
                        self.counts["bad"] += 1
                        return self._owner == client, None
                    self._start(client, int(sr), now)
                elif state == "off" and self._owner == client:
                    self._stop()
                elif state is None:
                    self.counts["bad"] += 1
                return self._owner == client, None
            if self._owner != client:
                return False, None
            if len(msg) < HEADER.size or (len(msg) - HEADER.size) % 2:
                self.counts["bad"] += 1
                return True, None
            # token bucket: a page sending faster than max_rate x real time loses the excess
            self._tokens = min(self._tokens + (now - self._tokens_t) * self.max_rate * 2 * self._in_sr,
                               self.max_rate * 2 * self._in_sr)
            self._tokens_t = now
            if len(msg) > self._tokens:
                self.counts["dropped_rate"] += 1
                return True, None
            self._tokens -= len(msg)
            _, page_ms = HEADER.unpack_from(msg)
            y = np.frombuffer(msg, dtype="<i2", offset=HEADER.size).astype(np.float32)
            y *= np.float32(1 / 32768)   # a power of two: the same values as a division, no second array
            if self._resampler is not None:
                y = self._resampler.resample_chunk(y)
            self.counts["blocks"] += 1
            self.counts["bytes"] += len(msg)
            self._last_rx = now
            if not len(y):
                return True, None
            start = self._sent + self._n_pending
            self._append(y)
            self._marks.append((start, start + len(y), float(page_ms)))
            return True, self._block_for_consumer(y, start, time.perf_counter() - self._loop_offset)

    def _start(self, client, sr: int, now: float) -> None:
        self._owner, self._in_sr = client, sr
        self._resampler = None
        if sr != self.sr:
            import soxr

            self._resampler = soxr.ResampleStream(sr, self.sr, 1, dtype="float32", quality="HQ")
        self._tokens, self._tokens_t, self._last_rx = self.max_rate * 2 * sr * 0.25, now, now
        self.counts["starts"] += 1

    def _stop(self) -> None:
        self._owner = None
        self.counts["stops"] += 1

    def detach(self, client) -> None:
        """The page's connection closed: if it was the microphone, the microphone is off."""
        with self._lock:
            if self._owner == client:
                self._stop()

    def detach_all(self) -> None:
        with self._lock:
            if self._owner is not None:
                self._stop()

    def _append(self, y: np.ndarray) -> None:
        self._pending.append(y)
        self._n_pending += len(y)
        limit = int(self.max_buffer_s * self.sr)
        while self._n_pending > limit and len(self._pending) > 1:
            old = self._pending.popleft()
            self._n_pending -= len(old)
            self.counts["dropped_buffer"] += len(old)
            if not self._consumers:
                # lost, not delayed: the loop stalled; the later samples move up on the clock,
                # so the page times marked on it no longer hold
                self._marks.clear()
            else:
                # the consumer had them: they stay on the clock, only the loop's blocks (the
                # take's WAV) lose them
                self._sent += len(old)

    def _block_for_consumer(self, y: np.ndarray, start: int, arrived: float) -> dict | None:
        if not self._consumers:
            return None
        block = {"samples": y, "sr": self.sr, "t0": start / self.sr, "index": self._index, "wrap_at": None,
                 "end": False, "source": "microphone", "arrived": arrived}
        self._index += 1
        return block

    def attach(self, consumer) -> None:
        """Feed `consumer(block)` every sample as it reaches the clock (module doc, "At once").

        Call it once the consumer has had the block of the last :meth:`take`: the samples that
        arrived since go to it at once, then each page message's on the server's thread and the
        silence :meth:`take` fills in on the loop's. A block dict is that of :meth:`take` plus
        ``arrived``, the loop time (s) at which its samples came. `consumer` must not raise
        (it runs on the server's thread) and must not write into the samples' array. Several
        consumers may attach (each one once); None detaches them all.
        """
        with self._feed:
            with self._lock:
                if consumer is None:
                    self._consumers = []
                    return
                if consumer in self._consumers:
                    return
                y = None
                if self._n_pending:
                    y = np.concatenate(self._pending) if len(self._pending) > 1 else self._pending[0]
                # the index of a block only the newcomer gets: the others skip nothing they lack
                block = None if y is None else {"samples": y, "sr": self.sr, "t0": self._sent / self.sr,
                                                "index": self._index - 1 if self._consumers else self._index,
                                                "wrap_at": None, "end": False, "source": "microphone",
                                                "arrived": time.perf_counter() - self._loop_offset}
                if block is not None and not self._consumers:
                    self._index += 1
                self._consumers.append(consumer)
            if block is not None:
                consumer(block)

    # ------------------------------------------------------------------ the loop's side
    def take(self, now: float) -> dict:
        """The audio block of what arrived since the last call (kagura.nodes.audio.stream).

        Parameters
        ----------
        now : float
            the loop's time (s): while no microphone is on, silence fills the sample clock
            up to it.

        With consumers attached, the silence goes to them first and the block's ``index`` is
        that of their last block (they have its samples); without, each call has its own index.
        With ``at_once`` the block carries ``attach``.
        """
        with self._feed:
            with self._lock:
                self._loop_offset = time.perf_counter() - now
                silence = None
                if not self._live(time.monotonic()):
                    start = self._sent + self._n_pending
                    gap = int(round(now * self.sr)) - start
                    if gap > 0:
                        z = np.zeros(gap, dtype=np.float32)
                        self._append(z)
                        self.counts["silence_samples"] += gap
                        silence = self._block_for_consumer(z, start, now)
                y = np.concatenate(self._pending) if len(self._pending) > 1 else (
                    self._pending[0] if self._pending else np.zeros(0, dtype=np.float32))
                self._pending.clear()
                self._n_pending = 0
                t0 = self._sent / self.sr
                self._sent += len(y)
                if not self._consumers:
                    index = self._index
                    self._index += 1
                else:
                    index = self._index - 1   # the consumers' last block: they have these samples
                block = {"samples": y, "sr": self.sr, "t0": t0, "index": index, "wrap_at": None,
                         "end": False, "source": "microphone"}
                if self.at_once:
                    block["attach"] = self.attach
            if silence is not None:
                for fn in self._consumers:
                    fn(silence)
            return block

    def page_ms(self, t: float) -> float | None:
        """The page time (ms) at which the page had the sample at stream time `t` (s); None
        when that sample was silence filled in or is older than the marks kept."""
        s = t * self.sr
        with self._lock:
            for start, end, ms in reversed(self._marks):
                if start <= s < end:
                    return ms - (end - 1 - s) / self.sr * 1000.0
                if end <= s:
                    return None
        return None
