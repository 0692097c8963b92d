"""Feet in crossfades (issue 13): contacts from the data (height and speed), both feet held by
leg IK while the blend plants them, and the real Bandai Namco walks no longer skating."""
import numpy as np
import pytest

from kagura.nodes.core import quat
from kagura.nodes.core.types import MotionClip
from kagura.nodes.motion.skeleton import clip_positions, foot_contacts, leg_chain, pose_positions, reach_foot

from .conftest import shared_bvh


def _leg_pose(demo_clips, frame=40):
    clip = demo_clips[0]
    rot = np.array(clip.rotations[frame])
    pos = pose_positions(clip.parents, clip.offsets, clip.root_translation[frame], rot)
    foot = clip.joint_names.index("LeftFoot")
    return clip, rot, pos, foot


def test_reach_foot_puts_the_foot_on_its_target_and_keeps_fk_and_the_foot_orientation(demo_clips):
    clip, rot, pos, foot = _leg_pose(demo_clips)
    chain = leg_chain(clip.parents, foot)
    _, hip, knee, _ = chain[:4]
    reach = np.linalg.norm(pos[knee] - pos[hip]) + np.linalg.norm(pos[foot] - pos[knee])
    rng = np.random.default_rng(1)
    for _ in range(20):
        # targets inside the leg's reach, around where the foot is
        target = pos[foot] + rng.normal(0.0, 6.0, 3)
        if np.linalg.norm(target - pos[hip]) > 0.98 * reach:
            continue
        r, p = rot.copy(), pos.copy()
        reach_foot(r, p, chain, target)
        assert np.abs(p[foot] - target).max() < 1e-6
        # the positions it moved are the FK of the rotations it set
        fk = pose_positions(clip.parents, clip.offsets, clip.root_translation[40], r)
        assert np.abs(fk - p).max() < 1e-6
        # only the leg moved; the foot's world orientation is unchanged (toes stay put)
        leg = set(chain[4]) | set(chain[5]) | set(chain[6])
        others = [j for j in range(len(p)) if j not in leg]
        assert np.abs(p[others] - pos[others]).max() < 1e-9
        toe = [j for j in chain[6] if j != foot]
        if toe:
            assert np.allclose(p[toe] - p[foot], pos[toe] - pos[foot], atol=1e-6)
    # out of reach: the leg points at the target, straight
    r, p = rot.copy(), pos.copy()
    far = pos[hip] + 2.0 * reach * np.array([0.0, -1.0, 0.3]) / np.linalg.norm([0.0, -1.0, 0.3])
    reach_foot(r, p, chain, far)
    got = (p[foot] - p[hip]) / np.linalg.norm(p[foot] - p[hip])
    want = (far - p[hip]) / np.linalg.norm(far - p[hip])
    assert got @ want > 1.0 - 1e-9
    assert abs(np.linalg.norm(p[foot] - p[hip]) - reach) < 1e-3 * reach


def test_foot_contacts_need_low_and_still(demo_clips):
    clip = demo_clips[0]
    feet = [clip.joint_names.index(n) for n in ("LeftFoot", "RightFoot")]
    h, planted = foot_contacts(clip, feet, contact_height=1e9, contact_speed=5.0)
    p = clip_positions(clip, joints=feet)
    v = np.linalg.norm(np.gradient(p[:, :, [0, 2]], axis=0), axis=-1) * clip.fps
    assert np.array_equal(planted, v < 5.0) and np.allclose(h, p[:, :, 1])
    assert planted.any() and not planted.all()
    _, none = foot_contacts(clip, feet, contact_height=-1e9, contact_speed=1e9)
    assert not none.any()


BANDAI = ["dataset-1_walk_musical_001", "dataset-1_kick_normal_001", "dataset-2_walk_normal_001"]


@pytest.fixture(scope="module")
def bandai():
    from kagura.nodes.motion.bvh import read_bvh
    from kagura.nodes.motion.library import build_library, transition_table
    from kagura.nodes.motion.types import MotionLibrary, TransitionTable

    clips = [MotionClip(**read_bvh(shared_bvh(f"bandai/{n}.bvh"))) for n in BANDAI]
    lib = MotionLibrary(**build_library(clips, smooth_s=0.04, name="bandai"))
    return lib, TransitionTable(**transition_table(lib))


def test_bandai_fades_slide_no_more_than_the_clips(bandai):
    """A walk blended with a standing kick: a foot planted in one deck and swinging in the other
    skated (42.8 cm/s in fades against the clips' own 26.0 over bench_dance's 200) until both
    feet were held where the blend plants them."""
    from kagura.nodes.motion.evaluate import transition_quality

    lib, tab = bandai
    q = transition_quality(lib, tab, n_trials=40, seed=3, methods=("e_trans", "random"))
    for m in ("e_trans", "random"):
        assert q["methods"][m]["foot_slide_mean"] <= q["source_foot_slide"], (m, q["methods"][m], q["source_foot_slide"])
        assert q["methods"][m]["fade_speed_ratio_max"] <= 1.5 + 1e-6


def test_a_foot_held_in_a_fade_stays_until_the_deck_left_playing_lifts_it(bandai):
    """The hold outlives the fade (else the foot jumps to deck B's placement on the frame the
    fade ends) and lets go, eased, only when B's own data lifts the foot."""
    from kagura.nodes.motion.mixer import MasterClock, Mixer

    lib, tab = bandai
    walk, kick = 0, 1
    fps = lib.meta["fps"]
    clock = MasterClock(lib.bpm[walk])
    m = Mixer(lib.clips[walk], clock, lib, tab)
    m.load("A", walk, 1)
    clock.offset = m.deck("A").beat()
    m.load("B", kick, 10)
    for act in ({"do": "play", "deck": "A"}, {"do": "sync", "deck": "A"}, {"do": "play", "deck": "B"},
                {"do": "sync", "deck": "B"}):
        m.apply(act)
    m.pose()
    m.apply({"do": "crossfader", "value": 1.0, "over": 60.0 / clock.bpm})
    pos, own, held, at_end = [], [], [], None
    for _ in range(int(4 * fps)):
        pos.append(m.positions(*m.tick(1.0 / fps))[m.feet])
        d = m.deck("B")
        own.append(pose_positions(m.parents, d.local_translations(), *d.world_pose())[m.feet])
        held.append([bool(s[0]) for s in m._held] if m._held is not None else [False, False])
        if at_end is None and not m.fading:
            at_end = list(held[-1])
        if at_end is not None and m._held is None:
            break
    assert at_end is not None and any(at_end), "no foot held when the fade ended: the test tests nothing"
    assert m._held is None, "the hold never ended"
    pos, own, held = np.asarray(pos), np.asarray(own), np.asarray(held)
    step = np.linalg.norm(np.diff(pos[:, :, [0, 2]], axis=0), axis=-1)
    # a held foot does not move on the floor (across the fade's end too), and no foot moves
    # faster than deck B's own feet do (the kick's swing: 25 cm a frame at 30 fps)
    assert step[held[1:] & held[:-1]].max() < 1e-6
    assert step.max() <= 1.5 * np.linalg.norm(np.diff(own[:, :, [0, 2]], axis=0), axis=-1).max()
