"""Library building and analysis: skeleton checks, resampling, beats, the transition table."""
import dataclasses

import mir_eval
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from kagura.nodes.motion.bvh import read_bvh
from kagura.nodes.motion.demo import demo_dance, drum_track
from kagura.nodes.motion.library import build_library, candidates, e_trans_block, track_music, transition_table
from kagura.nodes.motion.skeleton import clip_positions, frame_at, map_to_skeleton, resample
from kagura.nodes.motion.types import MotionLibrary, TransitionTable
from kagura.nodes.core.types import MotionClip

from .conftest import shared_bvh

TOL = 0.07  # mir_eval's default window, seconds


def test_motion_beats_match_the_known_beats(demo_lib):
    for c, clip in enumerate(demo_lib.clips):
        truth = np.asarray(clip.meta["music"]["beat_times"])
        est = demo_lib.motion_beats[c] / demo_lib.meta["fps"]
        f = mir_eval.beat.f_measure(truth, est, TOL)
        assert f >= 0.9, f"{clip.name}: motion-beat F = {f:.3f}"
        assert demo_lib.bpm[c] == pytest.approx(clip.meta["music"]["bpm"])


@pytest.mark.parametrize("style", ["bounce", "robot"])   # the slowest and fastest demo tempi
def test_beat_tracking_of_the_demo_music(style):
    d = demo_dance(style)
    truth = np.asarray(d["meta"]["music"]["beat_times"])
    y = drum_track(truth, truth[-1] + 1.0, sr=22050)
    song = track_music(y, 22050, name=style)
    assert mir_eval.beat.f_measure(truth, song.beats, TOL) >= 0.95
    assert mir_eval.beat.f_measure(truth[::4], song.downbeats, TOL) >= 0.95


@pytest.mark.parametrize("kind", ["silence", "tone", "noise"])
def test_music_without_a_beat_is_a_clear_error(kind):
    sr = 22050
    t = np.arange(8 * sr) / sr
    y = {"silence": np.zeros_like(t), "tone": 0.3 * np.sin(2 * np.pi * 220 * t),
         "noise": np.random.default_rng(0).normal(0, 0.1, len(t))}[kind]
    with pytest.raises(InputError, match=f"{kind}: "):
        track_music(y.astype(np.float32), sr, name=kind)


def test_clips_on_different_skeletons_need_a_map(demo_clips):
    a = demo_clips[0]
    names = list(a.joint_names)
    names[names.index("LeftHand")] = "L_Wrist"
    parents = np.asarray(a.parents).copy()
    b = dataclasses.replace(demo_clips[1], joint_names=names, parents=parents)
    with pytest.raises(InputError) as e:
        build_library([a, b])
    msg = str(e.value)
    assert "different skeleton" in msg and "missing in 'march': LeftHand" in msg and "L_Wrist" in msg
    lib = build_library([a, b], joint_map={n: ("LeftHand" if n == "L_Wrist" else n) for n in names})
    np.testing.assert_allclose(lib["clips"][1].rotations[:, a.joint_names.index("LeftHand")],
                               b.rotations[:, names.index("L_Wrist")])


def test_map_lists_offsets_that_differ(demo_clips):
    a = demo_clips[0]
    off = np.asarray(a.offsets).copy()
    off[a.joint_names.index("LeftLeg")] *= 1.5
    b = dataclasses.replace(demo_clips[1], offsets=off)
    with pytest.raises(InputError, match="offset of LeftLeg differs by"):
        map_to_skeleton(b, a)


def test_zero_frame_clip_is_rejected(demo_clips):
    a = demo_clips[0]
    empty = dataclasses.replace(a, rotations=a.rotations[:0], root_translation=a.root_translation[:0], name="empty")
    with pytest.raises(InputError, match="'empty'.*zero frames"):
        build_library([a, empty])


def test_resampling_keeps_the_motion(demo_clips):
    a = demo_clips[2]
    half = resample(a, 30.0)
    assert half.fps == 30.0 and len(half.rotations) == (len(a.rotations) - 1) // 2 + 1
    assert quat.angle_between(half.rotations, a.rotations[::2]).max() < 1e-9
    back = resample(half, 60.0)
    # the in-between frames are SLERPed: close to the original at 60 fps
    assert np.abs(clip_positions(back) - clip_positions(a)[:len(back.rotations)]).max() < 2.0
    r, q = frame_at(a, 1.0 / 120.0)
    assert quat.angle_between(q, quat.slerp(a.rotations[0], a.rotations[1], 0.5)).max() < 1e-12


def test_mixed_frame_rates_join_one_library(demo_clips):
    slow = resample(demo_clips[1], 30.0)
    lib = build_library([demo_clips[0], slow])
    assert lib["meta"]["fps"] == 60.0 and lib["clips"][1].fps == 60.0
    assert lib["meta"]["beat_source"] == ["metadata", "metadata"]


def test_transition_table_and_candidates(demo_lib, demo_table):
    n = [len(b) for b in demo_lib.beat_times]
    assert demo_table.pose_distance.shape == (sum(n), sum(n))
    assert list(np.diff(demo_table.offsets)) == n
    # a clip against itself at the same beat: distance 0
    # (complex64 products: distances are exact to about 0.1 cm)
    np.testing.assert_allclose(np.diag(demo_table.pose_distance), 0.0, atol=0.15)
    block = demo_table.block(0, 3)
    assert block.shape == (n[0], n[3])
    ranked = candidates(demo_table, 0, 8, 3, k=5)
    costs = [r["e_trans"] for r in ranked]
    assert costs == sorted(costs) and len(ranked) == 5
    full = e_trans_block(demo_table, 0, 3)[8]
    assert costs[0] == pytest.approx(full[: n[3] - 4].min())
    assert all(r["beat"] <= n[3] - 5 for r in ranked)
    # "bounce" borrows "march"'s phrase (beats 8-15): from there the best way into march is
    # march's own phrase (beats 0-7, 16-23), at the same step of its left-right cycle
    into_march = candidates(demo_table, 0, 10, 1, k=1)[0]
    assert into_march["beat"] % 16 < 8 and into_march["beat"] % 2 == 10 % 2 and into_march["e_pose"] < 0.05
    with pytest.raises(InputError, match="outside clip"):
        candidates(demo_table, 0, 999, 3)


def test_cmu_dances_analyse(tmp_path):
    clips = [MotionClip(**read_bvh(shared_bvh(n))) for n in ("cmu_005_02.bvh", "cmu_005_05.bvh", "cmu_005_09.bvh")]
    lib = MotionLibrary(**build_library(clips, smooth_s=0.04, name="cmu"))
    # no music, and modern dance without a steady pulse of its own: free play, not a guessed tempo
    assert lib.meta["beat_source"] == ["free"] * 3 and lib.meta["beat_fallback"] == ["free"] * 3
    assert all(c < lib.meta["min_confidence"] for c in lib.meta["beat_confidence"])
    for c in range(3):
        assert np.allclose(np.diff(lib.beat_times[c]), 0.5) and len(lib.motion_beats[c]) == 0
    tab = TransitionTable(**transition_table(lib))
    assert np.isfinite(tab.pose_distance).all() and tab.pose_scale > 0
    assert candidates(tab, 0, 2, 1, k=3)


def test_an_unknown_dance_style_is_an_input_error():
    with pytest.raises(InputError, match=r"unknown dance style 'tango'; styles: bounce, march, wave"):
        demo_dance("tango")
