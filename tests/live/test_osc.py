"""OSC out (live.osc_out): datagrams byte for byte python-osc's, and a real UDP server
(python-osc's dispatcher and server on 127.0.0.1) receiving a `kagura live --fast` run of
graphs/dance_live.yaml with the OSC node switched on, and a face's ARKit weights."""
import socket
import subprocess
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.osc_server import ThreadingOSCUDPServer

from kagura.nodes.core import quat
from kagura.nodes.live.nodes import OscOut
from kagura.nodes.live.osc import (UNITY_BONES, OscSender, frame_messages, local_transforms, osc_bundle,
                                   osc_message, parse_destination)
from kagura.nodes.motion.demo import _JOINTS
from kagura.runner.errors import InputError
from kagura.runner.spec import load_graph
from tests.support.warm import warm_cache

REPO = Path(__file__).resolve().parents[2]
GRAPH = REPO / "graphs" / "dance_live.yaml"


class Receiver:
    """python-osc's UDP server on 127.0.0.1 in a thread: every message, with the datagram it came in."""

    def __init__(self):
        self.got = []            # (address, args)
        self.lock = threading.Lock()
        d = Dispatcher()
        d.set_default_handler(self._on)
        self.server = ThreadingOSCUDPServer(("127.0.0.1", 0), d)
        # a --fast run sends 60 frames in well under a second: room for all of them
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _on(self, address, *args):
        with self.lock:
            self.got.append((address, args))

    def close(self):
        self.server.shutdown()
        self.server.server_close()


def test_the_encoder_is_byte_for_byte_python_osc():
    b = OscBundleBuilder(IMMEDIATELY)
    m = OscMessageBuilder("/VMC/Ext/Bone/Pos")
    m.add_arg("LeftUpperArm", "s")
    for v in (0.1, -2.5, 3.0, 0.0, 0.70710677, 0.0, 0.70710677):
        m.add_arg(v, "f")
    b.add_content(m.build())
    for addr, args, tags in (("/kagura/deck", ("A", "bounce", True, False, 1.0, 0.5, 12.25, 120.0), "ssiiffff"),
                             ("/VMC/Ext/Blend/Apply", (), ""), ("/VMC/Ext/OK", (1,), "i")):
        mm = OscMessageBuilder(addr)
        for a, t in zip(args, tags):
            mm.add_arg(int(a) if t == "i" else a, t)
        b.add_content(mm.build())
    want = b.build().dgram
    s = OscSender("127.0.0.1", 9)
    rows = np.array([[0.1, -2.5, 3.0, 0.0, 0.70710677, 0.0, 0.70710677]])
    mine = s.named_rows("/VMC/Ext/Bone/Pos", ["LeftUpperArm"], rows) + [
        osc_message("/kagura/deck", "A", "bounce", True, False, 1.0, 0.5, 12.25, 120.0),
        osc_message("/VMC/Ext/Blend/Apply"), osc_message("/VMC/Ext/OK", 1)]
    s.close()
    assert osc_bundle(mine) == want


def test_destinations_and_the_off_switch():
    assert parse_destination("127.0.0.1:39539") == ("127.0.0.1", 39539)
    assert parse_destination("9000") == ("127.0.0.1", 9000)
    for bad in ("127.0.0.1", "host:0", "host:70000", "host:x"):
        with pytest.raises(InputError, match="HOST:PORT"):
            parse_destination(bad)
    # the DanceDJ graph ships with OSC off: its node is built with no destination
    assert yaml.safe_load(GRAPH.read_text())["params"]["osc"]["default"] == ""
    node = load_graph(GRAPH, {"view_port": 0}).nodes["osc"]
    assert node.params["to"] == ""
    off = OscOut(to="")
    assert off.sender is None and off.tick(0.0, [], frame=None) == 0


def test_local_transforms_invert_forward_kinematics():
    rng = np.random.default_rng(0)
    parents = [-1, 0, 1, 1, 3]
    offsets = rng.normal(size=(5, 3))
    rot = quat.normalize(rng.normal(size=(5, 4)))
    world_rot, world = np.empty((5, 4)), np.empty((5, 3))
    for j, p in enumerate(parents):
        world_rot[j] = rot[j] if p < 0 else quat.mul(world_rot[p], rot[j])
        world[j] = offsets[j] if p < 0 else world[p] + quat.rotate(world_rot[p], offsets[j])
    pos, r = local_transforms(parents, world, rot)
    assert np.abs(pos - offsets).max() < 1e-12
    assert np.array_equal(r, rot)


@pytest.fixture(scope="module")
def show(tmp_path_factory, dance_live_cache):
    """`kagura live graphs/dance_live.yaml --fast --frames 120 --set osc=...` in its own process
    (its cache holds the batch part already: the session's, copied)."""
    tmp = tmp_path_factory.mktemp("osc")
    warm_cache(dance_live_cache, tmp / "cache")
    rx = Receiver()
    try:
        cmd = [str(REPO / ".venv" / "bin" / "kagura"), "live", str(GRAPH), "--fast", "--frames", "120",
               "--set", f"osc=127.0.0.1:{rx.port}", "--set", "view_port=0",
               "--out", str(tmp / "out"), "--cache", str(tmp / "cache")]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        time.sleep(0.3)  # the server thread's last datagrams
    finally:
        rx.close()
    return p, rx.got


def test_a_live_show_reaches_a_udp_server_in_vmc_and_kagura_addresses(show):
    p, got = show
    assert p.returncode == 0, p.stdout + p.stderr
    assert "OSC: 120 frames" in p.stdout + p.stderr
    by = defaultdict(list)
    for addr, args in got:
        by[addr].append(args)
    times = [a[0] for a in by["/VMC/Ext/T"]]
    # UDP on 127.0.0.1 with an 8 MiB buffer: every frame arrives, in order
    assert len(times) == 120 and np.allclose(np.diff(times), 1 / 60, atol=1e-6)
    assert all(a == (1,) for a in by["/VMC/Ext/OK"])
    assert set(by["/VMC/Ext/Root/Pos"]) == {("root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)}
    bones = by["/VMC/Ext/Bone/Pos"]
    assert len(bones) == 120 * 21
    names = {b[0] for b in bones}
    assert names == {UNITY_BONES[j] for j, _, _ in _JOINTS}
    assert {"Hips", "LeftUpperArm", "RightLowerLeg", "LeftToes"} <= names
    # every non-root bone's position is its rig offset in metres, x mirrored (Unity's frame)
    offsets = {UNITY_BONES[j]: np.array([-o[0], o[1], o[2]]) * 0.01 for j, par, o in _JOINTS if par}
    for b in bones:
        q = np.array(b[4:8])
        assert abs(np.linalg.norm(q) - 1) < 1e-5
        if b[0] in offsets:
            assert np.abs(np.array(b[1:4]) - offsets[b[0]]).max() < 1e-5, b
    hips = np.array([b[1:8] for b in bones if b[0] == "Hips"])
    assert 0.5 < hips[:, 1].min() and hips[:, 1].max() < 1.5           # hip height in metres
    arm = np.array([b[4:8] for b in bones if b[0] == "LeftUpperArm"])
    assert np.abs(np.diff(arm, axis=0)).max() > 1e-3                   # the dancer moves
    # beat and bpm: the master's beat advances at about bpm / 60 per second of show; the beat
    # follows the grid's tracked beats (audio.song_from_audio, a hop of jitter: up to about
    # 0.05 beat over these 4 beats) while bpm is the grid's regression tempo
    bpm = np.array([a[0] for a in by["/kagura/bpm"]])
    beat = np.array([a[0] for a in by["/kagura/beat"]])
    assert len(bpm) == len(beat) == 120 and np.allclose(bpm, 120.0, atol=0.5)
    assert np.all(np.diff(beat) > 0)
    slope = np.polyfit(times, beat, 1)[0]
    assert abs(slope / (bpm.mean() / 60) - 1) < 0.02
    decks = by["/kagura/deck"]
    assert len(decks) == 240 and {d[0] for d in decks} == {"A", "B"}
    a = [d for d in decks if d[0] == "A"]
    assert a[0][1] == "bounce" and all(isinstance(d[2], int) for d in a)
    assert len(by["/kagura/crossfader"]) == 120
    # the demo performance sends no MIDI clock, and there is no face in this graph
    assert "/kagura/clock" not in by and "/VMC/Ext/Blend/Val" not in by


def test_face_weights_as_vmc_blendshapes_and_bounded_frames():
    from kagura.nodes.face.arkit import ARKIT_52

    rx = Receiver()
    try:
        node = OscOut(to=f"127.0.0.1:{rx.port}", max_shapes=40, max_datagram=1024)
        w = {n: (i + 1) / 64 for i, n in enumerate(ARKIT_52)}
        node.tick(0.0, [], face={"weights": w}, clock={"bpm": 126.0, "beat": 3.5})
        node.tick(1 / 60, [], face={"weights": w}, clock={"bpm": 126.0, "beat": None})
        sender = node.sender
        time.sleep(0.3)
        node.close()
    finally:
        rx.close()
    assert sender.sent == 2 and sender.datagrams > 2  # split: each bundle at most 1,024 bytes
    vals = [a for addr, a in rx.got if addr == "/VMC/Ext/Blend/Val"]
    assert len(vals) == 80 and [v[0] for v in vals[:40]] == ARKIT_52[:40]
    assert all(abs(v[1] - w[v[0]]) < 1e-7 for v in vals)
    addrs = [addr for addr, _ in rx.got]
    assert addrs.count("/VMC/Ext/Blend/Apply") == 2
    # Apply follows its frame's values (UDP on 127.0.0.1 keeps the order of one sender)
    first = addrs.index("/VMC/Ext/Blend/Apply")
    assert addrs[:first].count("/VMC/Ext/Blend/Val") == 40
    assert [a for addr, a in rx.got if addr == "/kagura/clock"] == [(126.0, 3.5), (126.0, -1.0)]


def test_per_frame_cost_of_a_dance_frame():
    """Bounded per-frame work: a 21-joint dance frame and 52 face weights, built and sent."""
    from kagura.nodes.face.arkit import ARKIT_52
    J = len(_JOINTS)
    rng = np.random.default_rng(1)
    frame = {"t": 0.0, "joints": [j for j, _, _ in _JOINTS], "parents": [-1] + [0] * (J - 1),
             "mix": rng.normal(size=(J, 3)), "pose": {"rotations": quat.normalize(rng.normal(size=(1, J, 4)))},
             "master": {"bpm": 120.0, "beat": 1.0}, "crossfader": 0.5,
             "decks": {d: {"clip": "bounce", "playing": True, "synced": True, "speed": 1.0, "weight": 0.5,
                           "beat": 1.0, "bpm": 120.0} for d in "AB"}}
    face = {"weights": {n: 0.5 for n in ARKIT_52}}
    s = OscSender("127.0.0.1", 9)
    names = [UNITY_BONES.get(j, j) for j in frame["joints"]]
    cost = []
    for _ in range(200):
        t0 = time.perf_counter()
        s.send(frame_messages(s, frame, face, None, names, 64))
        cost.append(time.perf_counter() - t0)
    s.close()
    med = np.median(cost) * 1e3
    print(f"\nOSC frame (21 bones, 52 shapes, {s.datagrams // 200} datagram(s)): median {med:.3f} ms, "
          f"p99 {np.percentile(cost, 99) * 1e3:.3f} ms")
    assert med < 16.7 / 4  # a quarter of a 60 Hz frame at most, on a loaded 2-core machine
