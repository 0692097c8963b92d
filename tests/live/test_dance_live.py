"""Live DanceDJ end to end: graphs/dance_live.yaml from the demo MIDI performance (--fast),
the recorded set re-rendered offline, the stage validated, the frame schema, tick times,
and MIDI -> applied-frame latency over a real socket in real time."""
import threading
import time
from pathlib import Path

import mido
import numpy as np
import pytest

from kagura.nodes.motion.live import LiveMixer
from kagura.runner.api import open_cache
from kagura.runner.live import run_live
from kagura.runner.spec import load_graph
from tests.live.probe import PROBE, dance_live_with, free_port
from tests.support.warm import warm_cache

REPO = Path(__file__).resolve().parents[2]
GRAPH = REPO / "graphs" / "dance_live.yaml"
MAPPING = REPO / "graphs" / "controllers" / "ddj.yaml"


@pytest.fixture(scope="module")
def shared(tmp_path_factory, dance_live_cache):
    """This module's folder; its cache holds the batch part already (the session's, copied)."""
    d = tmp_path_factory.mktemp("dance_live")
    warm_cache(dance_live_cache, d / "cache")
    return d


@pytest.fixture(scope="module")
def fast_run(shared):
    g = load_graph(GRAPH, {"view_port": 0}, out_dir=shared / "out")
    t0 = time.perf_counter()
    r = run_live(g, open_cache(shared / "cache"), realtime=False)
    return r, shared / "out", time.perf_counter() - t0


def test_the_demo_performance_plays_to_the_end_and_validates(fast_run):
    r, out, _ = fast_run
    assert r.ok, (r.error, r.traceback)
    assert r.stop_reason.startswith("stopped by the MIDI file played out")
    assert r.frames == int(round((35.4667 + 2.0) * 60)) + 1 or abs(r.frames - 2249) <= 2
    frame = r.final["mixer"]["frame"]
    assert frame["n_errors"] == 0
    from kagura.nodes.usd.stage import validate_stage

    assert validate_stage(out / "dance_live" / "live_set.usda") == []
    assert r.after["check"].status == "ran"
    rec = r.final["record"]["clip"]
    assert rec.rotations.shape == (r.frames, 21, 4)


def test_a_live_run_records_what_the_offline_set_renders(fast_run):
    """The seed's design: a live show and the same actions rendered offline are one dance."""
    from kagura.nodes.motion.library import song_music
    from kagura.nodes.motion.sets import load_set, render_set

    r, out, _ = fast_run
    spec = load_set(out / "dance_live" / "live_set.yaml")
    kinds = {a["do"] for a in spec["actions"]}
    assert {"load", "toggle", "sync", "cue", "crossfader", "scrub", "weights", "speed"} <= kinds
    lib = r.batch.outputs_of("library")["library"]
    table = r.batch.outputs_of("table")["table"]
    song = r.batch.outputs_of("grid")["song"]
    offline = render_set(spec, lib, table, song_music(song))
    live = r.final["record"]["clip"]
    assert offline["rotations"].shape == live.rotations.shape
    assert np.abs(offline["rotations"] - live.rotations).max() <= 1e-9
    assert np.abs(offline["root_translation"] - live.root_translation).max() <= 1e-9
    # and the mix really changes dancers: both decks were heard, B at the end of the show
    assert offline["crossfader"].min() == 0.0 and offline["crossfader"].max() == 1.0


def test_frame_schema_and_tick_cost(fast_run):
    r, out, seconds = fast_run
    f = r.final["mixer"]["frame"]
    J = len(f["joints"])
    assert J == 21 and len(f["parents"]) == J and f["fps"] == 60.0
    assert f["mix"].shape == (J, 3) and 1.0 < f["mix"][:, 1].max() < 2.5  # metres, Y up
    for name in "AB":
        d = f["decks"][name]
        assert d["positions"].shape == (J, 3)
        assert isinstance(d["clip"], str) and d["n_beats"] > 8 and d["duration_s"] > 5
        assert len(d["timeline"]) == d["n_beats"] and 0.0 <= min(d["timeline"]) <= max(d["timeline"]) <= 1.0
        assert isinstance(f["best_cue"][name], int)
        assert set(d) == {"positions", "clip", "title", "duration_s", "bpm", "beat", "n_beats", "playing",
                          "synced", "speed", "weight", "timeline"}
    assert f["decks"]["A"]["weight"] + f["decks"]["B"]["weight"] == pytest.approx(1.0)
    assert f["master"]["bpm"] == pytest.approx(120.0, abs=0.5)
    assert {"t", "fps", "joints", "parents", "mix", "decks", "crossfader", "master", "best_cue", "actions",
            "errors"} <= set(f)
    ms = r.stats["mixer"]
    print(f"\nlive_mixer tick: median {ms['median_ms']:.3f} ms, p99 {ms['p99_ms']:.3f} ms over {ms['ticks']} "
          f"frames; controller median {r.stats['control']['median_ms'] * 1000:.1f} us; whole run {seconds:.1f} s")
    assert ms["median_ms"] < 5.0  # generous: a shared 2-core machine; the figure is in docs/live.md


def test_a_bad_action_is_shown_and_counted_not_fatal(fast_run):
    r, _, _ = fast_run
    lib = r.batch.outputs_of("library")["library"]
    m = LiveMixer(lib, None, decks={"A": "bounce"})
    f0 = m.step(0.0, [{"do": "play", "deck": "A"}])
    f1 = m.step(1 / 60, [{"do": "cue", "deck": "B", "target": 3, "source": "ddj.yaml:25"},
                         {"do": "speed", "deck": "A", "value": None}, {"do": "warp"},
                         {"do": "crossfader", "value": 0.5}])
    assert f0["errors"] == [] and len(f1["errors"]) == 3 and f1["n_errors"] == 3
    assert f1["errors"][0].startswith("ddj.yaml:25: frame 1:") and "no clip loaded" in f1["errors"][0]
    assert f1["actions"] == [{"do": "crossfader", "value": 0.5}]
    f2 = m.step(2 / 60, [])
    assert f2["errors"] == [] and f2["decks"]["A"]["playing"] and f2["decks"]["B"]["timeline"] is None


def test_dropped_frames_are_stepped_through_and_off_grid_times_refused(fast_run):
    r, _, _ = fast_run
    lib = r.batch.outputs_of("library")["library"]
    start = [{"do": "play", "deck": "A"}]
    a, b = LiveMixer(lib, decks={"A": "march"}), LiveMixer(lib, decks={"A": "march"})
    a.step(0.0, start)
    b.step(0.0, start)
    for k in (1, 2, 3):
        fb = b.step(k / 60, [])
    fa = a.step(3 / 60, [])  # a real-time loop skipped frames 1 and 2
    assert fa["pose"]["rotations"].shape == (3, 21, 4)
    assert np.array_equal(fa["pose"]["rotations"][-1], fb["pose"]["rotations"][0])
    from kagura.runner.errors import InputError

    with pytest.raises(InputError, match=r"runs at 60 fps .* off its frame grid: set fps"):
        a.step(3.5 / 60, [])


def test_midi_to_applied_frame_latency_over_a_socket_in_real_time(shared, fast_run):
    port = free_port()
    g_path = dance_live_with("{type: testlive.probe, inputs: {frame: mixer.frame}}", shared / "dance_live_probe.yaml")
    g = load_graph(g_path, {"midi": f"socket:127.0.0.1:{port}", "mapping": str(MAPPING), "view_port": 0}, out_dir=shared / "out_rt")
    sent = {}

    def bridge():
        for _ in range(400):  # the batch part (cached) runs first; then the source listens
            try:
                c = mido.sockets.connect("127.0.0.1", port)
                break
            except OSError:
                time.sleep(0.02)
        else:
            return
        time.sleep(0.3)
        for v in range(1, 61):  # 60 crossfader moves at 20 Hz, off the frame grid
            t = time.perf_counter()  # before the send: the loop may apply it before send() returns
            c.send(mido.Message("control_change", control=31, value=v, channel=6))
            sent[v] = t
            time.sleep(0.0497)
        c.close()

    th = threading.Thread(target=bridge, daemon=True)
    th.start()
    r = run_live(g, open_cache(shared / "cache"), duration=5.0, realtime=True)
    th.join(5)
    assert r.ok, (r.error, r.traceback)
    from kagura.nodes.live.controller import _unit

    by_value = {}
    for wall, acts in PROBE:
        for a in acts:
            if a["do"] == "crossfader":
                by_value.setdefault(round(a["value"], 9), wall)
    lat = np.array([by_value[round(_unit("cc", v), 9)] - t for v, t in sent.items()
                    if round(_unit("cc", v), 9) in by_value]) * 1000.0
    assert len(sent) == 60 and len(lat) == 60  # every message applied, none lost
    print(f"\nMIDI -> applied frame over 127.0.0.1, 60 fps real time: median {np.median(lat):.1f} ms, "
          f"p99 {np.percentile(lat, 99):.1f} ms, max {lat.max():.1f} ms; {r.dropped_frames} dropped frames, "
          f"{r.late_frames} late")
    assert lat.min() >= 0.0 and np.median(lat) < 1000.0 / 60 + 5.0  # within about a frame


def test_blender_plays_the_recorded_show_as_kagura_posed_it(fast_run):
    """The recorded performance imports into a real Blender: armature, action length, and the
    body's deformation at sampled frames equal kagura's forward kinematics of the recording."""
    from tests.support.dance import assert_blender_deforms_like_kagura, blender_dance

    r, out, _ = fast_run
    c = r.final["record"]["clip"]
    frames = [0, 700, len(c.rotations) - 1]
    got = blender_dance(out / "dance_live" / "live_set.usda", frames)
    assert got["end"] == len(c.rotations) - 1
    assert_blender_deforms_like_kagura(got, c, frames)
