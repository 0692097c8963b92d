"""OSC out: the live show's pose, decks, beat and face as one OSC bundle a frame over UDP.

The names follow the VMC protocol (Virtual Motion Capture, https://protocol.vmc.info/), which
VTuber tools (VSeeFace, VMC, Warudo, VNyan) and engine plug-ins (Unity EVMC4U, Unreal VMC4UE)
receive; kagura's own state goes under ``/kagura/``. The addresses are listed in docs/live.md.

Coordinates: kagura is Y-up right-handed in metres (as USD); VMC is Unity's Y-up left-handed
frame, so x is mirrored: a position ``(x, y, z)`` is sent as ``(-x, y, z)`` and a rotation
``(w, x, y, z)`` as ``(x, -y, -z, w)`` (xyzw: the axis of a rotation is a pseudovector, so
mirroring x negates its y and z).

The encoder is kagura's own (struct, with each bone's address, type tags and name encoded
once): python-osc's builders take 16 ms for the 80 messages of one frame, a whole 60 Hz frame,
where this takes well under a millisecond. ``tests/live/test_osc.py`` checks the datagrams
are byte for byte python-osc's and parses them with python-osc's server.
"""
from __future__ import annotations

import socket
import struct

import numpy as np

from kagura.nodes.core import quat
from kagura.runner.errors import InputError

__all__ = ["VMC_PORT", "UNITY_BONES", "osc_string", "osc_message", "osc_bundle", "parse_destination",
           "local_transforms", "to_unity", "OscSender", "frame_messages"]

#: the VMC protocol's usual receiving port (VSeeFace, EVMC4U)
VMC_PORT = 39539

#: BVH-style joint names (kagura's demo rig, CMU, Bandai) -> Unity HumanBodyBones, the names
#: VMC receivers look bones up by; other names are sent as the rig spells them
UNITY_BONES = {
    "Hips": "Hips", "Spine": "Spine", "Spine1": "Chest", "Chest": "Chest", "Spine2": "UpperChest",
    "UpperChest": "UpperChest", "Neck": "Neck", "Head": "Head",
    **{f"{s}{a}": f"{s}{b}" for s in ("Left", "Right") for a, b in (
        ("Shoulder", "Shoulder"), ("Arm", "UpperArm"), ("UpperArm", "UpperArm"), ("ForeArm", "LowerArm"),
        ("LowerArm", "LowerArm"), ("Hand", "Hand"), ("UpLeg", "UpperLeg"), ("UpperLeg", "UpperLeg"),
        ("Leg", "LowerLeg"), ("LowerLeg", "LowerLeg"), ("Foot", "Foot"), ("Toe", "Toes"), ("ToeBase", "Toes"),
        ("Toes", "Toes"))},
}

#: OSC time tag "immediately"
_IMMEDIATELY = struct.pack(">Q", 1)


def osc_string(s: str) -> bytes:
    """An OSC-string: UTF-8, NUL-terminated, padded with NULs to a multiple of 4 bytes."""
    b = s.encode("utf-8")
    return b + b"\0" * (4 - len(b) % 4)


def osc_message(address: str, *args) -> bytes:
    """One OSC message; args are str (s), bool or int (i, 32-bit) and float (f, 32-bit)."""
    tags, data = ",", []
    for a in args:
        if isinstance(a, str):
            tags += "s"
            data.append(osc_string(a))
        elif isinstance(a, (bool, int, np.integer)):
            tags += "i"
            data.append(struct.pack(">i", int(a)))
        else:
            tags += "f"
            data.append(struct.pack(">f", float(a)))
    return osc_string(address) + osc_string(tags) + b"".join(data)


def osc_bundle(messages: list[bytes]) -> bytes:
    """An OSC bundle of encoded messages, time tag "immediately"."""
    parts = [b"#bundle\0", _IMMEDIATELY]
    for m in messages:
        parts.append(struct.pack(">i", len(m)))
        parts.append(m)
    return b"".join(parts)


def parse_destination(spec: str) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1) -> (host, port); InputError if malformed."""
    host, _, port = spec.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 0 < p < 65536:
        raise InputError(f"live.osc_out to: {spec!r} is not HOST:PORT (e.g. 127.0.0.1:{VMC_PORT})")
    return host or "127.0.0.1", p


def local_transforms(parents, world_pos: np.ndarray, local_rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's position in its parent's frame, from world positions and local rotations.

    Parameters
    ----------
    parents : sequence of int, (J,)
        Parent index per joint, -1 for the root; parents come before children.
    world_pos : (J, 3) float
        Joint positions in the world (the mixer frame's ``mix``).
    local_rot : (J, 4) float
        Rotations relative to the parent, wxyz (the root's is its world rotation).

    Returns
    -------
    pos : (J, 3) float
        ``R_parent^-1 (p_j - p_parent)`` (FK inverted, seed eq. 5.1's forward kinematics);
        the root's world position.
    rot : (J, 4) float
        ``local_rot`` unchanged.
    """
    J = len(parents)
    world_rot = np.empty((J, 4))
    for j, p in enumerate(parents):
        world_rot[j] = local_rot[j] if p < 0 else quat.mul(world_rot[p], local_rot[j])
    par = np.asarray(parents)
    pos = np.array(world_pos, dtype=float)
    child = par >= 0
    pos[child] = quat.rotate(quat.conj(world_rot[par[child]]), world_pos[child] - world_pos[par[child]])
    return pos, np.asarray(local_rot, dtype=float)


def to_unity(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(J, 3) positions and (J, 4) wxyz rotations -> (J, 7) VMC rows: px py pz qx qy qz qw, x mirrored."""
    out = np.empty((len(pos), 7))
    out[:, 0] = -pos[:, 0]
    out[:, 1:3] = pos[:, 1:3]
    out[:, 3] = rot[:, 1]
    out[:, 4] = -rot[:, 2]
    out[:, 5] = -rot[:, 3]
    out[:, 6] = rot[:, 0]
    return out


class OscSender:
    """One UDP socket and the per-name message prefixes: a frame's bundle costs O(bones + shapes).

    Parameters
    ----------
    host, port : str, int
        Destination. Nobody listening costs nothing: UDP is fire and forget.
    max_datagram : int
        A bundle larger than this is split into several (each a whole bundle), so a big rig
        never exceeds what the receiver reads (65,507 bytes over IPv4, less for some tools).
    """

    def __init__(self, host: str, port: int, max_datagram: int = 8192):
        self.addr = (host, int(port))
        fam = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        # the show never waits on the network: a full send buffer drops the frame, counted
        self.sock.setblocking(False)
        self.max_datagram = int(max_datagram)
        self._prefix = {}
        self.sent = self.dropped = self.datagrams = 0

    def prefix(self, address: str, name: str, n_floats: int) -> bytes:
        """Address, type tags and the name argument of a "name + n floats" message, encoded once."""
        key = (address, name, n_floats)
        p = self._prefix.get(key)
        if p is None:
            p = self._prefix[key] = osc_string(address) + osc_string(",s" + "f" * n_floats) + osc_string(name)
        return p

    def named_rows(self, address: str, names, rows: np.ndarray) -> list[bytes]:
        """One message per row: ``address name row...`` (rows (n, k) float, sent as 32-bit floats)."""
        k = rows.shape[1]
        data = np.ascontiguousarray(rows, dtype=">f4").tobytes()
        step = 4 * k
        return [self.prefix(address, n, k) + data[i * step:(i + 1) * step] for i, n in enumerate(names)]

    def send(self, messages: list[bytes]) -> None:
        """Send the messages as one bundle, or as few bundles of at most max_datagram bytes."""
        groups, cur, size = [], [], 16
        for m in messages:
            if cur and size + 4 + len(m) > self.max_datagram:
                groups.append(cur)
                cur, size = [], 16
            cur.append(m)
            size += 4 + len(m)
        if cur:
            groups.append(cur)
        for g in groups:
            try:
                self.sock.sendto(osc_bundle(g), self.addr)
                self.datagrams += 1
            except (BlockingIOError, ConnectionRefusedError):
                self.dropped += 1
                return
        self.sent += 1

    def close(self) -> None:
        self.sock.close()


def frame_messages(sender: OscSender, frame: dict | None, face: dict | None, clock: dict | None,
                   names: list[str] | None, max_shapes: int) -> list[bytes]:
    """The OSC messages of one frame (addresses in docs/live.md); the inputs that are None are left out.

    Parameters
    ----------
    frame : dict or None
        motion.live_mixer's frame: joints, parents, mix (J, 3) m, pose.rotations (n, J, 4)
        wxyz (the last is this frame's), master {bpm, beat}, decks, crossfader.
    face : dict or None
        face.live_predict's frame: weights {ARKit name: value}; at most `max_shapes` are sent.
    clock : dict or None
        live.midi_clock's clock: bpm and beat of the DJ's clock (None while unheard).
    names : list of str or None
        Bone names to send for the frame's joints (UNITY_BONES applied), cached by the caller.
    """
    out = []
    t = None
    if frame is not None:
        t = float(frame["t"])
        pos, rot = local_transforms(frame["parents"], np.asarray(frame["mix"]),
                                    np.asarray(frame["pose"]["rotations"])[-1])
        rows = to_unity(pos, rot)
        # the avatar's root stays at the stage origin; the hips carry the world placement
        out.append(sender.prefix("/VMC/Ext/Root/Pos", "root", 7) + struct.pack(">7f", 0, 0, 0, 0, 0, 0, 1))
        out += sender.named_rows("/VMC/Ext/Bone/Pos", names, rows)
        m = frame["master"]
        out.append(osc_message("/kagura/bpm", m["bpm"]))
        out.append(osc_message("/kagura/beat", m["beat"]))
        out.append(osc_message("/kagura/crossfader", frame["crossfader"]))
        for name, d in frame["decks"].items():
            out.append(osc_message("/kagura/deck", name, d["clip"] or "", d["playing"], d["synced"],
                                   d["speed"], d["weight"], d["beat"], d["bpm"]))
    if clock is not None and clock.get("bpm") is not None:
        out.append(osc_message("/kagura/clock", clock["bpm"], -1.0 if clock.get("beat") is None else clock["beat"]))
    if face is not None and face.get("weights"):
        w = face["weights"]
        keys = list(w)[:max_shapes]
        out += sender.named_rows("/VMC/Ext/Blend/Val", keys, np.array([[w[k]] for k in keys], dtype=float))
        out.append(osc_message("/VMC/Ext/Blend/Apply"))
    if out:
        out.insert(0, osc_message("/VMC/Ext/OK", 1))
        if t is not None:
            out.insert(1, osc_message("/VMC/Ext/T", t))
    return out
