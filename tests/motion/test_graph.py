"""graphs/dance_mix.yaml end to end (fewer evaluation trials), and its cache."""
import json
from pathlib import Path

import numpy as np

import kagura
from kagura.nodes.motion.bvh import read_bvh
from kagura.nodes.motion.usd_io import read_usd_motion
from kagura.nodes.usd.stage import validate_stage
from kagura.nodes.core.types import MotionClip

GRAPH = Path(__file__).resolve().parents[2] / "graphs" / "dance_mix.yaml"


def test_dance_mix_graph(tmp_path):
    out = tmp_path / "out"
    res = kagura.run(GRAPH, {"trials": 30}, out=out, cache=tmp_path / "cache")
    assert res.ok
    usd = out / "dance_mix" / "demo_set.usda"
    assert validate_stage(usd) == []
    mix = MotionClip(**read_usd_motion(usd))
    bvh = MotionClip(**read_bvh(out / "dance_mix" / "demo_set.bvh"))
    assert len(mix.rotations) == len(bvh.rotations) > 60 * 40
    np.testing.assert_allclose(mix.root_translation, bvh.root_translation, atol=1e-3)
    # the stage carries the beat grid tracked from the set's 120 BPM music
    assert abs(mix.meta["music"]["bpm"] - 120.0) < 0.5 and len(mix.meta["music"]["beat_times"]) >= 95
    report = json.loads((out / "dance_mix" / "evaluation.json").read_text())
    assert all(r["motion_beat_f"] >= 0.9 for r in report["beat_accuracy"])
    assert all(r["music_beat_f"] >= 0.95 for r in report["beat_accuracy"])
    m = report["transition_quality"]["methods"]
    assert m["e_trans"]["pose_jump_mean"] < m["random"]["pose_jump_mean"]
    for fig in ("weight_effort", "e_beat", "pose_similarity", "e_trans"):
        assert (out / "dance_mix" / "figures" / f"{fig}.png").stat().st_size > 10_000
    again = kagura.run(GRAPH, {"trials": 30}, out=out, cache=tmp_path / "cache")
    assert again.counts()["ran"] == 0
