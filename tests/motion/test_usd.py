"""Dance USD: UsdValidation, read back, KaguraMusicAPI, and a real Blender import."""
import dataclasses

import numpy as np
import pytest

from kagura.nodes.core import quat
from kagura.nodes.motion.bvh import read_bvh
from kagura.nodes.motion.demo import demo_dance
from kagura.nodes.motion.usd_io import read_usd_motion, write_dance_usd
from kagura.nodes.usd.stage import validate_stage
from kagura.nodes.core.types import MotionClip
from tests.support.dance import assert_blender_deforms_like_kagura, blender_dance

from .conftest import shared_bvh


@pytest.fixture(scope="module")
def short_dance():
    c = MotionClip(**demo_dance("wave", n_beats=9))
    return dataclasses.replace(c, rotations=c.rotations[:60], root_translation=c.root_translation[:60])


@pytest.fixture(scope="module")
def written(tmp_path_factory, short_dance):
    path = tmp_path_factory.mktemp("usd") / "wave.usda"
    write_dance_usd(path, short_dance)
    return path


def test_stage_validates_and_reads_back(written, short_dance):
    assert validate_stage(written) == []
    back = MotionClip(**read_usd_motion(written))
    assert back.joint_names == short_dance.joint_names and list(back.parents) == list(short_dance.parents)
    assert back.fps == 60.0 and len(back.rotations) == 60
    assert np.rad2deg(quat.angle_between(back.rotations, short_dance.rotations)).max() < 1e-4   # float32 in USD
    np.testing.assert_allclose(back.root_translation, short_dance.root_translation, atol=1e-4)
    music = back.meta["music"]
    assert music["bpm"] == 112.0
    np.testing.assert_allclose(music["beat_times"], short_dance.meta["music"]["beat_times"])
    np.testing.assert_allclose(music["downbeat_times"], short_dance.meta["music"]["downbeat_times"])


def test_music_schema_attributes(written):
    from pxr import Usd

    stage = Usd.Stage.Open(str(written))
    root = stage.GetDefaultPrim()
    assert root.GetTypeName() == "SkelRoot" and "KaguraMusicAPI" in root.GetAppliedSchemas()
    assert root.GetAttribute("kagura:music:bpm").Get() == 112.0
    assert stage.GetTimeCodesPerSecond() == 60.0 and stage.GetEndTimeCode() == 59.0


def test_cmu_dance_to_usd(tmp_path):
    c = MotionClip(**read_bvh(shared_bvh("cmu_005_05.bvh")))
    c = dataclasses.replace(c, rotations=c.rotations[:120], root_translation=c.root_translation[:120])
    path = tmp_path / "cmu.usdc"
    write_dance_usd(path, c)
    assert validate_stage(path) == []
    back = MotionClip(**read_usd_motion(path))
    assert len(back.joint_names) == 100
    assert np.rad2deg(quat.angle_between(back.rotations, c.rotations)).max() < 1e-3


def test_bandai_dance_to_usd_keeps_joint_translations(tmp_path):
    from kagura.nodes.motion.skeleton import clip_positions

    c = MotionClip(**read_bvh(shared_bvh("bandai/dataset-1_walk_musical_001.bvh")))
    path = tmp_path / "bandai.usdc"
    write_dance_usd(path, c)
    assert validate_stage(path) == []
    back = MotionClip(**read_usd_motion(path))
    assert back.translations is not None
    # float32 in USD: positions a few metres from the origin keep about 1e-4 cm
    np.testing.assert_allclose(back.translations[:, 1:], c.translations[:, 1:], atol=1e-3)
    np.testing.assert_allclose(clip_positions(back), clip_positions(c), atol=1e-3)


def test_blender_deforms_the_body_like_kagura(written, short_dance):
    frames = [0, 23, 59]
    got = blender_dance(written, frames)
    assert_blender_deforms_like_kagura(got, short_dance, frames)
    # the body really moved between the frames
    assert np.abs(np.array(got["frames"]["59"]) - np.array(got["frames"]["0"])).max() > 0.1


def test_a_zero_rotation_in_the_file_names_its_joint_and_frame(written, short_dance, tmp_path):
    from pxr import Usd, UsdSkel, Vt

    from kagura.runner.errors import InputError

    stage = Usd.Stage.Open(str(written))
    anim = next(UsdSkel.Animation(p) for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    rot = np.array(anim.GetRotationsAttr().Get(5), dtype=np.float32)
    assert str(anim.GetJointsAttr().Get()[3]).endswith(short_dance.joint_names[3])
    rot[3] = 0.0
    anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(rot), 5)
    bad = tmp_path / "zero.usda"
    stage.Export(str(bad))
    with pytest.raises(InputError, match=rf"zero\.usda: SkelAnimation rotation of joint "
                                         rf"'{short_dance.joint_names[3]}' at time code 5 \(frame 5\)"):
        read_usd_motion(bad)
