"""Character Transfer's and Deformation Transfer's shapes on several threads (threads=...): the same
numbers to the bit as one thread, progress reported in order, a bad count refused."""
from __future__ import annotations

import numpy as np
import pytest

from kagura.runner.errors import InputError


@pytest.fixture(scope="module")
def case():
    from kagura.nodes.mesh import demo
    from kagura.nodes.mesh.segmentation import hierarchical_segmentation
    from kagura.nodes.mesh.solver import GradientSolver
    from kagura.nodes.mesh.transfer import deformation_transfer

    d = demo.make_demo(seed=0)
    tp, tt = d["target_points"], d["target_triangles"]
    solver = GradientSolver(tp, tt)
    pairs = np.stack([np.arange(len(tt))] * 2, axis=1)
    rough = deformation_transfer(tp, d["artist_offsets"] * 0.8, tt, solver, pairs)
    train = [d["names"].index(n) for n in demo.DEFAULT_TRAINING]
    art = d["artist_offsets"][train]
    return solver, rough, rough[train], art, hierarchical_segmentation(tp, tt, art)


@pytest.mark.parametrize("vertex", ["agree", "none"])
def test_threads_give_the_same_shapes_to_the_bit(case, vertex):
    from kagura.nodes.mesh.character import character_transfer

    one, info1 = character_transfer(*case, vertex=vertex, threads=1)
    done = []
    three, info3 = character_transfer(*case, vertex=vertex, threads=3, on_progress=done.append)
    assert np.array_equal(one, three)
    assert np.array_equal(info1["inverted_mappings"], info3["inverted_mappings"])
    assert done == list(range(1, len(one) + 1))


def test_a_thread_count_below_one_is_refused(case):
    from kagura.nodes.mesh.character import character_transfer

    with pytest.raises(InputError, match="threads must be at least 1, got 0"):
        character_transfer(*case, threads=0)


def test_deformation_transfer_on_threads_is_the_same_to_the_bit():
    from kagura.nodes.mesh import demo
    from kagura.nodes.mesh.solver import GradientSolver
    from kagura.nodes.mesh.transfer import deformation_transfer

    d = demo.make_demo(seed=1)
    tp, tt = d["target_points"], d["target_triangles"]
    solver = GradientSolver(tp, tt)
    pairs = np.stack([np.arange(len(tt))] * 2, axis=1)
    done = []
    one = deformation_transfer(tp, d["artist_offsets"], tt, solver, pairs, threads=1)
    two = deformation_transfer(tp, d["artist_offsets"], tt, solver, pairs, threads=2, on_progress=done.append)
    assert np.array_equal(one, two) and done == list(range(1, len(one) + 1))
