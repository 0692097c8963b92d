"""A Deck's public interface for the mixer: jumped, settle_at, shift_anchor; the mixer uses no
private field of a deck."""
import ast
import inspect

import numpy as np

from kagura.nodes.core import quat
from kagura.nodes.motion import mixer as mixer_module
from kagura.nodes.motion.mixer import Deck


def test_a_jump_stays_until_the_deck_is_settled(demo_clips):
    d = Deck("A")
    assert not d.jumped
    d.load(demo_clips[0])
    assert d.jumped
    d.settle_at(np.array([2.0, 5.0, -1.0]), heading=0.7)
    assert not d.jumped
    root, rot = d.world_pose()
    assert np.allclose(root[[0, 2]], [2.0, -1.0])              # on the target's floor position
    assert np.isclose(quat.yaw(rot[0]), 0.7)                    # facing its heading
    d.anchor_to(np.zeros(3), 0.0)                               # a plain refit is not a settle ...
    d.cue(1)
    assert d.jumped                                             # ... and a CUE is a jump again


def test_shift_anchor_moves_the_world_pose_and_nothing_else(demo_clips):
    d = Deck("B", demo_clips[1])
    d.settle_at(np.array([1.0, 0.0, 1.0]), heading=-0.3)
    root0, rot0 = d.world_pose()
    d.shift_anchor(np.array([0.25, 0.0, -0.5]))
    root1, rot1 = d.world_pose()
    assert np.allclose(root1 - root0, [0.25, 0.0, -0.5])
    assert np.array_equal(rot1, rot0)


def test_the_mixer_touches_no_private_field_of_a_deck():
    # every `x._name` in the module outside class Deck must be on `self` (the Mixer's own state)
    tree = ast.parse(inspect.getsource(mixer_module))
    deck = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Deck")
    inside = {id(n) for n in ast.walk(deck)}
    foreign = [f"line {n.lineno}: {ast.unparse(n)}" for n in ast.walk(tree)
               if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__")
               and id(n) not in inside and not (isinstance(n.value, ast.Name) and n.value.id == "self")]
    assert foreign == []
