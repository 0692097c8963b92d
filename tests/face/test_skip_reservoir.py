"""The linear skip path, the stacked inputs, the reservoir readout and the phrase inputs of the
singing network (issue 14): each streams as it predicts offline, survives a model file, and the
skip path starts at its ridge fit."""
import numpy as np
import pytest

from kagura.nodes.audio.song import PHRASE_FEATURES
from kagura.nodes.face.lstm import fit_readout, reservoir_features, reservoir_state, train_lstm
from kagura.nodes.face.modelio import load_model, save_model
from kagura.nodes.face.singing import predict_singing, train_singing
from kagura.runner.errors import InputError

from .test_stateful import _cut, _stream


@pytest.mark.parametrize("opts", [
    {"skip": True, "stack_offsets": (0, -2, -4), "phrase_gap": 0.3, "epochs": 3, "hidden": 8, "layers": 1},
    {"fit": "reservoir", "stack_offsets": (0, -2, -4), "hidden": 32, "nmf_k": None},
])
def test_stream_equals_offline_and_the_file_round_trips(aiko_takes, tmp_path, opts):
    m = train_singing([_cut(aiko_takes["song_a"], 24.0)], threads=1, want_duration=0, **opts)
    L = m["config"]["lstm"]
    assert L["stack"] == [0, -2, -4] and L["skip"] and "lstm.skip.weight" in m["arrays"]
    if "phrase_gap" in opts:
        assert m["config"]["input_names"][45:48] == PHRASE_FEATURES and m["config"]["song"]["phrase_gap"] == 0.3
    tk = _cut(aiko_takes["song_b"], 6.0)
    ch, off = predict_singing(m, tk.audio, tk.sr, tk.song, threads=1)
    stream, on = _stream(m, tk)
    assert stream.channels == ch and on.shape == off.shape and off.std(axis=0).max() > 0
    np.testing.assert_allclose(on, off, atol=2e-4)
    again = load_model(save_model(m, tmp_path / "m.npz"))
    np.testing.assert_array_equal(predict_singing(again, tk.audio, tk.sr, tk.song, threads=1)[1], off)


def test_the_skip_path_starts_at_its_linear_fit():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (400, 6)).astype(np.float32)
    coef = rng.normal(0, 0.3, (7, 2))
    y = (x @ coef[:-1] + coef[-1]).astype(np.float32)
    held = np.zeros(400, bool)
    held[320:] = True
    _, hist = train_lstm([x], [y], look_back=10, hidden=4, layers=1, batch=40, epochs=3, threads=1, mode="stateful",
                         held_out=[held], skip_init=coef, patience=1)
    # epoch 0 is the exact linear fit (held-out loss ~0, float32), which no training epoch beats
    assert hist["val_loss"][0] < 1e-10 and hist["best_epoch"] == 0
    with pytest.raises(ValueError, match="stateful"):
        train_lstm([x], [y], look_back=10, hidden=4, layers=1, epochs=1, threads=1, skip_init=coef)


def test_the_reservoir_remembers_and_its_readout_fits():
    """A unit's cell is a moving average of its input over its time constant: the reservoir holds the
    past the frame alone does not, and the readout recovers a slow average of an input's events."""
    rng = np.random.default_rng(1)
    x = (rng.uniform(0, 1, (600, 3)) > 0.9).astype(np.float32)      # sparse events
    target = np.zeros((600, 1), np.float32)
    for t in range(1, 600):                                            # 10-frame exponential average
        target[t, 0] = 0.9 * target[t - 1, 0] + 0.1 * x[t, 0]
    st = reservoir_state(3, 1, hidden=64, seed=0, fps=30.0)
    h = reservoir_features(st, [x])[0]
    assert h.shape == (600, 64) and np.isfinite(h).all()
    held = np.zeros(600, bool)
    held[480:] = True
    fitted, alphas, val = fit_readout(st, [x], [target], [held], (0.01, 0.1, 1.0))
    assert len(alphas) == 1 and alphas[0] in (0.01, 0.1, 1.0)
    # a linear map of the present frame cannot know the past: its held-out error is the target's variance
    assert val < 0.5 * float(target[held].var())


def test_options_that_do_not_fit_together_are_refused(aiko_takes):
    tk = _cut(aiko_takes["song_a"], 24.0)
    for opts, msg in (({"skip": True, "mode": "windowed"}, "stateful"),
                      ({"fit": "reservoir", "mode": "windowed"}, "stateful"),
                      ({"skip": True, "base": "ridge"}, "one linear part"),
                      ({"stack_offsets": (0, -40)}, "within the look-back"),
                      ({"fit": "magic"}, "fit")):
        with pytest.raises(InputError, match=msg):
            train_singing([tk], epochs=1, hidden=4, layers=1, threads=1, want_duration=0, **opts)


def test_the_default_network_is_refitted_on_every_frame(aiko_takes):
    m = train_singing([_cut(aiko_takes["song_a"], 24.0)], epochs=6, patience=2, hidden=8, layers=1, threads=1,
                      want_duration=0)
    L, tr = m["config"]["lstm"], m["config"]["train"]
    assert L["mode"] == "stateful" and L["skip"] and L["stack"] == [0, -2, -4] and L["skip_lr"] == 0.0
    assert L["skip_alpha"] in (0.01, 0.1, 1.0, 10.0, 100.0) and m["config"]["song"]["phrase_gap"] == 0.3
    # the epochs the held-out end chose, run again on every frame; nothing held out is left to shrink on
    assert tr["refit_epochs"] == tr["best_epoch"] <= tr["epochs_run"] and "calib_gain" not in m["arrays"]
    # the seed's windowed network keeps the seed's inputs and no skip path
    w = train_singing([_cut(aiko_takes["song_a"], 24.0)], epochs=1, hidden=4, layers=1, threads=1, want_duration=0,
                      mode="windowed", phrase_gap=None)
    assert not w["config"]["lstm"]["skip"] and w["config"]["lstm"]["stack"] is None
    assert w["config"]["train"]["refit_epochs"] is None and "calib_gain" in w["arrays"]


def test_pitch_shift_augmentation(aiko_takes):
    from kagura.nodes.face.singing import shift_take

    tk = _cut(aiko_takes["song_a"], 24.0)
    up = shift_take(tk, 2.0)
    assert len(up.audio) == len(tk.audio) and up.capture is tk.capture
    np.testing.assert_array_equal(up.song.notes[:, 2], tk.song.notes[:, 2] + 2)
    np.testing.assert_array_equal(up.song.notes[:, :2], tk.song.notes[:, :2])
    m = train_singing([tk], epochs=1, hidden=4, layers=1, threads=1, want_duration=0, augment_pitch=(-1.0, 1.0))
    assert m["config"]["train"]["takes"] == [tk.name, f"{tk.name}@-1st", f"{tk.name}@+1st"]
    # the copies add frames, not singing: the short-take warning counts the 24 s sung
    assert m["config"]["train"]["seconds_of_data"] == pytest.approx(24.0) and m["config"]["train"]["frames"] == 3 * 720
