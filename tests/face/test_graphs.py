"""The singing graphs load, and the prediction graph runs end to end on files a user would bring."""
from pathlib import Path

import numpy as np
import soundfile as sf

import kagura
from kagura.nodes.audio.song import write_midi
from kagura.nodes.face.modelio import save_model
from kagura.nodes.usd.stage import validate_stage

GRAPHS = Path(__file__).resolve().parents[2] / "graphs"


def test_training_graph_is_valid():
    assert kagura.validate(GRAPHS / "singing_train.yaml") == []


def test_prediction_graph_from_wav_midi_and_model_file(tmp_path, small_model, aiko_takes, cache_dir):
    tk = aiko_takes["song_b"]
    n = 6 * tk.sr
    sf.write(tmp_path / "voice.wav", tk.audio[:n], tk.sr)
    write_midi(tk.song, tmp_path / "score.mid")
    save_model(small_model, tmp_path / "model.npz")
    out = tmp_path / "out"
    res = kagura.run(GRAPHS / "singing_predict.yaml", {"voice": str(tmp_path / "voice.wav"),
                                                       "score": str(tmp_path / "score.mid"),
                                                       "model": str(tmp_path / "model.npz")},
                     out=out, cache=cache_dir)
    assert res.ok, {k: r.status for k, r in res.records.items()}
    stage = out / "singing" / "aiko_song_b.usda"
    assert stage.is_file() and validate_stage(stage) == []
    anim = res.outputs_of("decode")["animation"]
    assert anim.values.shape == (180, 55) and anim.fps == 30.0
    assert np.all((anim.values[:, :52] >= 0) & (anim.values[:, :52] <= 1))
    # a second run is a cache hit everywhere
    again = kagura.run(GRAPHS / "singing_predict.yaml", {"voice": str(tmp_path / "voice.wav"),
                                                         "score": str(tmp_path / "score.mid"),
                                                         "model": str(tmp_path / "model.npz")},
                       out=out, cache=cache_dir)
    assert again.counts().get("ran", 0) == 0, again.counts()


def test_animation_onto_a_rig_read_from_usd(tmp_path, small_model, aiko_takes):
    """A rig given by path (usd.read_rig, e.g. a Character Transfer result) takes the animation."""
    from kagura.nodes.face.capture import read_usd_weights
    from kagura.nodes.face.nodes import demo_rig, predict_singing, write_animation
    from kagura.nodes.audio.types import Audio
    from kagura.nodes.mesh.usdrig import read_usd_rig, write_rig_stage
    from kagura.nodes.core.types import Model

    write_rig_stage(tmp_path / "rig.usda", demo_rig())
    rig = read_usd_rig(tmp_path / "rig.usda")
    # a character with only some ARKit shapes, in another spelling
    keep = [i for i, n in enumerate(rig.names) if n.startswith(("eye", "jaw"))]
    rig.names = [rig.names[i][0].upper() + rig.names[i][1:] for i in keep]
    rig.offsets = rig.offsets[keep]
    tk = aiko_takes["song_b"]
    model = Model(kind=small_model["kind"], config=small_model["config"], arrays=small_model["arrays"])
    anim = predict_singing(model, Audio(samples=tk.audio[:3 * tk.sr], sr=tk.sr), tk.song, threads=1)
    out = write_animation(anim, rig, tk.song, path=str(tmp_path / "char.usda"))
    assert validate_stage(out.stage.path) == []
    report = dict(out.report.rows)
    assert report["shapes animated"] == len(keep) and report["head rotation"] == "yes"
    assert "browInnerUp" in report["channels without a shape on the rig"]
    fps, ch, back, meta = read_usd_weights(tmp_path / "char.usda")
    np.testing.assert_allclose(back[:, ch.index("eyeBlinkLeft")], anim.channel("eyeBlinkLeft"), atol=1e-6)
