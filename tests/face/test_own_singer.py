"""One's own singer, end to end: the three graphs of the README on a real voice (vocadito, cut
from ../shared) with Live Link Face captures made for it, song information from a notes CSV
and from the audio; the stages validate. Skips without ../shared."""
import warnings
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

import kagura
from kagura.nodes.audio.io import load_audio
from kagura.nodes.audio.pitch import track_pitch
from kagura.nodes.face.arkit import ARKIT_52, HEAD_CHANNELS
from kagura.nodes.face.capture import write_livelink_csv
from kagura.nodes.face.voicefaces import style_capture, voice_control
from kagura.nodes.usd.stage import validate_stage
from kagura.runner.cache import Cache
from kagura.runner.live import run_live
from kagura.runner.spec import load_graph

GRAPHS = Path(__file__).resolve().parents[2] / "graphs"
AUDIO = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "audio"
SR = 24000


def _voice_take(folder, stem, y, start_s, stop_s, notes=None):
    """Write a cut of a real voice, and a face capture made for it, as a user's take."""
    cut = y[int(start_s * SR):int(stop_s * SR)]
    sf.write(folder / f"{stem}.wav", cut, SR)
    tr = track_pitch(cut, SR)
    ctl = voice_control(cut, SR, tr["times"], np.where(tr["voiced"], tr["f0"], 0.0),
                        tr["times"][np.flatnonzero(np.diff(tr["voiced"].astype(int)) > 0)], fps=30.0)
    cap = style_capture(ctl, "warm", name=stem)
    write_livelink_csv(folder / f"{stem}_livelinkface.csv", list(ARKIT_52) + list(HEAD_CHANNELS), cap, 30.0)
    if notes is not None:
        keep = (notes[:, 0] >= start_s) & (notes[:, 0] + notes[:, 2] <= stop_s)
        rows = notes[keep] - [start_s, 0, 0]
        (folder / f"{stem}_notes.csv").write_text("".join(f"{a:.6f},{b:.3f},{c:.6f}\n" for a, b, c in rows))


@pytest.mark.skipif(not (AUDIO / "vocadito_1.wav").is_file(), reason="needs ../shared/data/audio")
def test_train_on_own_takes_predict_and_perform_a_new_song_from_audio(tmp_path, cache_dir):
    takes = tmp_path / "takes"
    takes.mkdir()
    y1, _ = load_audio(AUDIO / "vocadito_1.wav", sr=SR)
    y14, _ = load_audio(AUDIO / "vocadito_14.wav", sr=SR)
    notes = np.loadtxt(AUDIO / "vocadito_1_notesA1.csv", delimiter=",")
    _voice_take(takes, "verse", y1, 0.0, 20.0, notes=notes)     # song information from its notes CSV
    _voice_take(takes, "other_song", y14, 0.0, len(y14) / SR)     # ... from the audio
    new_song = tmp_path / "new_song.wav"
    sf.write(new_song, y1[20 * SR:], SR)
    out = tmp_path / "out"

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = kagura.run(GRAPHS / "singing_train_capture.yaml",
                         {"takes": [str(takes)], "singer": "me", "epochs": 5, "threads": 1}, out=out, cache=cache_dir)
    assert res.ok, {k: r.status for k, r in res.records.items()}
    tk = res.outputs_of("takes")["takes"]
    assert [t.name for t in tk] == ["other_song", "verse"]
    assert tk[1].song.source.startswith("notes:verse_notes.csv") and tk[0].song.source.startswith("audio:")
    model = res.outputs_of("train")["model"]
    assert model.config["lstm"]["look_back"] == 20 and model.config["train"]["recipe"] == "held_out"
    # 32 s of singing trains, with a warning saying how much the model wants
    assert any("the model wants at least 60 s" in str(w.message) for w in caught)
    assert model.config["train"]["warnings"]
    model_file = out / "singing" / "model_me.npz"
    assert model_file.is_file()

    res = kagura.run(GRAPHS / "singing_predict_audio.yaml", {"voice": str(new_song), "model": str(model_file)},
                     out=out, cache=cache_dir)
    assert res.ok, {k: r.status for k, r in res.records.items()}
    stage = out / "singing" / "song.usda"
    assert validate_stage(stage) == []
    anim = res.outputs_of("decode")["animation"]
    assert anim.values.shape[0] == int(np.ceil((len(y1) / SR - 20.0) * 30 - 1e-9)) and anim.fps == 30.0

    g = load_graph(GRAPHS / "singing_live_audio.yaml", {"voice": str(new_song), "model": str(model_file)},
                   out_dir=out)
    r = run_live(g, Cache(cache_dir), realtime=False)
    assert r.ok, r.error
    live_stage = out / "singing" / "live_song.usda"
    assert validate_stage(live_stage) == []
    from kagura.nodes.face.capture import read_usd_weights

    _, names, live, _ = read_usd_weights(live_stage)
    _, names_b, batch, _ = read_usd_weights(stage)
    assert names == names_b and live.shape == batch.shape
    np.testing.assert_allclose(live, batch, atol=2e-4)
