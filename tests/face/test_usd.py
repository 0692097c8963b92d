"""The face-animation stage: UsdValidation, read back by kagura, and imported by a real Blender."""
import numpy as np
import pytest

from kagura.nodes.face.arkit import HEAD_CHANNELS
from kagura.nodes.face.capture import read_usd_weights
from kagura.nodes.face.headpose import yaw_pitch_roll_to_quat
from kagura.nodes.face.singing import predict_singing
from kagura.nodes.face.usdface import demo_face_rig, write_face_usd
from kagura.nodes.usd.stage import validate_stage
from tests.support.blender import run_blender


@pytest.fixture(scope="module")
def written(small_model, aiko_takes, tmp_path_factory):
    tk = aiko_takes["song_b"]
    n = 3 * tk.sr
    channels, values = predict_singing(small_model, tk.audio[:n], tk.sr, tk.song, threads=1)
    # the small model barely moves the head: give it a visible turn so the test can see it
    values = values.copy()
    values[:, channels.index("headYaw")] += np.linspace(0, 25, len(values))
    values[:, channels.index("headPitch")] += np.linspace(0, -15, len(values))
    rig = demo_face_rig()
    path = tmp_path_factory.mktemp("face") / "face.usda"
    info = write_face_usd(path, channels=channels, values=values, fps=tk.fps, points=rig["points"],
                          face_counts=rig["face_counts"], face_indices=rig["face_indices"], shape_names=rig["names"],
                          shape_offsets=rig["offsets"], neck=rig["neck"])
    return path, channels, values, rig, info


def test_stage_validates_and_reads_back(written):
    from pxr import Usd

    path, channels, values, rig, info = written
    assert validate_stage(path) == []
    assert info["shapes_animated"] == 52 and info["unmatched_channels"] == [] and info["head"]
    stage = Usd.Stage.Open(str(path))
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetEndTimeCode() == len(values) - 1
    fps, ch, back, meta = read_usd_weights(path)
    assert fps == 30.0 and back.shape == (90, 55)
    for c in channels:
        atol = 1e-3 if c in HEAD_CHANNELS else 1e-6   # head angles pass through a float quaternion
        np.testing.assert_allclose(back[:, ch.index(c)], values[:, channels.index(c)], atol=atol, err_msg=c)


def test_blender_imports_animated_shape_keys_and_head(written):
    path, channels, values, rig, info = written
    frames = [0, 37, 89]
    got = run_blender('''
        import bpy
        path = sys.argv[1]
        frames = [int(f) for f in sys.argv[2].split(",")]
        objs = import_usd(path)
        mesh = next(o for o in objs if o.type == "MESH")
        curves = shape_key_fcurves(mesh)
        out = {"keys": [kb.name for kb in mesh.data.shape_keys.key_blocks], "frames": {}}
        for f in frames:
            bpy.context.scene.frame_set(f)
            dg = bpy.context.evaluated_depsgraph_get()
            ev = mesh.evaluated_get(dg)
            out["frames"][str(f)] = {"weights": {n: fc.evaluate(f) for n, fc in curves.items()},
                                     "world": [list(ev.matrix_world @ v.co) for v in ev.data.vertices]}
        print(json.dumps(out))
    ''', path, ",".join(map(str, frames)))
    assert got["keys"] == ["Basis"] + rig["names"]
    for f in frames:
        fr = got["frames"][str(f)]
        w = np.array([values[f, channels.index(n)] for n in rig["names"]])
        np.testing.assert_allclose([fr["weights"][n] for n in rig["names"]], w, atol=1e-5)
        # kagura's own deformation: blendshapes, then the head rotation about the neck
        shaped = rig["points"] + np.einsum("s,svc->vc", w, rig["offsets"])
        q = yaw_pitch_roll_to_quat(values[f:f + 1, [channels.index(h) for h in HEAD_CHANNELS]])[0]
        from kagura.nodes.core.quat import rotate

        expected = rotate(q, shaped - rig["neck"]) + rig["neck"]
        world = np.array(fr["world"])
        # Blender converts the stage's centimetres to metres and Y up to Z up at import
        np.testing.assert_allclose(world, np.c_[expected[:, 0], -expected[:, 2], expected[:, 1]] * 0.01, atol=1e-5)
    # the head really turned: the nose tip moved between the first and last frame
    assert np.abs(np.array(got["frames"]["89"]["world"]) - np.array(got["frames"]["0"]["world"])).max() > 0.02
