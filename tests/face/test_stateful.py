"""Stateful singing-face models: trained over whole takes, predicted in one pass, streamed one
LSTM step per frame; live equals offline, and old (windowed) models keep working."""
import numpy as np
import pytest

from kagura.runner.errors import InputError
from kagura.nodes.face.lstm import _stateful_pieces, train_lstm, training_runs
from kagura.nodes.face.modelio import load_model, save_model
from kagura.nodes.face.singing import (SingingTake, StreamingSingingPredictor, held_out_mask, lstm_activations,
                                       predict_singing, singing_inputs, train_singing)

from .test_live import test_a_looping_file_restarts_the_song as looping_file_restarts_the_song


def _cut(take, seconds):
    return SingingTake(name=f"{take.name}[:{seconds}s]", audio=take.audio[:int(seconds * take.sr)], sr=take.sr,
                       fps=take.fps, channels=take.channels, capture=take.capture[:int(seconds * take.fps)],
                       song=take.song, singer=take.singer)


@pytest.fixture(scope="module")
def stateful_model(aiko_takes):
    return train_singing([_cut(aiko_takes["song_a"], 30.0)], epochs=3, hidden=16, layers=2, threads=1,
                         mode="stateful")


def _stream(model, tk, seed=0):
    stream = StreamingSingingPredictor(model, tk.song)
    rng = np.random.default_rng(seed)
    got, i = [], 0
    while i < len(tk.audio):
        n = int(rng.integers(100, 3000))
        got.append(stream.push(tk.audio[i:i + n])[1])
        i += n
    got.append(stream.flush()[1])
    return stream, np.concatenate(got)


def test_stateful_stream_equals_offline(stateful_model, aiko_takes):
    assert stateful_model["config"]["lstm"]["mode"] == "stateful"
    tk = _cut(aiko_takes["song_b"], 8.0)
    ch, off = predict_singing(stateful_model, tk.audio, tk.sr, tk.song, threads=1)
    stream, on = _stream(stateful_model, tk)
    assert stream.channels == ch and on.shape == off.shape
    # the network stage alone: numpy cell (stream) against torch's nn.LSTM (offline) to 1e-6
    x, _ = singing_inputs(stateful_model, tk.audio, tk.sr, tk.song)
    h = lstm_activations(stateful_model, x, threads=1)
    cell = StreamingSingingPredictor(stateful_model, tk.song)._net
    from kagura.nodes.face.lstm import windows
    from kagura.nodes.face.singing import _activations, net_input
    cfg = stateful_model["config"]
    h_cell = _activations(cfg, stateful_model["arrays"], cell(net_input(cfg, windows(x, cfg["lstm"]["look_back"]))))
    np.testing.assert_allclose(h_cell, h, atol=1e-6, rtol=0)
    np.testing.assert_allclose(on, off, atol=2e-4)


def test_windowed_stream_equals_offline(aiko_takes):
    """The seed's windowed model, whatever the default mode: the stream reruns torch's windows."""
    m = train_singing([_cut(aiko_takes["song_a"], 25.0)], epochs=2, hidden=8, layers=1, threads=1,
                      mode="windowed")
    assert m["config"]["lstm"]["mode"] == "windowed"
    tk = _cut(aiko_takes["song_b"], 5.0)
    _, off = predict_singing(m, tk.audio, tk.sr, tk.song, threads=1)
    np.testing.assert_allclose(_stream(m, tk, seed=2)[1], off, atol=2e-4)


def test_stateful_with_ridge_base_streams_as_offline(aiko_takes):
    m = train_singing([_cut(aiko_takes["song_a"], 25.0)], epochs=2, hidden=8, layers=1, threads=1,
                      mode="stateful", base="ridge")
    tk = _cut(aiko_takes["song_b"], 5.0)
    _, off = predict_singing(m, tk.audio, tk.sr, tk.song, threads=1)
    np.testing.assert_allclose(_stream(m, tk, seed=1)[1], off, atol=2e-4)


def test_stateful_live_looping_file_equals_offline(stateful_model, aiko_takes):
    """A looping file restarts the stream: each pass starts from the zero state, as offline does."""
    looping_file_restarts_the_song(stateful_model, aiko_takes)


def test_stateful_training_is_deterministic_and_early_stopped(aiko_takes):
    tk = _cut(aiko_takes["song_a"], 25.0)
    a = train_singing([tk], epochs=40, patience=2, hidden=8, layers=1, threads=1, mode="stateful")
    b = train_singing([tk], epochs=40, patience=2, hidden=8, layers=1, threads=1, mode="stateful")
    for k in a["arrays"]:
        np.testing.assert_array_equal(a["arrays"][k], b["arrays"][k], err_msg=k)
    tr = a["config"]["train"]
    assert tr["epochs_run"] < 40 and tr["epochs_run"] == tr["best_epoch"] + 2
    assert np.isfinite(tr["best_val_loss"]) and tr["best_val_loss"] > 0


def test_saved_stateful_model_and_old_models_without_a_mode(stateful_model, aiko_takes, small_model, tmp_path):
    tk = _cut(aiko_takes["song_b"], 4.0)
    save_model(stateful_model, tmp_path / "s.npz")
    back = load_model(tmp_path / "s.npz")
    assert back["config"]["lstm"]["mode"] == "stateful"
    np.testing.assert_array_equal(predict_singing(back, tk.audio, tk.sr, tk.song, threads=1)[1],
                                  predict_singing(stateful_model, tk.audio, tk.sr, tk.song, threads=1)[1])
    # a model written before modes existed has no key: it is windowed
    windowed = train_singing([_cut(aiko_takes["song_a"], 25.0)], epochs=1, hidden=8, layers=1, threads=1,
                             mode="windowed")
    old = {**windowed, "config": {**windowed["config"], "lstm": dict(windowed["config"]["lstm"])}}
    old["config"]["lstm"]["mode"] = "windowed"
    want = predict_singing(old, tk.audio, tk.sr, tk.song, threads=1)[1]
    del old["config"]["lstm"]["mode"]
    save_model(old, tmp_path / "old.npz")
    np.testing.assert_array_equal(predict_singing(load_model(tmp_path / "old.npz"), tk.audio, tk.sr, tk.song,
                                                  threads=1)[1], want)
    with pytest.raises(InputError, match="mode: one of"):
        train_singing([_cut(aiko_takes["song_a"], 25.0)], epochs=1, mode="chunked")
    # a model file whose mode kagura does not know is refused when read, naming the file
    old["config"]["lstm"]["mode"] = "chunked"
    save_model(old, tmp_path / "edited.npz")
    with pytest.raises(InputError, match=r"edited.npz: the model's lstm mode is 'chunked'; kagura knows windowed, stateful"):
        load_model(tmp_path / "edited.npz")


def test_an_epoch_scores_every_training_frame_once_outside_the_burn_in():
    mask = held_out_mask(1000, 0.2, 20)
    runs = [(0, r) for r in training_runs(~mask)] + [(1, (0, 333))]
    assert runs[0] == (0, (0, 800))
    for offset in (0, 7, 99):
        pieces = _stateful_pieces(runs, 100, offset, 20)
        for take, n in ((0, 800), (1, 333)):
            p = sorted((s, e, f) for i, s, e, f in pieces if i == take)
            # the pieces tile the training frames
            assert p[0][0] == 0 and p[-1][1] == n and all(a[1] == b[0] for a, b in zip(p, p[1:]))
            assert max(e - s for s, e, _ in p) <= 100
            # only a piece starting at the take's first frame scores its first frames
            assert all(f == s if s == 0 else f == min(s + 20, e) for s, e, f in p)


def test_stateful_training_learns_what_needs_the_look_back():
    """A target that is the mean of the last 8 inputs: the current frame alone explains 1/8 of its
    variance, so a held-out error well under 7/8 of it needs the state."""
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (2000, 3)).astype(np.float32)
    y = (0.8 * np.convolve(x[:, 0], np.ones(8) / 8)[:len(x), None]).astype(np.float32)
    mask = held_out_mask(len(x), 0.2, 10)
    _, hist = train_lstm([x], [y], look_back=10, hidden=16, layers=1, epochs=30, lr=1e-2, threads=1,
                         held_out=[mask], mode="stateful")
    assert min(hist["val_loss"]) < 0.3 * float(np.var(y[mask]))
