"""The two-deck mixer: SYNC, tempo fader, CUE, turntable, crossfader, root alignment, foot lock."""
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from kagura.nodes.motion.analysis import floor_alignment
from kagura.nodes.motion.evaluate import transition_quality
from kagura.nodes.motion.mixer import MasterClock, Mixer
from kagura.nodes.motion.skeleton import pose_positions

DT = 1.0 / 60.0


def _mixer(lib, table, bpm=120.0, **kw):
    return Mixer(lib.clips[0], MasterClock(bpm), lib, table, **kw)


def test_sync_locks_tempo_and_beat_phase(demo_lib, demo_table):
    m = _mixer(demo_lib, demo_table)
    m.apply({"do": "load", "deck": "A", "clip": "bounce", "target": 3})   # 96 BPM dance, off-phase start
    m.apply({"do": "scrub", "deck": "A", "value": 11})                     # 0.29 beat late
    m.apply({"do": "play", "deck": "A"})
    m.apply({"do": "sync", "deck": "A"})
    errs = []
    for _ in range(360):
        m.tick(DT)
        d = m.deck("A")
        errs.append((m.clock.beat(m.t) - d.beat() + 0.5) % 1.0 - 0.5)
    errs = np.abs(errs)
    assert errs[:5].max() > 0.2                  # it started out of phase ...
    assert errs[180:].max() < 0.01               # ... and is locked after 3 s (6 beats)
    assert m.deck("A").rate == pytest.approx(120.0 / 96.0, rel=1e-3)


def test_tempo_fader_without_sync(demo_lib, demo_table):
    m = _mixer(demo_lib, demo_table)
    m.apply({"do": "load", "deck": "A", "clip": "wave"})
    m.apply({"do": "speed", "deck": "A", "value": 0.8})
    m.apply({"do": "play", "deck": "A"})
    p0 = m.deck("A").position
    for _ in range(60):
        m.tick(DT)
    assert m.deck("A").position - p0 == pytest.approx(0.8, abs=1e-9)
    m.apply({"do": "pause", "deck": "A"})
    p1 = m.deck("A").position
    m.tick(DT)
    assert m.deck("A").position == p1


def test_cue_and_turntable(demo_lib, demo_table):
    m = _mixer(demo_lib, demo_table)
    m.apply({"do": "load", "deck": "A", "clip": "clap"})
    m.apply({"do": "cue", "deck": "A", "target": 7})
    d = m.deck("A")
    assert d.position == pytest.approx(demo_lib.beat_times[3][7]) and d.beat() == pytest.approx(7.0)
    m.apply({"do": "scrub", "deck": "A", "value": -3})
    assert d.position == pytest.approx(demo_lib.beat_times[3][7] - 3 / 60.0)
    with pytest.raises(InputError, match="beat 99 is outside clip 'clap'"):
        m.apply({"do": "cue", "deck": "A", "target": 99})
    with pytest.raises(InputError, match="deck B has no clip"):
        m.apply({"do": "play", "deck": "B"})
    with pytest.raises(InputError, match="unknown mixer action 'jump'"):
        m.apply({"do": "jump", "deck": "A"})
    with pytest.raises(InputError, match=r"crossfader must be in \[0, 1\]"):
        m.apply({"do": "crossfader", "value": 1.5})
    with pytest.raises(InputError, match="no clip named 'tango'"):
        m.apply({"do": "load", "deck": "B", "clip": "tango"})


def _run_transition(lib, table, foot_lock):
    m = _mixer(lib, table, foot_lock=foot_lock)
    for a in ({"do": "load", "deck": "A", "clip": "bounce"}, {"do": "play", "deck": "A"}, {"do": "sync", "deck": "A"},
              {"do": "load", "deck": "B", "clip": "march"}):
        m.apply(a)
    roots, heads, poses = [], [], []
    for f in range(360):
        if f == 120:
            m.apply({"do": "cue", "deck": "B", "target": "best"})
            m.apply({"do": "play", "deck": "B"})
            m.apply({"do": "sync", "deck": "B"})
            m.apply({"do": "crossfader", "value": 1.0, "over": 1.0})
        r, q = m.tick(DT)
        if f == 119:
            # B is placed where its whole pose best covers the mix's (Kovar's alignment): no
            # further yaw or floor shift brings it closer
            d = m.deck("B")
            pb = pose_positions(d.clip.parents, d.local_translations(), *d.world_pose())
            yaw, c_from, c_to = floor_alignment(m.positions(r, q), pb)
            assert abs(yaw) < 1e-9 and np.abs(c_from - c_to).max() < 1e-9, "B is placed on the mix"
        roots.append(r)
        poses.append(q)
    return np.asarray(roots), np.asarray(poses), m


def test_crossfade_neither_jumps_nor_teleports(demo_lib, demo_table):
    roots, poses, m = _run_transition(demo_lib, demo_table, foot_lock=True)
    speed = np.linalg.norm(np.diff(roots, axis=0), axis=1) / DT
    # the fastest the two dances' own roots move, at the rates SYNC plays them (120 BPM)
    src = max(np.linalg.norm(np.diff(demo_lib.clips[c].root_translation, axis=0), axis=1).max() * 60 * 120 / demo_lib.bpm[c]
              for c in (0, 1))
    assert speed.max() < 1.1 * src, f"root moved {speed.max():.1f} cm/s; the dances' roots reach {src:.1f}"
    assert m.crossfader == 1.0 and m.weight("A") == 0.0


def test_blend_is_per_joint_slerp(demo_lib, demo_table):
    m = _mixer(demo_lib, demo_table, foot_lock=False)
    m.apply({"do": "load", "deck": "A", "clip": "wave", "target": 4})
    m.apply({"do": "load", "deck": "B", "clip": "robot", "target": 9})
    m.apply({"do": "crossfader", "value": 0.3})
    r, q = m.pose()
    ra, qa = m.deck("A").world_pose()
    rb, qb = m.deck("B").world_pose()
    assert quat.angle_between(q, quat.slerp(qa, qb, 0.3)).max() < 1e-12
    np.testing.assert_allclose(r, 0.7 * ra + 0.3 * rb)


def test_foot_lock_reduces_sliding_during_a_fade(demo_lib, demo_table):
    from kagura.nodes.motion.evaluate import foot_sliding
    from kagura.nodes.motion.skeleton import floor_contact_height, foot_joints, forward_kinematics

    feet = foot_joints(demo_lib.clips[0].joint_names)
    contact = floor_contact_height(demo_lib.clips, feet)
    out = {}
    for lock in (False, True):
        roots, poses, _ = _run_transition(demo_lib, demo_table, lock)
        _, pos = forward_kinematics(demo_lib.clips[0].parents, demo_lib.clips[0].offsets, roots, poses)
        out[lock] = foot_sliding(pos[120:181], 60.0, feet, contact)
    assert out[True] < out[False]


def test_e_trans_transitions_beat_random_ones(demo_lib, demo_table):
    q = transition_quality(demo_lib, demo_table, n_trials=60, seed=1)
    m = q["methods"]
    assert m["e_trans"]["pose_jump_mean"] < m["random"]["pose_jump_mean"]
    assert m["e_trans"]["foot_slide_mean"] < m["random"]["foot_slide_mean"]


def _spin_clips(demo_clips, joint, end_deg):
    """Two still clips but for one joint: A holds it at rest, B turns it about X from 170
    degrees to ``end_deg`` over two seconds (through 180: the decks' shortest arc flips there)."""
    import dataclasses

    base = demo_clips[0]
    T = 121
    rot = np.repeat(base.rotations[:1], T, axis=0)
    rot[:, joint] = quat.identity()
    a = dataclasses.replace(base, name="still", rotations=rot.copy(), root_translation=np.repeat(base.root_translation[:1], T, 0), meta={})
    ang = np.radians(np.linspace(170.0, end_deg, T))
    rb = rot.copy()
    rb[:, joint] = quat.make_continuous(quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), ang))
    return a, dataclasses.replace(a, name="spin", rotations=rb)


@pytest.mark.parametrize("fade", ["paced", "linear"])
def test_a_fade_never_flips_a_joint_when_the_decks_pass_180_degrees_apart(demo_clips, fade):
    joint = demo_clips[0].joint_names.index("LeftForeArm") if "LeftForeArm" in demo_clips[0].joint_names else 5
    a, b = _spin_clips(demo_clips, joint, 190.0)
    m = Mixer(a, MasterClock(120.0), foot_lock=False, fade=fade)
    m.decks["A"].load(a)
    m.decks["B"].load(b)
    for d in "AB":
        m.apply({"do": "play", "deck": d})
    m.apply({"do": "crossfader", "value": 0.5})
    qs = np.asarray([m.tick(DT)[1][joint] for _ in range(110)])
    step = np.degrees(quat.angle_between(qs[1:], qs[:-1]))
    # B turns 20 degrees in 2 s (0.17 degree a frame); half of it is in the blend. A per-frame
    # shortest arc would jump by 180 degrees where the decks are 180 apart.
    assert step.max() < 0.5, f"the blended joint jumped {step.max():.1f} degrees in one frame"
    half = np.degrees(quat.angle_between(qs[-1], quat.identity()))
    b_end = 170.0 + 20.0 * 110 / 120
    if fade == "linear":
        # the blend sits halfway along the arc it started on: 85 -> 94 degrees
        assert abs(half - b_end / 2) < 0.1
    else:
        # handed over to B at 180 degrees apart: B's rotation less half the 180-degree offset
        assert abs(half - (b_end - 90.0)) < 0.1


def test_a_deck_does_not_wrap_its_loop_inside_a_fade(demo_lib, demo_table):
    m = _mixer(demo_lib, demo_table, foot_lock=False)
    for act in ({"do": "load", "deck": "A", "clip": "bounce"}, {"do": "load", "deck": "B", "clip": "march"},
                {"do": "play", "deck": "A"}, {"do": "play", "deck": "B"}):
        m.apply(act)
    a = m.deck("A")
    end, start = a.loop_points
    a.position = end - 0.1  # a tenth of a second before A's loop point
    m.apply({"do": "crossfader", "value": 1.0, "over": 0.5})
    epoch = a.epoch
    for _ in range(24):  # 0.4 s, inside the fade
        m.tick(DT)
    assert a.epoch == epoch and a.position > end, "A played on past its loop end while heard in the fade"
    for _ in range(30):  # the fade is over: A is silent and wraps
        m.tick(DT)
    assert a.epoch == epoch + 1 and a.position < end
