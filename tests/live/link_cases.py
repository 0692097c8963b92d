"""Ableton Link (live.link_clock, kagura.nodes.live.link): two peers in separate processes on
this machine, started at different tempi, agree on tempo and phase; the node follows a peer's
tempo change and leads with the performer's.

Not collected on its own (no ``test_`` prefix): Link discovers peers by multicast on every
interface, so ``test_link.py`` runs these cases inside a network namespace that holds only
the loopback, where nothing can leave 127.0.0.1."""
import json
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("aalink")

from kagura.nodes.live.link import open_link  # noqa: E402
from kagura.nodes.live.nodes import LinkClock  # noqa: E402

QUANTUM = 4.0


def peer(bpm, seconds, *change):
    """A Link peer in its own process printing (time_s, beat, bpm, peers) samples."""
    return subprocess.Popen([sys.executable, "-m", "kagura.nodes.live.link", str(bpm), str(seconds),
                             *map(str, change)], stdout=subprocess.PIPE, text=True)


def samples(p):
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 0
    return np.array([json.loads(line) for line in out.splitlines()])


def test_two_peers_at_different_tempi_agree_on_tempo_and_phase():
    a = peer(120.0, 6.0)
    time.sleep(1.5)            # A's session runs alone at 120 first
    b = peer(93.0, 3.0)
    sa, sb = samples(a), samples(b)
    assert np.all(sb[sb[:, 3] == 0][:, 2] == 93.0)    # alone, B ran at its own tempo
    joined = sb[sb[:, 3] >= 1]
    assert len(joined) > 100, "the peers never found each other"
    # B joined A's session: its tempo is A's, not its own 93
    late = joined[joined[:, 0] > joined[0, 0] + 0.5]
    assert np.abs(late[:, 2] - 120.0).max() < 0.1
    both = sa[(sa[:, 0] >= late[0, 0]) & (sa[:, 0] <= late[-1, 0])]
    assert np.abs(both[:, 2] - late[:, 2].mean()).max() < 0.1
    # phase: A's beat at B's sample times (A samples every 5 ms, the beat is linear between)
    ba = np.interp(late[:, 0], sa[:, 0], sa[:, 1])
    d = (late[:, 1] - ba + QUANTUM / 2) % QUANTUM - QUANTUM / 2
    err_ms = np.abs(d) * 60.0 / 120.0 * 1e3
    print(f"\nLink: {len(late)} samples, tempo {late[:, 2].min():.4f}-{late[:, 2].max():.4f} BPM, "
          f"phase error median {np.median(err_ms):.3f} ms, max {err_ms.max():.3f} ms")
    assert err_ms.max() < 5.0


def test_the_node_follows_a_peers_tempo_change_and_leads_with_the_performers():
    p = peer(120.0, 6.0, 3.0, 126.0)
    node = None
    try:
        p.stdout.readline()    # the peer's session is up (its imports take a second or two)
        time.sleep(0.5)
        node = LinkClock(bpm=100.0)
        t0 = time.monotonic()
        acts, clocks = [], []
        while (t := time.monotonic() - t0) < 3.5:
            out = node.tick(t, [], [])
            acts += [a for a in out["actions"]]
            clocks.append(out["clock"])
            time.sleep(1 / 60)
        bpms = [a["value"] for a in acts if a["do"] == "master_bpm"]
        print("\nmaster_bpm actions:", bpms)
        assert abs(bpms[-1] - 126.0) < 0.1 and any(abs(b - 120.0) < 0.1 for b in bpms)
        assert clocks[-1]["peers"] >= 1
        assert any(a["do"] == "master_phase" for a in acts)
        # the performer's tempo goes to the session: the peer follows
        node.tick(3.5, [], [{"do": "master_bpm", "value": 110.0}])
        assert node.tick(3.51, [], [])["clock"]["bpm"] == pytest.approx(110.0)
        sp = samples(p)
        assert abs(sp[-1, 2] - 110.0) < 0.1
    finally:
        if node is not None:
            node.close()
        if p.poll() is None:
            p.kill()


def test_a_fast_render_sees_the_session_as_if_in_real_time():
    """Ticked far faster than real time (as in --fast), the beat follows t, not the wall clock:
    one phase at the start, none after, the beat at bpm / 60 per second of t."""
    node = LinkClock(bpm=120.0)
    try:
        phases, beats = [], []
        for f in range(300):
            out = node.tick(f / 60, [], [])
            phases += [a for a in out["actions"] if a["do"] == "master_phase"]
            beats.append(out["clock"]["beat"])
        bpm = out["clock"]["bpm"]
    finally:
        node.close()
    assert len(phases) == 1 and phases[0]["at"] == 0.0
    slope = np.polyfit(np.arange(300) / 60, beats, 1)[0]
    assert abs(slope - bpm / 60) < 1e-6
