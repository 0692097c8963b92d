"""The singing-face model: determinism, stream == offline, model files, bad input, and that it learns."""
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.face.arkit import HEAD_CHANNELS
from kagura.nodes.face.evaluate import face_mse, mean_pose_mse
from kagura.nodes.face.modelio import load_model, save_model
from kagura.nodes.face.singing import (SingingTake, StreamingSingingPredictor, check_take, predict_singing,
                                       train_singing)


def _cut(take, seconds, capture_seconds=None):
    n = int(seconds * take.sr)
    f = int((capture_seconds if capture_seconds is not None else seconds) * take.fps)
    return SingingTake(name=f"{take.name}[:{seconds}s]", audio=take.audio[:n], sr=take.sr, fps=take.fps,
                       channels=take.channels, capture=take.capture[:f], song=take.song, singer=take.singer)


def test_training_is_deterministic(aiko_takes):
    tk = _cut(aiko_takes["song_a"], 25.0)
    a = train_singing([tk], epochs=2, hidden=8, layers=1, threads=1)
    b = train_singing([tk], epochs=2, hidden=8, layers=1, threads=1)
    assert a["config"]["train"]["final_loss"] == b["config"]["train"]["final_loss"]
    for k in a["arrays"]:
        np.testing.assert_array_equal(a["arrays"][k], b["arrays"][k], err_msg=k)
    c = train_singing([tk], epochs=2, hidden=8, layers=1, threads=1, seed=1)
    assert not np.array_equal(a["arrays"]["lstm.head.weight"], c["arrays"]["lstm.head.weight"])


def test_model_contents(small_model):
    cfg, arr = small_model["config"], small_model["arrays"]
    assert cfg["targets"][-3:] == HEAD_CHANNELS and len(cfg["targets"]) == 27
    # the voice, the song with its phrase inputs (kagura's default), the mouth
    assert len(cfg["mouth_channels"]) == 28 and len(cfg["input_names"]) == 42 + 6 + 28
    assert arr["nmf_W"].shape == (27, 7) and arr["in_lo"].shape == (76,)
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in arr.values())


def test_stream_equals_offline(small_model, aiko_takes):
    tk = _cut(aiko_takes["song_b"], 8.0)
    ch, off = predict_singing(small_model, tk.audio, tk.sr, tk.song, threads=1)
    stream = StreamingSingingPredictor(small_model, tk.song)
    assert stream.latency_frames == 4 and 0.15 < stream.latency_s < 0.16  # 4 frames + half a 1024 window
    rng = np.random.default_rng(0)
    got, i, expect_first = [], 0, 0
    while i < len(tk.audio):
        n = int(rng.integers(100, 3000))
        first, frames = stream.push(tk.audio[i:i + n])
        i += n
        assert first == expect_first
        expect_first += len(frames)
        # a frame is out once the audio is latency_s past its time
        if len(frames):
            assert (first + len(frames) - 1) / tk.fps + stream.latency_s <= i / tk.sr + 1e-9
        got.append(frames)
    got.append(stream.flush()[1])
    on = np.concatenate(got)
    assert stream.channels == ch and on.shape == off.shape
    np.testing.assert_allclose(on, off, atol=2e-4)


def test_model_file_round_trip(small_model, aiko_takes, tmp_path):
    save_model(small_model, tmp_path / "m.npz")
    back = load_model(tmp_path / "m.npz")
    tk = _cut(aiko_takes["song_b"], 6.0)
    a = predict_singing(small_model, tk.audio, tk.sr, tk.song, threads=1)[1]
    b = predict_singing(back, tk.audio, tk.sr, tk.song, threads=1)[1]
    np.testing.assert_array_equal(a, b)
    (tmp_path / "x.npz").write_bytes(b"PK junk")
    with pytest.raises(InputError, match="x.npz: not a kagura model file"):
        load_model(tmp_path / "x.npz")


def test_a_five_second_song(small_model, aiko_takes):
    """A short take trains, with a warning saying how much data the model wants; under
    `min_duration` it is refused; predicting 5 s is fine."""
    from kagura.nodes.face.singing import ShortTrainingWarning

    tk = _cut(aiko_takes["song_b"], 5.0)
    with pytest.warns(ShortTrainingWarning, match=r"5.0 s of training data \(aiko_song_b\[:5.0s\]\); the model "
                                                  r"wants at least 60 s"):
        m = train_singing([tk], epochs=1, hidden=8, layers=1, threads=1)
    assert m["config"]["train"]["warnings"] and m["config"]["train"]["seconds_of_data"] == 5.0
    with pytest.raises(InputError, match=r"1.5 s is too short to train on \(at least 2 s are needed\)"):
        train_singing([_cut(tk, 1.5)], epochs=1)
    ch, v = predict_singing(small_model, tk.audio, tk.sr, tk.song, threads=1)
    assert v.shape == (150, 55) and np.all(np.isfinite(v))  # predicting 5 s is fine: the look-back is 20 frames


def test_look_back_is_in_seconds(aiko_takes):
    """A 60 fps capture gets the 30 fps take's look-back in time: 40 frames, not 20."""
    from kagura.nodes.face.synthetic import demo_takes

    tk60 = _cut(demo_takes(singers=["aiko"], songs=["song_a"], fps=60.0, tempo_test=False)[0], 4.0)
    m60 = train_singing([tk60], epochs=1, hidden=4, layers=1, threads=1, want_duration=0)
    m30 = train_singing([_cut(aiko_takes["song_a"], 4.0)], epochs=1, hidden=4, layers=1, threads=1, want_duration=0)
    assert m60["config"]["lstm"]["look_back"] == 40 and m30["config"]["lstm"]["look_back"] == 20
    assert m60["config"]["lstm"]["look_back_s"] == m30["config"]["lstm"]["look_back_s"] == pytest.approx(2 / 3)
    assert train_singing([tk60], epochs=1, hidden=4, layers=1, threads=1, look_back=7,
                         want_duration=0)["config"]["lstm"]["look_back"] == 7


def test_threads_auto_follows_the_machine():
    import os

    from kagura.nodes.face.lstm import resolve_threads

    n = len(os.sched_getaffinity(0))
    assert resolve_threads("auto") == max(1, min(4, n // 2)) and resolve_threads(3) == 3


def test_held_out_training_stops_early_and_never_shrinks_past_the_mean(aiko_takes):
    """The held-out recipe of the network alone: early stopping on the end of each take, then
    per-activation shrinking towards the mean fitted there; without NMF an activation is a face
    parameter, and on those frames none is worse than its mean. (The default skip network is
    refitted on every frame after the early stopping: nothing is left to shrink on.)"""
    from kagura.nodes.face.singing import held_out_mask

    tk = _cut(aiko_takes["song_a"], 24.0)
    m = train_singing([tk], nmf_k=None, epochs=60, patience=5, hidden=16, layers=1, threads=1, want_duration=0,
                      skip=False)
    tr, arr = m["config"]["train"], m["arrays"]
    assert tr["recipe"] == "held_out" and tr["epochs_run"] <= 60 and tr["best_epoch"] <= tr["epochs_run"]
    if tr["epochs_run"] < 60:
        assert tr["epochs_run"] - tr["best_epoch"] == 5
    g = arr["calib_gain"]
    assert g.shape == (len(m["config"]["targets"]),) and np.all((g >= 0) & (g <= 1)) and g.min() < 1
    mask = held_out_mask(tk.n_frames, 0.2, 20)
    ch, pred = predict_singing(m, tk.audio, tk.sr, tk.song, n_frames=tk.n_frames, threads=1)
    idx = [ch.index(c) for c in m["config"]["targets"]]
    true = tk.capture[:, [tk.channels.index(c) for c in m["config"]["targets"]]]
    err = np.mean((pred[mask][:, idx] - true[mask]) ** 2, axis=0)
    mean = tk.capture[~mask][:, [tk.channels.index(c) for c in m["config"]["targets"]]].mean(axis=0)
    mean_err = np.mean((mean - true[mask]) ** 2, axis=0)
    # weights are clipped to [0, 1] after shrinking, which only brings them closer to the truth
    assert np.all(err <= mean_err * (1 + 1e-4) + 1e-6), (err - mean_err).max()
    seed = train_singing([tk], epochs=3, recipe="seed", hidden=16, layers=1, threads=1, want_duration=0)
    assert seed["config"]["train"]["epochs_run"] == 3 and "calib_gain" not in seed["arrays"]


def test_audio_and_capture_of_different_lengths(aiko_takes):
    tk = aiko_takes["song_a"]
    far = _cut(tk, 30.0, capture_seconds=28.0)
    with pytest.raises(InputError, match=r"the audio lasts 30.00 s but the capture 840 frames at 30 fps = 28.00 s"):
        check_take(far)
    near = _cut(tk, 30.0, capture_seconds=29.8)
    assert check_take(near) == 894              # cut to the shorter one, both start at 0
    assert check_take(_cut(tk, 29.8, capture_seconds=30.0)) == 894
    nan = _cut(tk, 30.0)
    nan.capture = nan.capture.copy()
    nan.capture[100, 3] = np.nan
    with pytest.raises(InputError, match="capture frame 100 has NaN"):
        check_take(nan)


def test_the_full_model_beats_the_mean_pose_on_the_other_song(aiko_takes):
    """Accuracy, in small: 12 epochs of the seed's network on one song, tested on the other."""
    train, test = aiko_takes["song_a"], aiko_takes["song_b"]
    m = train_singing([train], epochs=12, threads=2)
    ch, pred = predict_singing(m, test.audio, test.sr, test.song)
    model = face_mse(ch, pred, test, m["config"]["targets"])
    floor = mean_pose_mse(train, test, m["config"]["targets"])
    assert model["all"] < 0.8 * floor["all"], (model["all"], floor["all"])
    # the mouth model too: well under the error of the mean mouth
    nm = len(m["config"]["mouth_channels"])
    mouth_true = test.capture[:, [test.channels.index(c) for c in ch[:nm]]]
    mouth_mean = train.capture[:, [train.channels.index(c) for c in ch[:nm]]].mean(0)
    assert np.mean((pred[:, :nm] - mouth_true) ** 2) < 0.6 * np.mean((mouth_mean - mouth_true) ** 2)


def test_training_in_parallel_threads_gives_the_serial_result(aiko_takes):
    """The runner runs independent nodes in threads of one process. torch's seed, thread count
    and deterministic flag are process-wide: two trainings that overlap would draw their
    initial weights from one interleaved random stream and restore each other's settings."""
    from concurrent.futures import ThreadPoolExecutor

    tk = _cut(aiko_takes["song_a"], 22.0)
    kw = dict(epochs=3, hidden=16, layers=2, threads=2)
    serial = [train_singing([tk], seed=s, **kw)["arrays"]["lstm.head.weight"] for s in (0, 1)]
    with ThreadPoolExecutor(2) as pool:
        futs = [pool.submit(train_singing, [tk], seed=s, **kw) for s in (0, 1)]
        par = [f.result()["arrays"]["lstm.head.weight"] for f in futs]
    for p, q in zip(par, serial):
        np.testing.assert_array_equal(p, q)
