"""The face on the view pages: what the live singing face sends to the browsers.

The pages draw the face next to the dancer (static/face.js): with a blendshape rig, its
front projection with the frame's weights applied (``v = n + sum_k w_k d_k``, the
blendshape model of seed eq. 3.1) and the head rotated by yaw, pitch and roll; without one,
bars of the ARKit weights. The rig goes to each page once (:func:`rig_message`); per frame
only the weights (1/1000 steps), the head angles and timing are sent (:func:`face_message`),
by :class:`FaceOut`: at each loop frame, and at once from a predictor that computes its frames
as the microphone's audio arrives (kagura.nodes.face.live, "At once").
"""
from __future__ import annotations

import json

import numpy as np

__all__ = ["FaceOut", "face_channels", "face_message", "rig_message"]


def face_channels(face: dict) -> list[str]:
    """The weight names of a live face frame (kagura.nodes.face.live), in the order frames send them."""
    return list((face or {}).get("weights") or {})


def face_message(face: dict, channels: list[str], *, mic: bool | None = None, page_ms: float | None = None,
                 neutral: bool = False) -> dict:
    """The per-frame face: ``{"i", "t", "w": [int weights x1000], "head": [yaw, pitch, roll deg],
    "mic", "cap", "lat"}``.

    Parameters
    ----------
    face : dict
        a live face frame (index, t, weights, head, latency_s).
    channels : list of str
        the weight order (:func:`face_channels` of the first frame).
    mic : bool or None
        whether the page microphone is on (None: the face listens to another source).
    page_ms : float or None
        the page time (ms) at which the performer's page had the audio of this frame's time:
        the page measures audio-in to face-out latency from it.
    neutral : bool
        send the neutral face instead of the frame's (the microphone stopped).
    """
    w = face.get("weights") or {}
    head = face.get("head") or {}
    if neutral:
        ws, hd = [0] * len(channels), [0.0, 0.0, 0.0]
    else:
        ws = np.rint(np.clip([w.get(c, 0.0) for c in channels], 0.0, 1.0) * 1000).astype(int).tolist()
        hd = [round(float(head.get(k, 0.0)), 2) for k in ("yaw", "pitch", "roll")]
    lat = face.get("latency_s")
    return {"i": face.get("index"), "t": None if face.get("t") is None else round(float(face["t"]), 4),
            "w": ws, "head": hd, "mic": mic, "cap": None if page_ms is None else round(page_ms, 2),
            "lat": None if lat is None else round(float(lat), 4)}


class FaceOut:
    """The live face to the pages of one view server (the ``view.dance`` node's face).

    :meth:`tick` takes the loop frame's face: it sends the channels and rig when they change
    and returns the frame's message; a face that offers ``subscribe`` (the live predictor's)
    is subscribed to, so each frame it makes between two loop frames goes out at once
    (:meth:`publish`, on the thread that delivered the audio). The server keeps the newest:
    a tick's face never undoes a newer one.

    Parameters
    ----------
    server : ViewServer
    """

    def __init__(self, server):
        self.server = server
        self.channels: list[str] = []
        self._key = None
        self._subscribed = None

    def tick(self, face: dict, rig=None) -> dict:
        """The message of the loop frame's `face` (:func:`face_message`); `rig`: its Rig or None."""
        channels = face_channels(face)
        if self._key != (channels, id(rig)):
            self._key, self.channels = (channels, id(rig)), channels
            self.server.set_face(channels, rig_message(rig, channels) if rig is not None else None)
        sub = face.get("subscribe")
        if sub is not None and sub != self._subscribed:
            self._subscribed = sub
            sub(self.publish)
        return self.message(face)

    def message(self, face: dict) -> dict:
        """:func:`face_message` with the microphone's state: the neutral face while it is off,
        and the page time of the frame's audio (``cap``) while it is on."""
        mic = self.server.mic
        on = None if mic is None else mic.on
        page_ms = None if mic is None or face.get("t") is None else mic.page_ms(face["t"])
        return face_message(face, self.channels, mic=on, page_ms=page_ms, neutral=on is False)

    def publish(self, face: dict) -> None:
        """Send `face` to the pages now (a subscriber of the live predictor)."""
        self.server.publish_face(self.message(face))


def rig_message(rig, channels: list[str], *, max_triangles: int = 6000) -> str:
    """The rig's front projection for the pages, as JSON (sent once).

    Coordinates are scaled so the neutral face spans [-1000, 1000] in its largest extent and
    sent as integers; ``x`` right, ``y`` up, ``z`` towards the viewer (the rig's own axes:
    kagura's rigs face +Z with Y up). Only the vertex offsets that move (over 1/1000 of the
    extent) are sent, per blendshape the frames name.

    Parameters
    ----------
    rig : Rig
    channels : list of str
        the frame's weight names; shapes of the rig not among them are left out.
    max_triangles : int
        a larger mesh is thinned to this many triangles (every k-th; the page fills each
        triangle on a 2D canvas per frame).

    Returns
    -------
    json : str
        ``{"n": V, "p": [3V ints], "tri": [3T ints], "pivot": [3 ints], "shapes": [[channel
        index, [vertex ids], [3 ints per id]], ...]}``.
    """
    p = np.asarray(rig.neutral.points, dtype=np.float64)
    tri = np.asarray(rig.neutral.triangles, dtype=np.int64).reshape(-1, 3)
    if len(tri) > max_triangles:
        tri = tri[:: int(np.ceil(len(tri) / max_triangles))]
    centre = (p.min(0) + p.max(0)) / 2
    scale = 1000.0 / max(float((p.max(0) - p.min(0)).max()) / 2, 1e-12)
    q = lambda a: np.rint(a * scale).astype(np.int64)  # noqa: E731
    neck = (rig.meta or {}).get("neck")
    pivot = q(np.asarray(neck, dtype=np.float64) - centre) if neck is not None else np.array([0, -1000, 0])
    shapes = []
    names = list(rig.names)
    for ci, c in enumerate(channels):
        if c not in names:
            continue
        d = q(np.asarray(rig.offsets[names.index(c)], dtype=np.float64))
        moving = np.flatnonzero(np.abs(d).max(1) >= 1)
        if len(moving):
            shapes.append([ci, moving.tolist(), d[moving].reshape(-1).tolist()])
    return json.dumps({"n": len(p), "p": q(p - centre).reshape(-1).tolist(), "tri": tri.reshape(-1).tolist(),
                       "pivot": pivot.tolist(), "shapes": shapes}, separators=(",", ":"))
