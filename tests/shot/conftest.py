"""A short performer shot built from the demo assets, once per session (no trained model needed:
the face is a deterministic set of weight and head curves)."""
from dataclasses import dataclass

import numpy as np
import pytest


@dataclass
class Built:
    folder: object
    paths: dict
    character: object
    face: dict
    weights: np.ndarray
    head_angles: np.ndarray
    root: np.ndarray
    rotations: np.ndarray
    fps: float
    duration: float
    head_weight: float


def demo_character(dance):
    from kagura.nodes.shot.body import demo_body
    from kagura.nodes.shot.types import Character

    J = len(dance["joint_names"])
    rest_q = np.tile([1.0, 0, 0, 0], (J, 1))
    b = demo_body(dance["joint_names"], dance["parents"], dance["offsets"], rest_q)
    return Character(name="demo", joint_names=list(dance["joint_names"]), parents=np.asarray(dance["parents"]),
                     rest_translations=np.asarray(dance["offsets"], float), rest_rotations=rest_q, head="Head", **b)


def demo_face():
    from kagura.nodes.face.usdface import demo_face_rig

    r = demo_face_rig()
    return {"points": r["points"], "face_counts": r["face_counts"], "face_indices": r["face_indices"],
            "names": r["names"], "offsets": r["offsets"], "pivot": r["neck"]}


def build_shot(folder, style="wave", fps=30.0, duration=6.0, head_weight=0.8, song_sr=22050, character=None,
               clip=None):
    """A shot of `character` dancing `clip` (default: the demo body dancing the demo `style`)."""
    import soundfile as sf

    from kagura.nodes.motion.demo import demo_dance
    from kagura.nodes.shot.performer import dance_tracks, shot_frames, write_shot
    from kagura.nodes.core.types import MotionClip

    folder.mkdir(parents=True, exist_ok=True)
    if clip is None:
        dance = demo_dance(style, fps=60.0)
        clip, character = MotionClip(**dance), demo_character(dance)
    face = demo_face()
    n = shot_frames(duration, fps)
    root, rot, tr = dance_tracks(clip, character, fps=fps, n_frames=n)
    t = np.arange(n) / fps
    S = len(face["names"])
    weights = 0.5 + 0.5 * np.sin(2 * np.pi * (0.3 + 0.05 * np.arange(S))[None] * t[:, None] + np.arange(S)[None])
    head = np.c_[25 * np.sin(2 * np.pi * 0.4 * t), 12 * np.sin(2 * np.pi * 0.7 * t), 8 * np.sin(2 * np.pi * 0.2 * t)]
    song = folder / "song.wav"
    sf.write(song, 0.1 * np.sin(2 * np.pi * 440 * np.arange(int(duration * song_sr)) / song_sr), song_sr)
    music = {"bpm": 120.0, "beat_times": list(np.arange(0.5, duration, 0.5)), "downbeat_times": list(np.arange(0.5, duration, 2.0))}
    paths = write_shot(folder, character=character, face=face, face_weights=weights, head_angles=head,
                       root_translation=root, rotations=rot, translations=tr, fps=fps, song_file=song, music=music,
                       head_weight=head_weight, provenance={"graph": "test", "node": "shot"})
    return Built(folder, paths, character, face, weights, head, root, rot, fps, duration, head_weight)


def blender_vs_usdskel(shot_file, frames, height, blend, meters_per_unit=0.01):
    """Import `shot_file` with the add-on in real Blender, save it as `blend`, and compare its
    evaluated meshes at `frames` with UsdSkel's own deformation.

    Returns
    -------
    info : dict, the add-on's import report (`kagura blender-import --json`)
    got : dict, Blender's bones, the Face's shape keys
    worst : {mesh name: the largest vertex deviation over the frames, as a fraction of `height`}
    """
    import json
    import os
    import subprocess
    import sys

    from kagura.nodes.usd.skel import skinned_points
    from kagura.nodes.usd.stage import open_stage
    from tests.support.blender import BLENDER_PYTHON, run_blender

    if not BLENDER_PYTHON.exists():
        pytest.fail(f"Blender's venv is missing ({BLENDER_PYTHON}): run `make test`")
    proc = subprocess.run([sys.executable, "-m", "kagura.runner.cli", "blender-import", str(shot_file), "--blender",
                           str(BLENDER_PYTHON), "--save", str(blend), "--json"], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    got = run_blender('''
        import bpy
        bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
        frames = [int(f) for f in sys.argv[2].split(",")]
        arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        meshes = {o.name: o for o in bpy.data.objects if o.type == "MESH"}
        out = {"bones": [b.name for b in arm.data.bones],
               "keys": [k.name for k in meshes["Face"].data.shape_keys.key_blocks], "frames": {}}
        for f in frames:
            bpy.context.scene.frame_set(f)
            dg = bpy.context.evaluated_depsgraph_get()
            out["frames"][str(f)] = {}
            for name, ob in meshes.items():
                ev = ob.evaluated_get(dg)
                out["frames"][str(f)][name] = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
        print(json.dumps(out))
    ''', blend, ",".join(map(str, frames)))
    stage = open_stage(shot_file)
    worst = {}
    for f in frames:
        for name in ("Body", "Face"):
            usd = skinned_points(stage, f"/Shot/Performer/{name}", float(f))
            # Blender converts the stage's units to metres and Y up to Z up at import
            expected = np.c_[usd[:, 0], -usd[:, 2], usd[:, 1]] * meters_per_unit
            err = np.abs(np.array(got["frames"][str(f)][name]) - expected).max() / (height * meters_per_unit)
            worst[name] = max(worst.get(name, 0.0), float(err))
    return info, got, worst


@pytest.fixture(scope="session")
def shot(tmp_path_factory):
    return build_shot(tmp_path_factory.mktemp("shot") / "performer")
