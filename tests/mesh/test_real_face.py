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


def test_ct_learns_a_spatially_varying_exaggeration_of_a_real_face_from_four_examples():
    case = next(real_face.cases(retopologised=[False], kinds=["exaggeration"]))
    sp_, st, so = case["source"]
    tp, tt = case["target"]
    names, truth = case["names"], case["truth"]
    M, matched = correspondence_matrix(case["pairs"], len(tt), len(st))
    solver = GradientSolver(tp, tt, pin_scores=pin_scores(tt, len(tp), sp_, so, st, M, matched))
    rough = deformation_transfer(sp_, so, st, solver, case["pairs"])
    idx = [names.index(n) for n in real_face.TRAINING[4]]
    labels = hierarchical_segmentation(tp, tt, truth[idx])
    out, _ = character_transfer(solver, rough, rough[idx], truth[idx], labels)
    assert np.array_equal(out[idx], truth[idx])
    held = [k for k in range(len(names)) if k not in idx]
    dt = np.mean([rmse(rough[k], truth[k]) for k in held])
    ct = np.mean([rmse(out[k], truth[k]) for k in held])
    # measured 0.714 (DT 0.0703 cm, CT 0.0502 cm)
    assert ct < 0.75 * dt, (ct, dt)
