"""Shot node declarations: a skinned performer, and the performer's USD shot."""
from __future__ import annotations

from typing import Annotated, Literal, NamedTuple

import numpy as np

from kagura.runner import InputFile, OutputFile, Param, atomic_path, node
from kagura.runner.errors import InputError
from kagura.runner.types import File, Stage, Table
from kagura.nodes.core.types import MotionClip, Rig, Track

from ..audio.types import Audio, SongInfo
from .types import Character


def _provenance() -> dict:
    from kagura.runner.progress import provenance

    return provenance()


@node("shot.demo_body", version=1, output="character")
def demo_body(dance: MotionClip, *,
              head: Annotated[str, Param("the joint the face rides on")] = "Head",
              name: Annotated[str, Param("character name")] = "demo_performer",
              meters_per_unit: Annotated[float, Param("the skeleton's unit in metres", gt=0)] = 0.01,
              ) -> Character:
    """A generated skinned body on a dance's skeleton: tubes along its joint chains, smooth skin weights.

    The rest pose is the skeleton's (offsets, identity rotations); the head's chain stops at
    `head`, where the face goes (see kagura.nodes.shot.body).
    """
    from .body import demo_body as _body

    J = len(dance.joint_names)
    if head not in dance.joint_names:
        raise InputError(f"dance {dance.name!r} has no joint {head!r} for the face (joints: {list(dance.joint_names)})")
    rest = np.asarray(dance.offsets, dtype=np.float64).copy()
    rest_q = np.tile([1.0, 0.0, 0.0, 0.0], (J, 1))
    b = _body(list(dance.joint_names), dance.parents, rest, rest_q, head=head)
    return Character(name=name, joint_names=list(dance.joint_names), parents=np.asarray(dance.parents),
                     rest_translations=rest, rest_rotations=rest_q, head=head, meters_per_unit=meters_per_unit,
                     meta={"generator": "kagura demo body"}, **b)


class GltfCharacter(NamedTuple):
    character: Character
    clip: MotionClip


@node("shot.read_gltf", version=1)
def read_gltf(*, path: Annotated[str, InputFile("a skinned glTF 2.0 character (.glb or .gltf)")],
              head: Annotated[str, Param("the joint the face rides on; empty: the first named like 'head', "
                                         "else the last named like 'neck'")] = "",
              animation: Annotated[str, Param("the animation to read, by name or index; empty: none "
                                              "(a one-frame clip of the bind pose)")] = "0",
              fps: Annotated[float, Param("the clip's frame rate; 0: its keys' spacing", ge=0)] = 0.0,
              ) -> GltfCharacter:
    """A skinned glTF character: its body (mesh, 4 skin weights a vertex), skeleton at the bind
    pose (from the inverse bind matrices), turned Y up and in centimetres, and one of its
    animations as a MotionClip on that skeleton (see kagura.nodes.shot.gltf)."""
    from .gltf import read_gltf as _read

    anim = None if animation == "" else (int(animation) if animation.isdigit() else animation)
    character, clip = _read(path, animation=anim, head=head or None, fps=fps or None)
    return GltfCharacter(character=character, clip=clip)


@node("shot.retarget", version=1, output="dance")
def retarget(dance: MotionClip, character: Character, *,
             source_profile: Annotated[str, Param("the dance's skeleton profile (nodes/motion/profiles); "
                                                  "empty: detected from its joint names")] = "",
             target_profile: Annotated[str, Param("the character's skeleton profile; empty: detected")] = "",
             ) -> MotionClip:
    """A dance on the character's own skeleton, by bone directions through skeleton profiles
    (the character's rest joints may be rotated, as a glTF skin's bind pose is; its feet stand
    flat where the dance's do; see kagura.nodes.shot.performer.retarget_onto)."""
    from .performer import retarget_onto

    return retarget_onto(dance, character, source_profile=source_profile or None,
                         target_profile=target_profile or None)


class Shot(NamedTuple):
    stage: Stage
    rig: Stage
    face: Stage
    body: Stage
    song: File
    report: Table


@node("shot.write", version=1)
def write(character: Character, face_rig: Rig, face: Track, dance: MotionClip, audio: Audio,
          song: SongInfo | None = None, *,
          folder: Annotated[str, OutputFile("folder of the shot's layers (rig, face_anim, body_anim, shot, song.wav)")] = "performer",
          fps: Annotated[float, Param("the shot's one frame rate", gt=0)] = 30.0,
          head_weight: Annotated[float, Param("how much of the singing head rotation is added to the dance's", ge=0)] = 1.0,
          pivot: Annotated[list[float] | None, Param("the face rig's neck, set on the head joint; empty: its meta "
                                                      "'neck', else the bottom of its bounding box")] = None,
          format: Annotated[Literal["usda", "usdc"], Param("layer format")] = "usda",
          ) -> Shot:
    """One performer as a USD shot composed of layers: the character singing `face` and dancing `dance` to `audio`.

    rig (skeleton, skinned body, the face on the head joint with its blendshapes), face_anim
    (blendshape weights), body_anim (joint motion, the singing head added to the dance's with
    `head_weight`) and shot (references them by relative paths; the song as a UsdMedia
    SpatialAudio prim). One fps and one song: the face and the dance are resampled to `fps`,
    and the shot lasts the song (a shorter track holds its last frame). bpm, beats and
    downbeats come from `song` (else the dance's music) as KaguraMusicAPI, source = the song file.
    """
    import soundfile as sf

    from kagura.nodes.motion.library import clip_music, song_music

    from .performer import dance_tracks, face_tracks, shot_frames, write_shot

    from pathlib import Path

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    n = shot_frames(audio.duration, fps)
    weights, head, unmatched = face_tracks(face.channels, face.values, face.fps, face_rig.names, fps=fps, n_frames=n)
    root, rot, tr = dance_tracks(dance, character, fps=fps, n_frames=n)
    pts = np.asarray(face_rig.neutral.points)
    if pivot is not None and len(pivot) != 3:
        raise InputError(f"{folder}: pivot needs 3 numbers (the face's neck x, y, z), got {list(pivot)}")
    if pivot is None:
        pivot = face_rig.meta.get("neck") or [float(pts[:, 0].mean()), float(pts[:, 1].min()), float(pts[:, 2].mean())]
    if face_rig.neutral.face_counts is not None:
        counts, idx = face_rig.neutral.face_counts, face_rig.neutral.face_indices
    else:
        counts, idx = np.full(len(face_rig.neutral.triangles), 3), np.asarray(face_rig.neutral.triangles).ravel()
    song_file = out / "song.wav"
    with atomic_path(song_file) as tmp:
        sf.write(str(tmp), np.asarray(audio.samples, dtype=np.float32), int(audio.sr), format="WAV")
    music = song_music(song) if song is not None else clip_music(dance)
    paths = write_shot(out, character=character,
                       face={"points": pts, "face_counts": counts, "face_indices": idx, "names": list(face_rig.names),
                             "offsets": face_rig.offsets, "pivot": pivot},
                       face_weights=weights, head_angles=head, root_translation=root, rotations=rot, translations=tr,
                       fps=fps, song_file=song_file, music=music, head_weight=head_weight, ext=f".{format}",
                       provenance=_provenance())
    rows = [["frames", n], ["fps", fps], ["seconds", round(audio.duration, 3)], ["joints", character.n_joints],
            ["body vertices", len(character.points)], ["blendshapes", len(face_rig.names)],
            ["head rotation added", f"x{head_weight:g}" if head is not None else "no head channels"],
            ["channels without a shape on the rig", ", ".join(unmatched) or "none"]]
    return Shot(stage=Stage(str(paths["shot"])), rig=Stage(str(paths["rig"])), face=Stage(str(paths["face"])),
                body=Stage(str(paths["body"])), song=File(str(song_file)),
                report=Table(title=f"performer shot {paths['shot']}", columns=["what", "value"], rows=rows))
