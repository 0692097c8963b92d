"""The node's `vertex` parameter (the per-vertex individuality maps of
`kagura.nodes.mesh.character.vertex_maps`) on the demo: every mode runs through the node, keeps
the artist's examples exactly, and changes the held-out shapes from the gradient domain's
(`none`); the default is `agree`; an unknown mode is refused."""
import numpy as np
import pytest

from kagura.nodes.mesh import demo, nodes
from kagura.runner.errors import InputError

TRAINING = list(demo.DEFAULT_TRAINING)


@pytest.fixture(scope="module")
def assets():
    a = nodes.demo_assets()
    return a, nodes.correspondence(a.source, a.target, a.markers)


@pytest.mark.parametrize("mode", ["only", "mean", "agree"])
def test_every_vertex_mode_keeps_the_examples_and_moves_the_held_out_shapes(assets, mode):
    a, corr = assets
    plain = nodes.character_transfer(a.source, a.target, a.artist, corr, training=TRAINING, vertex="none")
    out = nodes.character_transfer(a.source, a.target, a.artist, corr, training=TRAINING, vertex=mode)
    names = list(out.rig.names)
    art = {n: a.artist.offsets[list(a.artist.names).index(n)] for n in TRAINING}
    size = np.ptp(a.target.points, axis=0).max()
    for n in TRAINING:
        assert np.abs(out.rig.offsets[names.index(n)] - art[n]).max() <= 1e-6 * size, (mode, n)
    held = [i for i, n in enumerate(names) if n not in TRAINING]
    moved = np.abs(out.rig.offsets[held] - plain.rig.offsets[held]).max()
    assert moved > 1e-4 * size, f"vertex={mode} left the held-out shapes as the gradient domain made them"
    assert np.isfinite(out.rig.offsets).all()
    if mode == "agree":                                   # the default
        default = nodes.character_transfer(a.source, a.target, a.artist, corr, training=TRAINING)
        assert np.array_equal(default.rig.offsets, out.rig.offsets)


def test_an_unknown_vertex_mode_is_refused(assets):
    a, corr = assets
    with pytest.raises(InputError, match="vertex"):
        nodes.character_transfer(a.source, a.target, a.artist, corr, training=TRAINING, vertex="sometimes")
