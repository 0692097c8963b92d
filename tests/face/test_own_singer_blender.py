"""The README's three commands for one's own singer (issue 14), as a user types them, on a real voice
(vocadito_1 cut from ../shared) with a Live Link Face CSV made for it: train, predict a new song from
its audio, perform it live with the causal model; both stages validate and a real Blender imports
them with the face's shape keys animated. Skips without ../shared; about a minute (2 epochs)."""
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from kagura.nodes.audio.io import load_audio
from kagura.nodes.face.capture import read_usd_weights
from kagura.nodes.usd.stage import validate_stage
from tests.face.test_own_singer import AUDIO, SR, _voice_take
from tests.support.blender import run_blender

REPO = Path(__file__).resolve().parents[2]
KAGURA = Path(sys.executable).parent / "kagura"


def _readme_commands() -> list[list[str]]:
    """The commands of the README's "Your own singer" section, as argument lists."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Your own singer", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    return [shlex.split(line) for line in block.strip().splitlines()]


@pytest.mark.skipif(not (AUDIO / "vocadito_1.wav").is_file(), reason="needs ../shared/data/audio")
def test_the_readme_commands_give_stages_blender_imports_with_animated_shape_keys(tmp_path):
    cmds = _readme_commands()
    assert [c[1:3] for c in cmds] == [["run", "graphs/singing_train_capture.yaml"],
                                      ["run", "graphs/singing_predict_audio.yaml"],
                                      ["live", "graphs/singing_live_audio.yaml"]]
    assert cmds[2][-1] == "model=out/singing/model_me_live.npz"   # the live command uses the causal model
    takes = tmp_path / "my_takes"
    takes.mkdir()
    y, _ = load_audio(AUDIO / "vocadito_1.wav", sr=SR)
    notes = np.loadtxt(AUDIO / "vocadito_1_notesA1.csv", delimiter=",")
    _voice_take(takes, "verse", y, 0.0, 20.0, notes=notes)
    sf.write(tmp_path / "new_song.wav", y[20 * SR:30 * SR], SR)
    for c in cmds:
        # the README's paths are relative to the working directory: run there; short training
        args = [str(KAGURA), *c[1:], "--cache", str(tmp_path / "cache")]
        if c[1] == "run" and "train" in c[2]:
            args += ["--set", "epochs=2", "--set", "threads=1"]
        args[2] = str(REPO / c[2])
        p = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, (c, p.stdout[-2000:], p.stderr[-3000:])
    out = tmp_path / "out" / "singing"
    assert (out / "model_me.npz").is_file() and (out / "model_me_live.npz").is_file()
    stages = [out / "song.usda", out / "live_song.usda"]
    weights = {}
    for s in stages:
        assert validate_stage(s) == []
        weights[s.name] = read_usd_weights(s)
    fps, names, live, _ = weights["live_song.usda"]
    assert fps == 30.0 and live.shape[0] == 300 and {"jawOpen", "eyeBlinkLeft", "headYaw"} <= set(names)

    frames = [0, 100, 299]
    got = run_blender('''
        import bpy
        frames = [int(f) for f in sys.argv[3].split(",")]
        res = {}
        for path in sys.argv[1:3]:
            objs = import_usd(path)
            mesh = next(o for o in objs if o.type == "MESH")
            curves = shape_key_fcurves(mesh)
            res[path] = {"keys": [kb.name for kb in mesh.data.shape_keys.key_blocks],
                         "range": list(curves["jawOpen"].range()),
                         "weights": {str(f): {n: fc.evaluate(f) for n, fc in curves.items()} for f in frames}}
        print(json.dumps(res))
    ''', *stages, ",".join(map(str, frames)))
    for s in stages:
        fps, names, values, _ = weights[s.name]
        r = got[str(s)]
        shapes = [n for n in names if n in r["keys"]]
        assert r["range"] == [0, len(values) - 1]   # a key per frame of the stage
        assert len(shapes) == 52 and set(r["weights"]["0"]) == set(shapes)
        for f in frames:
            np.testing.assert_allclose([r["weights"][str(f)][n] for n in shapes],
                                       values[f, [names.index(n) for n in shapes]], atol=1e-5)
        # animated: the mouth opens and closes with the voice over these frames
        jaw = [r["weights"][str(f)]["jawOpen"] for f in frames]
        assert max(jaw) - min(jaw) > 0.01, jaw
