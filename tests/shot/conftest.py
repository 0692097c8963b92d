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


def build_shot(folder, style="wave", fps=30.0, duration=6.0, head_weight=0.8, song_sr=22050):
    import soundfile as sf

    from kagura.nodes.motion.demo import demo_dance
    from kagura.nodes.shot.performer import dance_tracks, shot_frames, write_shot
    from kagura.nodes.core.types import MotionClip

    folder.mkdir(parents=True, exist_ok=True)
    dance = demo_dance(style, fps=60.0)
    character = demo_character(dance)
    face = demo_face()
    n = shot_frames(duration, fps)
    root, rot, _ = dance_tracks(MotionClip(**dance), character, fps=fps, n_frames=n)
    t = np.arange(n) / fps
    S = len(face["names"])
    weights = 0.5 + 0.5 * np.sin(2 * np.pi * (0.3 + 0.05 * np.arange(S))[None] * t[:, None] + np.arange(S)[None])
    head = np.c_[25 * np.sin(2 * np.pi * 0.4 * t), 12 * np.sin(2 * np.pi * 0.7 * t), 8 * np.sin(2 * np.pi * 0.2 * t)]
    song = folder / "song.wav"
    sf.write(song, 0.1 * np.sin(2 * np.pi * 440 * np.arange(int(duration * song_sr)) / song_sr), song_sr)
    music = {"bpm": 120.0, "beat_times": list(np.arange(0.5, duration, 0.5)), "downbeat_times": list(np.arange(0.5, duration, 2.0))}
    paths = write_shot(folder, character=character, face=face, face_weights=weights, head_angles=head,
                       root_translation=root, rotations=rot, fps=fps, song_file=song, music=music,
                       head_weight=head_weight, provenance={"graph": "test", "node": "shot"})
    return Built(folder, paths, character, face, weights, head, root, rot, fps, duration, head_weight)


@pytest.fixture(scope="session")
def shot(tmp_path_factory):
    return build_shot(tmp_path_factory.mktemp("shot") / "performer")
