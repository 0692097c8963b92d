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


def test_a_cue_within_a_bar_waits_for_its_cut_and_brings_the_fade_with_it(demo_lib, demo_table):
    from kagura.nodes.motion.mixer import MasterClock, Mixer, check_action

    check_action({"do": "cue", "deck": "B", "target": "best", "within": 4})
    m = Mixer(demo_lib.clips[0], MasterClock(demo_lib.bpm[0]), demo_lib, demo_table)
    for act in ({"do": "load", "deck": "A", "clip": 0, "target": 2}, {"do": "load", "deck": "B", "clip": 3},
                {"do": "play", "deck": "A"}, {"do": "play", "deck": "B"}):
        m.apply(act)
    m.pose()
    a, b = m.deck("A"), m.deck("B")
    # the best cut within 4 beats of A's next beat, found here by the library's query; the
    # demo has one that is not the next beat (else this test would check nothing)
    want = [best_transition(demo_table, 0, i, 3, 4) for i in range(a.current_beat(), 12)]
    want = next(w for w in want if w["wait_beats"] > 0)
    while a.current_beat() < want["source_beat"] - want["wait_beats"]:
        m.tick(1 / 60)
    m.apply({"do": "cue", "deck": "B", "target": "best", "within": 4})
    m.apply({"do": "crossfader", "value": 1.0, "over": 0.5})
    assert m.waiting and not m.fading and m._pending["beat"] == want["beat"]
    epoch = b.epoch
    while m.waiting:
        m.tick(1 / 60)
        assert m.crossfader == 0.0 or not m.waiting
    # the cut came when A reached the chosen beat, B at its target, and the fade started then
    assert want["source_beat"] <= a.beat() < want["source_beat"] + 0.1
    assert b.epoch == epoch + 1 and m.fading
    assert b.beat() < want["beat"] + 0.1
    while m.fading:
        m.tick(1 / 60)
    assert m.crossfader == 1.0
    with pytest.raises(InputError, match="needs target 'best'"):
        m.apply({"do": "cue", "deck": "A", "target": 3, "within": 2})
