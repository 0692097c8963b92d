"""The live singing face (seed chapter 4; its future work: "real-time control of singing animation").

:class:`LiveFacePredictor` turns audio blocks (:mod:`kagura.nodes.audio.stream`) into face
frames with :class:`kagura.nodes.face.singing.StreamingSingingPredictor`, whose frames equal
the offline prediction of the same audio; :class:`FaceRecording` collects the frames of a
performance for the one singing-face USD writer. Both are plain classes; the live nodes in
``nodes.py`` are thin declarations over them.

A face frame is a plain dict::

    {"index": int or None, "t": float or None, "song_t": float or None, "fps": float,
     "weights": {ARKit blendshape name: value in [0, 1]},
     "head": {"yaw": deg, "pitch": deg, "roll": deg},
     "head_wxyz": [w, x, y, z],          # the same rotation, R = Ry(yaw) Rx(pitch) Rz(roll)
     "latency_s": float or None,
     "frames": [face frames made by this block, oldest first, without a "frames" key]}

``t`` is the frame's performance time (``index / fps`` on the audio's sample clock; a looping
file keeps counting), ``song_t`` its time in the song (restarts when a file loops).
``latency_s`` is the audio-to-face latency: the loop time at which the frame came out minus
``t``; it is at least the stream's :attr:`StreamingSingingPredictor.latency_s` (4 frames of
delta look-ahead and half an analysis window: 0.155 s at 30 fps and 24 kHz) plus up to one
loop frame of block quantisation. Before the first frame the dict is the neutral face with
``index``, ``t`` and ``latency_s`` set to None.

At once: a block that offers ``attach`` (the page microphone's, :mod:`kagura.nodes.view.mic`)
gets the predictor attached to its source after it, and from then on the source pushes its
samples into :meth:`LiveFacePredictor.arrive` as they come, on its own thread: a face frame
is computed the moment its audio is complete, not at the next loop frame (up to 16.7 ms
later at 60 Hz), and handed at once to the subscribers (:meth:`LiveFacePredictor.subscribe`: the
view, which sends it to the pages). The loop's ticks still output every frame, once, in
order (for the recorder); the audio and the frames are the same, only when they are
computed changes. The tick's dict carries ``subscribe`` for that.
"""
from __future__ import annotations

import threading

import numpy as np

from kagura.runner.errors import InputError
from .arkit import HEAD_CHANNELS
from .headpose import yaw_pitch_roll_to_quat
from .singing import StreamingSingingPredictor, model_parts, output_channels

__all__ = ["LiveFacePredictor", "FaceRecording", "neutral_frame", "warm_up"]

_HEAD_KEYS = ("yaw", "pitch", "roll")


def _split_channels(channels):
    head = [channels.index(h) for h in HEAD_CHANNELS] if all(h in channels for h in HEAD_CHANNELS) else None
    weights = [i for i, c in enumerate(channels) if c not in HEAD_CHANNELS]
    return weights, head


def neutral_frame(channels, fps: float) -> dict:
    """The face frame before any prediction: every weight 0, head straight."""
    return {"index": None, "t": None, "song_t": None, "fps": float(fps),
            "weights": {c: 0.0 for c in channels if c not in HEAD_CHANNELS},
            "head": dict.fromkeys(_HEAD_KEYS, 0.0), "head_wxyz": [1.0, 0.0, 0.0, 0.0],
            "latency_s": None, "frames": []}


def warm_up(features: dict | None = None, *, threads: int = 1) -> None:
    """Pay the first-call costs of a live predictor before the loop starts.

    Importing torch, librosa (mel filters) and scipy.signal, building the filters and torch's
    first LSTM pass take about 1.5 s together: in the first tick they would stall the loop
    and drop a second and a half of frames. The live node calls this from its constructor,
    which runs before the first frame; the model is not known yet, so the default feature
    configuration (or `features`) and a throwaway network are used.
    """
    import torch

    from ..audio.features import FeatureConfig, VoiceFeatureStream
    from . import lstm as _lstm

    cfg = FeatureConfig(**(features or {}))
    VoiceFeatureStream(cfg).push(np.zeros(int(0.3 * cfg["sr"]), dtype=np.float32))
    net = _lstm.build_network(8, 2, hidden=8, layers=1)
    with _lstm.torch_settings(threads, deterministic=None), torch.inference_mode():
        net(torch.zeros((1, 2, 8)))


class LiveFacePredictor:
    """Face frames from audio blocks as they arrive.

    Parameters
    ----------
    model : dict or Model
        a singing-face model (:func:`kagura.nodes.face.singing.train_singing`).
    song : SongInfo
        the song being sung (score or estimate); known ahead, like the offline predictor's.
    threads : int
        torch threads of a windowed model's per-block network pass (1 leaves the other core to
        the loop); a stateful model's frame is one numpy LSTM step per layer, no torch call.
    """

    def __init__(self, model, song, *, threads: int = 1):
        self.model, self.song, self.threads = model, song, int(threads)
        config, _ = model_parts(model)
        self.sr = int(config["features"].get("sr", 24000))
        self.fps = float(config["fps"])
        self.channels = output_channels(config)
        self._w_idx, self._h_idx = _split_channels(self.channels)
        self._w_names = [self.channels[i] for i in self._w_idx]
        self._stream = StreamingSingingPredictor(model, song, threads=self.threads)
        self._stream_t0 = 0.0      # performance time of the current stream's song time 0
        self._stream_first = 0     # global index of the current stream's frame 0
        self._n = 0                # frames emitted so far (global index of the next one)
        self._last_block = -1
        self._ended = False
        self.latest = neutral_frame(self.channels, self.fps)
        # arrive() runs on the source's thread, push() on the loop's
        self._lock = threading.Lock()
        self._outbox: list[dict] = []     # frames made by arrive() that no tick has output yet
        self._listeners: list = []
        self._attached = False
        self._error: BaseException | None = None

    @property
    def latency_s(self) -> float:
        """The stream's own latency (s): frame time to the moment its audio is complete."""
        return self._stream.latency_s

    def push(self, block: dict, t: float) -> dict:
        """Feed one audio block at loop time `t` (s); returns the newest face frame (module doc)
        with every frame made since the last call, :meth:`arrive`'s included.

        A block already seen (same ``index``) adds nothing, so a source that repeats its last
        output does not double the audio. A block with ``attach`` attaches :meth:`arrive` to
        its source (module doc, "At once"). An error in :meth:`arrive` is raised here.
        """
        with self._lock:
            if self._error is not None:
                e, self._error = self._error, None
                raise e
            out = self._outbox + self._feed(block, t)
            self._outbox = []
            if out:
                self.latest = {**out[-1], "frames": out}
            face = {**self.latest, "frames": out, "subscribe": self.subscribe}
            attach = None if block is None or self._attached else block.get("attach")
            self._attached = self._attached or attach is not None
        if attach is not None:
            attach(self.arrive)
        return face

    def arrive(self, block: dict) -> None:
        """Feed a block the moment its samples came (``block["arrived"]``, loop s), from any
        thread; the frames it completes go to the subscribers at once and to the next
        :meth:`push`'s output. Raises nothing: an error (its own or a subscriber's) waits for
        the next :meth:`push`."""
        with self._lock:
            if self._error is not None:
                return
            try:
                out = self._feed(block, float(block.get("arrived", 0.0)))
            except Exception as e:  # noqa: BLE001 - raised in the loop, which names the node
                self._error = e
                return
            if not out:
                return
            self._outbox += out
            self.latest = face = {**out[-1], "frames": out}
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(face)
            except Exception as e:  # noqa: BLE001 - the source's thread must go on; the loop raises it
                with self._lock:
                    self._error = self._error or e

    def subscribe(self, fn) -> None:
        """Call `fn(frame)` with the newest face frame (its ``frames`` the new ones) each time
        :meth:`arrive` completes frames, on the thread that delivered the audio."""
        with self._lock:
            if fn not in self._listeners:
                self._listeners.append(fn)

    def _feed(self, block: dict, t: float) -> list[dict]:
        """The frames one block completes (the caller holds the lock)."""
        if block is None or block.get("index", 0) <= self._last_block or self._ended:
            return []
        self._last_block = int(block.get("index", self._last_block + 1))
        sr = int(block.get("sr", self.sr))
        if sr != self.sr:
            raise InputError(f"audio block {self._last_block} from {block.get('source') or 'the source'} is at "
                             f"{sr} Hz; the model expects {self.sr} Hz (set the source's sr to {self.sr})")
        y = np.asarray(block["samples"], dtype=np.float32)
        out = []
        wrap = block.get("wrap_at")
        if wrap is not None:
            # a looping file starts over: finish this pass of the song, then a fresh stream
            out += self._frames(*self._stream.push(y[:wrap]), t)
            out += self._frames(*self._stream.flush(), t)
            self._stream_first = self._n
            self._stream_t0 = float(block["t0"]) + wrap / sr
            self._stream = StreamingSingingPredictor(self.model, self.song, threads=self.threads)
            y = y[wrap:]
        out += self._frames(*self._stream.push(y), t)
        if block.get("end"):
            out += self._frames(*self._stream.flush(), t)
            self._ended = True
        return out

    def finish(self, t: float) -> dict:
        """End the performance at loop time `t`: flush the stream's look-ahead.

        The last frames (about the stream's latency) come from the audio heard so far, as at
        the end of a file, instead of being lost when a show stops by duration or Ctrl-C.
        Returns the frame dict with those frames and those :meth:`arrive` made since the last
        :meth:`push` (``frames`` empty when already ended); later arrivals add nothing.
        """
        with self._lock:
            out, self._outbox = self._outbox, []
            if not self._ended:
                self._ended = True
                out += self._frames(*self._stream.flush(), t)
            if out:
                self.latest = {**out[-1], "frames": out}
                return self.latest
            return {**self.latest, "frames": []}

    def _frames(self, first: int, values: np.ndarray, t: float) -> list[dict]:
        if not len(values):
            return []
        v = values.astype(np.float64)
        if self._h_idx is not None:
            angles = v[:, self._h_idx]
            quats = yaw_pitch_roll_to_quat(angles)
        out = []
        for k in range(len(v)):
            i = first + k
            song_t = i / self.fps
            ft = self._stream_t0 + song_t
            f = {"index": self._stream_first + i, "t": ft, "song_t": song_t, "fps": self.fps,
                 "weights": dict(zip(self._w_names, v[k, self._w_idx].tolist())),
                 "latency_s": float(t - ft)}
            if self._h_idx is not None:
                f["head"] = dict(zip(_HEAD_KEYS, angles[k].tolist()))
                f["head_wxyz"] = quats[k].tolist()
            else:
                f["head"], f["head_wxyz"] = dict.fromkeys(_HEAD_KEYS, 0.0), [1.0, 0.0, 0.0, 0.0]
            out.append(f)
        self._n = max(self._n, self._stream_first + first + len(v))
        return out


class FaceRecording:
    """The frames of a live performance, gathered for one USD stage.

    ``add(frame)`` takes the face frames (module doc) a live predictor outputs each tick and
    keeps every entry of their ``frames`` list once (by ``index``); :meth:`values` gives them
    as one array in frame order, ready for
    :func:`kagura.nodes.face.usdface.write_face_usd` (through the ``face.write_animation`` node).
    """

    def __init__(self):
        self.channels: list[str] | None = None
        self.fps: float | None = None
        self._rows: list[np.ndarray] = []
        self._next = 0
        self.latencies: list[float] = []

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, frame: dict) -> int:
        """Record the new frames of one tick's face frame; returns how many were new."""
        if not frame:
            return 0
        new = 0
        for f in frame.get("frames") or []:
            i = f["index"]
            if i < self._next:
                continue  # seen already (a repeated output)
            if i > self._next:
                raise InputError(f"face frame {i} arrived after frame {self._next - 1}: frames "
                                 f"{self._next}..{i - 1} are missing from the live predictor's output")
            if self.channels is None:
                self.channels = list(f["weights"]) + list(HEAD_CHANNELS)
                self.fps = float(f["fps"])
            row = [f["weights"].get(c, 0.0) for c in self.channels[:-3]] + [f["head"][k] for k in _HEAD_KEYS]
            self._rows.append(np.asarray(row, dtype=np.float32))
            if f.get("latency_s") is not None:
                self.latencies.append(float(f["latency_s"]))
            self._next += 1
            new += 1
        return new

    def values(self) -> np.ndarray:
        """The recorded frames [shape=(T, C), float32]: weights, then head yaw/pitch/roll (deg)."""
        if not self._rows:
            raise InputError("no face frames were recorded: the live loop stopped before the first frame "
                             "came out (the singing face lags the audio by about 0.16 s)")
        return np.stack(self._rows)
