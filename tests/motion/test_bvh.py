"""BVH reading and writing: layouts, round trips, the real CMU dances, and bad files."""
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from kagura.nodes.motion.bvh import read_bvh, write_bvh
from kagura.nodes.motion.skeleton import clip_positions
from kagura.nodes.core.types import MotionClip

from .conftest import shared_bvh

# A root with positions listed after rotations, a joint in XZY order, a 6-channel (translating)
# joint, a rotation-only leaf with an End Site, and values that wrap past 180 degrees.
SMALL = """HIERARCHY
ROOT hips
{
  OFFSET 0 90 0
  CHANNELS 6 Yrotation Xposition Zrotation Yposition Xrotation Zposition
  JOINT spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT slider
    {
      OFFSET 5 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 4 0
      }
    }
  }
  JOINT leg
  {
    OFFSET 8 -5 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.033333
10 1 20 2 30 3   5 6 7   1 2 3 40 50 60   170 -80 10
12 1.5 22 2 33 3   8 9 10  1 2 4 45 55 65   -175 -85 20
14 2 24 2 36 3   11 12 13 1 2 5 50 60 70  179 -89.9 30
"""


def _write(tmp_path, text, name="m.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_small_layout_is_read_as_declared(tmp_path):
    c = MotionClip(**read_bvh(_write(tmp_path, SMALL)))
    assert c.joint_names == ["hips", "spine", "slider", "leg"]
    assert list(c.parents) == [-1, 0, 1, 0]
    assert c.fps == 30.0 and c.meta["frame_time"] == 0.033333
    assert c.meta["end_sites"] == {"slider": [0.0, 4.0, 0.0], "leg": [0.0, -40.0, 0.0]}
    # root position channels are the root's absolute position (the OFFSET is only its rest place)
    np.testing.assert_allclose(c.root_translation[1], [1.5, 2.0, 3.0])
    # root rotation: channels Y, Z, X in that order -> R = Ry Rz Rx
    np.testing.assert_allclose(quat.to_matrix(c.rotations[0, 0]),
                               quat.to_matrix(quat.from_euler([10, 20, 30], "YZX", degrees=True)), atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(c.rotations[2, 1]),
                               quat.to_matrix(quat.from_euler([11, 12, 13], "XZY", degrees=True)), atol=1e-12)
    # the 6-channel joint's position channels replace its offset per frame; the others keep theirs
    np.testing.assert_allclose(c.translations[2, 2], [1, 2, 5])
    np.testing.assert_allclose(c.translations[:, 3], np.broadcast_to([8, -5, 0], (3, 3)))


def test_round_trip_keeps_layout_and_values(tmp_path):
    src = MotionClip(**read_bvh(_write(tmp_path, SMALL)))
    out = tmp_path / "out.bvh"
    write_bvh(src, out)
    back = MotionClip(**read_bvh(out))
    assert back.meta["channels"] == src.meta["channels"]
    assert back.meta["end_sites"] == src.meta["end_sites"]
    assert back.meta["frame_time"] == src.meta["frame_time"]
    assert np.rad2deg(quat.angle_between(src.rotations, back.rotations)).max() < 1e-4
    np.testing.assert_allclose(back.root_translation, src.root_translation, atol=1e-6)
    np.testing.assert_allclose(back.translations[:, 1:], src.translations[:, 1:], atol=1e-6)
    np.testing.assert_allclose(clip_positions(back), clip_positions(src), atol=1e-5)


def test_written_euler_curves_do_not_wrap(tmp_path):
    # a joint spinning past 180 degrees must come out as one continuous curve
    src = MotionClip(**read_bvh(_write(tmp_path, SMALL)))
    T = 40
    ang = np.linspace(0, 400, T)
    rot = np.repeat(src.rotations[:1], T, axis=0)
    rot[:, 3] = quat.from_euler(np.stack([ang, 0 * ang, 0 * ang], 1), "ZYX", degrees=True)
    clip = MotionClip(**{**src.__dict__, "rotations": rot, "root_translation": np.repeat(src.root_translation[:1], T, 0),
                         "translations": np.repeat(src.translations[:1], T, 0)})
    out = tmp_path / "spin.bvh"
    write_bvh(clip, out)
    lines = out.read_text().splitlines()
    values = np.array([l.split() for l in lines[lines.index("MOTION") + 3:]], float)
    z = values[:, -3]  # leg's Zrotation (its channels are last)
    assert np.abs(np.diff(z)).max() < 15
    np.testing.assert_allclose(z[-1], 400.0, atol=1e-4)


def test_cmu_dances_load_and_round_trip(tmp_path):
    for name in ("cmu_005_02.bvh", "cmu_005_05.bvh", "cmu_005_09.bvh"):
        c = MotionClip(**read_bvh(shared_bvh(name)))
        assert len(c.joint_names) == 100 and c.fps == 60.0 and c.joint_names[0] == "CC_Base_Hip"
        out = tmp_path / name
        write_bvh(c, out)
        back = MotionClip(**read_bvh(out))
        err = np.rad2deg(quat.angle_between(c.rotations, back.rotations)).max()
        assert err < 1e-4, f"{name}: rotations differ by {err} degrees"
        np.testing.assert_allclose(back.root_translation, c.root_translation, atol=1e-5)
        np.testing.assert_array_equal(back.offsets, c.offsets)
        assert back.meta["channels"] == c.meta["channels"]


BAD = {
    "channel count": (SMALL.replace("CHANNELS 3 Xrotation Zrotation Yrotation", "CHANNELS 4 Xrotation Zrotation Yrotation"),
                      r"m\.bvh:10: joint 'spine' declares CHANNELS 4 but 'JOINT' is not a channel"),
    "values per frame": (SMALL.replace("12 1.5 22 2 33 3   8 9 10", "12 1.5 22 2 33 3   8 9"),
                         r"m\.bvh:34: frame 1 has 17 values but the hierarchy declares 18 channels"),
    "truncated": ("\n".join(SMALL.splitlines()[:-2]) + "\n",
                  r"truncated MOTION block: the header declares 3 frames but the file holds 1"),
    "non-numeric": (SMALL.replace("14 2 24", "14 2 abc"), r"m\.bvh:35: frame 2, channel 2: 'abc' is not a number"),
    "nan": (SMALL.replace("14 2 24", "14 2 nan"), r"m\.bvh:35: frame 2, channel 2 is nan \(not finite\)"),
    "zero frames": ("\n".join(SMALL.splitlines()[:-3]).replace("Frames: 3", "Frames: 0") + "\n",
                    r"m\.bvh:31: the clip has zero frames"),
    "no motion": (SMALL.split("MOTION")[0], r"no MOTION block"),
    "bad offset": (SMALL.replace("OFFSET 8 -5 0", "OFFSET 8 x 0"), r"m\.bvh:22: OFFSET of joint 'leg' must be a number, found 'x'"),
    "two rotations": (SMALL.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 2 Zrotation Yrotation"),
                      r"joint 'leg' has 2 rotation channels"),
    # an Euler order the quaternion code could not read never gets past the reader
    "repeated rotation": (SMALL.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Zrotation Xrotation"),
                          r"m\.bvh:23: joint 'leg' lists a channel twice"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_name_file_line_and_problem(tmp_path, case):
    text, pattern = BAD[case]
    with pytest.raises(InputError, match=pattern):
        read_bvh(_write(tmp_path, text))
