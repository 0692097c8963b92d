"""The one UsdSkel writer: a stage that passes UsdValidation and that Blender imports whole."""
import numpy as np
import pytest

from kagura.nodes.usd.skel import (SkelAnimation, Skeleton, SkinnedMesh, local_matrices, world_matrices,
                                   write_skel_stage)
from kagura.nodes.usd.stage import validate_stage
from tests.support.blender import run_blender


def _character(tmp_path, n_frames=12):
    rng = np.random.default_rng(0)
    sk = Skeleton(["root", "spine", "head"], np.array([-1, 0, 1]),
                  np.array([[0, 0, 0], [0, 10, 0], [0, 10, 0]], float))
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 5 + [0, 20, 0]
    offsets = rng.normal(size=(2, 4, 3))
    mesh = SkinnedMesh("Face", pts, np.array([3, 3, 3, 3]), np.array([0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3]),
                       rigid_joint=2, blendshape_names=["jawOpen", "eyeBlinkLeft"], blendshape_offsets=offsets,
                       face_primvars={"kagura:region": np.array([0, 0, 1, 1])})
    q = np.zeros((n_frames, 3, 4))
    q[..., 0] = 1
    ang = np.linspace(0, 1.2, n_frames)
    q[:, 2, 0], q[:, 2, 2] = np.cos(ang / 2), np.sin(ang / 2)      # head turns about Y
    weights = rng.uniform(0, 1, (n_frames, 2))
    anim = SkelAnimation(n_frames, rotations=q, blendshape_names=["jawOpen", "eyeBlinkLeft"], blendshape_weights=weights)
    path = write_skel_stage(tmp_path / "c.usda", skeleton=sk, meshes=[mesh], animation=anim, fps=30,
                            provenance={"graph": "test", "node": "w"}, music={"bpm": 120, "beat_times": [0.5, 1.0]})
    return path, sk, mesh, anim


def test_stage_validates_and_carries_schemas(tmp_path):
    from pxr import Usd, UsdGeom

    path, *_ = _character(tmp_path)
    assert validate_stage(path) == []
    stage = Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim()
    assert root.HasAPI("KaguraProvenanceAPI") and root.HasAPI("KaguraMusicAPI")
    assert root.GetAttribute("kagura:provenance:graph").Get() == "test"
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and stage.GetTimeCodesPerSecond() == 30
    assert stage.GetEndTimeCode() == 11


def test_write_is_atomic_on_failure(tmp_path):
    path, sk, mesh, anim = _character(tmp_path)
    before = path.read_bytes()
    bad = SkelAnimation(3, rotations=np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="rotations"):
        write_skel_stage(path, skeleton=sk, meshes=[mesh], animation=bad)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.usda"]


def test_blender_imports_shape_keys_armature_and_animation(tmp_path):
    path, sk, mesh, anim = _character(tmp_path)
    frame = 7
    got = run_blender('''
        import bpy
        path, frame = sys.argv[1], int(sys.argv[2])
        objs = import_usd(path)
        mesh = next(o for o in objs if o.type == "MESH")
        arm = next(o for o in objs if o.type == "ARMATURE")
        keys = [kb.name for kb in mesh.data.shape_keys.key_blocks]
        basis = mesh.data.shape_keys.key_blocks[0].data
        offs = {kb.name: [[kb.data[i].co[k] - basis[i].co[k] for k in range(3)] for i in range(len(basis))]
                for kb in mesh.data.shape_keys.key_blocks[1:]}
        curves = shape_key_fcurves(mesh)
        bpy.context.scene.frame_set(frame)
        dg = bpy.context.evaluated_depsgraph_get()
        ev = mesh.evaluated_get(dg)
        world = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
        print(json.dumps({"keys": keys, "offsets": offs, "bones": [b.name for b in arm.data.bones],
                          "weights": {n: fc.evaluate(frame) for n, fc in curves.items()}, "world": world}))
    ''', path, frame)
    assert got["keys"] == ["Basis", "jawOpen", "eyeBlinkLeft"]
    assert sorted(got["bones"]) == ["head", "root", "spine"]
    for k, name in enumerate(mesh.blendshape_names):
        np.testing.assert_allclose(got["offsets"][name], mesh.blendshape_offsets[k], atol=1e-5)
        assert got["weights"][name] == pytest.approx(anim.blendshape_weights[frame, k], abs=1e-5)
    # kagura's own deformation: blendshapes, then the head joint's skinning transform
    shaped = mesh.points + np.einsum("s,svc->vc", anim.blendshape_weights[frame], mesh.blendshape_offsets)
    bind = world_matrices(local_matrices(sk.rest_translations, None), sk.parents)
    posed = world_matrices(local_matrices(np.broadcast_to(sk.rest_translations, (3, 3)), anim.rotations[frame]), sk.parents)
    skin = np.linalg.inv(bind[2]) @ posed[2]
    expected = (np.c_[shaped, np.ones(4)] @ skin)[:, :3]
    # Blender converts the stage's centimetres to metres and Y up to Z up at import
    world = np.array(got["world"])
    expected_blender = np.c_[expected[:, 0], -expected[:, 2], expected[:, 1]] * 0.01
    np.testing.assert_allclose(world, expected_blender, atol=1e-5)
