"""One performer as a USD shot: a skinned body that dances, a face that sings on its head, one song.

The shot is a folder of layers composed the USD way, so an artist swaps or overrides one
without touching the others::

    shot.usda         /Shot (default prim; fps, frame range)
                          Performer   references face_anim.usda, body_anim.usda, rig.usda
                                      (strongest first; each layer's /Performer)
                          Song        UsdMedia SpatialAudio: ./song.wav from the first frame
    rig.usda          /Performer SkelRoot: Skeleton, Body (smooth skin weights), Face (bound
                      rigidly to the head joint, with its BlendShapes); no animation
    face_anim.usda    /Performer/Animation: blendShapes, blendShapeWeights
    body_anim.usda    /Performer/Animation: joints, translations, rotations, scales; points
                      the rig's Skeleton at the animation (skel:animationSource)

USD merges the two animation layers' opinions onto one SkelAnimation, which is how UsdSkel
wants joint motion and blendshape weights (one animation per skeleton). All layers share one
timeCodesPerSecond and frame 0 is time code 0; bpm, beats and downbeats are KaguraMusicAPI on
the animation, its ``source`` the song's file name relative to the shot.

The face rides on the body's head joint; the singing model's head rotation is *added* to the
dance's head motion with a weight (:func:`add_head_motion`), so the head both dances and sings.
Joint rotations are one array per time sample, so the sum lives in body_anim.usda: a new
dance is a new body layer written with the same face's head motion (:func:`write_body_layer`)
and a new shot that references it in place of the old one (:func:`compose_shot`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kagura.nodes.core import quat
from kagura.nodes.face.headpose import yaw_pitch_roll_to_quat
from kagura.nodes.usd.skel import (SkelAnimation, Skeleton, SkinnedMesh, local_matrices, world_matrices,
                                   write_animation_layer, write_skel_stage)
from kagura.nodes.usd.stage import define_song, new_stage, reference_layers, save_stage, stamp_provenance
from kagura.runner.errors import InputError

__all__ = ["ROOT", "shot_frames", "resample_values", "add_head_motion", "rest_world", "place_face", "head_index",
           "write_rig_layer", "write_face_layer", "write_body_layer", "compose_shot", "write_shot",
           "fit_frames", "face_tracks", "dance_tracks", "rest_clip", "stance_foot_pitch", "retarget_onto"]

#: the performer's prim name in every layer (the shot references each layer's default prim)
ROOT = "Performer"


def shot_frames(duration_s: float, fps: float) -> int:
    """Frames of a shot covering a song of `duration_s` seconds: time codes 0 .. floor(d * fps)."""
    return int(np.floor(duration_s * fps + 1e-6)) + 1


def resample_values(values: np.ndarray, fps_from: float, fps_to: float, n_frames: int) -> np.ndarray:
    """Linear resampling of a sampled track [shape=(T, C)] to `n_frames` frames at `fps_to`;
    the first and last samples hold outside the track."""
    values = np.asarray(values, dtype=np.float64)
    src = np.arange(len(values)) / fps_from
    dst = np.arange(n_frames) / fps_to
    return np.stack([np.interp(dst, src, values[:, c]) for c in range(values.shape[1])], 1) if values.size \
        else np.zeros((n_frames, values.shape[1] if values.ndim == 2 else 0))


def rest_world(rest_translations, rest_rotations, parents) -> np.ndarray:
    """Skeleton-space rest transforms [shape=(J, 4, 4)] (USD row-vector matrices)."""
    return world_matrices(local_matrices(rest_translations, rest_rotations), np.asarray(parents))


def add_head_motion(rotations: np.ndarray, head: int, angles_deg: np.ndarray, weight: float,
                    head_rest_rotation: np.ndarray | None = None) -> np.ndarray:
    """The dance's joint rotations with the singing head rotation added at the head joint.

    The singing model's yaw/pitch/roll (seed section 4.3's head channels) are about the
    character's axes at rest (Y up, facing +Z). Scaled by `weight` and turned into the head
    joint's rest frame, they apply after the dance's own head rotation:
    ``q_head = q_dance (r0^-1 s r0)``, with ``s`` the singing rotation and ``r0`` the head's
    skeleton-space rest rotation (identity for kagura's demo skeleton).

    Parameters
    ----------
    rotations : np.ndarray [shape=(T, J, 4)], parent-local (w, x, y, z)
    head : int
        Head joint index.
    angles_deg : np.ndarray [shape=(T, 3)]
        headYaw, headPitch, headRoll in degrees.
    weight : float
        0 keeps the dance's head, 1 adds the whole singing rotation.
    head_rest_rotation : np.ndarray [shape=(4,)] or None

    Returns
    -------
    np.ndarray [shape=(T, J, 4)]
    """
    rotations = np.array(rotations, dtype=np.float64)
    s = yaw_pitch_roll_to_quat(weight * np.asarray(angles_deg, dtype=np.float64))
    if head_rest_rotation is not None:
        r0 = np.broadcast_to(np.asarray(head_rest_rotation, dtype=np.float64), s.shape)
        s = quat.mul(quat.inv(r0), quat.mul(s, r0))
    rotations[:, head] = quat.normalize(quat.mul(rotations[:, head], s))
    return rotations


def place_face(points: np.ndarray, pivot, head_position) -> np.ndarray:
    """Face points [shape=(V, 3)] moved so the rig's pivot (its neck) sits on the head joint."""
    return np.asarray(points, dtype=np.float64) - np.asarray(pivot, dtype=np.float64) + np.asarray(head_position)


def _skeleton(character) -> Skeleton:
    return Skeleton(names=list(character.joint_names), parents=np.asarray(character.parents),
                    rest_translations=np.asarray(character.rest_translations),
                    rest_rotations=np.asarray(character.rest_rotations))


def head_index(character) -> int:
    """Index of the character's head joint (an InputError naming the joints when it has none)."""
    if character.head not in character.joint_names:
        raise InputError(f"character {character.name!r}: no head joint {character.head!r} among its joints "
                         f"{list(character.joint_names)}")
    return list(character.joint_names).index(character.head)


def write_rig_layer(path, character, face: dict, *, fps: float, provenance: dict | None = None) -> Path:
    """rig.usda: the skeleton, the skinned body and the face on the head joint with its blendshapes.

    Parameters
    ----------
    character : Character
    face : dict
        ``points`` [shape=(V, 3)] (the rig's own space), ``face_counts``, ``face_indices``,
        ``names`` [length S], ``offsets`` [shape=(S, V, 3)], ``pivot`` [shape=(3,)] (its neck).
    """
    h = head_index(character)
    head_pos = rest_world(character.rest_translations, character.rest_rotations, character.parents)[h, 3, :3]
    body = SkinnedMesh(name="Body", points=np.asarray(character.points), face_counts=np.asarray(character.face_counts),
                       face_indices=np.asarray(character.face_indices), joint_indices=np.asarray(character.joint_indices),
                       joint_weights=np.asarray(character.joint_weights), display_color=(0.55, 0.62, 0.85))
    face_mesh = SkinnedMesh(name="Face", points=place_face(face["points"], face["pivot"], head_pos),
                            face_counts=np.asarray(face["face_counts"]), face_indices=np.asarray(face["face_indices"]),
                            rigid_joint=h, blendshape_names=list(face["names"]),
                            blendshape_offsets=np.asarray(face["offsets"]), sparse_blendshapes=True,
                            display_color=(0.93, 0.78, 0.66))
    return write_skel_stage(path, skeleton=_skeleton(character), meshes=[body, face_mesh], fps=fps,
                            meters_per_unit=character.meters_per_unit, root=ROOT, provenance=provenance)


def write_face_layer(path, names, weights: np.ndarray, *, fps: float, meters_per_unit: float = 0.01,
                     music: dict | None = None, provenance: dict | None = None) -> Path:
    """face_anim.usda: blendshape weights [shape=(T, S)] of the shapes `names`, one sample per frame."""
    weights = np.asarray(weights, dtype=np.float64)
    anim = SkelAnimation(n_frames=len(weights), blendshape_names=list(names), blendshape_weights=weights)
    return write_animation_layer(path, animation=anim, joints=False, fps=fps, meters_per_unit=meters_per_unit,
                                 root=ROOT, music=music, provenance=provenance)


def write_body_layer(path, character, *, root_translation: np.ndarray, rotations: np.ndarray,
                     translations: np.ndarray | None = None, head_angles: np.ndarray | None = None,
                     head_weight: float = 1.0, fps: float, music: dict | None = None,
                     provenance: dict | None = None) -> Path:
    """body_anim.usda: the dance on the character's skeleton, the singing head added to it.

    Parameters
    ----------
    character : Character
    root_translation : np.ndarray [shape=(T, 3)]
    rotations : np.ndarray [shape=(T, J, 4)], parent-local (w, x, y, z), the character's joints
    translations : np.ndarray [shape=(T, J, 3)] or None
        Per-frame local offsets of translating joints; None: the rest offsets.
    head_angles : np.ndarray [shape=(T, 3)] or None
        The singing head's yaw/pitch/roll in degrees (:func:`add_head_motion`).
    head_weight : float
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    T, J = rotations.shape[:2]
    if J != character.n_joints:
        raise InputError(f"the dance drives {J} joints but character {character.name!r} has {character.n_joints}: "
                         f"retarget the dance onto the character's skeleton first")
    if head_angles is not None:
        h = head_index(character)
        rest_q = quat.from_matrix(np.swapaxes(rest_world(character.rest_translations, character.rest_rotations,
                                                         character.parents)[h, :3, :3], 0, 1))
        rotations = add_head_motion(rotations, h, head_angles, head_weight, rest_q)
    tr = (np.broadcast_to(np.asarray(character.rest_translations, dtype=np.float64), (T, J, 3)).copy()
          if translations is None else np.array(translations, dtype=np.float64))
    tr[:, 0] = root_translation
    # sign-continuous quaternions: a DCC interpolating keys linearly would otherwise spin
    anim = SkelAnimation(n_frames=T, translations=tr, rotations=quat.make_continuous(rotations, axis=0))
    return write_animation_layer(path, animation=anim, skeleton=_skeleton(character), blendshapes=False, bind=True,
                                 fps=fps, meters_per_unit=character.meters_per_unit, root=ROOT, music=music,
                                 provenance=provenance)


def compose_shot(path, layers, *, song_file, fps: float, n_frames: int, song_start_s: float = 0.0,
                 meters_per_unit: float = 0.01, provenance: dict | None = None) -> Path:
    """shot.usda: /Shot/Performer referencing `layers` (strongest first) and /Shot/Song.

    Parameters
    ----------
    layers : list of path
        Layer files, e.g. [face_anim, body_anim, rig]; referenced by relative paths.
    song_file : path
        The song (a file the DCC can play), referenced relative to the shot.
    n_frames : int
        Time codes 0 .. n_frames - 1.
    song_start_s : float
        When the song starts, in seconds of the shot.
    """
    path = Path(path)
    for layer in layers:
        if not Path(layer).is_file():
            raise InputError(f"{path}: layer {layer} does not exist")
    if not Path(song_file).is_file():
        raise InputError(f"{path}: song {song_file} does not exist")
    stage, root = new_stage(fps=fps, start=0.0, end=float(max(n_frames - 1, 0)), meters_per_unit=meters_per_unit,
                            root="Shot", root_type="Xform")
    performer = stage.DefinePrim(root.GetPath().AppendChild(ROOT)).GetPath()
    define_song(stage, root.GetPath().AppendChild("Song"), song_file, anchor=path, start_time=song_start_s * fps,
                end_time=float(max(n_frames - 1, 0)))
    if provenance is not None:
        stamp_provenance(root, provenance)
    from pxr import Sdf

    # the references go on a copy of the layer that no stage composes (see reference_layers)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.TransferContent(stage.GetRootLayer())
    reference_layers(layer, performer, layers, anchor=path)
    return save_stage(layer, path)


def write_shot(folder, *, character, face: dict, face_weights: np.ndarray, head_angles: np.ndarray | None,
               root_translation: np.ndarray, rotations: np.ndarray, translations: np.ndarray | None = None,
               fps: float, song_file, music: dict | None = None, head_weight: float = 1.0, ext: str = ".usda",
               provenance: dict | None = None) -> dict:
    """Write the four layers of a performer shot into `folder` (see the module docstring).

    Parameters
    ----------
    folder : path
        Receives rig, face_anim, body_anim (with `ext`, ".usda" or ".usdc") and shot.usda.
    character : Character
    face : dict
        The face rig (:func:`write_rig_layer`).
    face_weights : np.ndarray [shape=(T, S)], the face's blendshape weights at `fps`
    head_angles : np.ndarray [shape=(T, 3)] or None, the singing head at `fps`
    root_translation, rotations, translations : the dance at `fps` (:func:`write_body_layer`)
    song_file : path
        The song, inside `folder` or anywhere (referenced by a relative path).
    music : dict or None
        bpm, beat_times, downbeat_times (KaguraMusicAPI); its source becomes the song's path.

    Returns
    -------
    dict
        ``shot``, ``rig``, ``face``, ``body`` (Path) and ``frames``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    T = len(rotations)
    if len(face_weights) != T or len(root_translation) != T or (head_angles is not None and len(head_angles) != T):
        raise InputError(f"{folder}: the shot's tracks differ in length (dance {T}, face {len(face_weights)}, "
                         f"root {len(root_translation)} frames)")
    paths = {k: folder / f"{k}{ext}" for k in ("rig", "face_anim", "body_anim")}
    # the assembly stays text whatever the layers' format: a few lines a person reads and edits
    paths["shot"] = folder / "shot.usda"
    if music is not None:
        from kagura.nodes.usd.stage import relative_asset

        music = {**music, "source": relative_asset(song_file, paths["shot"])}
    write_rig_layer(paths["rig"], character, face, fps=fps, provenance=provenance)
    write_face_layer(paths["face_anim"], face["names"], face_weights, fps=fps,
                     meters_per_unit=character.meters_per_unit, music=music, provenance=provenance)
    write_body_layer(paths["body_anim"], character, root_translation=root_translation, rotations=rotations,
                     translations=translations, head_angles=head_angles, head_weight=head_weight, fps=fps,
                     music=music, provenance=provenance)
    compose_shot(paths["shot"], [paths["face_anim"], paths["body_anim"], paths["rig"]], song_file=song_file,
                 fps=fps, n_frames=T, meters_per_unit=character.meters_per_unit, provenance=provenance)
    return {"shot": paths["shot"], "rig": paths["rig"], "face": paths["face_anim"], "body": paths["body_anim"],
            "frames": T}


def fit_frames(values: np.ndarray, n_frames: int) -> np.ndarray:
    """The first `n_frames` frames of a track [shape=(T, ...)], its last frame held when shorter."""
    values = np.asarray(values)
    if len(values) >= n_frames:
        return values[:n_frames]
    return np.concatenate([values, np.repeat(values[-1:], n_frames - len(values), axis=0)])


def face_tracks(channels, values: np.ndarray, fps_from: float, shape_names, *, fps: float, n_frames: int):
    """A face animation (blendshape and head channels) as the shot's tracks at `fps`.

    Channels are matched to the rig's shapes by ARKit name (:func:`kagura.nodes.face.usdface.
    match_channels`); a shape without a channel stays at 0.

    Returns
    -------
    weights : np.ndarray [shape=(n_frames, S)], in [0, 1]
    head_angles : np.ndarray [shape=(n_frames, 3)] or None (no head channels)
    unmatched : list of str, channels the rig has no shape for
    """
    from kagura.nodes.face.arkit import HEAD_CHANNELS
    from kagura.nodes.face.usdface import match_channels

    channels = list(channels)
    values = resample_values(values, fps_from, fps, n_frames)
    ci, si, unmatched = match_channels(channels, shape_names)
    weights = np.zeros((n_frames, len(shape_names)))
    weights[:, si] = np.clip(values[:, ci], 0.0, 1.0)
    head = None
    if all(h in channels for h in HEAD_CHANNELS):
        head = values[:, [channels.index(h) for h in HEAD_CHANNELS]]
    return weights, head, unmatched


def dance_tracks(clip, character, *, fps: float, n_frames: int):
    """A dance clip on the character's skeleton as the shot's tracks at `fps`.

    Returns
    -------
    root_translation [shape=(n_frames, 3)], rotations [shape=(n_frames, J, 4)],
    translations [shape=(n_frames, J, 3)] or None
    """
    from kagura.nodes.motion.skeleton import check_clip, local_translations, resample

    check_clip(clip)
    if list(clip.joint_names) != list(character.joint_names):
        missing = sorted(set(character.joint_names) - set(clip.joint_names))
        raise InputError(f"dance {clip.name!r} is on another skeleton than character {character.name!r} "
                         f"({len(clip.joint_names)} joints vs {character.n_joints}; missing {missing[:5]}): "
                         f"retarget it onto the character's skeleton first")
    clip = resample(clip, fps)
    tr = local_translations(clip)
    return (fit_frames(clip.root_translation, n_frames), fit_frames(clip.rotations, n_frames),
            None if tr is None else fit_frames(tr, n_frames))


def rest_clip(character):
    """The character's skeleton as a one-frame MotionClip whose rest pose has no joint rotations:
    offsets are the rest joints' world position differences (what :func:`kagura.nodes.motion.
    retarget.retarget` takes a target's rest pose from).

    Returns
    -------
    clip : MotionClip [1 frame, J joints]; identity rotations, the root at its rest position.
    """
    from kagura.nodes.core.types import MotionClip

    parents = np.asarray(character.parents)
    pos = rest_world(character.rest_translations, character.rest_rotations, parents)[:, 3, :3]
    offsets = pos - np.where(parents[:, None] >= 0, pos[np.maximum(parents, 0)], 0.0)
    J = character.n_joints
    return MotionClip(name=f"{character.name}_rest", joint_names=list(character.joint_names), parents=parents.copy(),
                      offsets=offsets, root_translation=pos[:1].copy(), rotations=quat.identity((1, J)), fps=30.0)


def stance_foot_pitch(clip, profile) -> float:
    """How far a dance's feet point down while they stand: the median over both feet, over the
    frames where a foot joint is in the lowest quarter of its heights, of the foot -> toe line's
    angle below the horizontal, in radians.

    Parameters
    ----------
    clip : MotionClip
    profile : dict
        Its skeleton profile (:func:`kagura.nodes.motion.retarget.load_profile`).
    """
    from kagura.nodes.motion.skeleton import clip_positions

    pos = clip_positions(clip)
    names = list(clip.joint_names)
    pitches = []
    for s in "lr":
        a, b = (names.index(profile["joints"][f"{s}_{r}"]) for r in ("foot", "toe"))
        d = pos[:, b] - pos[:, a]
        low = pos[:, a, 1] <= np.percentile(pos[:, a, 1], 25)
        pitches.append(np.arcsin(-d[low, 1] / np.linalg.norm(d[low], axis=-1)))
    return float(np.median(np.concatenate(pitches)))


def retarget_onto(clip, character, *, source_profile=None, target_profile=None, floor_height: float | None = None):
    """A dance retargeted by bone directions onto a character whose rest joints are rotated (a
    glTF skin's bind pose), as a clip on the character's own joints.

    :func:`kagura.nodes.motion.retarget.retarget` works on the rotation-free rest pose of
    :func:`rest_clip`; its local rotations ``q_j`` become the character's as
    ``L_j = R_p^-1 q_j R_j`` (``R`` the rest joints' world rotations, ``R_p`` the parent's,
    identity above the root), which keeps every joint's world position and turns each joint
    by the retargeted world rotation from its own rest orientation.

    The feet are the exception to copying directions: where a rig puts its toe joint is its own
    (CesiumMan's sits 6.5 cm below his ankle, 64 degrees down; the demo rig's 23 degrees), while
    every rig's rest foot stands flat. So the foot follows the source's foot as if the target's
    toe pointed as far down as the source's standing feet do (:func:`stance_foot_pitch`): a
    standing source foot gives a flat target foot, and the root is put back on the floor by the
    real toe joints.

    Parameters
    ----------
    clip : MotionClip
        The source dance.
    character : Character
    source_profile, target_profile : dict, str or None
        Skeleton profiles (``nodes/motion/profiles``); None detects them from the joint names.
    floor_height : float or None
        Height of the lowest foot or toe joint on the floor; None: the character's at rest.

    Returns
    -------
    clip : MotionClip
        On ``character``'s joints (offsets its rest translations), ``meta["retarget"]`` as
        retarget's plus ``foot_pitch`` (degrees).

    Raises
    ------
    InputError
        No profile fits one of the skeletons, or a given profile's joints are missing.
    """
    import dataclasses

    from kagura.nodes.motion import retarget as rt
    from kagura.nodes.motion.skeleton import clip_positions

    rest = rest_clip(character)
    sp, tp = rt.resolve_profiles(clip, rest, source_profile, target_profile)
    names = list(character.joint_names)
    feet = [names.index(n) for n in tp["feet"] + tp["toes"]]
    if floor_height is None:
        floor_height = rt.lowest_foot_height(clip_positions(rest), feet)
    pitch = stance_foot_pitch(clip, sp)
    offsets = rest.offsets.copy()
    for s in "lr":
        toe = names.index(tp["joints"][f"{s}_toe"])
        d = offsets[toe]
        heading = np.array([d[0], 0.0, d[2]]) / np.hypot(d[0], d[2])
        offsets[toe] = np.linalg.norm(d) * (np.cos(pitch) * heading - np.array([0.0, np.sin(pitch), 0.0]))
    out = rt.retarget(clip, dataclasses.replace(rest, offsets=offsets), source_profile=sp, target_profile=tp,
                      floor_height=floor_height)
    parents = np.asarray(character.parents)
    r = quat.from_matrix(np.swapaxes(rest_world(character.rest_translations, character.rest_rotations,
                                                parents)[:, :3, :3], -1, -2))          # (J, 4) world rest
    r_parent = np.where(parents[:, None] >= 0, r[np.maximum(parents, 0)], quat.identity((len(parents),)))
    local = quat.mul(quat.mul(quat.inv(r_parent)[None], out.rotations), r[None])
    out = dataclasses.replace(out, offsets=np.asarray(character.rest_translations, dtype=np.float64).copy(),
                              rotations=quat.make_continuous(quat.normalize(local), axis=0))
    # retarget stood the stand-in toes on the floor: the real ones go there
    lift = floor_height - rt.lowest_foot_height(clip_positions(out), feet)
    out.meta["retarget"]["foot_pitch"] = float(np.degrees(pitch))
    return dataclasses.replace(out, root_translation=out.root_translation + np.array([0.0, lift, 0.0]))
