"""Character Transfer on the generated demo assets: what the issue says it must show, measured.

- CT beats DT on held-out expressions (Table 3.1) and on a random animation (Table 3.2);
- on the extreme mixes of training examples, linear blending flips or collapses triangles
  and makes inverted mappings where polar blending makes none;
- the "what to sculpt next" ranking beats random orders;
- the graph runs end to end and leaves the USD, tables and figures.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kagura.nodes.mesh import demo, evaluation as ev, nodes
from kagura.nodes.mesh.character import character_transfer
from kagura.nodes.mesh.segmentation import region_vertices
from kagura.nodes.mesh.solver import GradientSolver, connected_components
from kagura.nodes.mesh.suggest import evaluate_order, rank_next_examples

REPO = Path(__file__).resolve().parents[2]
TRAINING = list(demo.DEFAULT_TRAINING)


@pytest.fixture(scope="module")
def run():
    a = nodes.demo_assets()
    corr = nodes.correspondence(a.source, a.target, a.markers)
    # the gradient domain alone (vertex="none"): the seed's tables on the demo, what the demo graph's
    # split stages compute; the node's default adds the per-vertex maps (test_vertex_node.py)
    ct = nodes.character_transfer(a.source, a.target, a.artist, corr, training=TRAINING, vertex="none")
    lin = nodes.character_transfer(a.source, a.target, a.artist, corr, training=TRAINING, blend="linear",
                                   vertex="none")
    return {"assets": a, "corr": corr, "ct": ct, "linear": lin}


def test_demo_assets_are_deterministic_and_sized_like_the_seed():
    a, b = demo.make_demo(seed=0), demo.make_demo(seed=0)
    for k, v in a.items():
        if isinstance(v, np.ndarray):
            assert np.array_equal(v, b[k]), k
    assert 4500 <= len(a["target_points"]) <= 5500                      # the seed's 5K-vertex face
    assert len(a["names"]) >= 14 and set(demo.DEFAULT_TRAINING) <= set(a["names"])
    assert connected_components(len(a["target_points"]), a["target_triangles"])[1] == 3   # face + 2 eyes
    assert len(a["source_triangles"]) != len(a["target_triangles"])      # different topology


def test_marker_correspondence_leaves_few_target_triangles_unmatched(run):
    c = run["corr"]
    assert c.method == "markers" and c.unmatched < 0.05
    # paired triangles lie close together once the source is fitted onto the target
    a = run["assets"]
    src = c.deformed_source[a.source.neutral.triangles].mean(axis=1)
    tgt = a.target.points[a.target.triangles].mean(axis=1)
    d = np.linalg.norm(src[c.pairs[:, 1]] - tgt[c.pairs[:, 0]], axis=1)
    assert np.median(d) < 0.3                                           # cm, on a 17 cm wide face


def test_character_transfer_beats_deformation_transfer(run):
    a, ct = run["assets"], run["ct"]
    names = list(a.artist.names)
    held = [n for n in names if n not in TRAINING]
    rows, mean = ev.heldout_table(names, held, a.artist.offsets, {"dt": ct.dt.offsets, "ct": ct.rig.offsets})
    assert mean["ct"] < 0.95 * mean["dt"], mean
    rel = [n for n in held if n in demo.RELATIVES]
    _, m_rel = ev.heldout_table(names, rel, a.artist.offsets, {"dt": ct.dt.offsets, "ct": ct.rig.offsets})
    assert m_rel["ct"] < 0.85 * m_rel["dt"], m_rel
    W = ev.random_animation(len(names), n_frames=270)
    assert ev.animation_rmse(ct.rig.offsets, a.artist.offsets, W) < 0.8 * ev.animation_rmse(ct.dt.offsets, a.artist.offsets, W)
    # the training examples themselves come back as the artist sculpted them
    for n in TRAINING:
        k = names.index(n)
        assert ev.rmse(ct.rig.offsets[k], a.artist.offsets[k]) < 0.01 * ev.rmse(ct.dt.offsets[k], a.artist.offsets[k])


def test_polar_blending_never_inverts_where_linear_blending_does(run):
    a, ct = run["assets"], run["ct"]
    d = demo.make_demo(seed=0)
    names = list(ct.dt.names)
    idx = [names.index(n) for n in TRAINING]
    s = GradientSolver(a.target.points, a.target.triangles, pins=ct.dt.meta["pins"])
    counts = {"polar": [0, 0], "linear": [0, 0]}
    for combo in demo.COMBINATIONS:
        truth = demo.artist_combination(demo.CHARACTER, combo, d["target_points"], d["target_uv"], d["target_part"])
        rough = sum(w * ct.dt.offsets[names.index(n)] for n, w in combo.items())
        for blend in counts:
            # the seed's blending alone (fig. 3.5): the local map would take most of the
            # rotation out of the mappings that are blended
            out, info = character_transfer(s, rough[None], ct.dt.offsets[idx], a.artist.offsets[idx],
                                           ct.regions.labels, blend=blend, local=False)
            bad = ev.flipped_triangles(a.target.points, a.target.triangles, out[0], truth) \
                | ev.collapsed_triangles(a.target.points, a.target.triangles, out[0], truth)
            counts[blend][0] += int(bad.sum())
            counts[blend][1] += int(info["inverted_mappings"][0])
    assert counts["polar"] == [0, 0], counts
    assert counts["linear"][0] > 0 and counts["linear"][1] > 0, counts


def test_suggested_examples_beat_random_orders(run):
    a, ct = run["assets"], run["ct"]
    names = list(ct.dt.names)
    idx = [names.index(n) for n in TRAINING]
    members = region_vertices(ct.regions.labels, a.target.triangles, len(a.target.points))
    order, shares = rank_next_examples(ct.dt.offsets, idx, members, n=2)
    assert len(set(order)) == 2 and not set(order) & set(idx) and all(0 < x <= 1 for x in shares)
    s = GradientSolver(a.target.points, a.target.triangles, pins=ct.dt.meta["pins"])
    sug, rnd = evaluate_order(s, ct.dt.offsets, a.artist.offsets, idx, order, ct.regions.labels,
                              steps=2, n_random=3, seed=1)
    assert sug[2] < rnd[:, 2].mean() and sug[1] <= rnd[:, 1].mean() + 1e-9, (sug, rnd)


def test_graph_runs_end_to_end(tmp_path):
    import kagura
    from kagura.nodes.usd.stage import validate_stage

    out = tmp_path / "out"
    res = kagura.run(REPO / "graphs" / "character_transfer.yaml", {"suggestions": 1, "random_orders": 1},
                     out=out, cache=tmp_path / "cache", jobs=2)
    assert res.ok
    d = out / "character_transfer"
    assert validate_stage(d / "character_rig.usda") == []
    t31 = json.loads((d / "table_3_1.json").read_text())
    mean = next(r for r in t31["records"] if r["expression"] == "mean (held-out)")
    assert mean["Character Transfer"] < mean["DT (Sumner 2004)"]
    for png in ("fig3_4_regions.png", "fig3_5_blending.png", "fig3_7_error_maps.png", "suggest_next.png"):
        assert (d / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
