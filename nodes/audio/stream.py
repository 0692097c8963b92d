"""Audio that arrives in blocks, for the live mode (seed chapter 4, "real-time control").

There is no sound card on kagura's build machines, so the live audio source every test can
run is a recording played back in real time: :class:`BlockPlayer` hands out, for each frame
of the live loop, the samples that "arrived" since the previous frame. An optional
sound-device input (:func:`open_input_device`) uses the ``sounddevice`` package where it is
installed; kagura does not depend on it or on PortAudio.

An audio block is a plain dict (the live loop passes dicts between live nodes without
registration or caching)::

    {"samples": float32 [shape=(n,)], "sr": int, "t0": float, "index": int,
     "wrap_at": int or None, "end": bool, "source": str}

``t0`` is the performance time (s) of the block's first sample, counted on the sample clock
from the start of the stream; ``index`` counts blocks from 0, so a consumer can ignore a block
it has already seen; ``wrap_at`` is the offset in ``samples`` where a looping file starts over
(the song restarts there); ``end`` marks the last block of a stream that does not loop.
"""
from __future__ import annotations

import numpy as np

from kagura.runner.errors import InputError

__all__ = ["BlockPlayer", "empty_block", "open_input_device", "DeviceInput"]


def empty_block(sr: int, *, t0: float = 0.0, index: int = 0, source: str = "") -> dict:
    """An audio block with no samples (the first frame of a stream: nothing has arrived yet)."""
    return {"samples": np.zeros(0, dtype=np.float32), "sr": int(sr), "t0": float(t0), "index": int(index),
            "wrap_at": None, "end": False, "source": source}


class BlockPlayer:
    """A recording played back in real time as audio blocks.

    ``block(t)`` returns the samples of the performance interval ``[t_prev, t)``, where
    ``t_prev`` is the time of the previous call: the samples a microphone would have delivered
    during one frame of the live loop. Sample boundaries are ``round(t * sr)`` on one sample
    clock, so blocks never overlap or drop a sample whatever the frame rate.

    Parameters
    ----------
    samples : np.ndarray [shape=(n,)]
        mono audio at `sr` Hz.
    sr : int
    loop : bool
        start over at the end instead of ending (``wrap_at`` marks the restart in a block).
    gain : float
        linear factor applied to every sample.
    name : str
        the block's ``source``.
    """

    def __init__(self, samples: np.ndarray, sr: int, *, loop: bool = False, gain: float = 1.0, name: str = ""):
        y = np.asarray(samples, dtype=np.float32).reshape(-1)
        if not len(y):
            raise InputError(f"{name or 'audio'}: no samples to play")
        self.samples = y * np.float32(gain) if gain != 1.0 else y
        self.sr, self.loop, self.name = int(sr), bool(loop), name
        self._sent = 0          # samples delivered so far (performance clock, loops included)
        self._index = 0
        self.ended = False      # the last block (end=True) has been delivered

    @property
    def duration(self) -> float:
        return len(self.samples) / self.sr

    def block(self, t: float) -> dict:
        """The samples that arrived by performance time `t` (s) since the previous call."""
        n = len(self.samples)
        upto = int(round(t * self.sr))
        if not self.loop:
            upto = min(upto, n)
        upto = max(upto, self._sent)
        start = self._sent
        wrap_at = None
        if self.loop:
            a, b = start % n, start % n + (upto - start)
            if b <= n:
                out = self.samples[a:b]
            else:
                # a block longer than the file (a frame rate below 1 / duration) would wrap
                # more than once: tile instead of slicing; wrap_at is the first restart
                out = self.samples[np.arange(start, upto) % n]
            if a == 0 and start > 0 and upto > start:
                wrap_at = 0          # the previous block ended exactly at the end of the file
            elif b > n:
                wrap_at = int(n - a)
        else:
            out = self.samples[start:upto]
        self._sent = upto
        end = (not self.loop) and upto >= n
        blk = {"samples": out, "sr": self.sr, "t0": start / self.sr, "index": self._index,
               "wrap_at": wrap_at, "end": bool(end and not self.ended), "source": self.name}
        self.ended = self.ended or end
        self._index += 1
        return blk


class DeviceInput:
    """Blocks from a sound-card input (``sounddevice``), the live counterpart of :class:`BlockPlayer`.

    The device's callback thread appends to a queue; ``block(t)`` drains it. ``t0`` counts
    samples received, so the performance clock is the device's sample clock.
    """

    def __init__(self, stream, queue, sr: int, name: str):
        self._stream, self._queue, self.sr, self.name = stream, queue, int(sr), name
        self._sent = 0
        self._index = 0
        self.ended = False

    def block(self, t: float) -> dict:  # noqa: ARG002 (the device, not t, decides what arrived)
        import queue as _q

        parts = []
        while True:
            try:
                parts.append(self._queue.get_nowait())
            except _q.Empty:
                break
        out = np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, dtype=np.float32)
        blk = {"samples": out, "sr": self.sr, "t0": self._sent / self.sr, "index": self._index,
               "wrap_at": None, "end": False, "source": self.name}
        self._sent += len(out)
        self._index += 1
        return blk

    def close(self) -> None:
        self._stream.stop()
        self._stream.close()


def open_input_device(device: str | int | None = None, *, sr: int = 24000, blocksize: int = 256) -> DeviceInput:
    """Open a sound-card input for live audio (mono, `sr` Hz), if the machine has one.

    Needs the optional ``sounddevice`` package and the PortAudio library; without either, or
    with no input device, raises InputError saying what is missing and what to use instead.
    """
    hint = "use audio.live_file to play a recording in real time instead"
    try:
        import sounddevice as sd
    except ImportError:
        raise InputError(f"no sound-device support: the optional package 'sounddevice' is not installed "
                         f"(pip install sounddevice; it needs the PortAudio library); {hint}") from None
    except OSError as exc:  # sounddevice raises OSError when libportaudio is missing
        raise InputError(f"no sound-device support: {exc}; {hint}") from None
    import queue as _q

    try:
        devices = [d for d in sd.query_devices() if d.get("max_input_channels", 0) > 0]
    except Exception as exc:  # PortAudio errors are plain exceptions with C messages
        raise InputError(f"cannot list audio devices ({exc}); {hint}") from None
    if not devices:
        raise InputError(f"no audio input devices on this machine; available: none; {hint}")
    q: _q.Queue = _q.Queue()

    def _callback(indata, frames, time, status):  # noqa: ARG001 (PortAudio's signature)
        q.put(indata[:, 0].copy())

    try:
        stream = sd.InputStream(device=device, channels=1, samplerate=sr, blocksize=blocksize, dtype="float32",
                                callback=_callback)
        stream.start()
    except Exception as exc:
        names = ", ".join(f"{d['index']}: {d['name']}" for d in devices)
        raise InputError(f"cannot open audio input {device!r} at {sr} Hz ({exc}); available: {names}") from None
    return DeviceInput(stream, q, sr, str(device if device is not None else "default"))
