"""Letting deck A play on for a better cut (issue 13): :func:`library.best_transition`."""
import numpy as np
import pytest

from kagura.nodes.motion.evaluate import transition_quality
from kagura.nodes.motion.library import best_transition, candidates, e_trans_block
from kagura.runner.errors import InputError


def test_best_transition_without_waiting_is_the_cue_query(demo_table):
    for a, i, b in ((0, 3, 1), (2, 10, 4), (5, 0, 5)):
        got = best_transition(demo_table, a, i, b)
        top = candidates(demo_table, a, i, b, k=1)[0]
        assert (got["source_beat"], got["wait_beats"], got["beat"]) == (i, 0, top["beat"])
        assert got["e_trans"] == pytest.approx(top["e_trans"], abs=1e-12)


def test_best_transition_takes_the_lowest_cost_in_the_wait(demo_table):
    na = int(demo_table.offsets[1] - demo_table.offsets[0])
    nb = int(demo_table.offsets[2] - demo_table.offsets[1])
    previous = np.inf
    for wait in (0, 1, 4, 8):
        got = best_transition(demo_table, 0, 5, 1, wait)
        rows = np.arange(5, min(5 + wait, na - 3) + 1)
        e = e_trans_block(demo_table, 0, 1, rows=rows)[:, :nb - 4]
        assert got["e_trans"] == pytest.approx(e.min(), abs=1e-12)
        assert got["source_beat"] in rows and got["beat"] < nb - 4
        assert e[got["source_beat"] - 5, got["beat"]] == pytest.approx(got["e_trans"], abs=1e-12)
        assert got["e_trans"] <= previous   # a longer wait never finds a worse cut
        previous = got["e_trans"]
    # near the end of A the wait is cut short: A must play through the fade
    assert best_transition(demo_table, 0, na - 3, 1, 8)["source_beat"] == na - 3
    with pytest.raises(InputError, match="wait_beats"):
        best_transition(demo_table, 0, 5, 1, -1)


def test_transition_quality_waits_only_for_ranked_cues(demo_lib, demo_table):
    q = transition_quality(demo_lib, demo_table, n_trials=6, seed=1, wait_beats=4, methods=("e_pose", "random"))
    assert set(q["methods"]) == {"e_pose", "random"}
    bt = demo_lib.beat_times
    names = [c.name for c in demo_lib.clips]
    for t in q["trials"]:
        assert t["random"]["source_beat"] == t["i"] and t["random"]["wait_s"] == 0.0
        src = t["e_pose"]["source_beat"]
        assert t["i"] <= src <= t["i"] + 4
        a = names.index(t["a"])
        assert t["e_pose"]["wait_s"] == pytest.approx(bt[a][src] - bt[a][t["i"]])
    assert q["methods"]["e_pose"]["pose_jump_mean"] < q["methods"]["random"]["pose_jump_mean"]
