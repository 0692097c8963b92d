"""The stateful stream's frame path (preallocated rings, the song inputs computed ahead, the
decoder as one affine map; the voice features' one-frame path) gives the offline prediction, for
every decoder a stateful model can have, fed frame by frame as a live source feeds it."""
import numpy as np
import pytest

from kagura.nodes.face.singing import StreamingSingingPredictor, predict_singing, train_singing
from kagura.runner.errors import InputError

from .test_stateful import _cut


@pytest.mark.parametrize("opts", [
    {"skip": False},                                  # held-out shrinking (calib_gain) in the decoder
    {"skip": False, "nmf_k": None, "phrase_gap": None},  # no NMF: the decoder only un-normalises
    {},                                               # kagura's default: stacked inputs, skip path, refit
])
def test_frame_by_frame_stream_equals_offline(aiko_takes, opts):
    m = train_singing([_cut(aiko_takes["song_a"], 24.0)], epochs=3, hidden=8, layers=2, threads=1,
                      want_duration=0, mode="stateful", **opts)
    assert ("calib_gain" in m["arrays"]) == (opts.get("skip") is False)
    tk = _cut(aiko_takes["song_b"], 6.0)
    ch, off = predict_singing(m, tk.audio, tk.sr, tk.song, threads=1)
    stream = StreamingSingingPredictor(m, tk.song)
    hop = int(round(tk.sr / m["config"]["fps"]))
    got, firsts = [], []
    for i in range(0, len(tk.audio), hop):
        first, frames = stream.push(tk.audio[i:i + hop])
        assert len(frames) <= 1
        if len(frames):
            firsts.append(first)
        got.append(frames)
    got.append(stream.flush()[1])
    on = np.concatenate(got)
    assert firsts == list(range(len(firsts))) and stream.channels == ch and on.shape == off.shape
    assert off.std(axis=0).max() > 0
    np.testing.assert_allclose(on, off, atol=2e-4)


def test_input_noise_is_seeded_and_stateful_only(aiko_takes):
    tk = _cut(aiko_takes["song_a"], 24.0)
    kw = dict(epochs=2, hidden=8, layers=1, threads=1, want_duration=0, refit=False)
    a = train_singing([tk], input_noise=0.1, **kw)
    b = train_singing([tk], input_noise=0.1, **kw)
    clean = train_singing([tk], **kw)
    assert a["config"]["lstm"]["input_noise"] == 0.1 and "input_noise" not in clean["config"]["lstm"]
    for k in a["arrays"]:
        np.testing.assert_array_equal(a["arrays"][k], b["arrays"][k], err_msg=k)
    assert not np.array_equal(a["arrays"]["lstm.lstm.weight_hh_l0"], clean["arrays"]["lstm.lstm.weight_hh_l0"])
    with pytest.raises(InputError, match="input_noise needs mode='stateful'"):
        train_singing([tk], input_noise=0.1, mode="windowed", **kw)
