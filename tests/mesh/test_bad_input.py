"""Bad input gets an InputError that names the file, line, shape or vertex; never a deep
numpy traceback, a hang or a silently wrong result."""
from __future__ import annotations

import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.mesh import correspondence as corr
from kagura.nodes.mesh import meshio, nodes, solver, transfer
from kagura.nodes.mesh import usdrig
from kagura.nodes.core.types import Mesh, Rig

TRI_OBJ = """\
v 0 0 0
v 1 0 0
v 0 1 0
v 1 1 0
f 1 2 3
f 2 4 3
"""


def grid(n=6):
    u, v = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    pts = np.c_[u.ravel(), v.ravel(), 0.1 * np.sin(u.ravel())]
    tri = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            tri += [[a, a + 1, a + n + 1], [a, a + n + 1, a + n]]
    return pts, np.asarray(tri)


def test_shape_with_a_different_vertex_count_names_the_file(tmp_path):
    (tmp_path / "neutral.obj").write_text(TRI_OBJ)
    (tmp_path / "smile.obj").write_text(TRI_OBJ.replace("v 1 1 0\n", "v 1 1 0\nv 2 2 0\n"))
    with pytest.raises(InputError, match=r"smile\.obj: blendshape 'smile' has 5 vertices but the neutral neutral\.obj has 4"):
        meshio.read_rig_folder(tmp_path)


def test_usd_blendshape_with_the_wrong_offset_count(tmp_path):
    from pxr import Usd, UsdSkel

    pts, tri = grid()
    r = Rig(neutral=Mesh(points=pts, triangles=tri), names=["jawOpen"], offsets=np.zeros((1, len(pts), 3)))
    path = usdrig.write_rig_stage(tmp_path / "r.usda", r)
    stage = Usd.Stage.Open(str(path))
    UsdSkel.BlendShape(stage.GetPrimAtPath("/Character/Face/jawOpen")).GetOffsetsAttr().Set([(0, 0, 0)] * 5)
    stage.Save()
    with pytest.raises(InputError, match=r"jawOpen: blendshape 'jawOpen' has 5 offsets but the mesh has 36 points"):
        usdrig.read_usd_rig(path)


def test_degenerate_triangles_raise_or_are_dropped_on_request(tmp_path):
    p = tmp_path / "deg.obj"
    p.write_text(TRI_OBJ + "v 2 0 0\nf 2 5 2\n")          # a triangle with a repeated vertex
    with pytest.raises(InputError, match=r"deg\.obj: 1 triangle\(s\) have zero area \(first: triangle 2"):
        meshio.read_mesh_file(p)
    pts, tri, dropped = meshio.read_mesh_file(p, repair="drop_degenerate")
    assert dropped == 1 and tri.tolist() == [[0, 1, 2], [1, 3, 2]]
    # the solver itself refuses a degenerate rest mesh rather than dividing by zero
    with pytest.raises(InputError, match="zero area"):
        solver.GradientSolver(pts, np.array([[0, 1, 2], [1, 1, 2]]))


def test_training_names_missing_from_the_source_rig():
    pts, tri = grid()
    mesh = Mesh(points=pts, triangles=tri)
    src = Rig(neutral=mesh, names=["jawOpen", "mouthFunnel"], offsets=np.zeros((2, len(pts), 3)))
    ex = Rig(neutral=mesh, names=["jawOpen", "mouthSmile_L"], offsets=np.zeros((2, len(pts), 3)))
    with pytest.raises(InputError, match=r"source rig: training example\(s\) \['mouthSmile_L'\] are not blendshapes"):
        nodes.character_transfer(src, mesh, ex, training=["jawOpen", "mouthSmile_L"])


def test_markers_out_of_range_name_the_file_and_line(tmp_path):
    f = tmp_path / "markers.yaml"
    f.write_text("markers:\n  - [0, 1]\n  - [3, 2]\n  - [2, 999]\n")
    m, lines = corr.read_markers(f)
    assert lines == [2, 3, 4]
    with pytest.raises(InputError, match=r"markers\.yaml:4: target vertex 999 is out of range \(the target mesh has 36"):
        corr.check_markers(m, 36, 36, where=str(f), lines=lines)
    f.write_text("- {source: 1, target: 2}\n- [1, two]\n")
    with pytest.raises(InputError, match=r"markers\.yaml:2: a marker must be"):
        corr.read_markers(f)


def test_nan_coordinates_name_the_file_line_and_vertex(tmp_path):
    p = tmp_path / "nan.obj"
    p.write_text(TRI_OBJ.replace("v 1 1 0", "v 1 nan 0"))
    with pytest.raises(InputError, match=r"nan\.obj:4: vertex 3 has a non-finite coordinate"):
        meshio.read_mesh_file(p)
    pts, tri = grid()
    off = np.zeros((2, len(pts), 3))
    off[1, 7, 2] = np.nan
    with pytest.raises(InputError, match=r"blendshape 'eyeBlinkLeft' has a non-finite coordinate at vertex 7"):
        transfer.check_shapes(pts, off, ["jawOpen", "eyeBlinkLeft"], what="rig")


def test_empty_meshes_are_refused(tmp_path):
    p = tmp_path / "empty.obj"
    p.write_text("# nothing here\n")
    with pytest.raises(InputError, match=r"empty\.obj: the mesh is empty"):
        meshio.read_mesh_file(p)
    p.write_text("v 0 0 0\nv 1 0 0\n")
    with pytest.raises(InputError, match="the mesh is empty"):
        meshio.read_mesh_file(p)
    with pytest.raises(InputError, match="the neutral mesh is empty"):
        transfer.check_shapes(np.zeros((0, 3)), np.zeros((0, 0, 3)))


def test_mismatched_correspondence_is_refused():
    pts, tri = grid()
    mesh = Mesh(points=pts, triangles=tri)
    src = Rig(neutral=mesh, names=["a"], offsets=np.zeros((1, len(pts), 3)))
    from kagura.nodes.mesh.types import Correspondence

    c = Correspondence(pairs=np.zeros((1, 2), np.int64), n_target=3, n_source=len(tri))
    with pytest.raises(InputError, match="the correspondence pairs 3 target"):
        nodes.deformation_transfer(src, mesh, c)
