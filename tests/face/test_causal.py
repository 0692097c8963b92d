"""The causal live model (issue 16): voice deltas without look-ahead, a model trained on them the
same way, its stream equal to its offline prediction and out as soon as a frame's window is heard."""
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.audio.features import FeatureConfig, VoiceFeatureStream, voice_features
from kagura.nodes.face.singing import StreamingSingingPredictor, predict_singing, train_singing

SR, FPS = 24000, 30.0


def _voice(seconds=4.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    f0 = 220 * 2 ** (np.cumsum(rng.normal(0, 0.002, len(t))))
    return (0.3 * np.sin(2 * np.pi * np.cumsum(f0) / SR) * (1 + np.sin(2 * np.pi * 1.3 * t))
            + 0.01 * rng.normal(size=len(t))).astype(np.float32)


@pytest.mark.parametrize("ahead", [0, 2])
def test_a_frame_depends_on_no_audio_after_its_look_ahead(ahead):
    """Changing the audio after frame i's window (plus `ahead` frames) leaves frames <= i as they were;
    the centred deltas do change (the test can fail)."""
    y = _voice()
    i = 60
    end = int(round((i + ahead) * SR / FPS)) + 512  # the last sample frame i + ahead's window reads
    z = y.copy()
    z[end:] = _voice(seed=1)[end:]
    a = voice_features(y, SR, FPS, delta_look_ahead=ahead)
    b = voice_features(z, SR, FPS, delta_look_ahead=ahead)
    np.testing.assert_array_equal(a[:i + 1], b[:i + 1])
    assert not np.allclose(a[i + ahead + 1], b[i + ahead + 1])
    c, d = voice_features(y, SR, FPS), voice_features(z, SR, FPS)
    assert not np.allclose(c[i], d[i])


def test_causal_deltas_are_the_centred_ones_later_and_the_base_features_unchanged():
    y = _voice()
    cen, cau = voice_features(y, SR, FPS), voice_features(y, SR, FPS, delta_look_ahead=0)
    np.testing.assert_array_equal(cen[:, :13], cau[:, :13])      # MFCCs
    np.testing.assert_array_equal(cen[:, 39], cau[:, 39])        # power
    # inside the signal a line (curvature) fit over frames t-8..t is the fit over (t-4)-4..(t-4)+4
    np.testing.assert_allclose(cau[8:-4, 13:39], cen[4:-8, 13:39], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(cau[8:-4, 40:], cen[4:-8, 40:], rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("ahead", [0, 1, 4])
def test_the_stream_gives_the_offline_features_and_its_latency(ahead):
    y = _voice()
    cfg = FeatureConfig(fps=FPS, delta_look_ahead=ahead)
    off = voice_features(y, SR, FPS, delta_look_ahead=ahead)
    s = VoiceFeatureStream(cfg)
    assert s.latency_frames == ahead
    assert s.latency_s == pytest.approx(ahead / FPS + 512 / SR)
    rng = np.random.default_rng(3)
    got, i = [], 0
    while i < len(y):
        n = int(rng.integers(64, 2000))
        got.append(s.push(y[i:i + n]))
        i += n
        done = sum(len(g) for g in got)
        # every frame whose window and look-ahead are heard is out
        assert done == max(0, min(len(off), int(np.floor(((i - 512) / SR) * FPS + 1e-9)) + 1 - ahead)) or i >= len(y)
    got.append(s.flush(len(off)))
    # tests/audio/test_features.py's stream tolerance (float32 spectra of different batches)
    np.testing.assert_allclose(np.concatenate(got), off, atol=1e-4)


def test_a_bad_look_ahead_is_refused():
    with pytest.raises(InputError, match=r"delta_look_ahead must be .* from 0 to delta_width // 2 = 4, got 5"):
        FeatureConfig(delta_look_ahead=5)


@pytest.fixture(scope="module")
def causal_model(aiko_takes):
    return train_singing([aiko_takes["song_a"]], epochs=2, hidden=16, layers=2, threads=1, look_ahead_s=0)


def test_a_causal_model_streams_its_offline_prediction_with_no_frame_of_delay(causal_model, aiko_takes):
    assert causal_model["config"]["features"]["delta_look_ahead"] == 0
    tk = aiko_takes["song_b"]
    y = tk.audio[:int(6 * tk.sr)]
    ch, off = predict_singing(causal_model, y, tk.sr, tk.song, threads=1)
    stream = StreamingSingingPredictor(causal_model, tk.song)
    assert stream.latency_frames == 0 and stream.latency_s == pytest.approx(512 / 24000)
    got, i = [], 0
    for n in (256, 512, 1024) * 1000:
        if i >= len(y):
            break
        first, frames = stream.push(y[i:i + n])
        i += n
        if len(frames):
            last = first + len(frames) - 1
            assert last / tk.fps + stream.latency_s <= i / tk.sr + 1e-9
        # the newest frame whose window is heard is out, not a frame later
        heard = int(np.floor((i / tk.sr - stream.latency_s) * tk.fps + 1e-9))
        assert first + len(frames) - 1 == min(heard, len(off) - 1)
        got.append(frames)
    got.append(stream.flush()[1])
    np.testing.assert_allclose(np.concatenate(got), off, atol=2e-4)


def test_look_ahead_is_the_deltas_and_future_mouth_context_together(aiko_takes):
    tk = aiko_takes["song_a"]
    cut = type(tk)(name="a", audio=tk.audio[:int(5 * tk.sr)], sr=tk.sr, fps=tk.fps, channels=tk.channels,
                   capture=tk.capture[:int(5 * tk.fps)], song=tk.song)
    kw = dict(epochs=1, hidden=4, layers=1, threads=1, want_duration=0)
    m = train_singing([cut], look_ahead_s=3 / 30, mouth_offsets=(-2, 0, 1), **kw)
    assert m["config"]["features"]["delta_look_ahead"] == 2
    assert StreamingSingingPredictor(m, tk.song).latency_frames == 3
    with pytest.raises(InputError, match=r"look_ahead_s=0: must be >= 0 and cover the mouth context's 1 future"):
        train_singing([cut], look_ahead_s=0, mouth_offsets=(-2, 0, 1), **kw)


def test_the_node_offers_the_base_and_the_look_ahead(aiko_takes, tmp_path, cache_dir):
    """face.train_singing takes base and look_ahead_s from a graph."""
    import kagura

    graph = tmp_path / "g.yaml"
    graph.write_text("""kagura: 1
name: causal
nodes:
  data:  {type: face.demo_singers, params: {seed: 0}}
  takes: {type: face.select_takes, inputs: {dataset: data.dataset}, params: {singers: [aiko], songs: [song_a]}}
  train: {type: face.train_singing, inputs: {takes: takes.takes},
          params: {epochs: 1, hidden: 4, layers: 1, threads: 1, base: ridge, look_ahead_s: 0.0}}
outputs:
  model: train.model
""")
    res = kagura.run(graph, {}, out=tmp_path / "out", cache=cache_dir)
    assert res.ok, {k: r.status for k, r in res.records.items()}
    cfg = res.outputs_of("train")["model"].config
    assert cfg["features"]["delta_look_ahead"] == 0 and cfg["base"]["kind"] == "ridge"


def test_audio_pushed_as_it_arrives_gives_each_frame_at_once_and_the_offline_prediction(causal_model, aiko_takes):
    """LiveFacePredictor.arrive (the page microphone's path): a frame leaves with the block that
    completes its window, to the subscribers at once; the loop's push outputs every frame once,
    in order; the frames are the offline prediction. An error there is raised at the next push."""
    from kagura.nodes.face.live import FaceRecording, LiveFacePredictor

    tk = aiko_takes["song_b"]
    y = tk.audio[:int(4 * tk.sr)].astype(np.float32)
    ch, off = predict_singing(causal_model, y, tk.sr, tk.song, threads=1)
    attached = []
    p, rec = LiveFacePredictor(causal_model, tk.song), FaceRecording()
    first = {"samples": y[:1000], "sr": SR, "t0": 0.0, "index": 0, "source": "mic", "attach": attached.append}
    f0 = p.push(first, 0.05)
    assert attached == [p.arrive] and f0["subscribe"] == p.subscribe
    rec.add(f0)
    heard = []
    p.subscribe(lambda f: heard.append((f["frames"], n_heard)))
    n_heard, k, tick = 1000, 1, 1
    while n_heard < len(y):
        b = y[n_heard:n_heard + 128]
        n_heard += len(b)
        p.arrive({"samples": b, "sr": SR, "t0": (n_heard - len(b)) / SR, "index": k, "arrived": n_heard / SR})
        k += 1
        if n_heard >= tick * 400 + 1000:     # the loop's frames, every 400 samples
            # the loop's block: the samples the predictor had already (the source's last index)
            seen = {"samples": y[:0], "sr": SR, "index": k - 1}
            f = p.push(seen, n_heard / SR)
            assert p.push(seen, n_heard / SR)["frames"] == []       # each frame once
            rec.add(f)
            tick += 1
    rec.add(p.finish(len(y) / SR))
    np.testing.assert_allclose(rec.values(), off, atol=2e-4)
    # each frame went to the subscriber with the very block that completed its window
    out = [(f["index"], n) for frames, n in heard for f in frames]
    assert len(out) > 100 and [i for i, _ in out] == list(range(out[0][0], out[0][0] + len(out)))
    for i, n in out:
        need = int(round(i * SR / tk.fps)) + 512        # the last sample frame i's window reads
        assert need <= n < need + 128 + 1, (i, n)
    # latency_s: when the block came minus the frame's time, the half window plus under one block
    lat = np.array([f["latency_s"] for frames, _ in heard for f in frames])
    assert lat.min() >= 512 / SR - 1e-9 and lat.max() <= (512 + 129) / SR
    # a wrong block on the source's thread is not raised there but at the loop's next push
    q = LiveFacePredictor(causal_model, tk.song)
    q.arrive({"samples": np.zeros(441, np.float32), "sr": 44100, "index": 0, "source": "mic", "arrived": 0.0})
    with pytest.raises(InputError, match="block 0 from mic is at 44100 Hz"):
        q.push(None, 0.1)
    # so is a subscriber's error
    r = LiveFacePredictor(causal_model, tk.song)
    r.subscribe(lambda f: 1 / 0)
    r.arrive({"samples": y[:2000], "sr": SR, "index": 0, "arrived": 2000 / SR})
    with pytest.raises(ZeroDivisionError):
        r.push(None, 0.1)
