"""Face animation to USD: blendshape weights and head rotation on a UsdSkel face rig.

The stage is written by kagura's one UsdSkel writer (:mod:`kagura.nodes.usd.skel`): a
SkelRoot with a one-joint Skeleton (``head``, at the neck pivot), the face Mesh rigidly
bound to it with its blendshapes, and a SkelAnimation holding ``blendShapeWeights`` (one
sample per frame, time code = frame) and the head joint's rotation from yaw / pitch / roll
(:mod:`kagura.nodes.face.headpose`). Channels are matched to the rig's shapes by ARKit
name in any case; a channel the rig lacks is skipped and reported.

:func:`demo_face_rig` makes a small procedural face with ARKit's 52 shapes so a demo has a
rig to animate when no Character Transfer rig is given.
"""
from __future__ import annotations

import numpy as np

from .arkit import ARKIT_52, HEAD_CHANNELS, canonical_name
from .headpose import yaw_pitch_roll_to_quat

__all__ = ["demo_face_rig", "match_channels", "write_face_usd"]


def demo_face_rig(n_lat: int = 24, n_lon: int = 32) -> dict:
    """A procedural head (an ellipsoid in centimetres, facing +Z, Y up) with ARKit's 52 shapes.

    Each shape moves the vertices near its feature (eye, brow, cheek, nose, lips, jaw) with a
    Gaussian falloff, in the direction that expression moves them; it is a stand-in that
    shows which channel moves, not a sculpted face.

    Returns
    -------
    rig : dict
        ``points`` [shape=(V, 3)], ``face_counts`` [shape=(P,)], ``face_indices``,
        ``names`` (ARKIT_52), ``offsets`` [shape=(52, V, 3)], ``neck`` [shape=(3,)].
    """
    lat = np.linspace(0, np.pi, n_lat + 1)
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat[1:-1], lon, indexing="ij")
    radii = np.array([7.5, 11.0, 8.5])
    ring = np.stack([np.sin(la) * np.sin(lo), np.cos(la), np.sin(la) * np.cos(lo)], -1).reshape(-1, 3)
    pts = np.vstack([[0, 1, 0], ring, [0, -1, 0]]) * radii
    top, bottom = 0, len(pts) - 1
    faces, counts = [], []
    idx = lambda i, j: 1 + i * n_lon + (j % n_lon)  # noqa: E731
    for j in range(n_lon):
        faces += [top, idx(0, j), idx(0, j + 1)]
        counts.append(3)
        faces += [bottom, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)]
        counts.append(3)
    for i in range(n_lat - 2):
        for j in range(n_lon):
            faces += [idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)]
            counts.append(4)
    # counter-clockwise seen from outside: the loops above wind the other way round
    fc = np.array(counts)
    fi = np.array(faces)
    out, s = [], 0
    for c in fc:
        out.extend(fi[s:s + c][::-1])
        s += c
    fi = np.array(out)

    def bump(centre, sigma, direction):
        w = np.exp(-np.sum((pts - np.asarray(centre)) ** 2, axis=1) / (2 * sigma ** 2))
        w *= pts[:, 2] > 0  # front of the head only
        w[w < 1e-3] = 0.0   # sparse shapes: only the feature's neighbourhood moves
        return w[:, None] * np.asarray(direction, dtype=float)[None, :]

    feats = {"eyeL": (3.0, 2.5, 7.6), "eyeR": (-3.0, 2.5, 7.6), "browL": (3.2, 4.6, 7.2),
             "browR": (-3.2, 4.6, 7.2), "browC": (0.0, 4.4, 7.8), "nose": (0.0, 0.5, 8.5),
             "cheekL": (4.3, -1.0, 6.5), "cheekR": (-4.3, -1.0, 6.5), "lipU": (0.0, -3.6, 8.2),
             "lipD": (0.0, -5.0, 8.0), "cornerL": (2.4, -4.3, 7.6), "cornerR": (-2.4, -4.3, 7.6),
             "jaw": (0.0, -7.5, 6.5)}
    side = {"Left": "L", "Right": "R"}
    off = {}
    for s_, k in side.items():
        sx = 1.0 if k == "L" else -1.0
        e, b, c, cn = feats[f"eye{k}"], feats[f"brow{k}"], feats[f"cheek{k}"], feats[f"corner{k}"]
        off[f"eyeBlink{s_}"] = bump(e, 0.9, (0, -1.2, 0))
        off[f"eyeLookDown{s_}"] = bump(e, 0.6, (0, -0.4, 0))
        off[f"eyeLookUp{s_}"] = bump(e, 0.6, (0, 0.4, 0))
        off[f"eyeLookIn{s_}"] = bump(e, 0.6, (-0.4 * sx, 0, 0))
        off[f"eyeLookOut{s_}"] = bump(e, 0.6, (0.4 * sx, 0, 0))
        off[f"eyeSquint{s_}"] = bump(e, 1.0, (0, 0.5, 0))
        off[f"eyeWide{s_}"] = bump(e, 1.0, (0, 0.6, 0.1))
        off[f"browDown{s_}"] = bump(b, 1.2, (0, -0.8, 0))
        off[f"browOuterUp{s_}"] = bump(np.add(b, (1.2 * sx, 0, -0.3)), 1.0, (0, 0.9, 0))
        off[f"cheekSquint{s_}"] = bump(c, 1.3, (0, 0.6, 0.2))
        off[f"noseSneer{s_}"] = bump(np.add(feats["nose"], (0.8 * sx, 0.5, 0)), 0.7, (0, 0.5, 0))
        off[f"mouthSmile{s_}"] = bump(cn, 1.0, (0.6 * sx, 0.8, -0.2))
        off[f"mouthFrown{s_}"] = bump(cn, 1.0, (0.2 * sx, -0.8, 0))
        off[f"mouthDimple{s_}"] = bump(cn, 0.8, (0.3 * sx, 0, -0.4))
        off[f"mouthStretch{s_}"] = bump(cn, 1.0, (0.9 * sx, -0.3, 0))
        off[f"mouthPress{s_}"] = bump(np.add(cn, (-0.8 * sx, 0, 0)), 0.8, (0, 0, -0.3))
        off[f"mouthLowerDown{s_}"] = bump(np.add(feats["lipD"], (1.0 * sx, 0, 0)), 0.9, (0, -0.8, 0))
        off[f"mouthUpperUp{s_}"] = bump(np.add(feats["lipU"], (1.0 * sx, 0, 0)), 0.9, (0, 0.7, 0))
        off[f"jaw{s_}"] = bump(feats["jaw"], 3.0, (0.8 * sx, 0, 0))
    off["mouth" + "Left"] = bump(feats["lipU"], 2.0, (0.8, 0, 0)) + bump(feats["lipD"], 2.0, (0.8, 0, 0))
    off["mouth" + "Right"] = -off["mouthLeft"]
    off["browInnerUp"] = bump(feats["browC"], 1.3, (0, 1.0, 0))
    off["cheekPuff"] = bump(feats["cheekL"], 1.5, (0.6, 0, 0.4)) + bump(feats["cheekR"], 1.5, (-0.6, 0, 0.4))
    off["jawOpen"] = bump(feats["jaw"], 3.0, (0, -2.5, -0.5)) + bump(feats["lipD"], 1.5, (0, -1.5, 0))
    off["jawForward"] = bump(feats["jaw"], 3.0, (0, 0, 0.8))
    off["mouthClose"] = bump(feats["lipD"], 1.2, (0, 0.8, 0))
    off["mouthFunnel"] = bump(feats["lipU"], 1.2, (0, 0, 0.7)) + bump(feats["lipD"], 1.2, (0, 0, 0.7))
    off["mouthPucker"] = (bump(feats["cornerL"], 1.0, (-0.7, 0, 0.4)) + bump(feats["cornerR"], 1.0, (0.7, 0, 0.4)))
    off["mouthRollLower"] = bump(feats["lipD"], 0.9, (0, 0.2, -0.6))
    off["mouthRollUpper"] = bump(feats["lipU"], 0.9, (0, -0.2, -0.6))
    off["mouthShrugLower"] = bump(feats["lipD"], 1.2, (0, 0.6, 0.2))
    off["mouthShrugUpper"] = bump(feats["lipU"], 1.2, (0, 0.5, 0.2))
    off["tongueOut"] = bump(feats["lipD"], 1.0, (0, -0.3, 1.0))
    missing = set(ARKIT_52) - set(off)
    assert not missing, missing
    return {"points": pts, "face_counts": fc, "face_indices": fi, "names": list(ARKIT_52),
            "offsets": np.stack([off[n] for n in ARKIT_52]), "neck": np.array([0.0, -9.0, -1.0])}


def match_channels(channels, shape_names) -> tuple[list[int], list[int], list[str]]:
    """Pair animation channels with rig shapes by canonical (ARKit) name.

    Returns
    -------
    channel_idx, shape_idx : list of int
        ``channels[channel_idx[k]]`` drives ``shape_names[shape_idx[k]]``.
    unmatched : list of str
        blendshape channels with no shape on the rig (head channels are not blendshapes).
    """
    canon = {(canonical_name(s) or s).lower(): i for i, s in enumerate(shape_names)}
    ci, si, unmatched = [], [], []
    for i, c in enumerate(channels):
        if c in HEAD_CHANNELS:
            continue
        j = canon.get((canonical_name(c) or c).lower())
        if j is None:
            unmatched.append(c)
        else:
            ci.append(i)
            si.append(j)
    return ci, si, unmatched


def write_face_usd(path, *, channels, values: np.ndarray, fps: float, points: np.ndarray,
                   face_counts: np.ndarray, face_indices: np.ndarray, shape_names, shape_offsets: np.ndarray,
                   neck=(0.0, 0.0, 0.0), mesh_name: str = "Face", root: str = "SingingFace",
                   meters_per_unit: float = 0.01, provenance: dict | None = None, music: dict | None = None) -> dict:
    """Write a face animation onto a blendshape rig as a UsdSkel stage.

    Parameters
    ----------
    path : str or Path
        .usda or .usdc.
    channels : list of str
        names of the columns of `values`; blendshape names and optionally HEAD_CHANNELS.
    values : np.ndarray [shape=(T, C)]
        weights (clipped to [0, 1] by the writer's caller) and head angles in degrees.
    fps : float
        timeCodesPerSecond; frame f is time code f.
    points, face_counts, face_indices :
        the rig's neutral mesh (``points`` [shape=(V, 3)] in stage units).
    shape_names : list of str; shape_offsets : np.ndarray [shape=(S, V, 3)]
        the rig's blendshapes.
    neck : sequence of 3 floats
        the head joint's pivot.

    Returns
    -------
    info : dict
        ``path``, ``shapes_animated``, ``unmatched_channels``, ``head`` (bool), ``frames``.
    """
    from ..usd.skel import SkelAnimation, Skeleton, SkinnedMesh, write_skel_stage

    values = np.asarray(values, dtype=np.float64)
    T = len(values)
    if values.ndim != 2 or values.shape[1] != len(channels):
        raise ValueError(f"values of shape {values.shape} for {len(channels)} channels")
    ci, si, unmatched = match_channels(channels, shape_names)
    weights = np.zeros((T, len(shape_names)), dtype=np.float32)
    weights[:, si] = values[:, ci]
    head = all(h in channels for h in HEAD_CHANNELS)
    rot = None
    if head:
        angles = values[:, [channels.index(h) for h in HEAD_CHANNELS]]
        rot = yaw_pitch_roll_to_quat(angles)[:, None, :]
    neck = np.asarray(neck, dtype=np.float64)
    skel = Skeleton(names=["head"], parents=np.array([-1]), rest_translations=neck[None, :])
    mesh = SkinnedMesh(name=mesh_name, points=np.asarray(points), face_counts=np.asarray(face_counts),
                       face_indices=np.asarray(face_indices), rigid_joint=0,
                       blendshape_names=list(shape_names), blendshape_offsets=np.asarray(shape_offsets),
                       sparse_blendshapes=True)
    anim = SkelAnimation(n_frames=T, rotations=rot, blendshape_names=list(shape_names), blendshape_weights=weights)
    out = write_skel_stage(path, skeleton=skel, meshes=[mesh], animation=anim, fps=fps,
                           meters_per_unit=meters_per_unit, root=root, provenance=provenance, music=music)
    return {"path": str(out), "shapes_animated": len(si), "unmatched_channels": unmatched,
            "head": head, "frames": T}
