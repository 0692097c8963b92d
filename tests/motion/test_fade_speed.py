"""Paced crossfades (issue 13: no joint faster than 1.5x the faster deck inside a fade) and the
mixer frame's own kinematics and interpolation (issue 17), checked against the library's."""
import dataclasses

import numpy as np
import pytest

from kagura.nodes.core import quat
from kagura.nodes.motion.analysis import time_to_beat
from kagura.nodes.motion.mixer import Deck, MasterClock, Mixer, fade_step
from kagura.nodes.motion.skeleton import frame_at, pose_positions

DT = 1.0 / 60.0


def test_fade_step_takes_the_step_up_to_the_limit():
    rng = np.random.default_rng(0)
    d0 = rng.normal(0.0, 0.2, (30, 3))
    d1 = d0 + rng.normal(0.0, 3.0, (30, 3))
    lim = 1.5
    s = fade_step(d0, d1, lim)
    assert 0.0 < s < 1.0
    move = lambda u: np.linalg.norm(d0 + u * (d1 - d0), axis=1).max()  # noqa: E731
    assert abs(move(s) - lim) < 1e-9 and move(s + 1e-6) > lim
    assert fade_step(d0, d0 * 1.01, lim) == 1.0            # the whole step fits
    assert fade_step(d0 * 100.0, d1, lim) == 0.0           # past the limit without any step


def _walking_pair(demo_clips, speed_cm_s=40.0):
    """Two held poses far apart (frame 0 and the frame most unlike it of the first demo dance),
    both carried across the floor at the same steady speed: every joint of either deck moves
    ``speed_cm_s``, so the decks' speed is known at every frame."""
    from kagura.nodes.motion.skeleton import clip_positions

    base = demo_clips[0]
    pos = clip_positions(base)
    far = int(np.argmax(np.sqrt(((pos - pos[0]) ** 2).sum(-1).mean(-1))))
    T = 600
    walk = base.root_translation[0] + np.outer(np.arange(T) / 60.0, [speed_cm_s, 0.0, 0.0])

    def held(frame, name):
        return dataclasses.replace(base, name=name, rotations=np.repeat(base.rotations[frame:frame + 1], T, 0),
                                   root_translation=walk.copy(), meta={})

    return held(0, "A"), held(far, "B")


def _fade(a, b, over, **kw):
    """Run a fade from A into B: per frame, the mix's fastest joint over the faster deck's, and
    the number of frames the crossfader moved."""
    m = Mixer(a, MasterClock(120.0), foot_lock=False, **kw)
    m.decks["A"].load(a)
    m.decks["B"].load(b)
    for d in "AB":
        m.apply({"do": "play", "deck": d})
    m.pose()

    def frame():
        r, q = m.pose() if not frames else m.tick(DT)
        decks = [pose_positions(m.parents, d.local_translations(), *d.world_pose()) for d in m.decks.values()]
        return m.positions(r, q), decks

    frames = []
    frames.append(frame())
    m.apply({"do": "crossfader", "value": 1.0, "over": over})
    while m.fading:
        frames.append(frame())
    frames.append(frame())
    mix = np.array([f[0] for f in frames])
    decks = np.array([f[1] for f in frames])
    v_mix = np.linalg.norm(np.diff(mix, axis=0), axis=-1).max(axis=-1)
    v_deck = np.linalg.norm(np.diff(decks, axis=0), axis=-1).max(axis=(1, 2))
    return v_mix / v_deck, len(frames) - 2, m


def test_a_paced_fade_keeps_every_joint_within_the_cap(demo_clips):
    a, b = _walking_pair(demo_clips)
    # a stretch that does not bind: the cap alone sets the length
    paced, n_paced, m = _fade(a, b, 0.25, fade_stretch=100.0)
    linear, n_linear, _ = _fade(a, b, 0.25, fade="linear")
    # the linear fade crosses the whole pose gap in a quarter second
    assert linear.max() > 3.0
    # the paced one takes as long as 1.5x the decks' own speed needs (to first order in a step)
    assert paced.max() < 1.5 * 1.001, f"paced fade: a joint at {paced.max():.3f}x the decks"
    assert m.crossfader == 1.0 and 4 * n_linear < n_paced < 100 * 15 and n_linear <= 16


def test_a_paced_fade_ends_by_its_longest(demo_clips):
    a, b = _walking_pair(demo_clips, speed_cm_s=0.0)  # nothing moves: only the deadline drives it
    ratio, n, m = _fade(a, b, 0.5, fade_stretch=3.0)
    assert n == 90 and m.crossfader == 1.0


def _twisting_pair(twist_deg_s=600.0, speed_cm_s=40.0, T=600):
    """An arm whose upper bone twists one way while the hand twists back (deck A: the finger
    stays put, as CMU's distributed twist does) and the same arm bent and still (deck B), both
    carried across the floor at ``speed_cm_s``: any blend of the two twists moves the finger,
    at a crossfader that stands still, much faster than either deck moves anything."""
    from kagura.nodes.core.types import MotionClip

    names = ["root", "upper", "hand", "finger"]
    parents = np.array([-1, 0, 1, 2])
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 30.0], [0.0, 0.0, 30.0], [10.0, 0.0, 0.0]])
    t = np.arange(T) / 60.0
    root = np.c_[speed_cm_s * t, np.full(T, 100.0), np.zeros(T)]
    twist = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(twist_deg_s) * t)
    qa = np.tile(quat.identity(), (T, 4, 1))
    qa[:, 1], qa[:, 2] = twist, quat.conj(twist)
    qb = np.tile(quat.identity(), (T, 4, 1))
    qb[:, 1] = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(100.0))
    qb[:, 2] = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(80.0))
    return [MotionClip(name=n, joint_names=names, parents=parents, offsets=offsets, root_translation=root.copy(),
                       rotations=q, fps=60.0, meta={}) for n, q in (("A", qa), ("B", qb))]


def test_a_blend_that_outruns_both_decks_is_followed_at_the_cap():
    a, b = _twisting_pair()
    linear, n_linear, _ = _fade(a, b, 0.5, fade="linear")
    assert linear.max() > 5.0
    # a crossfader held still cannot help here: the blend at any x between 0 and 1 outruns the
    # decks (the pacing of the crossfader alone reached 2.18 on this pair); the mix follows it
    paced, n_paced, m = _fade(a, b, 0.5)
    assert paced.max() <= 1.5, f"paced fade: a joint at {paced.max():.4f}x the decks"
    # the fade is over only when the mix has caught up: it is deck B's pose then
    assert m.crossfader == 1.0 and not m._lagging and n_linear < n_paced <= 4 * 30
    r, q = m.tick(DT)
    deck_b = pose_positions(m.parents, m.decks["B"].local_translations(), *m.decks["B"].world_pose())
    np.testing.assert_allclose(m.positions(r, q), deck_b, atol=1e-9)


def test_paced_false_keeps_the_linear_ramp(demo_clips):
    a, b = _walking_pair(demo_clips)
    m = Mixer(a, MasterClock(120.0), foot_lock=False)
    m.decks["A"].load(a)
    m.decks["B"].load(b)
    m.pose()
    m.apply({"do": "crossfader", "value": 1.0, "over": 0.5, "paced": False})
    xs = [(m.tick(DT), m.crossfader)[1] for _ in range(30)]
    np.testing.assert_allclose(xs, np.arange(1, 31) * DT / 0.5, rtol=0, atol=1e-12)
    m.tick(DT)  # (30 steps of 1/60 s fall short of 0.5 s by a rounding)
    assert not m.fading and m.crossfader == 1.0


def test_the_mixer_frame_computes_what_the_skeleton_functions_do(demo_lib, demo_table):
    m = Mixer(demo_lib.clips[0], MasterClock(120.0), demo_lib, demo_table)
    for act in ({"do": "load", "deck": "A", "clip": 0}, {"do": "load", "deck": "B", "clip": 1},
                {"do": "play", "deck": "A"}, {"do": "play", "deck": "B"}, {"do": "sync", "deck": "B"},
                {"do": "crossfader", "value": 0.4}):
        m.apply(act)
    for _ in range(100):
        r, q = m.tick(DT)
        np.testing.assert_allclose(m.positions(r, q), pose_positions(m.parents, m.translations, r, q), atol=1e-9)
        d = m.deck("B")
        root, rot = d.local_pose()
        root2, rot2 = frame_at(d.clip, d.position)
        assert np.abs(root - root2).max() < 1e-12 and np.abs(rot - rot2).max() < 1e-12
    grid = np.asarray(demo_lib.beat_times[0])
    clock = MasterClock(120.0, grid)
    ts = np.r_[grid[0] - 1.0, grid, (grid[:-1] + grid[1:]) / 2, grid[-1] + 2.0]
    np.testing.assert_allclose([clock.beat(t) for t in ts], time_to_beat(ts, grid), rtol=0, atol=1e-12)
    deck = Deck("A", demo_lib.clips[0], grid)
    for t in ts[1:-1]:
        deck.position = float(t)
        assert abs(deck.beat() - time_to_beat(np.array([t]), grid)[0]) < 1e-12


@pytest.mark.parametrize("depth", [1, 3, 11])
def test_the_mixer_fk_equals_pose_positions_at_any_depth(depth):
    from kagura.nodes.motion.mixer import _Kinematics

    rng = np.random.default_rng(depth)
    parents = np.r_[-1, [max(j - 1 - int(rng.integers(0, 3)), 0) if j > depth else j - 1 for j in range(1, 40)]]
    offsets = rng.normal(0, 10, (40, 3))
    q = quat.normalize(rng.normal(size=(40, 4)))
    root = rng.normal(size=3)
    np.testing.assert_allclose(_Kinematics(parents).positions(offsets, root, q),
                               pose_positions(parents, offsets, root, q), atol=1e-10)


def test_paced_fades_on_real_cmu_clips_are_slower_to_outrun_the_decks():
    from kagura.nodes.core.types import MotionClip
    from kagura.nodes.motion.bvh import read_bvh
    from kagura.nodes.motion.evaluate import transition_quality
    from kagura.nodes.motion.library import build_library, transition_table
    from kagura.nodes.motion.types import MotionLibrary, TransitionTable

    from .conftest import shared_bvh

    clips = [MotionClip(**read_bvh(shared_bvh(f"cmu_005_{n}.bvh"))) for n in ("02", "05", "09")]
    lib = MotionLibrary(**build_library(clips, smooth_s=0.04, name="cmu"))
    tab = TransitionTable(**transition_table(lib))
    # 30 transitions: foot slide is a mean over fades, too noisy over fewer (8: 19.8 cm/s)
    got = {p: transition_quality(lib, tab, n_trials=30, seed=0, paced=p) for p in (True, False)}
    paced, linear = got[True]["methods"]["e_trans"], got[False]["methods"]["e_trans"]
    # (200 transitions in bench_dance: linear 13.5, paced 1.50)
    assert paced["fade_speed_ratio_max"] <= 1.5 < 2.0 < linear["fade_speed_ratio_max"]
    # no worse than the clips themselves (issue 13). Since both feet are held in fades (round 6)
    # paced and linear fades slide alike, 1.03 and 1.57 cm/s here against the clips' 14.4 (over
    # bench_dance's 200: 1.89 and 2.40), so which of the two is lower is noise at this count
    assert paced["foot_slide_mean"] <= 0.25 * got[True]["source_foot_slide"]
    assert linear["foot_slide_mean"] <= 0.25 * got[True]["source_foot_slide"]
    assert 1.0 <= paced["fade_stretch_mean"] and paced["fade_stretch_max"] <= 4.0 + 1e-9
