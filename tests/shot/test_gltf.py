"""A real glTF 2.0 character (Khronos' CesiumMan: 19-joint skin, 3,273 vertices, a 2 s walk, Z up)
read into the rig, and a shot of it walking (its own animation) that validates, deforms as glTF
says and imports in Blender; the demo dance and a CMU clip retargeted onto its skeleton, and a
shot of it dancing the demo dance."""
from pathlib import Path

import numpy as np
import pytest

from kagura.nodes.core import quat
from kagura.nodes.face.headpose import yaw_pitch_roll_to_quat
from kagura.nodes.usd.skel import skinned_points
from kagura.nodes.usd.stage import open_stage, validate_stage

from .conftest import blender_vs_usdskel, build_shot

CESIUM = Path(__file__).resolve().parents[3] / "shared" / "data" / "character" / "CesiumMan.glb"

pytestmark = pytest.mark.skipif(not CESIUM.is_file(), reason=f"needs {CESIUM} (../shared)")


@pytest.fixture(scope="module")
def cesium():
    from kagura.nodes.shot.gltf import read_gltf

    return read_gltf(CESIUM)


@pytest.fixture(scope="module")
def cesium_shot(cesium, tmp_path_factory):
    character, clip = cesium
    duration = (clip.n_frames - 1) / clip.fps
    return build_shot(tmp_path_factory.mktemp("gltf") / "performer", fps=30.0, duration=duration, head_weight=0.5,
                      character=character, clip=clip)


def _gltf_skinned(t: float | None, head_node: int | None = None, sing=None) -> np.ndarray:
    """The glTF specification's skinning (section 3.7.3) straight from the file, independently of
    kagura's joint order, rest pose and USD: v' = sum_k w_k G[j_k](t) IBM[j_k] v, in centimetres
    (t None: the nodes' own transforms, no animation). `sing` (w, x, y, z), a rotation about the
    scene's axes, is added after `head_node`'s own, turned into its rest frame: r0^-1 sing r0."""
    import pygltflib

    from kagura.nodes.shot.gltf import accessor, node_matrix, sample_channel

    g = pygltflib.GLTF2().load(str(CESIUM))
    anim = g.animations[0]
    local = {i: node_matrix(n) for i, n in enumerate(g.nodes)}
    trs = {}
    for c in anim.channels if t is not None else []:
        s = anim.samplers[c.sampler]
        trs.setdefault(c.target.node, {})[c.target.path] = sample_channel(
            accessor(g, s.input).ravel(), accessor(g, s.output), s.interpolation, np.array([t]),
            rotation=c.target.path == "rotation")[0]
    for i, ch in trs.items():
        n = g.nodes[i]
        x, y, z, w = ch.get("rotation", n.rotation)
        m = np.eye(4)
        m[:3, :3] = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                              [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                              [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]) * ch.get("scale", n.scale)
        m[:3, 3] = ch.get("translation", n.translation)
        local[i] = m
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}

    def world(i, m=local):
        return m[i] if i not in parent else world(parent[i], m) @ m[i]

    if sing is not None:
        rest = {i: node_matrix(n) for i, n in enumerate(g.nodes)}
        r0 = world(head_node, rest)[:3, :3]
        r0 /= np.cbrt(np.linalg.det(r0))
        added = np.eye(4)
        added[:3, :3] = r0.T @ quat.to_matrix(sing) @ r0
        local[head_node] = local[head_node] @ added

    skin = g.skins[0]
    ibm = accessor(g, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_m = np.stack([world(j) @ ibm[k] for k, j in enumerate(skin.joints)])
    prim = g.meshes[0].primitives[0]
    v = np.c_[accessor(g, prim.attributes.POSITION), np.ones(len(accessor(g, prim.attributes.POSITION)))]
    jn = accessor(g, prim.attributes.JOINTS_0).astype(int)
    wt = accessor(g, prim.attributes.WEIGHTS_0).astype(float)
    out = np.einsum("vk,vkab,vb->va", wt, joint_m[jn], v)[:, :3]
    return out * 100.0


def test_the_gltf_reads_as_a_skinned_y_up_character_in_centimetres(cesium):
    character, clip = cesium
    assert character.n_joints == 19 and len(character.points) == 3273
    assert character.joint_indices.shape == (3273, 4)
    np.testing.assert_allclose(character.joint_weights.sum(1), 1.0, atol=1e-6)
    assert (np.sort(character.joint_weights, 1)[:, -2] > 0.1).mean() > 0.2    # smooth, not rigid
    assert all(p < j for j, p in enumerate(character.parents) if p >= 0)
    # Z up in the file, Y up here: a 1.51 m man standing on y = 0, facing +Z
    lo, hi = character.points.min(0), character.points.max(0)
    assert abs(character.height - 150.655) < 0.01 and abs(lo[1]) < 1e-3
    assert np.ptp(character.points[:, 0]) > 100 > np.ptp(character.points[:, 2])   # arms out along X
    assert character.head == "Skeleton_neck_joint_2" and character.meters_per_unit == 0.01
    assert clip.fps == 24.0 and clip.n_frames == 49 and clip.joint_names == character.joint_names


def test_the_rest_pose_is_the_inverse_bind_matrices(cesium):
    """The file's nodes stand in its bind pose: skinned there, glTF gives the rig's rest points
    (the Z-up armature turned Y up by its root node), and the head sits above the hips."""
    from kagura.nodes.shot.performer import rest_world

    character, _ = cesium
    np.testing.assert_allclose(_gltf_skinned(None), character.points, atol=1e-4 * character.height)
    assert np.abs(_gltf_skinned(0.0) - character.points).max() > 1.0     # the walk's first frame is not
    rest = rest_world(character.rest_translations, character.rest_rotations, character.parents)
    h = character.joint_names.index(character.head)
    assert rest[h, 3, 1] > rest[0, 3, 1] + 40


def test_a_shot_of_the_gltf_walk_validates_and_deforms_as_gltf_says(cesium_shot):
    for name in ("shot", "rig", "face", "body"):
        assert validate_stage(cesium_shot.paths[name]) == [], name
    st = open_stage(cesium_shot.paths["shot"])
    n = len(cesium_shot.rotations)
    ch = cesium_shot.character
    height = ch.height
    worst = 0.0
    for f in np.linspace(0, n - 1, 6).round().astype(int):
        got = skinned_points(st, "/Shot/Performer/Body", float(f))
        # the head also sings: the shot's yaw/pitch/roll, weighted, added in the head's rest frame
        sing = yaw_pitch_roll_to_quat(cesium_shot.head_weight * cesium_shot.head_angles[f:f + 1])[0]
        err = np.abs(got - _gltf_skinned(f / cesium_shot.fps, ch.meta["joint_nodes"][ch.joint_names.index(ch.head)],
                                         sing)).max() / height
        worst = max(worst, err)
        assert err < 1e-4, (f, err)
    # the walk moves him: the test could fail
    a = skinned_points(st, "/Shot/Performer/Body", 0.0)
    b = skinned_points(st, "/Shot/Performer/Body", float(n // 2))
    assert np.abs(a - b).max() > 10.0
    print(f"worst UsdSkel vs glTF skinning: {worst:.2e} of the character's height")


def test_the_face_rides_on_the_gltf_head(cesium_shot):
    from kagura.nodes.shot.performer import rest_world

    ch = cesium_shot.character
    st = open_stage(cesium_shot.paths["shot"])
    h = ch.joint_names.index(ch.head)
    head_rest = rest_world(ch.rest_translations, ch.rest_rotations, ch.parents)[h, 3, :3]
    face = skinned_points(st, "/Shot/Performer/Face", 0.0)
    # the face's neck pivot was placed on the head joint at rest: the face is up there, not at the feet
    assert face[:, 1].min() > head_rest[1] - 20 and face[:, 1].mean() > 0.7 * ch.height


def test_blender_imports_the_gltf_shot_like_usdskel(cesium_shot, tmp_path):
    n = len(cesium_shot.rotations)
    frames = [0, n // 3, 2 * n // 3, n - 1]
    info, got, worst = blender_vs_usdskel(cesium_shot.paths["shot"], frames, cesium_shot.character.height,
                                          tmp_path / "cesium.blend")
    assert info["scene"]["fps"] == 30.0 and info["scene"]["frame_end"] == n - 1
    assert sorted(got["bones"]) == sorted(cesium_shot.character.joint_names)
    assert max(worst.values()) < 1e-4, worst
    print(f"worst Blender vs UsdSkel deviation (CesiumMan): {worst}")


def test_sampler_interpolations():
    from kagura.nodes.shot.gltf import sample_channel

    times = np.array([0.0, 1.0])
    # LINEAR rotation is spherical: halfway between identity and 90 degrees about Z is 45 degrees
    rot = np.array([[0, 0, 0, 1.0], [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]])
    mid = sample_channel(times, rot, "LINEAR", np.array([0.5]), rotation=True)[0]
    np.testing.assert_allclose(mid, [0, 0, np.sin(np.pi / 8), np.cos(np.pi / 8)], atol=1e-12)
    vals = np.array([[0.0], [2.0]])
    np.testing.assert_allclose(sample_channel(times, vals, "STEP", np.array([-1, 0.99, 1.0, 5.0]))[:, 0], [0, 0, 2, 2])
    # CUBICSPLINE: (in-tangent, value, out-tangent) per key; zero tangents give smoothstep
    cubic = np.array([[0.0], [0.0], [0.0], [0.0], [2.0], [0.0]])
    got = sample_channel(times, cubic, "CUBICSPLINE", np.array([0.0, 0.25, 0.5, 1.0]))[:, 0]
    np.testing.assert_allclose(got, 2 * np.array([0, 3 * 0.25**2 - 2 * 0.25**3, 0.5, 1.0]), atol=1e-12)


def test_a_file_that_is_not_gltf_is_refused_by_name(tmp_path):
    from kagura.nodes.shot.gltf import read_gltf
    from kagura.runner.errors import InputError

    bad = tmp_path / "walk.glb"
    bad.write_bytes(b"not a glb at all")
    with pytest.raises(InputError, match="walk.glb"):
        read_gltf(bad)


def test_a_gltf_with_its_buffer_in_a_bin_file_or_a_data_uri_reads_the_same(cesium, tmp_path):
    import base64
    import json

    import pygltflib

    from kagura.nodes.shot.gltf import read_gltf

    g = pygltflib.GLTF2().load(str(CESIUM))
    g.convert_buffers(pygltflib.BufferFormat.DATAURI)
    g.save(str(tmp_path / "embedded.gltf"))
    doc = json.loads((tmp_path / "embedded.gltf").read_text())
    (tmp_path / "man.bin").write_bytes(base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1]))
    doc["buffers"][0]["uri"] = "man.bin"
    (tmp_path / "man.gltf").write_text(json.dumps(doc))
    character, clip = cesium
    for f in ("embedded.gltf", "man.gltf"):
        c, m = read_gltf(tmp_path / f)
        np.testing.assert_array_equal(c.points, character.points)
        np.testing.assert_array_equal(c.joint_weights, character.joint_weights)
        np.testing.assert_array_equal(m.rotations, clip.rotations)
    from kagura.runner.errors import InputError

    (tmp_path / "man.bin").unlink()
    with pytest.raises(InputError, match=r"man.gltf: its buffers \['man.bin'\] could not be read"):
        read_gltf(tmp_path / "man.gltf")


# -- a retargeted dance (issue 15): the kagura demo dance and a CMU clip on CesiumMan's skeleton --

CMU_CLIP = CESIUM.parents[1] / "bvh" / "cmu_005_02.bvh"


def _source(which):
    from kagura.nodes.core.types import MotionClip
    from kagura.nodes.motion.bvh import read_bvh
    from kagura.nodes.motion.demo import demo_dance

    if which == "kagura_demo":
        return MotionClip(**demo_dance("wave", fps=60.0))
    if not CMU_CLIP.is_file():
        pytest.skip(f"needs {CMU_CLIP} (../shared)")
    return MotionClip(**read_bvh(CMU_CLIP))


@pytest.fixture(scope="module")
def danced(cesium):
    from kagura.nodes.shot.performer import retarget_onto

    character, _ = cesium
    src = _source("kagura_demo")
    return src, retarget_onto(src, character, source_profile="kagura_demo", target_profile="cesium_man")


@pytest.fixture(scope="module")
def dance_shot(cesium, danced, tmp_path_factory):
    character, _ = cesium
    return build_shot(tmp_path_factory.mktemp("gltf_dance") / "performer", fps=30.0, duration=8.0, head_weight=0.5,
                      character=character, clip=danced[1])


def _stands(character, clip, source, source_profile):
    """Root height over the floor (median over frames) as a fraction of the rest pose's, the
    floor's error (cm), retarget's bone direction errors [shape=(T, bones)], the mean tilt of
    hips -> head from the vertical (degrees)."""
    from kagura.nodes.motion import retarget as rt
    from kagura.nodes.motion.skeleton import clip_positions
    from kagura.nodes.shot.performer import rest_clip

    prof = rt.load_profile("cesium_man")
    feet = [character.joint_names.index(n) for n in prof["feet"] + prof["toes"]]
    rest = clip_positions(rest_clip(character))
    pos = clip_positions(clip)
    floor_rest, floor = rt.lowest_foot_height(rest, feet), rt.lowest_foot_height(pos, feet)
    ratio = np.median(pos[:, 0, 1] - floor) / (rest[0, 0, 1] - floor_rest)
    err = rt.bone_direction_error(source, clip, source_profile, "cesium_man")
    head = character.joint_names.index(character.head)
    up = pos[:, head] - pos[:, 0]
    tilt = np.degrees(np.arccos(up[:, 1] / np.linalg.norm(up, axis=1)))
    return ratio, floor - floor_rest, err, tilt.mean()


@pytest.mark.parametrize("which", ["kagura_demo", "cmu"])
def test_a_retargeted_dance_stands_upright_on_cesium_man(cesium, which):
    from kagura.nodes.shot.performer import retarget_onto

    character, _ = cesium
    src = _source(which)
    clip = retarget_onto(src, character, source_profile=which, target_profile="cesium_man")
    assert clip.joint_names == character.joint_names and clip.meta["retarget"]["target_profile"] == "cesium_man"
    # both profiles detected from the joint names: the same dance
    np.testing.assert_array_equal(retarget_onto(src, character).rotations, clip.rotations)
    ratio, floor_err, err, tilt = _stands(character, clip, src, which)
    from kagura.nodes.motion.retarget import BONES

    # the feet point as far down as the source's standing feet, not along its foot -> toe line
    # (CesiumMan's toe joint is 64 degrees below his ankle): their error is that offset, by design
    kept = [k for k, (a, _) in enumerate(BONES) if not a.endswith("_foot")]
    print(f"{which}: root height {ratio:.3f} of rest, floor {floor_err:+.1e} cm, bone error mean {err.mean():.2f} "
          f"(without the feet {err[:, kept].mean():.2f}), per bone {np.round(err.mean(0), 1).tolist()} deg, "
          f"tilt {tilt:.1f} deg, foot pitch {clip.meta['retarget']['foot_pitch']:.1f} deg")
    assert abs(floor_err) <= 2.0                              # feet on his floor (cm)
    assert abs(ratio - 1.0) <= 0.10                           # root height within 10 % of his rest's
    assert err.mean() < 10.0 and err[:, kept].mean() < 10.0   # bones follow the source
    assert tilt < 15.0                                        # upright, not lying down


def test_a_shot_of_cesium_man_dancing_the_demo_dance_validates_and_stands(cesium, danced, dance_shot):
    from kagura.nodes.motion.skeleton import forward_kinematics

    for name in ("shot", "rig", "face", "body"):
        assert validate_stage(dance_shot.paths[name]) == [], name
    ch = cesium[0]
    st = open_stage(dance_shot.paths["shot"])
    n = len(dance_shot.rotations)
    frames = np.linspace(0, n - 1, 9).round().astype(int)
    # his body mesh, skinned by UsdSkel from the composed shot, stands on y = 0 where his rest mesh does
    lows = [skinned_points(st, "/Shot/Performer/Body", float(f))[:, 1].min() for f in frames]
    assert abs(np.median(lows)) <= 2.0, lows
    _, pos = forward_kinematics(ch.parents, ch.rest_translations, dance_shot.root, dance_shot.rotations)
    _, rest = forward_kinematics(ch.parents, ch.rest_translations, ch.rest_translations[:1],
                                 ch.rest_rotations[None])
    assert abs(np.median(pos[:, 0, 1]) / rest[0, 0, 1] - 1.0) <= 0.10
    # he dances: the mesh moves
    a, b = (skinned_points(st, "/Shot/Performer/Body", float(f)) for f in (frames[0], frames[4]))
    assert np.abs(a - b).max() > 10.0
    print(f"CesiumMan dancing: lowest vertex median {np.median(lows):+.2f} cm, root {np.median(pos[:, 0, 1]):.1f} "
          f"cm (rest {rest[0, 0, 1]:.1f})")


def test_the_face_rides_on_cesium_mans_head_while_he_dances(cesium, dance_shot):
    from kagura.nodes.motion.skeleton import forward_kinematics
    from kagura.nodes.shot.performer import rest_world

    ch = cesium[0]
    h = ch.joint_names.index(ch.head)
    rw = rest_world(ch.rest_translations, ch.rest_rotations, ch.parents)
    r0 = quat.from_matrix(rw[h, :3, :3].T)                   # the head's rest orientation (column form)
    st = open_stage(dance_shot.paths["shot"])
    face = dance_shot.face
    n = len(dance_shot.rotations)
    moved, worst = [], 0.0
    for f in np.linspace(0, n - 1, 7).round().astype(int):
        rot = np.array(dance_shot.rotations[f:f + 1], dtype=float)
        sing = yaw_pitch_roll_to_quat(dance_shot.head_weight * dance_shot.head_angles[f:f + 1])[0]
        rot[:, h] = quat.mul(rot[:, h], quat.mul(quat.inv(r0), quat.mul(sing, r0)))
        g, pos = forward_kinematics(ch.parents, ch.rest_translations, dance_shot.root[f:f + 1], rot)
        shaped = face["points"] + np.einsum("s,svc->vc", dance_shot.weights[f], face["offsets"])
        # rigid on the head: its rest offset from the head joint, in the head's rest frame, turned now
        expected = quat.rotate(quat.mul(g[0, h], quat.inv(r0)), shaped - face["pivot"]) + pos[0, h]
        got = skinned_points(st, "/Shot/Performer/Face", float(f))
        np.testing.assert_allclose(got, expected, atol=1e-4 * ch.height, err_msg=f"frame {f}")
        worst = max(worst, np.abs(got - expected).max() / ch.height)
        moved.append(got)
    assert max(np.abs(m - moved[0]).max() for m in moved) > 5.0       # the face travels with him
    print(f"face on CesiumMan's head while he dances: worst {worst:.1e} of his height")
