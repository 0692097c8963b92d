"""Skeletons: forward kinematics, resampling and mapping clips onto one skeleton.

Functions here take *clips*: any object with the fields of kagura's ``MotionClip`` port type
(``name, joint_names, parents, offsets, root_translation, rotations, fps, meta``). Functions
that make a new clip from an old one return ``dataclasses.replace(clip, ...)``, so this module
never imports the runner.

Conventions
- ``parents[0] == -1`` and ``parents[j] < j`` (a joint follows its parent, as in a BVH file).
- ``root_translation[t]`` is the root joint's position in the world frame (it replaces
  ``offsets[0]``); ``rotations[t, j]`` is joint ``j``'s rotation relative to its parent.
- Skeletons whose joints translate (BVH joints with position channels) carry per-frame
  local offsets in ``clip.translations`` [shape=(T, J, 3)]; :func:`local_translations`
  also reads the older ``meta["translations"]`` form.
"""
from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat

__all__ = [
    "check_clip",
    "depth_levels",
    "forward_kinematics",
    "clip_positions",
    "pose_positions",
    "local_translations",
    "with_translations",
    "resample",
    "skeleton_difference",
    "map_to_skeleton",
    "skeleton_height",
    "joint_index",
    "foot_joints",
    "travel_on_root",
    "floor_contact_height",
    "foot_contacts",
    "leg_chain",
    "reach_foot",
    "frame_at",
    "translations_at",
]


def check_clip(clip, where: str = "") -> None:
    """Raise :class:`InputError` if a clip's arrays are inconsistent.

    Parameters
    ----------
    clip : MotionClip-like
    where : str
        Prefix for the message (file name, node), so the user knows which clip is bad.
    """
    tag = f"{where}: " if where else f"clip {getattr(clip, 'name', '?')!r}: "
    J = len(clip.joint_names)
    parents = np.asarray(clip.parents)
    rot = np.asarray(clip.rotations)
    root = np.asarray(clip.root_translation)
    if J == 0:
        raise InputError(tag + "the skeleton has no joints")
    if parents.shape != (J,) or np.asarray(clip.offsets).shape != (J, 3):
        raise InputError(tag + f"{J} joint names but parents of shape {parents.shape} and "
                         f"offsets of shape {np.asarray(clip.offsets).shape}")
    if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, J)):
        bad = [clip.joint_names[j] for j in range(1, J) if not 0 <= parents[j] < j]
        raise InputError(tag + "joints must follow their parent and only joint 0 may be a root; "
                         f"bad joints: {bad[:8]}")
    if rot.ndim != 3 or rot.shape[1:] != (J, 4):
        raise InputError(tag + f"rotations must have shape (T, {J}, 4), got {rot.shape}")
    if rot.shape[0] == 0:
        raise InputError(tag + "the clip has zero frames")
    if root.shape != (rot.shape[0], 3):
        raise InputError(tag + f"root_translation must have shape ({rot.shape[0]}, 3), got {root.shape}")
    if not (np.isfinite(rot).all() and np.isfinite(root).all()):
        f = int(np.argwhere(~np.isfinite(rot).all(axis=(1, 2)) | ~np.isfinite(root).all(axis=1))[0, 0])
        raise InputError(tag + f"frame {f} holds a non-finite value")
    if not clip.fps > 0:
        raise InputError(tag + f"fps must be positive, got {clip.fps}")
    tr = getattr(clip, "translations", None)
    if tr is not None:
        tr = np.asarray(tr)
        if tr.shape != (rot.shape[0], J, 3):
            raise InputError(tag + f"translations must have shape ({rot.shape[0]}, {J}, 3), got {tr.shape}")
        if not np.isfinite(tr).all():
            f = int(np.argwhere(~np.isfinite(tr).all(axis=(1, 2)))[0, 0])
            raise InputError(tag + f"frame {f} holds a non-finite joint translation")


@lru_cache(maxsize=64)
def _levels(parents: tuple) -> tuple:
    depth = np.zeros(len(parents), dtype=int)
    for j in range(1, len(parents)):
        depth[j] = depth[parents[j]] + 1
    out = []
    for d in range(1, int(depth.max(initial=0)) + 1):
        idx = np.flatnonzero(depth == d)
        out.append((idx, np.asarray(parents)[idx]))
    return tuple(out)


def depth_levels(parents: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Joints grouped by depth below the root, for vectorised forward kinematics.

    Parameters
    ----------
    parents : np.ndarray [shape=(J,)]

    Returns
    -------
    levels : list of (joints, their parents), one pair of index arrays per depth >= 1.
    """
    return list(_levels(tuple(int(p) for p in parents)))


def forward_kinematics(parents, offsets, root_translation, rotations, translations=None):
    """Global joint rotations and positions.

    Parameters
    ----------
    parents : np.ndarray [shape=(J,)]
    offsets : np.ndarray [shape=(J, 3)]
        Local offset of each joint from its parent (``offsets[0]`` is unused).
    root_translation : np.ndarray [shape=(..., 3)]
    rotations : np.ndarray [shape=(..., J, 4)]
        Parent-local unit quaternions.
    translations : np.ndarray [shape=(..., J, 3)] or None
        Per-frame local offsets replacing ``offsets`` (joints with position channels).

    Returns
    -------
    global_rotations : np.ndarray [shape=(..., J, 4)]
    positions : np.ndarray [shape=(..., J, 3)]

    Notes
    -----
    One batched quaternion product per depth level rather than per joint: a 100-joint
    CMU skeleton is about 15 levels deep.
    """
    rotations = np.asarray(rotations, dtype=float)
    lead = rotations.shape[:-2]
    J = rotations.shape[-2]
    g_rot = np.empty(lead + (J, 4))
    pos = np.empty(lead + (J, 3))
    g_rot[..., 0, :] = rotations[..., 0, :]
    pos[..., 0, :] = root_translation
    local = np.asarray(offsets, dtype=float) if translations is None else np.asarray(translations, dtype=float)
    for idx, par in _levels(tuple(int(p) for p in parents)):
        pr = g_rot[..., par, :]
        g_rot[..., idx, :] = quat.mul(pr, rotations[..., idx, :])
        pos[..., idx, :] = pos[..., par, :] + quat.rotate(pr, local[..., idx, :])
    return g_rot, pos


def pose_positions(parents, offsets, root_translation, rotations) -> np.ndarray:
    """World joint positions of one pose, fast (the mixer's per-frame FK).

    Parameters
    ----------
    parents : np.ndarray [shape=(J,)]
    offsets : np.ndarray [shape=(J, 3)]
        Rest offsets, or this pose's local translations (:func:`translations_at`).
    root_translation : np.ndarray [shape=(3,)]
    rotations : np.ndarray [shape=(J, 4)]

    Returns
    -------
    positions : np.ndarray [shape=(J, 3)]

    Notes
    -----
    Same result as :func:`forward_kinematics` on one frame, composed as 4x4 homogeneous
    matrices: one matrix product per depth level instead of a quaternion product and a
    rotation, which halves the numpy calls that dominate at this size.
    """
    J = len(parents)
    m = np.zeros((J, 4, 4))
    m[:, :3, :3] = quat.to_matrix(rotations)
    m[:, :3, 3] = offsets
    m[0, :3, 3] = root_translation
    m[:, 3, 3] = 1.0
    for idx, par in _levels(tuple(int(p) for p in parents)):
        m[idx] = m[par] @ m[idx]
    return m[:, :3, 3].copy()


def local_translations(clip) -> np.ndarray | None:
    """Per-frame local joint offsets [shape=(T, J, 3)] of a skeleton whose joints translate.

    ``clip.translations`` when set; else the older form ``meta["translations"]`` (``{joint:
    (T, 3)}``, the other joints at their offsets); else None (offsets hold at every frame).
    """
    tr = getattr(clip, "translations", None)
    if tr is not None:
        return np.asarray(tr, dtype=float)
    extra = (clip.meta or {}).get("translations") or {}
    if not extra:
        return None
    T = len(clip.rotations)
    out = np.broadcast_to(np.asarray(clip.offsets, dtype=float), (T, len(clip.joint_names), 3)).copy()
    for name, values in extra.items():
        out[:, clip.joint_names.index(name)] = values
    return out


def with_translations(clip, translations):
    """``dataclasses.replace`` of ``clip`` with per-frame local offsets [shape=(T, J, 3)] or None,
    dropping the older ``meta["translations"]`` so the two never disagree."""
    meta = clip.meta or {}
    if "translations" in meta:
        meta = {k: v for k, v in meta.items() if k != "translations"}
    return dataclasses.replace(clip, translations=translations, meta=meta)


def travel_on_root(clip):
    """Move a dance's floor travel from a translating child of a still root onto the root.

    Some rigs (Bandai Namco: ``joint_Root`` at the origin, ``Hips`` with position channels)
    walk by their hips' local translation. The mixer places a dance by its root (a deck's
    anchor, loop wraps, the foot lock), so travel kept below the root would cross meters inside
    a crossfade and jump back at every loop wrap.

    Parameters
    ----------
    clip : MotionClip-like

    Returns
    -------
    clip : MotionClip-like
        The same world positions of every joint but the root (which follows the travel on the
        floor); the child keeps only the vertical part of its translation beyond its OFFSET
        (the hips' bob), the horizontal part is in ``root_translation``. Unchanged when the
        root moves or not exactly one child of it travels.
    """
    tr = local_translations(clip)
    root = np.asarray(clip.root_translation, dtype=float)
    if tr is None or np.ptp(root, axis=0).max() > 0:
        return clip
    kids = [j for j, p in enumerate(clip.parents) if p == 0]
    moving = [j for j in kids if np.ptp(tr[:, j, [0, 2]], axis=0).max() > 0]
    if len(moving) != 1:
        # no travel, or two translating children: no single body to carry it
        return clip
    j = moving[0]
    off = np.asarray(clip.offsets, dtype=float)[j]
    keep = tr[:, j].copy()
    keep[:, [0, 2]] = off[[0, 2]]
    tr = tr.copy()
    delta = tr[:, j] - keep
    tr[:, j] = keep
    moved = root + quat.rotate(np.asarray(clip.rotations)[:, 0], delta)
    return dataclasses.replace(with_translations(clip, tr), root_translation=moved)


def _ancestors(parents: tuple, joints: tuple) -> np.ndarray:
    """The given joints and all their ancestors, sorted (parents before children)."""
    keep = set()
    for j in joints:
        while j >= 0 and j not in keep:
            keep.add(j)
            j = parents[j]
    return np.array(sorted(keep), dtype=int)


def clip_positions(clip, frames=None, joints=None) -> np.ndarray:
    """World positions of every joint (or of some).

    Parameters
    ----------
    clip : MotionClip-like
    frames : array-like of int or None
        Frames to evaluate (all when None).
    joints : array-like of int or None
        Joints wanted (all when None): only they and their ancestors are posed (the feet
        of a 100-joint rig need 7 of its joints).

    Returns
    -------
    positions : np.ndarray [shape=(F, J', 3)]
        ``J'`` the number of joints asked for, in the order given.

    Notes
    -----
    The same products as :func:`forward_kinematics`, laid out joint-major ``(J, F, .)``: each
    depth level then gathers whole rows of its parents instead of scattered 4-vectors,
    twice as fast on long clips, with the same numbers.
    """
    sel = slice(None) if frames is None else np.asarray(frames)
    parents = tuple(int(p) for p in clip.parents)
    tr = local_translations(clip)
    local = np.asarray(clip.offsets, dtype=float)[:, None, :] if tr is None else np.swapaxes(tr[sel], 0, 1)
    rot = np.asarray(clip.rotations)[sel]
    if joints is not None:
        want = tuple(int(j) for j in np.atleast_1d(joints))
        keep = _ancestors(parents, want)
        where = {j: k for k, j in enumerate(keep)}
        parents = tuple(where[parents[j]] if parents[j] >= 0 else -1 for j in keep)
        rot = rot[:, keep]
        local = local[keep]
    g = np.ascontiguousarray(np.swapaxes(rot, 0, 1), dtype=float)   # (J, F, 4), local, then global
    pos = np.empty(g.shape[:2] + (3,))
    pos[0] = np.asarray(clip.root_translation)[sel]
    for idx, par in _levels(parents):
        pr = g[par]
        g[idx] = quat.mul(pr, g[idx])
        pos[idx] = pos[par] + quat.rotate(pr, local[idx])
    if joints is not None:
        pos = pos[[where[j] for j in want]]
    return np.ascontiguousarray(np.swapaxes(pos, 0, 1))


def skeleton_height(clip) -> float:
    """Vertical extent of the rest pose (the unit E_pose is normalised by)."""
    rest = quat.identity((1, len(clip.joint_names)))
    _, pos = forward_kinematics(clip.parents, clip.offsets, np.zeros((1, 3)), rest)
    h = float(np.ptp(pos[0, :, 1]))
    return h if h > 0 else float(np.ptp(pos[0], axis=0).max() or 1.0)


def joint_index(clip, name: str) -> int:
    """Index of joint ``name``; :class:`InputError` listing the joints when absent."""
    try:
        return clip.joint_names.index(name)
    except ValueError:
        raise InputError(f"clip {clip.name!r} has no joint {name!r}; joints: "
                         f"{', '.join(clip.joint_names[:12])}{' ...' if len(clip.joint_names) > 12 else ''}") from None


def foot_joints(joint_names, names=None) -> list[int]:
    """Ankle joints: ``names`` when given (a skeleton profile's or the user's), else names ending
    in "foot" once a side marker is set aside (case-insensitive): LeftFoot, CC_Base_L_Foot,
    Foot_L (Bandai Namco), mixamorig:RightFoot, foot.r."""
    import re

    if names:
        joint_names = list(joint_names)
        missing = [n for n in names if n not in joint_names]
        if missing:
            raise InputError(f"foot joints {missing} are not in the skeleton; joints: {', '.join(joint_names[:12])} ...")
        return [joint_names.index(n) for n in names]

    side = re.compile(r"[_.\- ]?(l|r|left|right)$")
    idx = [j for j, n in enumerate(joint_names) if side.sub("", n.lower()).endswith("foot") or n.lower().endswith("foot")]
    if not idx:
        raise InputError("no foot joints found (no joint name ends in 'Foot', with or without a side "
                         "suffix such as _L); name them explicitly")
    return idx


def floor_contact_height(clips, feet, margin: float = 2.0) -> float:
    """Height below which a foot counts as on the floor.

    Parameters
    ----------
    clips : list of MotionClip-like
    feet : list of int
    margin : float
        Added to the floor level, in skeleton units (cm).

    Returns
    -------
    height : float
        The 5th percentile of foot heights over the clips (where stance feet rest) plus
        ``margin``.
    """
    h = np.concatenate([clip_positions(c, np.arange(0, len(c.rotations), 4), joints=feet)[..., 1].ravel() for c in clips])
    return float(np.percentile(h, 5) + margin)


def foot_contacts(clip, feet, contact_height: float, contact_speed: float):
    """Where each foot of a clip is planted, from the data: low and still.

    Parameters
    ----------
    clip : MotionClip-like
    feet : list of int
    contact_height : float
        A planted foot is below this height (:func:`floor_contact_height`).
    contact_speed : float
        ... and moves slower than this on the floor (units per second; central differences).
        Height alone also counts a swinging foot that passes low (a walk's ankle at heel strike
        and toe-off moves 100-390 cm/s below the height that marks its stance).

    Returns
    -------
    heights : np.ndarray [shape=(T, F)]
        The feet's heights.
    planted : np.ndarray [shape=(T, F), dtype=bool]
    """
    p = clip_positions(clip, joints=feet)
    v = np.linalg.norm(np.gradient(p[:, :, [0, 2]], axis=0), axis=-1) * float(clip.fps) if len(p) > 1 \
        else np.zeros(p.shape[:2])
    return p[:, :, 1], (p[:, :, 1] < contact_height) & (v < contact_speed)


def leg_chain(parents, foot: int) -> tuple:
    """What :func:`reach_foot` needs of one leg: the hip's ancestors (root first), the hip,
    knee and foot joints, and the joints that move with the thigh only, with the shin only,
    and with the foot."""
    parents = [int(p) for p in parents]
    knee = parents[foot]
    hip = parents[knee]
    if hip < 0:
        raise InputError(f"foot joint {foot} has no thigh above its shin (a leg needs hip, knee and foot joints)")
    anc = []
    j = parents[hip]
    while j >= 0:
        anc.append(j)
        j = parents[j]

    def below(top):
        out = [top]
        for j in range(top + 1, len(parents)):
            if parents[j] in out:
                out.append(j)
        return out

    under_f = below(foot)
    under_k = [j for j in below(knee) if j not in under_f]
    under_h = [j for j in below(hip) if j not in under_f and j not in under_k]
    return (anc[::-1], hip, knee, foot, under_h, under_k, under_f)


def reach_foot(rotations: np.ndarray, positions: np.ndarray, chain: tuple, target: np.ndarray) -> bool:
    """Two-bone IK: bend the knee and swing the thigh so the foot is at ``target``.

    Parameters
    ----------
    rotations : np.ndarray [shape=(J, 4)]
        Local rotations (the root's includes the world placement); changed in place.
    positions : np.ndarray [shape=(J, 3)]
        Their world joint positions; changed in place (the leg's joints follow).
    chain : tuple
        :func:`leg_chain` of the leg.
    target : np.ndarray [shape=(3,)]
        Out of reach, the leg points at it, straight (or as folded as it goes).

    Returns
    -------
    reached : bool
        Whether the target was within the leg's reach.

    Notes
    -----
    The knee's angle is set by the law of cosines in the plane the leg bends in now, then the
    whole leg turns about the hip onto the target. The foot keeps its world orientation, so a
    planted foot's toes stay on the floor. A leg's IK is a few dozen products of 3- and
    4-vectors: it runs on :mod:`kagura.nodes.core.quat`'s tuple functions, whose Python floats
    cost a fraction of numpy's per-call overhead (the mixer solves two legs a frame).
    """
    anc, h, k, f, under_h, under_k, under_f = chain
    H, K, F = (tuple(positions[j].tolist()) for j in (h, k, f))
    T = tuple(np.asarray(target, dtype=float).tolist())
    u = (H[0] - K[0], H[1] - K[1], H[2] - K[2])
    w = (F[0] - K[0], F[1] - K[1], F[2] - K[2])
    a, b = math.sqrt(quat.dot_t(u, u)), math.sqrt(quat.dot_t(w, w))
    th = (T[0] - H[0], T[1] - H[1], T[2] - H[2])
    dist = math.sqrt(quat.dot_t(th, th))
    d = min(max(dist, abs(a - b) + 1e-6), (a + b) * (1.0 - 1e-9))
    wp = (1.0, 0.0, 0.0, 0.0)
    for j in anc:
        wp = quat.mul_t(wp, tuple(rotations[j].tolist()))
    wh = quat.mul_t(wp, tuple(rotations[h].tolist()))
    wk = quat.mul_t(wh, tuple(rotations[k].tolist()))
    wf = quat.mul_t(wk, tuple(rotations[f].tolist()))
    n = quat.cross_t(u, w)
    if math.sqrt(quat.dot_t(n, n)) > 1e-9 * a * b:
        now = math.acos(min(max(quat.dot_t(u, w) / (a * b), -1.0), 1.0))
        want = math.acos(min(max((a * a + b * b - d * d) / (2.0 * a * b), -1.0), 1.0))
        d2 = quat.from_axis_angle_t(n, want - now)
    else:
        d2 = (1.0, 0.0, 0.0, 0.0)   # a straight leg has no plane to bend in: it only turns
    w1 = quat.rotate_t(d2, w)
    f1h = (K[0] + w1[0] - H[0], K[1] + w1[1] - H[1], K[2] + w1[2] - H[2])
    d1 = quat.arc_t(f1h, th)
    d12 = quat.mul_t(d1, d2)
    rotations[h] = quat.mul_t(quat.conj_t(wp), quat.mul_t(d1, wh))
    rotations[k] = quat.mul_t(quat.conj_t(wh), quat.mul_t(d2, wk))
    rotations[f] = quat.mul_t(quat.conj_t(quat.mul_t(d12, wk)), wf)
    f2 = quat.rotate_t(d1, f1h)
    shift = (H[0] + f2[0] - F[0], H[1] + f2[1] - F[1], H[2] + f2[2] - F[2])
    for j in under_f:
        p = positions[j]
        positions[j] = (p[0] + shift[0], p[1] + shift[1], p[2] + shift[2])
    # about the hip: the thigh's joints by d1, the shin's by d1 d2 about the knee (moved by d1)
    k1 = quat.rotate_t(d1, (-u[0], -u[1], -u[2]))
    for j in under_k:
        p = positions[j].tolist()
        r = quat.rotate_t(d12, (p[0] - K[0], p[1] - K[1], p[2] - K[2]))
        positions[j] = (H[0] + k1[0] + r[0], H[1] + k1[1] + r[1], H[2] + k1[2] + r[2])
    for j in under_h:
        p = positions[j].tolist()
        r = quat.rotate_t(d1, (p[0] - H[0], p[1] - H[1], p[2] - H[2]))
        positions[j] = (H[0] + r[0], H[1] + r[1], H[2] + r[2])
    return d == dist


def frame_at(clip, t: float):
    """Pose at time ``t`` seconds by interpolating neighbouring frames.

    Root translation is interpolated linearly, joint rotations by SLERP. ``t`` is clamped
    to the clip.

    Returns
    -------
    root : np.ndarray [shape=(3,)]
    rotations : np.ndarray [shape=(J, 4)]
    """
    T = len(clip.rotations)
    x = min(max(t * clip.fps, 0.0), T - 1.0)
    i = int(x)
    j = min(i + 1, T - 1)
    a = x - i
    root = (1.0 - a) * clip.root_translation[i] + a * clip.root_translation[j]
    return root, quat.slerp(clip.rotations[i], clip.rotations[j], a)


def translations_at(clip, t: float) -> np.ndarray:
    """Local joint offsets [shape=(J, 3)] at time ``t`` seconds (linear between frames, clamped),
    the partner of :func:`frame_at` for skeletons whose joints translate; the rest offsets
    for one whose joints do not."""
    tr = local_translations(clip)
    if tr is None:
        return np.asarray(clip.offsets, dtype=float)
    x = min(max(t * clip.fps, 0.0), len(tr) - 1.0)
    i = int(x)
    a = x - i
    return (1.0 - a) * tr[i] + a * tr[min(i + 1, len(tr) - 1)]


def resample(clip, fps: float):
    """The clip at another frame rate (same duration, SLERP between frames).

    Parameters
    ----------
    clip : MotionClip-like
    fps : float

    Returns
    -------
    clip : MotionClip-like
        ``dataclasses.replace`` of the input; ``meta["frame_time"]`` is dropped (it no longer
        applies) and joint translations are resampled too.
    """
    if not fps > 0:
        raise InputError(f"clip {clip.name!r}: target fps must be positive, got {fps}")
    if abs(fps - clip.fps) < 1e-9:
        return clip
    T = len(clip.rotations)
    duration = (T - 1) / clip.fps
    n = int(np.floor(duration * fps + 1e-9)) + 1
    x = np.arange(n) * (clip.fps / fps)
    i = np.minimum(np.floor(x).astype(int), T - 1)
    j = np.minimum(i + 1, T - 1)
    a = (x - i)
    root = (1 - a)[:, None] * clip.root_translation[i] + a[:, None] * clip.root_translation[j]
    rot = quat.slerp(clip.rotations[i], clip.rotations[j], np.broadcast_to(a[:, None], (n, len(clip.joint_names))))
    meta = {k: v for k, v in (clip.meta or {}).items() if k not in ("frame_time", "translations")}
    tr = local_translations(clip)
    if tr is not None:
        tr = (1 - a)[:, None, None] * tr[i] + a[:, None, None] * tr[j]
    return dataclasses.replace(clip, root_translation=root, rotations=rot, fps=float(fps), meta=meta,
                               translations=tr)


def skeleton_difference(clip, reference, rel_tol: float = 0.02) -> list[str]:
    """Joints on which two clips' skeletons differ (empty when they are the same).

    Parameters
    ----------
    clip, reference : MotionClip-like
    rel_tol : float
        Offsets may differ by this fraction of the reference's height (bone lengths of the
        same dancer from different sessions differ by a few millimetres).

    Returns
    -------
    differences : list of str
        One human-readable line per differing joint ("missing: X", "extra: Y",
        "parent of Z: A vs B", "offset of W differs by 3.1 cm").
    """
    out = []
    names, ref = list(clip.joint_names), list(reference.joint_names)
    out += [f"missing in {clip.name!r}: {n}" for n in ref if n not in names]
    out += [f"not in {reference.name!r}: {n}" for n in names if n not in ref]
    tol = rel_tol * skeleton_height(reference)
    for n in names:
        if n not in ref:
            continue
        j, k = names.index(n), ref.index(n)
        pj = names[clip.parents[j]] if clip.parents[j] >= 0 else None
        pk = ref[reference.parents[k]] if reference.parents[k] >= 0 else None
        if pj != pk:
            out.append(f"parent of {n}: {pj} vs {pk}")
        elif k > 0:
            d = float(np.linalg.norm(np.asarray(clip.offsets[j]) - reference.offsets[k]))
            if d > tol:
                out.append(f"offset of {n} differs by {d:.3g}")
    return out


def map_to_skeleton(clip, reference, joint_map: dict | None = None):
    """Express a clip on the reference skeleton.

    Parameters
    ----------
    clip, reference : MotionClip-like
    joint_map : dict or None
        ``{clip joint name: reference joint name}``. Without it the skeletons must match
        (same joints, parents, offsets within tolerance); with it, mapped joints take the
        clip's local rotations and unmapped reference joints stay at rest. This is a joint
        map, not a retargeting: it assumes the two rigs share rest-pose orientations.

    Returns
    -------
    clip : MotionClip-like
        On the reference skeleton (its names, parents and offsets).

    Raises
    ------
    InputError
        The skeletons differ and no map was given; the message lists the differing joints.
    """
    if joint_map is None:
        diff = skeleton_difference(clip, reference)
        if diff:
            more = f" (and {len(diff) - 20} more)" if len(diff) > 20 else ""
            raise InputError(f"clip {clip.name!r} is on a different skeleton from {reference.name!r} "
                             f"and no joint map was given; differing joints: {'; '.join(diff[:20])}{more}")
        if list(clip.joint_names) == list(reference.joint_names) and np.array_equal(clip.offsets, reference.offsets):
            return clip
        joint_map = {n: n for n in clip.joint_names}
    ref = list(reference.joint_names)
    bad = [f"{a}->{b}" for a, b in joint_map.items() if a not in clip.joint_names or b not in ref]
    if bad:
        raise InputError(f"joint map for clip {clip.name!r} names joints that do not exist: {bad[:10]}")
    T = len(clip.rotations)
    rot = quat.identity((T, len(ref)))
    src_tr = local_translations(clip)
    tr = None if src_tr is None else np.broadcast_to(np.asarray(reference.offsets, dtype=float), (T, len(ref), 3)).copy()
    for a, b in joint_map.items():
        rot[:, ref.index(b)] = clip.rotations[:, clip.joint_names.index(a)]
        if tr is not None and ref.index(b) > 0:
            tr[:, ref.index(b)] = src_tr[:, clip.joint_names.index(a)]
    meta = dict(clip.meta or {})
    meta.pop("translations", None)
    meta.pop("channels", None)
    meta.pop("end_sites", None)
    for key in ("channels", "end_sites"):
        if key in (reference.meta or {}):
            meta[key] = reference.meta[key]
    return dataclasses.replace(clip, joint_names=ref, parents=np.asarray(reference.parents).copy(),
                               offsets=np.asarray(reference.offsets, dtype=float).copy(),
                               rotations=rot, meta=meta, translations=tr)
