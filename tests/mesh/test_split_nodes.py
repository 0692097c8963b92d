"""Character Transfer in its stages: mesh.segment -> mesh.blend_map -> mesh.solve_transfer.

- the split graph gives the composite node's rig, with its automatic regions and with
  hand-made regions swapped in (read by mesh.read_regions);
- parameters are typed tightly enough that the loader names a wrong one with file:line;
- mesh.read_rig hashes its folder by names and content: an edited or added sculpt reruns the
  reader and everything downstream; a touched one does not.
"""
from __future__ import annotations

import json
import os
import textwrap

import numpy as np
import pytest

import kagura
from kagura.nodes.mesh import demo, nodes
from kagura.runner.errors import GraphError, InputError

#: a coarse demo target (~600 vertices instead of ~5K) so the graphs run in seconds
SPACING = 0.08
TRAINING = list(demo.DEFAULT_TRAINING)

SPLIT = """\
kagura: 1
name: ct_split
params:
  regions_file: {default: regions.json}
nodes:
  assets: {type: mesh.demo_assets, params: {target_spacing: %(spacing)s}}
  corr:   {type: mesh.correspondence, inputs: {source: assets.source, target: assets.target, markers: assets.markers}}
  hand:   {type: mesh.read_regions, params: {path: "${regions_file}"}}
  # the composite node, automatic and hand-made regions; the gradient domain alone (vertex: none),
  # which is what the stages compute (the per-vertex maps exist on the composite only)
  ct:      {type: mesh.character_transfer, params: {training: %(training)s, vertex: none},
            inputs: {rig: assets.source, target: assets.target, examples: assets.artist, correspondence: corr.correspondence}}
  ct_hand: {type: mesh.character_transfer, params: {training: %(training)s, vertex: none},
            inputs: {rig: assets.source, target: assets.target, examples: assets.artist,
                     correspondence: corr.correspondence, regions: hand.regions}}
  # the same in stages
  dt:      {type: mesh.deformation_transfer,
            inputs: {rig: assets.source, target: assets.target, correspondence: corr.correspondence}}
  segment: {type: mesh.segment, inputs: {target: assets.target, examples: assets.artist}, params: {training: %(training)s}}
  blend:   {type: mesh.blend_map, inputs: {dt: dt.rig, examples: assets.artist, regions: segment.regions},
            params: {training: %(training)s}}
  solve:   {type: mesh.solve_transfer, inputs: {dt: dt.rig, mappings: blend.mappings}}
  blend_hand: {type: mesh.blend_map, inputs: {dt: dt.rig, examples: assets.artist, regions: hand.regions},
               params: {training: %(training)s}}
  solve_hand: {type: mesh.solve_transfer, inputs: {dt: dt.rig, mappings: blend_hand.mappings}}
"""


def hand_regions(points, triangles):
    """Four regions an artist might draw: left/right of the mid line, above/below the mouth."""
    c = points[triangles].mean(axis=1)
    left = c[:, 0] < np.median(c[:, 0])
    upper = c[:, 1] > np.median(c[:, 1])
    labels = 2 * left + upper
    names = ["right lower", "right upper", "left lower", "left upper"]
    return {name: np.flatnonzero(labels == r).tolist() for r, name in enumerate(names)}


@pytest.fixture(scope="module")
def split_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("split")
    d = demo.make_demo(target_spacing=SPACING)
    (tmp / "regions.json").write_text(json.dumps(hand_regions(d["target_points"], d["target_triangles"])))
    graph = tmp / "ct_split.yaml"
    graph.write_text(SPLIT % {"spacing": SPACING, "training": json.dumps(TRAINING)})
    res = kagura.run(kagura.load(graph, {"regions_file": str(tmp / "regions.json")}, out=tmp / "out"),
                     out=tmp / "out", cache=None)
    assert res.ok, [r.error for r in res.failed()]
    return res


def test_split_graph_with_automatic_regions_equals_the_composite(split_run):
    r = split_run
    assert np.array_equal(r["segment.regions"].labels, r["ct.regions"].labels)
    assert np.abs(r["dt.rig"].offsets - r["ct.dt"].offsets).max() <= 1e-9
    ct, split = r["ct.rig"], r["solve.rig"]
    assert split.names == ct.names and split.offsets.shape == ct.offsets.shape
    assert np.abs(split.offsets - ct.offsets).max() <= 1e-9
    # not DT by another name: the examples' individuality moved the rig
    assert np.abs(split.offsets - r["dt.rig"].offsets).max() > 1e-2
    assert np.array_equal(split.meta["inverted_mappings"], ct.meta["inverted_mappings"])
    assert np.array_equal(split.meta["weights"], ct.meta["weights"])
    assert split.meta["training"] == ct.meta["training"] == TRAINING


def test_hand_made_regions_swapped_into_the_split_graph_give_the_composites_rig(split_run):
    r = split_run
    hand = r["hand.regions"]
    assert hand.n_regions == 4 and r["blend_hand.mappings"].weights.shape == (len(r["dt.rig"].names), 4, 4)
    assert np.abs(r["solve_hand.rig"].offsets - r["ct_hand.rig"].offsets).max() <= 1e-9
    # the swap took effect: other regions, another rig
    assert np.abs(r["solve_hand.rig"].offsets - r["solve.rig"].offsets).max() > 1e-3


def test_blended_mappings_are_the_identity_off_their_active_triangles(split_run):
    m = split_run["blend.mappings"]
    K = len(m.names)
    assert m.starts.shape == (K + 1,) and m.starts[-1] == len(m.active) == len(m.mappings)
    for k in range(K):
        act, maps = m.of(k)
        assert np.all(np.diff(act) > 0) and act.max(initial=0) < m.n_triangles
        full = m.dense(k)
        off = np.setdiff1d(np.arange(m.n_triangles), act)
        assert np.array_equal(full[off], np.broadcast_to(np.eye(3), (len(off), 3, 3)))
        assert np.array_equal(full[act], maps)
    # a training example's own mapping is learnt, not the identity, where its regions move
    k = m.names.index(TRAINING[0])
    assert len(m.of(k)[0]) > 0 and np.abs(m.of(k)[1] - np.eye(3)).max() > 1e-2


def test_solve_refuses_mappings_of_another_rig(split_run):
    r = split_run
    dt = r["dt.rig"]
    other = type(dt)(neutral=dt.neutral, names=dt.names[:-1], offsets=dt.offsets[:-1], meta=dt.meta)
    with pytest.raises(InputError, match="blended mappings are of"):
        nodes.solve_transfer(other, r["blend.mappings"])


@pytest.mark.parametrize("params, complaint", [
    ("{blend: cubic}", "must be one of ['polar', 'linear']"),
    ("{training: [jawOpen, 3]}", "expected list[str] | None, got ['jawOpen', 3]"),
    ("{depth: 12}", "must be <= 8"),
    ("{level_weights: [[1, 0], [1, x]]}", "expected list[list[float]] | None"),
])
def test_wrong_parameters_are_named_at_load_time(tmp_path, params, complaint):
    g = tmp_path / "bad.yaml"
    g.write_text(textwrap.dedent(f"""\
        kagura: 1
        name: bad
        nodes:
          assets: {{type: mesh.demo_assets}}
          seg: {{type: mesh.segment, inputs: {{target: assets.target, examples: assets.artist}}}}
          blend: {{type: mesh.blend_map, inputs: {{dt: assets.artist, examples: assets.artist, regions: seg.regions}}}}
          ct: {{type: mesh.character_transfer, params: {params},
               inputs: {{rig: assets.source, target: assets.target, examples: assets.artist}}}}
        """))
    with pytest.raises(GraphError) as e:
        kagura.load(g, out=tmp_path / "out")
    text = str(e.value)
    assert complaint in text and "bad.yaml:7" in text, text


def write_obj(path, points, triangles):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in points]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in triangles]
    path.write_text("\n".join(lines) + "\n")


def test_editing_a_sculpt_in_the_rig_folder_reruns_the_reader_and_everything_downstream(tmp_path):
    u, v = np.meshgrid(np.arange(4.0), np.arange(4.0))
    pts = np.c_[u.ravel(), v.ravel(), np.zeros(16)]
    tri = np.array([[i * 4 + j, i * 4 + j + 1, i * 4 + j + 4] for i in range(3) for j in range(3)]
                   + [[i * 4 + j + 1, i * 4 + j + 5, i * 4 + j + 4] for i in range(3) for j in range(3)])
    rig = tmp_path / "rig"
    rig.mkdir()
    write_obj(rig / "neutral.obj", pts, tri)
    write_obj(tmp_path / "target.obj", pts, tri)
    smile = pts.copy()
    smile[5, 2] = 0.5
    write_obj(rig / "smile.obj", smile, tri)
    g = tmp_path / "read.yaml"
    g.write_text(textwrap.dedent(f"""\
        kagura: 1
        name: read
        nodes:
          read: {{type: mesh.read_rig, params: {{folder: {rig}}}}}
          target: {{type: mesh.read_mesh, params: {{path: {tmp_path / "target.obj"}}}}}
          dt: {{type: mesh.deformation_transfer, inputs: {{rig: read.rig, target: target.mesh}}}}
        """))
    cache, out = tmp_path / "cache", tmp_path / "out"

    def run():
        res = kagura.run(g, out=out, cache=cache)
        assert res.ok
        return {n: r.status for n, r in res.records.items()}, res

    assert set(run()[0].values()) == {"ran"}
    assert set(run()[0].values()) == {"cached"}
    os.utime(rig / "smile.obj", ns=(1, 1))                 # touched, not edited: still cached
    assert set(run()[0].values()) == {"cached"}
    smile[5, 2] = 0.75
    write_obj(rig / "smile.obj", smile, tri)
    status, res = run()
    assert status == {"read": "ran", "target": "cached", "dt": "ran"}
    assert res["read.rig"].offsets[0, 5, 2] == pytest.approx(0.75)
    # same vertex order and triangles: DT on its own neutral gives the shape back
    assert res["dt.rig"].offsets[0, 5, 2] == pytest.approx(0.75, abs=1e-6)
    assert set(run()[0].values()) == {"cached"}
    # a new sculpt in the folder is a new input too
    write_obj(rig / "frown.obj", pts - [0, 0, 0.1], tri)
    status, res = run()
    assert status == {"read": "ran", "target": "cached", "dt": "ran"} and res["dt.rig"].names == ["frown", "smile"]


def test_a_folder_that_does_not_exist_is_named_at_load_time(tmp_path):
    g = tmp_path / "read.yaml"
    g.write_text("kagura: 1\nname: read\nnodes:\n  read: {type: mesh.read_rig, params: {folder: no_such_rig}}\n")
    with pytest.raises(GraphError, match=r"read.yaml:4: node 'read', 'folder': file not found: no_such_rig"):
        kagura.load(g, out=tmp_path / "out")


def test_gradients_of_the_wrong_shape_are_the_callers_mistake():
    from kagura.nodes.mesh.solver import GradientSolver

    pts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.2]])
    s = GradientSolver(pts, np.array([[0, 1, 2], [1, 3, 2]]))
    with pytest.raises(InputError, match=r"expected gradients of shape \(2, 3, 3\)"):
        s.solve(np.zeros((3, 3, 3)))
