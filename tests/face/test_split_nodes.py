"""face.predict_singing in its stages: face.singing_features -> face.lstm_predict -> face.nmf_decode.

The split stages give the composite's animation; the decoder takes activations from another
source; a model trained without NMF decodes by un-normalising; mistakes are caught with the
file and line (a wrong input group, at load time) or with what is wrong (mismatched tracks).
"""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kagura.nodes.audio.normalize import apply_minmax
from kagura.nodes.audio.types import Audio
from kagura.nodes.core.types import Model, Track
from kagura.nodes.face.nmf import nmf_encode
from kagura.nodes.face.nodes import lstm_predict, nmf_decode, predict_singing, singing_features
from kagura.nodes.face.singing import train_singing
from kagura.runner.errors import InputError

SECONDS = 4


def _model(m):
    return Model(kind=m["kind"], config=m["config"], arrays=m["arrays"])


def _stages(model, tk):
    audio = Audio(samples=tk.audio[:SECONDS * tk.sr], sr=tk.sr, name=tk.name)
    feats = singing_features(model, audio, tk.song)
    acts = lstm_predict(model, feats.features, threads=1)
    return audio, feats, acts, nmf_decode(model, acts, feats.mouth)


@pytest.fixture(scope="module")
def no_nmf_model(aiko_takes):
    return train_singing([aiko_takes["song_a"]], nmf_k=None, epochs=2, hidden=16, layers=2, threads=1)


@pytest.mark.parametrize("which", ["nmf", "no_nmf"])
def test_the_stages_give_the_composite(which, small_model, no_nmf_model, aiko_takes):
    model = _model(small_model if which == "nmf" else no_nmf_model)
    tk = aiko_takes["song_b"]
    audio, feats, acts, split = _stages(model, tk)
    whole = predict_singing(model, audio, tk.song, threads=1)
    assert split.channels == whole.channels and split.fps == whole.fps == 30.0 and split.meta == whole.meta
    assert split.values.shape == (SECONDS * 30, 55)
    np.testing.assert_array_equal(split.values, whole.values)
    cfg = model.config
    # voice 42, song 3 + 3 phrase inputs (the default), mouth 28
    assert feats.features.channels == cfg["input_names"] and feats.features.values.shape == (SECONDS * 30, 76)
    assert feats.mouth.channels == cfg["mouth_channels"] and split.channels[:28] == cfg["mouth_channels"]
    if which == "nmf":
        assert acts.channels == [f"nmf:{k}" for k in range(7)] and np.all(acts.values >= 0)
    else:
        assert acts.channels == [f"norm:{t}" for t in cfg["targets"]]
        # without NMF the decoder only un-normalises: weights = lo + a (hi - lo), then clipped
        lo, hi = model.arrays["out_lo"], model.arrays["out_hi"]
        brow = cfg["targets"].index("browInnerUp")
        expect = np.clip(lo[brow] + acts.values[:, brow] * (hi[brow] - lo[brow]), 0, 1)
        np.testing.assert_allclose(split.channel("browInnerUp"), expect, atol=1e-6)


def test_the_decoder_takes_activations_from_another_source(small_model, aiko_takes):
    """The training capture encoded on the model's basis (not the network) decodes back to that
    capture with the error the basis was fitted with."""
    model = _model(small_model)
    cfg, arr = model.config, model.arrays
    tk = aiko_takes["song_a"]
    truth = apply_minmax(tk.capture[:, [tk.channels.index(c) for c in cfg["targets"]]], arr["out_lo"], arr["out_hi"])
    h = nmf_encode(truth, arr["nmf_W"])
    captured = Track(fps=30.0, channels=[f"nmf:{k}" for k in range(7)], values=h, meta={"from": "capture"})
    decoded = nmf_decode(model, captured)
    assert decoded.channels == cfg["targets"] and decoded.meta == {"from": "capture"}  # no mouth given: none out
    assert decoded.values.shape == (tk.n_frames, 27)
    # normalised units, so weights and degrees count alike (as the NMF fit counts them)
    mse = float(np.mean((apply_minmax(decoded.values, arr["out_lo"], arr["out_hi"]) - truth) ** 2))
    assert mse == pytest.approx(cfg["train"]["nmf_recon_mse"], rel=0.01)
    assert 0.005 < mse < 0.02  # compressed, not copied, and not garbage


def test_mismatched_tracks_are_input_errors(small_model, no_nmf_model, aiko_takes):
    model, other = _model(small_model), _model(no_nmf_model)
    tk = aiko_takes["song_b"]
    _, feats, acts, _ = _stages(model, tk)
    with pytest.raises(InputError, match=r"activations: channel 0 is 'nmf:0' where the model has 'norm:"):
        nmf_decode(other, acts)
    short = Track(fps=30.0, channels=feats.mouth.channels, values=feats.mouth.values[:-5])
    with pytest.raises(InputError, match=r"mouth: 115 frames at 30 fps for 120 frames"):
        nmf_decode(model, acts, short)
    cut = Track(fps=30.0, channels=feats.features.channels[:42], values=feats.features.values[:, :42])
    with pytest.raises(InputError, match=r"features: channel 42 is missing .*\(42 channels, the model's 76\)"):
        lstm_predict(model, cut)


def test_a_wrong_input_group_is_caught_at_load_time(tmp_path):
    graph = tmp_path / "wrong_group.yaml"
    graph.write_text(
        "kagura: 1\n"
        "name: wrong_group\n"
        "nodes:\n"
        "  data:  {type: face.demo_singers}\n"
        "  takes: {type: face.select_takes, inputs: {dataset: data.dataset},\n"
        "          params: {singers: [aiko], songs: [song_a]}}\n"
        "  train: {type: face.train_singing, inputs: {takes: takes.takes},\n"
        "          params: {inputs: [sing, lyrics], epochs: 1}}\n")
    kagura = Path(sys.executable).with_name("kagura")
    res = subprocess.run([str(kagura), "validate", str(graph)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    err = res.stdout + res.stderr
    assert f"{graph.name}:8: node 'train', 'inputs'" in err, err
    assert "must be one of ['sing', 'song', 'mouth'], got 'lyrics'" in err, err


def test_groups_the_type_cannot_check_are_input_errors(aiko_takes):
    with pytest.raises(InputError, match=r"inputs \['song', 'mouth'\]: .*'mouth' needs 'sing'"):
        train_singing([aiko_takes["song_a"]], inputs=("song", "mouth"), epochs=1)
    with pytest.raises(InputError, match=r"nmf_k = 40: NMF needs 1 <= K <= 27"):
        train_singing([aiko_takes["song_a"]], nmf_k=40, epochs=1, hidden=4, layers=1)
