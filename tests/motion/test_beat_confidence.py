"""Motion beats with a confidence (issue 13): fallback to the music's beats or free play, no tempo
octave flip from smoothing, music that outlasts its motion."""
import dataclasses

import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from kagura.nodes.core.types import MotionClip
from kagura.nodes.motion import analysis
from kagura.nodes.motion.bvh import read_bvh
from kagura.nodes.motion.library import build_library, transition_table
from kagura.nodes.motion.mixer import MasterClock, Mixer
from kagura.nodes.motion.types import MotionLibrary, TransitionTable

from .conftest import shared_bvh

CMU = ("cmu_005_02.bvh", "cmu_005_05.bvh", "cmu_005_09.bvh")
BANDAI = ("bandai/dataset-1_kick_normal_001.bvh", "bandai/dataset-1_walk_musical_001.bvh",
          "bandai/dataset-2_walk_normal_001.bvh")


def _jitter_clip(clip, seed=0, seconds=None):
    """The clip's skeleton moved by smoothed noise: a motion with no pulse at all."""
    rng = np.random.default_rng(seed)
    T, J = clip.rotations.shape[:2]
    from scipy.ndimage import gaussian_filter1d

    rv = gaussian_filter1d(rng.normal(0, 0.6, (T, J, 3)), 6, axis=0)
    rot = quat.from_rotvec(rv)
    return dataclasses.replace(clip, name="jitter", rotations=rot, meta={})


@pytest.mark.parametrize("name", CMU)
def test_cmu_tempo_survives_smoothing_or_is_not_used(name):
    c = read_bvh(shared_bvh(name))
    r = analysis.motion_periodicity(c["rotations"], c["fps"], smooth_s=0.04)
    same = abs(r["bpm_raw"] - r["bpm_smoothed"]) <= 0.02 * min(r["bpm_raw"], r["bpm_smoothed"])
    lib = build_library([MotionClip(**c)], smooth_s=0.04, name="cmu")
    assert same or r["confidence"] == 0.0
    # a low confidence is used as such: no tempo from this motion
    if r["confidence"] < 0.6:
        assert lib["meta"]["beat_source"] == ["free"] and lib["meta"]["beat_fallback"] == ["free"]
    if name == "cmu_005_09.bvh":   # 109 BPM raw, 63 smoothed: the octave flip the issue measured
        assert not same and lib["meta"]["beat_source"] == ["free"]


def test_bandai_walks_keep_their_tempo_and_the_kick_plays_free():
    clips = [MotionClip(**read_bvh(shared_bvh(n))) for n in BANDAI]
    lib = MotionLibrary(**build_library(clips, smooth_s=0.04, name="bandai"))
    assert lib.meta["beat_source"] == ["free", "motion", "motion"]
    assert lib.meta["beat_fallback"] == ["free", None, None]
    conf = lib.meta["beat_confidence"]
    assert conf[0] == 0.0 and min(conf[1:]) >= 0.8
    for c in (1, 2):   # a walk's own tempo, the same raw and smoothed
        r = analysis.motion_periodicity(clips[c].rotations, clips[c].fps, smooth_s=0.04)
        assert abs(r["bpm_raw"] - r["bpm_smoothed"]) <= 0.02 * r["bpm_raw"]
        assert lib.bpm[c] == pytest.approx(r["bpm_smoothed"])
    tab = TransitionTable(**transition_table(lib))
    assert np.isfinite(tab.pose_distance).all()
    # SYNC leaves the free kick at its own speed while the walks lock to the clock
    mixer = Mixer(clips[0], MasterClock(150.0), lib, tab)
    mixer.load("A", 0, 2)
    mixer.load("B", 1, 2)
    for d in "AB":
        mixer.apply({"do": "play", "deck": d})
        mixer.apply({"do": "sync", "deck": d})
    for _ in range(30):
        mixer.tick(1.0 / 30)
    assert mixer.deck("A").rate == 1.0
    assert mixer.deck("B").rate != pytest.approx(1.0, abs=0.05)


def test_demo_dances_trust_their_motion_beats(demo_lib):
    assert all(f is None for f in demo_lib.meta["beat_fallback"])
    assert min(demo_lib.meta["beat_confidence"]) >= 0.9


def test_weak_motion_falls_back_to_the_music(demo_clips):
    clip = _jitter_clip(demo_clips[0])
    music = dict(demo_clips[0].meta["music"])
    lib = build_library([clip], [music], name="weak")
    assert lib["meta"]["beat_fallback"] == ["music"] and lib["meta"]["beat_confidence"][0] < 0.6
    beats = np.asarray(lib["beat_times"][0])
    assert np.array_equal(lib["motion_beats"][0], np.round(beats * 60).astype(np.int64))
    assert np.all(lib["beat_goodness"][0] == 1.0)
    # without music the same motion plays free
    free = build_library([clip], name="weak")
    assert free["meta"]["beat_source"] == ["free"] and free["meta"]["beat_fallback"] == ["free"]


def test_music_that_outlasts_the_motion_is_trimmed(demo_clips):
    clip = demo_clips[0]
    m = clip.meta["music"]
    beats = np.asarray(m["beat_times"])
    period = float(np.median(np.diff(beats)))
    duration = (len(clip.rotations) - 1) / clip.fps
    longer = {**m, "beat_times": np.concatenate([beats, beats[-1] + period * np.arange(1, 40)]).tolist(),
              "duration": duration + 30.0}
    lib = build_library([clip], [longer], name="long")
    assert lib["beat_times"][0][-1] <= duration
    assert len(lib["beat_times"][0]) == np.sum(beats <= duration + 1e-9)
    assert lib["meta"]["music_trimmed_s"][0] == pytest.approx(30.0, abs=1e-3)
    late = {**m, "beat_times": (duration + 1.0 + period * np.arange(8)).tolist()}
    with pytest.raises(InputError, match=r"clip 'bounce': its music has 0 beats within the motion"):
        build_library([clip], [late], name="late")


def test_stance_feet_and_their_term():
    h = np.array([[1.0, 9.0], [9.0, 1.0], [1.0, 1.0], [9.0, 9.0]])
    s = analysis.stance_feet(h, contact_height=3.0)
    assert s.tolist() == [0, 1, -1, -1]
    e = analysis.e_stance(s, s)
    assert e[0, 1] == 1.0 and e[1, 0] == 1.0 and e[0, 0] == 0.0 and not e[2:].any() and not e[:, 2:].any()


def test_the_table_keeps_each_beats_stance_and_weighs_it_on_request(demo_lib, demo_table):
    from kagura.nodes.motion.library import candidates, e_trans_block

    assert demo_table.stance.shape == demo_table.beat_times.shape
    assert set(np.unique(demo_table.stance)) <= {-1, 0, 1} and (demo_table.stance >= 0).any()
    plain = e_trans_block(demo_table, 0, 1)
    weighed = e_trans_block(demo_table, 0, 1, w3=1.0)
    o = demo_table.offsets
    mismatch = analysis.e_stance(demo_table.stance[o[0]:o[1]], demo_table.stance[o[1]:o[2]])
    assert np.allclose(weighed - plain, mismatch) and mismatch.any()
    best = candidates(demo_table, 0, 4, 1, k=1, w3=10.0)[0]
    s_a = demo_table.stance[o[0] + 4]
    if s_a >= 0:
        assert demo_table.stance[o[1] + best["beat"]] in (s_a, -1)
