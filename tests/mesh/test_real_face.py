"""Character Transfer on a real face (ICT FaceKit, ../shared): it learns an individuality that
DT cannot know, and gives the artist's examples back as sculpted. Skipped without ../shared."""
from __future__ import annotations

import numpy as np
import pytest

from kagura.nodes.mesh.character import character_transfer
from kagura.nodes.mesh.segmentation import hierarchical_segmentation
from kagura.nodes.mesh.solver import GradientSolver
from kagura.nodes.mesh.transfer import correspondence_matrix, deformation_transfer, pin_scores
from tests.support import real_face

pytestmark = pytest.mark.skipif(not real_face.available(),
                                reason=f"needs {real_face.DATA} (the project's ../shared real-data folder)")


def rmse(a, b):
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))


def same_topology_case(kind):
    """DT of one same-topology case, its 4 examples and their automatic regions."""
    case = next(real_face.cases(retopologised=[False], kinds=[kind]))
    sp_, st, so = case["source"]
    tp, tt = case["target"]
    names, truth = case["names"], case["truth"]
    M, matched = correspondence_matrix(case["pairs"], len(tt), len(st))
    solver = GradientSolver(tp, tt, pin_scores=pin_scores(tt, len(tp), sp_, so, st, M, matched))
    rough = deformation_transfer(sp_, so, st, solver, case["pairs"])
    idx = [names.index(n) for n in real_face.TRAINING[4]]
    return solver, rough, truth, names, idx, hierarchical_segmentation(tp, tt, truth[idx])


def test_ct_learns_a_spatially_varying_exaggeration_of_a_real_face_from_four_examples():
    solver, rough, truth, names, idx, labels = same_topology_case("exaggeration")
    out, _ = character_transfer(solver, rough, rough[idx], truth[idx], labels)     # the default, vertex="agree"
    grad, _ = character_transfer(solver, rough, rough[idx], truth[idx], labels, vertex="none")
    assert np.array_equal(out[idx], truth[idx]) and np.array_equal(grad[idx], truth[idx])
    held = [k for k in range(len(names)) if k not in idx]
    dt = np.mean([rmse(rough[k], truth[k]) for k in held])
    ct = np.mean([rmse(out[k], truth[k]) for k in held])
    # measured: the default 0.474 of DT (DT 0.0703 cm, CT 0.0333 cm); the gradient domain alone 0.714
    assert ct < 0.55 * dt, (ct, dt)
    assert np.mean([rmse(grad[k], truth[k]) for k in held]) < 0.75 * dt


def test_vertex_maps_with_ct_beat_ct_and_the_vertex_map_keep_the_sculpts_and_agree_on_no_worse_shape():
    from tests.benchmarks.bench_character_transfer import vertex_map
    solver, rough, truth, names, idx, labels = same_topology_case("asymmetry")
    held = [k for k in range(len(names)) if k not in idx]
    err, worst = {}, {}
    dt = np.array([rmse(rough[k], truth[k]) for k in held])
    for vertex in ("none", "mean", "agree"):
        out, info = character_transfer(solver, rough, rough[idx], truth[idx], labels, vertex=vertex)
        assert np.array_equal(out[idx], truth[idx])
        e = np.array([rmse(out[k], truth[k]) for k in held])
        err[vertex], worst[vertex] = e.mean(), (e / dt).max()
    vm = vertex_map(rough, rough[idx], truth[idx])
    err["map"] = np.mean([rmse(vm[k], truth[k]) for k in held])
    assert info["vertex_maps"]["alpha"].min() >= 0.0
    # measured (same topology, 4 examples): CT 0.0343, mean 0.0314, agree 0.0316, vertex map
    # 0.0333 cm; worst shape over DT: CT 1.25 (jawRight), mean 1.14, agree 0.97
    assert err["mean"] < 0.95 * err["none"] and err["mean"] < err["map"], err
    assert err["agree"] < 0.95 * err["none"] and err["agree"] < err["map"], err
    assert worst["agree"] < 1.02 < worst["mean"] < worst["none"], worst
