"""Readers (OBJ/PLY folders, USD dense and sparse) and the UsdSkel rig writer, checked against
a real USD stage (UsdValidation) and a real Blender import."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from kagura.runner.errors import InputError
from kagura.nodes.mesh import demo, meshio
from kagura.nodes.mesh import usdrig
from kagura.nodes.usd.stage import validate_stage
from kagura.nodes.core.types import Mesh, Rig
from tests.support.blender import run_blender

QUAD_OBJ = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0 0
v 2 1 0.5
v 3 0.5 0
vt 0 0
f 1/1 2/1 3/1 4/1
f 2 5 6 3
f 5 7 6
"""


def small_rig(n_shapes=3, seed=0):
    d = demo.make_demo(seed=seed)
    mesh = Mesh(points=d["target_points"], triangles=d["target_triangles"], name="character")
    return Rig(neutral=mesh, names=d["names"][:n_shapes], offsets=d["artist_offsets"][:n_shapes]), d


def test_fan_triangulation_of_quads_and_ngons():
    tri, face = meshio.triangulate([4, 3, 5], [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11])
    assert tri.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6], [7, 8, 9], [7, 9, 10], [7, 10, 11]]
    assert face.tolist() == [0, 0, 1, 2, 2, 2]


def test_obj_quads_read_consistently_across_a_rig_folder(tmp_path):
    (tmp_path / "neutral.obj").write_text(QUAD_OBJ)
    moved = QUAD_OBJ.replace("v 2 1 0.5", "v 2 1.5 0.5")
    (tmp_path / "smile.obj").write_text(moved)
    pts, tri, names, off = meshio.read_rig_folder(tmp_path)
    assert names == ["smile"] and tri.shape == (5, 3) and len(pts) == 7
    expect = np.zeros((7, 3))
    expect[5, 1] = 0.5
    assert np.allclose(off[0], expect)


def test_ply_rig_folder_round_trip(tmp_path):
    r, _ = small_rig()
    base = trimesh.Trimesh(r.neutral.points, r.neutral.triangles, process=False)
    base.export(tmp_path / "neutral.ply")
    for n, o in zip(r.names, r.offsets):
        trimesh.Trimesh(r.neutral.points + o, r.neutral.triangles, process=False).export(tmp_path / f"{n}.ply")
    pts, tri, names, off = meshio.read_rig_folder(tmp_path, names=r.names)
    assert np.array_equal(tri, r.neutral.triangles)
    assert np.abs(off - r.offsets).max() < 1e-5            # PLY stores float32


@pytest.mark.parametrize("sparse", [False, True])
def test_written_rig_validates_and_reads_back(tmp_path, sparse):
    from pxr import Usd, UsdGeom

    r, d = small_rig()
    labels = d["hand_regions"]
    path = usdrig.write_rig_stage(tmp_path / "rig.usda", r, regions=labels, region_names=d["hand_region_names"],
                                  preview=True, sparse=sparse)
    assert validate_stage(path) == []
    back = usdrig.read_usd_rig(path)
    assert back.names == r.names
    assert np.abs(back.offsets - r.offsets).max() < 1e-5
    assert np.array_equal(back.neutral.triangles, r.neutral.triangles)
    stage = Usd.Stage.Open(str(path))
    face = stage.GetPrimAtPath("/Character/Face")
    pv = UsdGeom.PrimvarsAPI(face).GetPrimvar("kagura:region")
    assert pv.GetInterpolation() == "uniform" and np.array_equal(np.asarray(pv.Get()), labels)
    assert face.HasAPI("KaguraRegionsAPI")
    assert stage.GetEndTimeCode() == 12 * len(r.names) - 1


def test_usd_mesh_with_quads_is_fan_triangulated(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "q.usda"))
    m = UsdGeom.Mesh.Define(stage, "/M")
    m.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0.5), (3, 0.5, 0)])
    m.CreateFaceVertexCountsAttr([4, 4, 3])
    m.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 5, 2, 4, 6, 5])
    stage.Save()
    mesh = usdrig.read_usd_mesh(tmp_path / "q.usda")
    assert mesh.triangles.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2], [4, 6, 5]]
    assert mesh.tri_to_face.tolist() == [0, 0, 1, 1, 2]


def test_blender_shows_one_shape_key_per_blendshape_with_kaguras_offsets(tmp_path):
    r, d = small_rig(n_shapes=16)
    path = usdrig.write_rig_stage(tmp_path / "rig.usdc", r, regions=d["hand_regions"], preview=True)
    got = run_blender('''
        import bpy
        objs = import_usd(sys.argv[1])
        mesh = [o for o in objs if o.type == "MESH"][0]
        keys = mesh.data.shape_keys.key_blocks
        basis = [tuple(v.co) for v in keys[0].data]
        out = {"names": [k.name for k in keys], "n_vertices": len(mesh.data.vertices),
               "offsets": {k.name: [[a - b for a, b in zip(v.co, bv)] for v, bv in zip(k.data, basis)] for k in keys[1:]},
               "basis": basis, "fcurves": sorted(shape_key_fcurves(mesh))}
        print(json.dumps(out))
    ''', path)
    assert got["names"][1:] == r.names                      # Basis + one key per blendshape, ARKit names kept
    assert got["n_vertices"] == len(r.neutral.points)
    assert np.abs(np.asarray(got["basis"]) - r.neutral.points).max() < 1e-5
    for k, name in enumerate(r.names):
        assert np.abs(np.asarray(got["offsets"][name]) - r.offsets[k]).max() < 1e-5, name
    assert got["fcurves"] == sorted(r.names)                 # the preview animates every shape


def test_hand_made_regions_read_from_json_or_yaml(tmp_path):
    from kagura.nodes.mesh.segmentation import read_regions_file

    (tmp_path / "r.yaml").write_text("mouth: [0, 2]\neyes: [1, 3]\n")
    labels, names = read_regions_file(tmp_path / "r.yaml", n_triangles=4)
    assert names == ["mouth", "eyes"] and labels.tolist() == [0, 1, 0, 1]
    (tmp_path / "r.json").write_text('{"labels": [1, 0, 0], "names": ["a", "b"]}')
    assert read_regions_file(tmp_path / "r.json")[0].tolist() == [1, 0, 0]
    (tmp_path / "gap.yaml").write_text("mouth: [0, 2]\n")
    with pytest.raises(InputError, match=r"gap\.yaml: triangle 1 is in no region"):
        read_regions_file(tmp_path / "gap.yaml", n_triangles=3)
