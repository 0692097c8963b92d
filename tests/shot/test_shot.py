"""The performer shot: layers composed the USD way, the face on the head joint, one song."""
import numpy as np
import pytest

from kagura.nodes.core import quat
from kagura.nodes.face.headpose import yaw_pitch_roll_to_quat
from kagura.nodes.motion.skeleton import forward_kinematics
from kagura.nodes.usd.skel import skinned_points
from kagura.nodes.usd.stage import open_stage, validate_stage

from .conftest import build_shot


def test_the_shot_and_each_layer_validate(shot):
    for name in ("shot", "rig", "face", "body"):
        assert validate_stage(shot.paths[name]) == [], name


def test_layers_are_composed_by_relative_references(shot):
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(shot.paths["shot"]))
    refs = layer.GetPrimAtPath("/Shot/Performer").referenceList.prependedItems
    assert [r.assetPath for r in refs] == ["./face_anim.usda", "./body_anim.usda", "./rig.usda"]
    stage = open_stage(shot.paths["shot"])
    used = {Sdf.Layer.FindOrOpen(str(shot.paths[k])) for k in ("rig", "face", "body")}
    assert used <= set(stage.GetUsedLayers())
    # each animation layer holds animation only: no geometry, no skeleton definition
    for k in ("face", "body"):
        alone = open_stage(shot.paths[k])
        types = {p.GetTypeName() for p in alone.Traverse()}
        assert types == {"SkelRoot", "SkelAnimation"}, (k, types)


def test_one_fps_and_the_song_length(shot):
    from pxr import Usd

    n = int(np.floor(shot.duration * shot.fps + 1e-6)) + 1
    for k in ("shot", "face", "body"):
        st = open_stage(shot.paths[k])
        assert st.GetTimeCodesPerSecond() == shot.fps and st.GetFramesPerSecond() == shot.fps, k
    st = open_stage(shot.paths["shot"])
    assert (st.GetStartTimeCode(), st.GetEndTimeCode()) == (0, n - 1)
    anim = st.GetPrimAtPath("/Shot/Performer/Animation")
    for attr in ("rotations", "blendShapeWeights"):
        samples = anim.GetAttribute(attr).GetTimeSamples()
        assert samples[0] == 0 and samples[-1] == n - 1 and len(samples) == n, attr
    assert (n - 1) / shot.fps <= shot.duration < n / shot.fps


def test_the_song_prim_names_an_existing_file_and_the_music_source(shot):
    from pxr import UsdMedia

    st = open_stage(shot.paths["shot"])
    audio = UsdMedia.SpatialAudio(st.GetPrimAtPath("/Shot/Song"))
    assert audio
    path = audio.GetFilePathAttr().Get()
    assert path.path == "./song.wav" and path.resolvedPath
    assert (shot.folder / "song.wav").is_file() and path.resolvedPath.endswith("song.wav")
    assert audio.GetStartTimeAttr().Get() == 0 and audio.GetAuralModeAttr().Get() == "nonSpatial"
    anim = st.GetPrimAtPath("/Shot/Performer/Animation")
    assert "KaguraMusicAPI" in anim.GetAppliedSchemas()
    assert anim.GetAttribute("kagura:music:source").Get() == "./song.wav"
    assert anim.GetAttribute("kagura:music:bpm").Get() == 120.0
    assert len(anim.GetAttribute("kagura:music:beatTimes").Get()) == len(np.arange(0.5, shot.duration, 0.5))


def _expected_face(shot, frame):
    """kagura's own numbers: the face's rest points in skeleton space carried by the head joint's
    transform (the dance's FK with the weighted singing head), after its blendshapes."""
    ch = shot.character
    h = ch.joint_names.index("Head")
    rot = np.array(shot.rotations[frame:frame + 1], dtype=float)
    sing = yaw_pitch_roll_to_quat(shot.head_weight * shot.head_angles[frame:frame + 1])
    rot[:, h] = quat.mul(rot[:, h], sing)
    g, pos = forward_kinematics(ch.parents, ch.rest_translations, shot.root[frame:frame + 1], rot)
    _, rest = forward_kinematics(ch.parents, ch.rest_translations, ch.rest_translations[:1],
                                 quat.identity((1, ch.n_joints)))
    face = shot.face
    shaped = face["points"] + np.einsum("s,svc->vc", shot.weights[frame], face["offsets"])
    on_head = shaped - face["pivot"] + rest[0, h]
    return quat.rotate(g[0, h], on_head - rest[0, h]) + pos[0, h]


def test_the_face_follows_the_head_joint_over_the_whole_song(shot):
    st = open_stage(shot.paths["shot"])
    n = len(shot.rotations)
    frames = np.linspace(0, n - 1, 7).round().astype(int)
    moved = []
    for f in frames:
        got = skinned_points(st, "/Shot/Performer/Face", float(f))
        np.testing.assert_allclose(got, _expected_face(shot, f), atol=2e-3, err_msg=f"frame {f}")
        moved.append(got)
    # the face really travels with the dance and the singing (the test could fail)
    assert max(np.abs(m - moved[0]).max() for m in moved) > 5.0


def test_the_singing_head_is_added_to_the_dance_not_replacing_it(shot):
    st = open_stage(shot.paths["shot"])
    h = shot.character.joint_names.index("Head")
    f = len(shot.rotations) // 2
    got = np.array(st.GetPrimAtPath("/Shot/Performer/Animation").GetAttribute("rotations").Get(f))[h]
    got = got[[3, 0, 1, 2]]   # Gf keeps the imaginary part first
    dance = shot.rotations[f, h]
    sing = yaw_pitch_roll_to_quat(shot.head_weight * shot.head_angles[f:f + 1])[0]
    added = quat.mul(dance, sing)
    assert quat.angle_between(got, added) < 1e-3
    assert quat.angle_between(got, dance) > 0.05 and quat.angle_between(got, sing) > 0.01


def test_the_body_is_skinned_smoothly(shot):
    ch = shot.character
    w = np.asarray(ch.joint_weights)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-5)
    # not bone proxies: many vertices blend two or more joints
    assert (np.sort(w, 1)[:, -2] > 0.1).mean() > 0.3
    st = open_stage(shot.paths["shot"])
    a = skinned_points(st, "/Shot/Performer/Body", 0.0)
    b = skinned_points(st, "/Shot/Performer/Body", float(len(shot.rotations) // 2))
    assert np.abs(a - b).max() > 5.0


def test_another_dance_overrides_one_layer_and_leaves_the_others_untouched(shot, tmp_path):
    from kagura.nodes.core.types import MotionClip
    from kagura.nodes.motion.demo import demo_dance
    from kagura.nodes.shot.performer import compose_shot, dance_tracks, write_body_layer

    before = {k: p.read_bytes() for k, p in shot.paths.items() if k != "frames"}
    n = len(shot.rotations)
    root, rot, _ = dance_tracks(MotionClip(**demo_dance("robot", fps=60.0)), shot.character, fps=shot.fps, n_frames=n)
    body_b = write_body_layer(shot.folder / "body_anim_robot.usda", shot.character, root_translation=root,
                              rotations=rot, head_angles=shot.head_angles, head_weight=shot.head_weight, fps=shot.fps)
    shot_b = compose_shot(shot.folder / "shot_robot.usda", [shot.paths["face"], body_b, shot.paths["rig"]],
                          song_file=shot.folder / "song.wav", fps=shot.fps, n_frames=n)
    try:
        assert {k: p.read_bytes() for k, p in shot.paths.items() if k != "frames"} == before
        assert validate_stage(shot_b) == []
        a, b = open_stage(shot.paths["shot"]), open_stage(shot_b)
        f = n // 2
        # the face's weights are the same layer's; the dance differs
        wa = np.array(a.GetPrimAtPath("/Shot/Performer/Animation").GetAttribute("blendShapeWeights").Get(f))
        wb = np.array(b.GetPrimAtPath("/Shot/Performer/Animation").GetAttribute("blendShapeWeights").Get(f))
        np.testing.assert_array_equal(wa, wb)
        body_a = skinned_points(a, "/Shot/Performer/Body", float(f))
        body_b_pts = skinned_points(b, "/Shot/Performer/Body", float(f))
        assert np.abs(body_a - body_b_pts).max() > 5.0
    finally:
        for p in (body_b, shot_b):
            p.unlink()


def test_a_dance_on_another_skeleton_is_refused(shot):
    from kagura.nodes.core.types import MotionClip
    from kagura.nodes.motion.demo import demo_dance
    from kagura.nodes.shot.performer import dance_tracks
    from kagura.runner.errors import InputError

    d = demo_dance("wave", fps=60.0)
    d["joint_names"] = ["X" + n for n in d["joint_names"]]
    with pytest.raises(InputError, match="retarget"):
        dance_tracks(MotionClip(**d), shot.character, fps=30.0, n_frames=10)
