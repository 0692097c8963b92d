"""Character Transfer as a new user meets it (issue 12, third round), on real files: examples
without a neutral, a wrong neutral refused, units from the mesh, source and target in other
frames and scales, the same vertices triangulated otherwise, every target triangle matched,
polygons and sparse blendshapes kept through USD and OBJ, marker files as ``source:target``.
The ICT FaceKit cases skip without ../shared."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kagura.nodes.core.types import Mesh, Rig
from kagura.nodes.mesh import correspondence as corr, demo, evaluation as ev, meshio, nodes, usdrig
from kagura.runner.errors import InputError
from tests.support import real_face
from tests.support.blender import run_blender

needs_real_face = pytest.mark.skipif(not real_face.available(),
                                     reason=f"needs {real_face.DATA} (the project's ../shared real-data folder)")


@pytest.fixture(scope="module")
def assets():
    return nodes.demo_assets()


@pytest.fixture(scope="module")
def ict():
    """ICT's generic face (quads split 0-2) as the source rig, identity001 as the target."""
    b = real_face.load()
    q = b["quads"]
    counts, idx = np.full(len(q), 4), q.reshape(-1)
    tri, t2f = meshio.triangulate(counts, idx)
    cm = {"meters_per_unit": 0.01}
    src = Rig(neutral=Mesh(points=b["source"], triangles=tri, name="generic", tri_to_face=t2f, face_counts=counts,
                           face_indices=idx, meta=cm), names=b["names"], offsets=b["offsets"])
    tgt = Mesh(points=b["target"], triangles=tri, name="identity001", tri_to_face=t2f, face_counts=counts,
               face_indices=idx, meta=dict(cm))
    return {"base": b, "source": src, "target": tgt, "quads": q}


def write_obj(path, points, faces):
    with open(path, "w") as f:
        np.savetxt(f, points, fmt="v %.6f %.6f %.6f")
        for face in faces:
            f.write("f " + " ".join(str(int(i) + 1) for i in face) + "\n")


# --------------------------------------------------------------------------- 6. marker files
def test_marker_files_in_the_source_target_form(tmp_path, assets):
    m = np.asarray(assets.markers)
    (tmp_path / "peer.txt").write_text("# source:target, as other DT tools write them\n"
                                       + "".join(f"{s}:{t}\n" for s, t in m) + "\n")
    got, lines = corr.read_markers(tmp_path / "peer.txt")
    assert np.array_equal(got, m) and lines[0] == 2
    # the same lines as YAML list items (YAML 1.1 would read 12:34 as the number 754)
    (tmp_path / "peer.yaml").write_text("markers:\n" + "".join(f"  - {s}:{t}\n" for s, t in m[:3])
                                        + "  - [5, 6]\n  - '7:8'\n")
    got, lines = corr.read_markers(tmp_path / "peer.yaml")
    assert got.tolist() == m[:3].tolist() + [[5, 6], [7, 8]] and lines == [2, 3, 4, 5, 6]
    (tmp_path / "bad.txt").write_text("1:2\n3:x\n")
    with pytest.raises(InputError, match=r"bad\.txt:1: expected a list of marker pairs|bad\.txt:2"):
        corr.read_markers(tmp_path / "bad.txt")
    c = nodes.correspondence(assets.source, assets.target, markers_file=str(tmp_path / "peer.txt"))
    assert c.method == "markers" and c.meta["markers"] == len(m)


# --------------------------------------------------------------------------- 1. the examples' neutral
def test_examples_need_no_neutral_and_a_wrong_one_is_refused_by_name(tmp_path, assets):
    tgt, art = assets.target, assets.artist
    write_obj(tmp_path / "character.obj", tgt.points, tgt.triangles)
    target = nodes.read_mesh(path=str(tmp_path / "character.obj"))
    ex = tmp_path / "examples"
    ex.mkdir()
    for n in demo.DEFAULT_TRAINING:
        write_obj(ex / f"{n}.obj", tgt.points + art.offsets[art.names.index(n)], tgt.triangles)
    rig = nodes.read_rig(target, folder=str(ex))
    assert rig.neutral is target and sorted(rig.names) == sorted(demo.DEFAULT_TRAINING)
    for n in rig.names:
        assert np.abs(rig.offsets[rig.names.index(n)] - art.offsets[art.names.index(n)]).max() < 2e-6
    # without the target, the folder must hold a neutral
    with pytest.raises(InputError, match=r"no neutral mesh neutral\.obj .*give the target mesh"):
        nodes.read_rig(folder=str(ex))
    # a copy of the target's neutral is fine; one 5 mm off at one vertex is named with both files
    write_obj(ex / "neutral.obj", tgt.points, tgt.triangles)
    assert np.abs(nodes.read_rig(target, folder=str(ex)).offsets - rig.offsets).max() == 0
    wrong = tgt.points.copy()
    wrong[17] += [0.3, 0.0, 0.4]
    write_obj(ex / "neutral.obj", wrong, tgt.triangles)
    with pytest.raises(InputError, match=r"examples/neutral\.obj is not the neutral of the target mesh "
                                         r".*character\.obj: the vertices differ by up to 0\.5 cm \(vertex 17; 1 of"):
        nodes.read_rig(target, folder=str(ex))
    # read without the target, the wrong neutral is caught where the examples meet the target
    alone = nodes.read_rig(folder=str(ex))
    with pytest.raises(InputError, match=r"the artist examples' neutral \(.*examples/neutral\.obj\) is not the "
                                         r"neutral of the target mesh \(.*character\.obj\): .* 0\.5 cm"):
        nodes.segment(target, alone, training=list(demo.DEFAULT_TRAINING))


@needs_real_face
def test_the_source_neutral_among_real_examples_is_refused(tmp_path, ict):
    """The mistake of issue 12: the source's neutral copied into the examples (same vertex
    order, another face) ran silently and gave CT 0.19 cm vs DT 0.07."""
    b, q = ict["base"], ict["quads"]
    write_obj(tmp_path / "identity001.obj", b["target"], q)
    target = nodes.read_mesh(path=str(tmp_path / "identity001.obj"))
    assert target.face_counts.tolist() == [4] * len(q)              # the OBJ's quads are kept
    ex = tmp_path / "examples"
    ex.mkdir()
    truth = real_face.individuality("exaggeration", b["target"], b["offsets"])
    for n in real_face.TRAINING[4]:
        write_obj(ex / f"{n}.obj", b["target"] + truth[b["names"].index(n)], q)
    write_obj(ex / "neutral.obj", b["source"], q)
    d = np.linalg.norm(b["source"] - b["target"], axis=1)
    with pytest.raises(InputError, match=rf"neutral\.obj is not the neutral of the target mesh .*identity001\.obj: "
                                         rf"the vertices differ by up to {d.max():.4g} cm"):
        nodes.read_rig(target, folder=str(ex))
    (ex / "neutral.obj").unlink()
    rig = nodes.read_rig(target, folder=str(ex))
    assert np.abs(rig.offsets - truth[[b["names"].index(n) for n in rig.names]]).max() < 2e-6


# --------------------------------------------------------------------------- 2. units
def test_units_come_from_the_mesh_and_reach_the_tables_and_the_stage(tmp_path, assets):
    from pxr import Usd, UsdGeom

    mm = Rig(neutral=Mesh(points=10 * assets.target.points, triangles=assets.target.triangles),
             names=list(assets.artist.names), offsets=10 * assets.artist.offsets)
    path = usdrig.write_rig_stage(tmp_path / "mm.usda", mm, meters_per_unit=0.001)
    truth = nodes.usd_read_rig(path=str(path))
    assert truth.neutral.meta["meters_per_unit"] == 0.001
    ct = Rig(neutral=truth.neutral, names=truth.names, offsets=truth.offsets, meta={"training": ["jawOpen"]})
    t = nodes.evaluate(truth, truth, ct, frames=4)
    assert "RMSE (mm)" in t.table_3_1.title and "RMSE (mm)" in t.table_3_2.title
    assert "cm" not in t.table_3_1.title
    # OBJ carries no unit: a parameter, kept through to the written stage
    write_obj(tmp_path / "face.obj", assets.target.points, assets.target.triangles)
    mesh = nodes.read_mesh(path=str(tmp_path / "face.obj"), units="mm")
    out = usdrig.write_rig_stage(tmp_path / "r.usda", Rig(neutral=mesh, names=[], offsets=np.zeros((0, len(mesh.points), 3))))
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(out))) == 0.001


# --------------------------------------------------------------------------- 3. alignment
def moved_rig(rig, R, s, t):
    n = rig.neutral
    return Rig(neutral=Mesh(points=s * n.points @ R.T + t, triangles=n.triangles, name="moved"),
               names=list(rig.names), offsets=s * rig.offsets @ R.T)


def test_a_source_in_another_frame_and_scale_is_aligned_from_the_markers(assets):
    R = Rotation.from_euler("xyz", [20, -35, 60], degrees=True).as_matrix()
    moved = moved_rig(assets.source, R, 0.01, np.array([3.0, -2.0, 50.0]))     # cm -> m, turned, elsewhere
    c = nodes.correspondence(moved, assets.target, assets.markers)
    assert c.alignment is not None and c.meta["residual_before"] > 40 and c.meta["residual_after"] < 1.0
    ref = nodes.correspondence(assets.source, assets.target, assets.markers, align="similarity")
    assert np.abs(c.alignment[:3, :3] @ (0.01 * R) - ref.alignment[:3, :3]).max() < 1e-9
    # Deformation Transfer does not see the source's frame: the same rig to 1e-9
    dt = nodes.deformation_transfer(moved, assets.target, c)
    dt_ref = nodes.deformation_transfer(assets.source, assets.target, ref)
    assert np.abs(dt.offsets - dt_ref.offsets).max() < 1e-9
    # unaligned, it is wrong by centimetres; aligned meshes are left alone by default
    raw = nodes.deformation_transfer(moved, assets.target, nodes.correspondence(moved, assets.target, assets.markers,
                                                                                align="none"))
    assert np.abs(raw.offsets - dt_ref.offsets).max() > 1.0
    assert nodes.correspondence(assets.source, assets.target, assets.markers).alignment is None
    with pytest.raises(InputError, match="needs at least 3 marker pairs"):
        nodes.correspondence(assets.source, assets.target, assets.markers[:2], align="rigid")


@needs_real_face
def test_a_real_face_in_metres_and_turned_is_aligned_from_its_shared_vertices(ict):
    src, tgt = ict["source"], ict["target"]
    R = Rotation.from_euler("y", 30, degrees=True).as_matrix()
    moved = moved_rig(src, R, 0.01, np.array([0.1, 1.5, 0.0]))
    c = nodes.correspondence(moved, tgt)
    assert c.method == "identity" and c.alignment is not None and c.meta["residual_after"] < 0.5
    ref = nodes.correspondence(src, tgt, align="similarity")
    dt = nodes.deformation_transfer(moved, tgt, c)
    dt_ref = nodes.deformation_transfer(src, tgt, ref)
    assert np.abs(dt.offsets - dt_ref.offsets).max() < 1e-8


# --------------------------------------------------------------------------- 4. same vertices, other triangles
def test_same_vertices_triangulated_otherwise_need_no_markers():
    n = 7
    u, v = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    pts = np.c_[u.ravel(), v.ravel(), 0.2 * np.sin(u.ravel()) * np.cos(v.ravel())]
    quads = np.array([[i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j]
                      for i in range(n - 1) for j in range(n - 1)])
    a = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    b = np.concatenate([quads[:, [0, 1, 3]], quads[:, [1, 2, 3]]])
    src = Rig(neutral=Mesh(points=pts, triangles=a), names=["up"], offsets=np.zeros((1, len(pts), 3)))
    c = nodes.correspondence(src, Mesh(points=pts + 0.01, triangles=b))
    assert c.method == "vertices" and c.unmatched == 0.0
    Q = len(quads)
    expect = {(t, s) for t in range(2 * Q) for s in (t % Q, t % Q + Q)}     # the two triangles of its quad
    assert set(map(tuple, c.pairs.tolist())) == expect
    with pytest.raises(InputError, match="identity correspondence needs the same vertices: the source has 49 "
                                         "vertices, the target 48"):
        nodes.correspondence(src, Mesh(points=pts[:-1], triangles=b[:10]), method="identity")


@needs_real_face
def test_the_real_face_with_other_diagonals_maps_triangles_through_shared_vertices(ict):
    src, tgt, q = ict["source"], ict["target"], ict["quads"]
    other = Mesh(points=tgt.points, triangles=np.concatenate([q[:, [0, 1, 3]], q[:, [1, 2, 3]]]), name="other")
    c = nodes.correspondence(src, other)                            # was: markers demanded
    Q = len(q)
    assert c.method == "vertices" and c.meta["unmatched_before_fill"] == 0.0
    # the source's quads are fans (quad i: triangles 2i, 2i + 1), the target's split the other way
    assert set(map(tuple, c.pairs.tolist())) == {(t, s) for t in range(2 * Q) for s in (2 * (t % Q), 2 * (t % Q) + 1)}
    truth = real_face.individuality("exaggeration", tgt.points, src.offsets)
    dt_other = nodes.deformation_transfer(src, other, c)
    dt_same = nodes.deformation_transfer(src, tgt, nodes.correspondence(src, tgt))
    e_other = np.mean([ev.rmse(o, t) for o, t in zip(dt_other.offsets, truth)])
    e_same = np.mean([ev.rmse(o, t) for o, t in zip(dt_same.offsets, truth)])
    assert abs(e_other - e_same) < 0.03 * e_same, (e_other, e_same)


# --------------------------------------------------------------------------- 7. coverage
def test_every_target_triangle_is_matched(assets):
    c0 = nodes.correspondence(assets.source, assets.target, assets.markers, fill=False)
    c = nodes.correspondence(assets.source, assets.target, assets.markers)
    # measured: 0.42% unmatched before filling (2.12% before the eyeballs were placed and
    # kept to their own part), none after
    assert 0 < c0.unmatched < 0.01 and c.meta["unmatched_before_fill"] == c0.unmatched
    assert c.unmatched == 0.0 and set(c.pairs[:, 0]) == set(range(len(assets.target.triangles)))
    kept = set(map(tuple, c0.pairs.tolist()))
    assert kept <= set(map(tuple, c.pairs.tolist()))                 # filling only adds
    # a filled triangle's partner lies on the same part (face or eyeball) with a compatible normal
    from kagura.nodes.mesh.gradient import triangle_normals
    from kagura.nodes.mesh.solver import connected_components

    new = np.array([p for p in c.pairs.tolist() if tuple(p) not in kept])
    ls, _ = connected_components(len(assets.source.neutral.points), assets.source.neutral.triangles)
    lt, _ = connected_components(len(assets.target.points), assets.target.triangles)
    st, tt = assets.source.neutral.triangles, assets.target.triangles
    assert np.array_equal(ls[st[new[:, 1], 0]] > 0, lt[tt[new[:, 0], 0]] > 0)
    ns = triangle_normals(c.deformed_source, st)[new[:, 1]]
    nt = triangle_normals(assets.target.points, tt)[new[:, 0]]
    assert (np.einsum("nc,nc->n", ns, nt) > 0).mean() > 0.9


# --------------------------------------------------------------------------- 5, 8. polygons, sparse, OBJ, Blender
@needs_real_face
def test_the_real_face_rig_keeps_its_quads_sparse_in_usd_and_as_obj(tmp_path, ict):
    src = ict["source"]
    rep = {}
    path = usdrig.write_rig_stage(tmp_path / "ict.usdc", src, report=rep)
    assert rep["sparse"] and rep["polygons"] == 9230 and rep["stored_offsets"] < 0.75 * rep["dense_offsets"]
    dense = {}
    usdrig.write_rig_stage(tmp_path / "ict_dense.usdc", src, sparse=False, report=dense)
    assert rep["bytes"] < 0.9 * dense["bytes"], (rep, dense)
    back = usdrig.read_usd_rig(path)
    assert back.neutral.face_counts.tolist() == [4] * 9230
    assert np.array_equal(back.neutral.face_indices, ict["quads"].reshape(-1))
    assert np.array_equal(back.neutral.triangles, src.neutral.triangles)
    assert np.abs(back.offsets - src.offsets).max() < 1e-5 and back.names == src.names
    # OBJ, one file per shape, quads kept, read back by mesh.read_rig
    f = nodes.write_obj(src, folder=str(tmp_path / "obj"))
    assert f.path.endswith("neutral.obj") and len(list((tmp_path / "obj").glob("*.obj"))) == 54
    assert sum(line.startswith("f ") and len(line.split()) == 5 for line in open(f.path)) == 9230
    obj = nodes.read_rig(folder=str(tmp_path / "obj"), names=src.names)
    assert obj.neutral.face_counts.tolist() == [4] * 9230
    assert np.abs(obj.offsets - src.offsets).max() < 2e-6


@needs_real_face
def test_blender_imports_the_real_face_rig_with_its_quads_and_one_key_per_shape(tmp_path, ict):
    src = ict["source"]
    path = usdrig.write_rig_stage(tmp_path / "ict.usdc", src, preview=True)
    got = run_blender('''
        import bpy
        objs = import_usd(sys.argv[1])
        mesh = [o for o in objs if o.type == "MESH"][0]
        keys = mesh.data.shape_keys.key_blocks
        basis = [tuple(v.co) for v in keys[0].data]
        out = {"names": [k.name for k in keys], "sizes": sorted({len(p.vertices) for p in mesh.data.polygons}),
               "n_polygons": len(mesh.data.polygons), "n_vertices": len(mesh.data.vertices),
               "offsets": {k.name: [[a - b for a, b in zip(v.co, bv)] for v, bv in zip(k.data, basis)]
                           for k in keys[1:] if k.name in sys.argv[2].split(",")},
               "basis": basis}
        print(json.dumps(out))
    ''', path, "jawOpen,eyeBlink_L,mouthSmile_R")
    assert got["names"][1:] == src.names                                # Basis + one key per shape (53)
    assert got["n_polygons"] == 9230 and got["sizes"] == [4]             # quads kept
    assert got["n_vertices"] == len(src.neutral.points)
    assert np.abs(np.asarray(got["basis"]) - src.neutral.points).max() < 1e-5
    for name, off in got["offsets"].items():
        assert np.abs(np.asarray(off) - src.offsets[src.names.index(name)]).max() < 1e-5, name
