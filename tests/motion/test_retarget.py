"""Retargeting through skeleton profiles (issue 13): a Bandai Namco clip on a CMU library."""
import dataclasses

import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from kagura.nodes.core.types import MotionClip
from kagura.nodes.motion import retarget as rt
from kagura.nodes.motion.bvh import read_bvh
from kagura.nodes.motion.demo import demo_dance
from kagura.nodes.motion.library import build_library
from kagura.nodes.motion.skeleton import clip_positions, resample

from .conftest import shared_bvh


def test_shipped_profiles_load_and_fit_their_skeletons():
    assert rt.profiles() == ["bandai", "cesium_man", "cmu", "kagura_demo", "mixamo"]
    for n in rt.profiles():
        p = rt.load_profile(n)
        assert set(p["joints"]) == set(rt.ROLES) and len(p["feet"]) == 2 and len(p["hands"]) == 2
    assert rt.detect_profile(demo_dance("bounce")["joint_names"])["name"] == "kagura_demo"
    with pytest.raises(InputError, match="no skeleton profile 'maya_hik'; profiles: bandai, cesium_man, cmu, kagura_demo, mixamo"):
        rt.load_profile("maya_hik")


def _as_mixamo(clip, prefix):
    """A Bandai clip with its joints renamed to Mixamo's (spelled with `prefix`): a Mixamo skeleton's
    names on real motion, since no Mixamo capture ships with the shared data."""
    bandai, mixamo = rt.load_profile("bandai")["joints"], rt.load_profile("mixamo")["joints"]
    rename = {bandai[r]: prefix + mixamo[r] for r in rt.ROLES}
    return dataclasses.replace(clip, name="mixamo_" + clip.name, joint_names=[rename.get(n, n) for n in clip.joint_names])


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig_", ""])
def test_a_mixamo_skeleton_is_detected_in_any_spelling_and_retargeted(prefix):
    cmu = MotionClip(**read_bvh(shared_bvh("cmu_005_02.bvh")))
    src = _as_mixamo(MotionClip(**read_bvh(shared_bvh("bandai/dataset-2_walk_normal_001.bvh"))), prefix)
    prof = rt.detect_profile(src.joint_names)
    assert prof["name"] == "mixamo" and prof["joints"]["hips"] == prefix + "Hips"
    assert prof["feet"] == [prefix + "LeftFoot", prefix + "RightFoot"]
    # a named profile is spelled the skeleton's way too
    assert rt.spelled_for(rt.load_profile("mixamo"), src.joint_names) == prof
    lib = build_library([cmu, src], smooth_s=0.04, name="mixed")
    assert lib["meta"]["retargeted"] == [src.name]
    err = rt.bone_direction_error(resample(src, cmu.fps), lib["clips"][1], "mixamo", "cmu")
    assert err.mean() < 10.0


def test_a_profile_with_bad_prefixes_is_refused(tmp_path):
    doc = (rt.PROFILE_DIR / "mixamo.yaml").read_text().replace('prefixes: ["mixamorig:"', 'prefixes: [3, "mixamorig:"')
    (tmp_path / "bad.yaml").write_text(doc)
    with pytest.raises(InputError, match=r"bad.yaml: `prefixes` must be a list of strings"):
        rt.load_profile(tmp_path / "bad.yaml")


def test_swing_takes_one_direction_onto_another():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = -a[0]                                   # the opposite case
    q = rt.swing(a, b)
    got = quat.rotate(q, a)
    assert np.allclose(got / np.linalg.norm(got, axis=1, keepdims=True), b / np.linalg.norm(b, axis=1, keepdims=True),
                       atol=1e-9)


@pytest.mark.parametrize("name", ["dataset-2_walk_normal_001.bvh", "dataset-1_kick_normal_001.bvh"])
def test_a_bandai_clip_on_a_cmu_library_stands_upright(name):
    cmu = MotionClip(**read_bvh(shared_bvh("cmu_005_02.bvh")))
    src = MotionClip(**read_bvh(shared_bvh(f"bandai/{name}")))
    lib = build_library([cmu, src], smooth_s=0.04, name="mixed")
    out = lib["clips"][1]
    assert lib["meta"]["retargeted"] == [src.name] and out.joint_names == cmu.joint_names
    cmu_prof, feet_names = rt.load_profile("cmu"), ["CC_Base_L_Foot", "CC_Base_R_Foot", "CC_Base_L_ToeBase",
                                                    "CC_Base_R_ToeBase"]
    feet = [cmu.joint_names.index(n) for n in feet_names]
    pt, pr = clip_positions(cmu), clip_positions(out)
    floor_t, floor_r = rt.lowest_foot_height(pt, feet), rt.lowest_foot_height(pr, feet)
    assert abs(floor_r - floor_t) <= 2.0                                   # feet on the floor (cm)
    hips = cmu.joint_names.index(cmu_prof["joints"]["hips"])
    h_t = np.median(pt[:, hips, 1]) - floor_t
    h_r = np.median(pr[:, hips, 1]) - floor_r
    assert abs(h_r / h_t - 1.0) <= 0.10                                    # root height
    head = cmu.joint_names.index(cmu_prof["joints"]["head"])
    up = pr[:, head] - pr[:, hips]
    tilt = np.degrees(np.arccos(up[:, 1] / np.linalg.norm(up, axis=1)))
    assert np.mean(tilt) < 15.0                                            # upright, not 90 degrees off
    src = resample(src, cmu.fps)                                           # the library's rate
    err = rt.bone_direction_error(src, out, "bandai", "cmu")
    assert err.mean() < 10.0                                               # bones follow the source
    # a rename alone (the joint_map path) does not stand on the library's floor: the measures can fail
    renamed = {v: cmu_prof["joints"][k] for k, v in rt.load_profile("bandai")["joints"].items()}
    mapped = build_library([cmu, src], joint_map=renamed, name="renamed")["clips"][1]
    pm = clip_positions(mapped)
    floor_m = rt.lowest_foot_height(pm, feet)
    assert abs(floor_m - floor_t) > 2.0 or abs((np.median(pm[:, hips, 1]) - floor_m) / h_t - 1.0) > 0.10


def test_a_skeleton_without_a_profile_is_refused_by_name():
    d = demo_dance("bounce")
    odd = dataclasses.replace(MotionClip(**d), name="odd",
                              joint_names=[f"j{k}" for k in range(len(d["joint_names"]))])
    with pytest.raises(InputError, match=r"clip 'odd' \(source\): no skeleton profile fits its joints"):
        rt.retarget(odd, MotionClip(**d))
    with pytest.raises(InputError, match="clip 'odd' is on a different skeleton"):
        build_library([MotionClip(**d), odd], name="lib")


def test_bandai_travel_moves_onto_the_root_with_the_same_world_positions():
    from kagura.nodes.motion.skeleton import travel_on_root

    src = MotionClip(**read_bvh(shared_bvh("bandai/dataset-2_walk_normal_001.bvh")))
    out = travel_on_root(src)
    # every joint where it was but the root itself, a dummy at the origin that now follows the walk
    np.testing.assert_allclose(clip_positions(out)[:, 1:], clip_positions(src)[:, 1:], atol=1e-6)
    hips = src.joint_names.index("Hips")
    assert np.ptp(out.root_translation[:, 2]) > 500          # the walk's travel, on the root now
    assert np.ptp(out.translations[:, hips, [0, 2]], axis=0).max() == 0.0 and out.translations[:, hips, 1].std() > 0.5
