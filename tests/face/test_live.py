"""The live singing face: a WAV played in real time through `kagura live` gives the offline prediction."""
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from kagura.nodes.audio.io import load_audio
from kagura.nodes.audio.song import read_midi, write_midi
from kagura.nodes.audio.stream import BlockPlayer, open_input_device
from kagura.runner.errors import InputError
from kagura.nodes.face.capture import read_usd_weights
from kagura.nodes.face.live import FaceRecording, LiveFacePredictor
from kagura.nodes.face.modelio import save_model
from kagura.nodes.face.singing import StreamingSingingPredictor, predict_singing
from kagura.nodes.usd.stage import validate_stage
from kagura.runner.cache import Cache
from kagura.runner.live import run_live
from kagura.runner.spec import load_graph

GRAPHS = Path(__file__).resolve().parents[2] / "graphs"
SECONDS = 8.0
#: the streaming/offline equivalence of tests/face/test_singing.py::test_stream_equals_offline
ATOL = 2e-4


@pytest.fixture(scope="module")
def files(tmp_path_factory, small_model, aiko_takes):
    """voice WAV, MIDI score and model file as singing_train.yaml writes them."""
    d = tmp_path_factory.mktemp("live")
    tk = aiko_takes["song_b"]
    sf.write(d / "voice.wav", tk.audio[:int(SECONDS * tk.sr)], tk.sr, subtype="PCM_16")
    write_midi(tk.song, d / "score.mid")
    save_model(small_model, d / "model.npz")
    return d


def _offline(files, model):
    y, _ = load_audio(files / "voice.wav", 24000)   # what audio.load / audio.live_file decode
    song = read_midi(files / "score.mid")
    return y, song, predict_singing(model, y, 24000, song, threads=1)


def _graph(files, out, **extra):
    params = {"voice": str(files / "voice.wav"), "score": str(files / "score.mid"),
              "model": str(files / "model.npz"), **extra}
    return load_graph(GRAPHS / "singing_live.yaml", params, out_dir=out)


def test_fast_live_run_equals_offline_prediction_and_the_stage_validates(files, small_model, tmp_path, cache_dir):
    out = tmp_path / "out"
    r = run_live(_graph(files, out), Cache(cache_dir), realtime=False)
    assert r.ok, r.error
    # frame 0 (t = 0) has no samples yet, frames 1..480 carry 8 s, frame 481 stops the loop
    assert r.frames == 482 and "played to its end" in r.stop_reason
    assert r.after["check"].status == "ran"
    stage = out / "singing" / "live_aiko_song_b.usda"
    assert r["stage"].path == str(stage) and validate_stage(stage) == []
    rows = dict(r["recording"].rows)
    assert rows["frames"] == 240 and rows["head rotation"] == "yes"
    lo, med, hi = (float(x) for x in rows["audio-to-face latency (s): min, median, max"].split(", "))
    assert 0 < lo < 0.154 < med <= hi < 0.154 + 1 / 60 + 1e-3   # the flushed tail comes out sooner

    y, song, (ch, off) = _offline(files, small_model)
    fps, names, back, _ = read_usd_weights(stage)
    assert fps == 30.0 and back.shape[0] == off.shape[0] == 240
    for c in names:  # every blendshape the rig animates, and the head angles
        np.testing.assert_allclose(back[:, names.index(c)], off[:, ch.index(c)], atol=ATOL, err_msg=c)
    assert {"headYaw", "headPitch", "headRoll"} <= set(names) and len(names) == 55

    # the last frame the predictor output is the offline last frame; the head quaternion matches the angles
    last = r.final["face"]["frame"]
    assert last["index"] == 239 and last["t"] == pytest.approx(239 / 30)
    np.testing.assert_allclose([last["weights"][c] for c in ch[:52]], off[-1, :52], atol=ATOL)
    yaw, pitch, roll = (last["head"][k] for k in ("yaw", "pitch", "roll"))
    np.testing.assert_allclose([yaw, pitch, roll], off[-1, 52:], atol=ATOL)
    from kagura.nodes.face.headpose import yaw_pitch_roll_to_quat

    np.testing.assert_allclose(last["head_wxyz"], yaw_pitch_roll_to_quat([[yaw, pitch, roll]])[0], atol=1e-9)


def test_latency_is_the_streams_plus_at_most_one_loop_frame(files, small_model):
    """Every frame comes out once its audio is complete, no later than one loop frame after."""
    y, song, (ch, off) = _offline(files, small_model)
    p, rec = LiveFacePredictor(small_model, song), FaceRecording()
    player = BlockPlayer(y, 24000)
    k, per_tick = 0, []
    while not player.ended:
        t = k / 60
        f = p.push(player.block(t), t)
        per_tick.append(len(f["frames"]))
        rec.add(f)
        k += 1
    lat = np.asarray(rec.latencies)
    stream_lat = StreamingSingingPredictor(small_model, song).latency_s
    assert p.latency_s == pytest.approx(stream_lat) and 0.154 < stream_lat < 0.155
    body = lat[:len(lat) - per_tick[-1]]   # the last block's frames come out at the end of the stream (flush), sooner
    assert body.min() >= stream_lat - 1e-9 and body.max() <= stream_lat + 1 / 60 + 1e-9
    # at 60 ticks/s and 30 frames/s a block yields 0 or 1 frames, the last one the flushed rest
    assert set(per_tick[:-1]) <= {0, 1} and per_tick[-1] >= 4 and sum(per_tick) == len(off)
    np.testing.assert_allclose(rec.values(), off, atol=ATOL)


def test_a_looping_file_restarts_the_song(small_model, aiko_takes):
    tk = aiko_takes["song_b"]
    y = tk.audio[:3 * tk.sr]
    _, off = predict_singing(small_model, y, tk.sr, tk.song, threads=1)
    player = BlockPlayer(y, tk.sr, loop=True)
    p, rec = LiveFacePredictor(small_model, tk.song), FaceRecording()
    wraps = 0
    for k in range(int(7.0 * 60)):
        b = player.block(k / 60)
        wraps += b["wrap_at"] is not None
        rec.add(p.push(b, k / 60))
    v = rec.values()
    assert wraps == 2 and len(v) > 2 * len(off)
    # each pass of the file is the offline prediction of the file; performance time keeps counting
    np.testing.assert_allclose(v[:len(off)], off, atol=ATOL)
    np.testing.assert_allclose(v[len(off):2 * len(off)], off, atol=ATOL)


def test_blocks_cover_the_file_exactly_whatever_the_frame_times(aiko_takes):
    y = aiko_takes["song_b"].audio[:24000]
    player = BlockPlayer(y, 24000)
    got, t = [], 0.0
    rng = np.random.default_rng(1)
    while not player.ended:
        t += float(rng.choice([1 / 60, 2 / 60, 5 / 60]))   # late frames skip ahead in real time
        b = player.block(t)
        assert b["t0"] == pytest.approx(sum(len(g) for g in got) / 24000)
        got.append(b["samples"])
    assert np.array_equal(np.concatenate(got), y) and b["end"]
    assert player.block(t + 1)["samples"].size == 0 and not player.block(t + 2)["end"]


def test_a_repeated_block_adds_nothing_and_a_wrong_rate_is_refused(small_model, aiko_takes):
    tk = aiko_takes["song_b"]
    p = LiveFacePredictor(small_model, tk.song)
    player = BlockPlayer(tk.audio[:tk.sr], tk.sr)
    first = p.push(player.block(0.05), 0.05)      # 50 ms of audio: no frame is complete yet
    assert first["index"] is None and first["frames"] == [] and first["head_wxyz"] == [1.0, 0.0, 0.0, 0.0]
    assert len(first["weights"]) == 52 and set(first["weights"].values()) == {0.0}
    for k in range(4, 40):
        b = player.block(k / 60)
        p.push(b, k / 60)
        assert p.push(b, k / 60)["frames"] == []    # the same block index again
    q = LiveFacePredictor(small_model, tk.song)
    bad = {"samples": np.zeros(441, np.float32), "sr": 44100, "t0": 0.0, "index": 0, "source": "mic"}
    with pytest.raises(InputError, match="block 0 from mic is at 44100 Hz; the model expects 24000 Hz"):
        q.push(bad, 0.0)


def test_a_loop_stopped_early_records_the_audio_heard_and_no_frames_says_why(files, small_model, tmp_path, cache_dir):
    # 5 loop frames = 83 ms of voice: the predictor's flush in close() still gives its frames
    out = tmp_path / "out"
    r = run_live(_graph(files, out), Cache(cache_dir), frames=5, realtime=False)
    assert r.ok, r.error
    _, _, back, _ = read_usd_weights(out / "singing" / "live_aiko_song_b.usda")
    assert 2 <= len(back) <= 3
    # a recorder that never got a frame says so
    from kagura.nodes.face.nodes import RecordLive

    rec = RecordLive(path=str(tmp_path / "empty.usda"))
    rec.tick(0.0, [], {"frames": []}, rig=object(), song=None)
    with pytest.raises(InputError, match="no face frames were recorded"):
        rec.close()


def test_a_missing_model_file_names_it(files, tmp_path):
    from kagura.runner.errors import GraphError

    with pytest.raises(GraphError, match="file not found: .*nope.npz"):
        _graph(files, tmp_path / "out", model=str(tmp_path / "nope.npz"))


def test_no_sound_device_is_a_clear_error_not_a_crash(tmp_path, cache_dir):
    # no sound card here; without sounddevice, without PortAudio or without a device: an InputError
    with pytest.raises(InputError, match="use audio.live_file"):
        open_input_device()
    g = tmp_path / "mic.yaml"
    g.write_text("kagura: 1\nnodes:\n  mic: {type: audio.live_input}\n")
    r = run_live(load_graph(g, {}, out_dir=tmp_path / "out"), Cache(cache_dir), frames=3, realtime=False)
    assert not r.ok and "mic.yaml:3: node 'mic' (audio.live_input): could not start" in r.error
    assert "use audio.live_file" in r.error and r.frames == 0


def test_real_time_tick_cost(files, small_model, tmp_path, cache_dir):
    """Real-time mode for 3 s of the song: the per-tick cost of each live node (printed, see docs)."""
    out = tmp_path / "out"
    r = run_live(_graph(files, out), Cache(cache_dir), duration=3.0, realtime=True)
    # stopped by the duration, not by the file: the recorder writes what it has
    # 180 frames of 60 Hz: ticked, or skipped by the loop when the machine held it up
    assert r.frames + r.dropped_frames == 180 and r.after["check"].status == "ran", r.error
    # every frame of the 3 s heard is recorded: the predictor's close() flushes its look-ahead
    # and the recorder's close() gets those frames; all but that flushed tail (the stream's
    # latency, 5 frames) are the offline ones, dropped loop frames or not
    _, _, (ch, off) = _offline(files, small_model)
    _, names, back, _ = read_usd_weights(out / "singing" / "live_aiko_song_b.usda")
    assert 89 <= len(back) <= 91
    np.testing.assert_allclose(back[:-5], off[:len(back) - 5, [ch.index(c) for c in names]], atol=ATOL)
    print(f"real time: {r.dropped_frames} dropped, {r.late_frames} late of {r.frames}")
    for n in ("voice", "face", "record"):
        s = r.stats[n]
        print(f"{n}: median {s['median_ms']:.3f} ms, p99 {s['p99_ms']:.3f} ms, max {s['max_ms']:.1f} ms")
        assert s["median_ms"] < 16.7          # a frame at 60 Hz
    assert r.stats["voice"]["median_ms"] < 1 and r.stats["record"]["median_ms"] < 1


def test_a_slower_loop_gets_two_frames_per_block_and_loses_none(files, small_model, tmp_path, cache_dir):
    """At 15 ticks/s a block carries two 30-fps frames: the recorder still gets every frame once."""
    out = tmp_path / "out"
    r = run_live(_graph(files, out), Cache(cache_dir), fps=15.0, realtime=False)
    assert r.ok, r.error
    _, _, (ch, off) = _offline(files, small_model)
    fps, names, back, _ = read_usd_weights(out / "singing" / "live_aiko_song_b.usda")
    assert back.shape == (240, 55)
    np.testing.assert_allclose(back, off[:, [ch.index(c) for c in names]], atol=ATOL)


def test_a_gap_in_the_frames_is_an_error_naming_them():
    f = {"t": 0.0, "fps": 30.0, "weights": {"browInnerUp": 0.5}, "head": {"yaw": 1.0, "pitch": 0.0, "roll": 0.0}}
    rec = FaceRecording()
    assert rec.add({"frames": [{**f, "index": 0}, {**f, "index": 1}]}) == 2
    assert rec.add({"frames": [{**f, "index": 1}]}) == 0          # repeated: kept once
    with pytest.raises(InputError, match=r"face frame 4 arrived after frame 1: frames 2..3 are missing"):
        rec.add({"frames": [{**f, "index": 4}]})
    assert rec.channels == ["browInnerUp", "headYaw", "headPitch", "headRoll"]
    np.testing.assert_array_equal(rec.values(), [[0.5, 1.0, 0.0, 0.0]] * 2)
