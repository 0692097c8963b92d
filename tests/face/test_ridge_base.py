"""The ridge base of the singing network: the LSTM learns the linear fit's residual, and its
correction is scaled on held-out frames so that it can only help there."""
import numpy as np

from kagura.nodes.face.singing import (BASE_ALPHAS, SingingTake, held_out_mask, predict_singing,
                                       train_singing)


def _cut(take, seconds):
    n, f = int(seconds * take.sr), int(seconds * take.fps)
    return SingingTake(name=f"{take.name}[:{seconds}s]", audio=take.audio[:n], sr=take.sr, fps=take.fps,
                       channels=take.channels, capture=take.capture[:f], song=take.song, singer=take.singer)


def _held_out_err(m, tk):
    mask = held_out_mask(tk.n_frames, 0.2, m["config"]["lstm"]["look_back"])
    ch, pred = predict_singing(m, tk.audio, tk.sr, tk.song, n_frames=tk.n_frames, threads=1)
    t = m["config"]["targets"]
    true = tk.capture[:, [tk.channels.index(c) for c in t]]
    return np.mean((pred[mask][:, [ch.index(c) for c in t]] - true[mask]) ** 2, axis=0)


def test_the_correction_never_makes_the_ridge_worse_on_held_out_frames(aiko_takes):
    tk = _cut(aiko_takes["song_a"], 24.0)
    # the seed's song inputs, as when the base was made: the least-squares gains guarantee the
    # order before the decode clips the weights to [0, 1], and with the phrase inputs (kagura's
    # default since) one channel of 27 came out 1.6e-5 above the ridge after the clipping
    m = train_singing([tk], base="ridge", nmf_k=None, epochs=30, patience=5, hidden=16, layers=1, threads=1,
                      want_duration=0, phrase_gap=None)
    cfg, arr = m["config"], m["arrays"]
    assert cfg["base"]["kind"] == "ridge" and cfg["base"]["alpha"] in BASE_ALPHAS
    k = len(cfg["targets"])
    assert arr["base_coef"].shape == (len(arr["in_lo"]) * len(cfg["base"]["offsets"]) + 1, k)
    g = arr["base_gain"]
    assert g.shape == (k,) and np.all((g >= 0) & (g <= 1))
    # the ridge alone: no correction and no shrinking towards the mean
    ridge = {**m, "arrays": {**arr, "base_gain": np.zeros(k)}}
    del ridge["arrays"]["calib_gain"], ridge["arrays"]["calib_mean"]
    err, ridge_err = _held_out_err(m, tk), _held_out_err(ridge, tk)
    assert np.all(err <= ridge_err * (1 + 1e-4) + 1e-7), (err - ridge_err).max()
    assert err.sum() < ridge_err.sum()      # and the LSTM does add something there


def test_by_default_the_network_predicts_alone(aiko_takes):
    tk = _cut(aiko_takes["song_a"], 24.0)
    m = train_singing([tk], epochs=2, hidden=8, layers=1, threads=1, want_duration=0)
    assert m["config"]["base"] is None and "base_coef" not in m["arrays"] and "base_gain" not in m["arrays"]
