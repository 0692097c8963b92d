"""graphs/show_live.yaml: the DanceDJ show with the singer's microphone at the performer page.

Without a page the microphone is silent (view.microphone fills silence), so a --fast run
checks the plumbing: the batch part, the loop over the mixer and the face, both recorded
stages validating. tests/view/test_mic.py drives the microphone from a real browser."""
from pathlib import Path

from kagura.nodes.face.modelio import save_model
from kagura.nodes.usd.stage import validate_stage
from kagura.runner.cache import Cache
from kagura.runner.live import run_live
from kagura.runner.spec import load_graph
from tests.support.warm import warm_cache

GRAPH = Path(__file__).resolve().parents[2] / "graphs" / "show_live.yaml"


def test_the_show_with_a_silent_microphone_records_both_stages(tmp_path, dance_live_cache, causal_model):
    save_model(causal_model, tmp_path / "model.npz")
    out = tmp_path / "out"
    g = load_graph(GRAPH, {"model": str(tmp_path / "model.npz"), "view_port": 0}, out_dir=out)
    # dance_live's batch part is show_live's too: the session's, copied
    r = run_live(g, Cache(warm_cache(dance_live_cache, tmp_path / "cache")), frames=180, realtime=False)
    assert r.ok, r.error
    assert r.frames == 180
    for name in ("live_set.usda", "face.usda"):
        assert validate_stage(out / "show_live" / name) == []
    assert r.after["check_face"].status == "ran"
