"""Dances as USD: a UsdSkel character (SkelRoot, Skeleton, SkelAnimation, a skinned body of
bone proxies) written through kagura's one skel writer, and read back.

The body is one mesh of boxes, one per bone, each bound rigidly to the bone's parent joint:
a stand-in any DCC deforms with the skeleton, so an imported dance is visible at once and
its deformation can be checked against kagura's forward kinematics. The music the dance is
timed to travels as KaguraMusicAPI on the SkelRoot (bpm, beat and downbeat times).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from .skeleton import check_clip, forward_kinematics, local_translations

__all__ = ["bone_proxies", "write_dance_usd", "read_usd_motion", "deform_proxies"]


def bone_proxies(parents, offsets, thickness: float | None = None):
    """A box along every bone, in the rest pose.

    Parameters
    ----------
    parents : np.ndarray [shape=(J,)]
    offsets : np.ndarray [shape=(J, 3)]
    thickness : float or None
        Box width; 4 % of the skeleton's extent when None.

    Returns
    -------
    points : np.ndarray [shape=(8 B, 3)]
        Rest-pose (skeleton space) positions.
    face_counts : np.ndarray [shape=(6 B,)]
    face_indices : np.ndarray [shape=(24 B,)]
    joint_of_vertex : np.ndarray [shape=(8 B,)]
        The joint each vertex is bound to (the bone's parent joint).
    """
    parents = np.asarray(parents)
    J = len(parents)
    rest = quat.identity((1, J))
    _, pos = forward_kinematics(parents, offsets, np.asarray(offsets[0])[None], rest)
    pos = pos[0]
    if thickness is None:
        thickness = 0.04 * max(float(np.ptp(pos, axis=0).max()), 1e-6)
    pts, counts, idx, joint = [], [], [], []
    # corners of a unit box [0,1] x [-1,1] x [-1,1] along a local frame, quads outward
    cube = np.array([[0, -1, -1], [1, -1, -1], [1, 1, -1], [0, 1, -1],
                     [0, -1, 1], [1, -1, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]]
    for j in range(1, J):
        p = parents[j]
        a, b = pos[p], pos[j]
        d = b - a
        length = float(np.linalg.norm(d))
        if length < 1e-6:
            continue
        x = d / length
        helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        y = np.cross(helper, x)
        y /= np.linalg.norm(y)
        z = np.cross(x, y)
        r = 0.5 * min(thickness, 0.5 * length)
        base = len(pts) * 8
        pts.append(a + cube[:, :1] * d + cube[:, 1:2] * r * y + cube[:, 2:3] * r * z)
        counts += [4] * 6
        idx += [base + v for q in quads for v in q]
        joint += [p] * 8
    if not pts:
        raise InputError("the skeleton has no bone of non-zero length to draw")
    return (np.concatenate(pts), np.asarray(counts, dtype=np.int32), np.asarray(idx, dtype=np.int32),
            np.asarray(joint, dtype=np.int32))


def deform_proxies(points, joint_of_vertex, parents, offsets, root_translation, rotations):
    """kagura's own skinning of :func:`bone_proxies` (rigid, one joint per vertex).

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)]
    joint_of_vertex : np.ndarray [shape=(V,)]
    parents, offsets : skeleton
    root_translation : np.ndarray [shape=(T, 3)]
    rotations : np.ndarray [shape=(T, J, 4)]

    Returns
    -------
    deformed : np.ndarray [shape=(T, V, 3)]
        ``R_j(t) (v - rest_j) + p_j(t)``: the rest pose has identity joint orientations, so
        the bind transform of joint j is a translation to its rest position ``rest_j``.
    """
    J = len(parents)
    _, rest = forward_kinematics(parents, offsets, np.asarray(offsets[0])[None], quat.identity((1, J)))
    g, p = forward_kinematics(parents, offsets, root_translation, rotations)
    j = np.asarray(joint_of_vertex)
    local = np.asarray(points) - rest[0, j]
    return quat.rotate(g[:, j], local[None]) + p[:, j]


def write_dance_usd(path, clip, music: dict | None = None, provenance: dict | None = None,
                    body: bool = True, root: str = "Dancer", meters_per_unit: float = 0.01) -> Path:
    """Write a dance as a UsdSkel stage.

    Parameters
    ----------
    path : str or Path
        .usda or .usdc.
    clip : MotionClip-like
    music : dict or None
        ``{"bpm", "beat_times", "downbeat_times", "source"}`` (KaguraMusicAPI); the clip's
        ``meta["music"]`` when None.
    provenance : dict or None
        KaguraProvenanceAPI fields (from the runner).
    body : bool
        Add the bone-proxy mesh (skinned to the skeleton).
    root : str
        SkelRoot prim name.
    meters_per_unit : float
        The clip's units (BVH files and kagura's demo rig are in centimetres).

    Returns
    -------
    path : Path
    """
    from kagura.nodes.usd.skel import SkelAnimation, Skeleton, SkinnedMesh, write_skel_stage

    check_clip(clip)
    J = len(clip.joint_names)
    T = len(clip.rotations)
    offsets = np.asarray(clip.offsets, dtype=float)
    rest = offsets.copy()
    rest[0] = np.asarray(clip.root_translation[0], dtype=float)
    tr = local_translations(clip)
    if tr is None:
        tr = np.broadcast_to(offsets, (T, J, 3)).copy()
    tr[:, 0] = clip.root_translation
    # sign-continuous quaternions: a DCC interpolating keys linearly would otherwise spin
    rot = quat.make_continuous(np.asarray(clip.rotations, dtype=float), axis=0)
    skel = Skeleton(names=list(clip.joint_names), parents=np.asarray(clip.parents), rest_translations=rest)
    meshes = []
    if body:
        pts, counts, idx, joint = bone_proxies(clip.parents, offsets)
        pts = pts - offsets[0] + rest[0]  # the proxies sit on the rest pose the stage binds
        meshes.append(SkinnedMesh(name="Body", points=pts, face_counts=counts, face_indices=idx,
                                  joint_indices=joint[:, None], joint_weights=np.ones((len(joint), 1)),
                                  display_color=(0.85, 0.55, 0.35)))
    m = music if music is not None else (clip.meta or {}).get("music")
    if m is not None:
        m = {"bpm": float(m.get("bpm", 0.0)), "beat_times": list(map(float, m.get("beat_times", []))),
             "downbeat_times": list(map(float, m.get("downbeat_times", []))), "source": str(m.get("source", ""))}
    return write_skel_stage(path, skeleton=skel, meshes=meshes,
                            animation=SkelAnimation(n_frames=T, translations=tr, rotations=rot),
                            fps=float(clip.fps), meters_per_unit=meters_per_unit, root=root,
                            provenance=provenance, music=m)


def read_usd_motion(path, name: str | None = None) -> dict:
    """Read the first animated Skeleton of a stage as ``MotionClip`` fields.

    Parameters
    ----------
    path : str or Path
    name : str or None
        Clip name (default: the file stem).

    Returns
    -------
    fields : dict
        ``MotionClip`` fields; ``meta["music"]`` from KaguraMusicAPI when present,
        ``translations`` [shape=(T, J, 3)] when non-root joints' translations are animated.

    Raises
    ------
    InputError
        No stage, no Skeleton with a SkelAnimation, joints out of parent order, no samples,
        a zero rotation quaternion (naming its joint and frame).
    """
    from pxr import UsdSkel

    from kagura.nodes.usd.stage import open_stage

    path = Path(path)
    stage = open_stage(path)
    skel = next((UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)), None)
    if skel is None:
        raise InputError(f"{path}: the stage has no Skeleton prim")
    query = UsdSkel.Cache().GetSkelQuery(skel)
    anim_q = query.GetAnimQuery()
    if not anim_q:
        raise InputError(f"{path}: Skeleton {skel.GetPath()} has no SkelAnimation (skel:animationSource)")
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    names = [j.rsplit("/", 1)[-1] for j in joints]
    index = {j: k for k, j in enumerate(joints)}
    parents = np.array([index.get(j.rsplit("/", 1)[0], -1) if "/" in j else -1 for j in joints], dtype=np.int64)
    if np.any(parents[1:] < 0) or np.any(parents >= np.arange(len(joints))):
        raise InputError(f"{path}: joints must list parents before children with a single root")
    rest = np.array(skel.GetRestTransformsAttr().Get(), dtype=float)  # (J, 4, 4) row-vector
    offsets = rest[:, 3, :3].copy()
    anim = UsdSkel.Animation(anim_q.GetPrim())
    anim_joints = [str(j) for j in anim.GetJointsAttr().Get()]
    if anim_joints != joints:
        order = [anim_joints.index(j) for j in joints]
    else:
        order = list(range(len(joints)))
    times = anim.GetRotationsAttr().GetTimeSamples()
    if not times:
        raise InputError(f"{path}: the SkelAnimation has no rotation samples")
    rot = np.array([np.array(anim.GetRotationsAttr().Get(t), dtype=float) for t in times])
    tr = np.array([np.array(anim.GetTranslationsAttr().Get(t), dtype=float) for t in times])
    # Gf quaternions convert to numpy as (imaginary..., real): reorder to w, x, y, z
    rot = rot[..., [3, 0, 1, 2]][:, order]
    tr = tr[:, order]
    zero = np.argwhere(np.linalg.norm(rot, axis=-1) < 1e-12)
    if len(zero):
        # a zero quaternion encodes no rotation: say where, rather than fail in quat.normalize
        f, j = zero[0]
        raise InputError(f"{path}: SkelAnimation rotation of joint {names[j]!r} at time code {times[f]:g} "
                         f"(frame {f}) is a zero quaternion")
    meta = {"source": str(path)}
    moving = len(joints) > 1 and np.abs(tr[:, 1:] - offsets[1:]).max() > 1e-5
    music = _read_music(stage)
    if music:
        meta["music"] = music
    fps = float(stage.GetTimeCodesPerSecond())
    return {"name": name or path.stem, "joint_names": names, "parents": parents, "offsets": offsets,
            "root_translation": tr[:, 0].copy(), "rotations": quat.normalize(rot), "fps": fps, "meta": meta,
            "translations": tr if moving else None}


def _read_music(stage) -> dict | None:
    for prim in stage.Traverse():
        a = prim.GetAttribute("kagura:music:beatTimes")
        if a and a.HasAuthoredValue():
            return {"bpm": float(prim.GetAttribute("kagura:music:bpm").Get() or 0.0),
                    "beat_times": [float(x) for x in a.Get()],
                    "downbeat_times": [float(x) for x in (prim.GetAttribute("kagura:music:downbeatTimes").Get() or [])],
                    "source": str(prim.GetAttribute("kagura:music:source").Get() or "")}
    return None
