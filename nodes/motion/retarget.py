"""Retargeting a dance onto another skeleton through skeleton profiles (issue 13).

A *profile* (``profiles/*.yaml``: CMU, Bandai Namco, Mixamo, Cesium Man, kagura's demo rig) names a skeleton's
joints by role (hips, spine, chest, neck, head, and per side shoulder, upper/lower arm, hand,
upper/lower leg, foot, toe) and lists its feet, toes and hands. Retargeting copies *bone
directions*, not local rotations: each mapped target bone is swung, in world space, onto the
direction the source's bone points at that frame. So rest poses may differ (T-pose against
A-pose, other joint axes): only where the bones point is taken from the source. The hips get
a whole orientation from two directions (the hips' lateral axis and the line to the chest).
The root path is scaled by the ratio of leg lengths and put on the floor the target stands on.

Not in the seed (its dances were all captured on one rig). Twist about a bone is not carried
(a swing is the shortest rotation between two directions), and unmapped target joints stay at
rest.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from .skeleton import clip_positions, forward_kinematics

__all__ = ["PROFILE_DIR", "BONES", "load_profile", "profiles", "spelled_for", "with_prefix", "detect_profile", "swing", "leg_length",
           "lowest_foot_height", "resolve_profiles", "retarget", "bone_direction_error"]

PROFILE_DIR = Path(__file__).with_name("profiles")

#: (joint role, child role whose direction the joint's bone follows)
BONES = [("spine", "chest"), ("chest", "neck"), ("neck", "head")] + [
    (f"{s}_{a}", f"{s}_{b}") for s in "lr" for a, b in (
        ("shoulder", "upper_arm"), ("upper_arm", "lower_arm"), ("lower_arm", "hand"),
        ("upper_leg", "lower_leg"), ("lower_leg", "foot"), ("foot", "toe"))]
ROLES = ["hips", "spine", "chest", "neck", "head"] + [
    f"{s}_{p}" for s in "lr" for p in ("shoulder", "upper_arm", "lower_arm", "hand", "upper_leg", "lower_leg",
                                       "foot", "toe")]


def load_profile(path_or_name) -> dict:
    """A skeleton profile from a YAML file, or by name from ``profiles/``.

    Returns
    -------
    profile : dict
        ``name``, ``joints`` ({role: joint name}, every role of :data:`ROLES`), ``feet``,
        ``toes``, ``hands`` (joint names).

    Raises
    ------
    InputError
        Unknown name (listing the known ones), a missing role or list, naming the file.
    """
    import yaml

    p = Path(path_or_name)
    if not p.suffix:
        p = PROFILE_DIR / f"{path_or_name}.yaml"
        if not p.is_file():
            raise InputError(f"no skeleton profile {path_or_name!r}; profiles: {', '.join(profiles())}")
    doc = yaml.safe_load(p.read_text()) or {}
    missing = [r for r in ROLES if r not in (doc.get("joints") or {})]
    missing += [k for k in ("feet", "toes", "hands") if not doc.get(k)]
    if missing:
        raise InputError(f"{p}: skeleton profile lacks {', '.join(missing)}")
    prefixes = doc.get("prefixes", [""])
    if not isinstance(prefixes, list) or not all(isinstance(x, str) for x in prefixes) or not prefixes:
        raise InputError(f"{p}: `prefixes` must be a list of strings (joint-name spellings, e.g. 'mixamorig:')")
    return {"name": str(doc.get("name", p.stem)), "joints": {r: str(doc["joints"][r]) for r in ROLES},
            "feet": [str(n) for n in doc["feet"]], "toes": [str(n) for n in doc["toes"]],
            "hands": [str(n) for n in doc["hands"]], "prefixes": prefixes}


def with_prefix(profile: dict, prefix: str) -> dict:
    """The profile with every joint name spelled with `prefix` (a skeleton's namespace)."""
    if not prefix:
        return profile
    add = lambda names: [prefix + n for n in names]  # noqa: E731
    return {**profile, "joints": {r: prefix + n for r, n in profile["joints"].items()}, "feet": add(profile["feet"]),
            "toes": add(profile["toes"]), "hands": add(profile["hands"]), "prefixes": [prefix]}


def profiles() -> list[str]:
    """Names of the profiles shipped in ``profiles/``."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml"))


def spelled_for(profile: dict, joint_names) -> dict:
    """The profile spelled with whichever of its ``prefixes`` the skeleton's joint names use
    (unchanged when none fits: the caller's check then names the missing joints)."""
    names = set(joint_names)
    for prefix in profile["prefixes"]:
        spelled = with_prefix(profile, prefix)
        if set(spelled["joints"].values()) <= names:
            return spelled
    return profile


def detect_profile(joint_names) -> dict | None:
    """The shipped profile whose joints a skeleton has (None when none fits)."""
    names = set(joint_names)
    for n in profiles():
        prof = spelled_for(load_profile(n), names)
        if set(prof["joints"].values()) <= names:
            return prof
    return None


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking direction ``a`` onto direction ``b``.

    Parameters
    ----------
    a, b : np.ndarray [shape=(..., 3)]
        Need not be unit length.

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]
        wxyz; for opposite directions a half turn about an axis perpendicular to ``a``.
    """
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):
        # any axis perpendicular to a: a x (x or z axis, whichever is less parallel)
        alt = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]))
        perp = np.cross(a, alt)
        v = np.where(opposite[..., None], perp / np.linalg.norm(perp, axis=-1, keepdims=True), v)
        w = np.where(opposite[..., None], 0.0, w)
    return quat.normalize(np.concatenate([w, v], axis=-1))


def _frame(lateral: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation matrices [shape=(..., 3, 3)] whose columns are lateral, up (made orthogonal), their cross."""
    x = lateral / np.linalg.norm(lateral, axis=-1, keepdims=True)
    y = up - np.sum(up * x, axis=-1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def leg_length(positions: np.ndarray, idx: dict) -> float:
    """Mean over both legs of upper leg -> lower leg -> foot (bone lengths do not depend on the
    rest pose; the median over frames for skeletons whose joints translate).

    Parameters
    ----------
    positions : np.ndarray [shape=(T, J, 3)]
    idx : dict
        {role: joint index}.
    """
    total = 0.0
    for s in "lr":
        a, b, c = (idx[f"{s}_{p}"] for p in ("upper_leg", "lower_leg", "foot"))
        total += np.median(np.linalg.norm(positions[:, b] - positions[:, a], axis=-1)
                           + np.linalg.norm(positions[:, c] - positions[:, b], axis=-1))
    return float(total / 2)


def lowest_foot_height(positions: np.ndarray, feet, percentile: float = 5.0) -> float:
    """Where a skeleton's feet meet the floor: the given percentile over frames of the lowest
    foot or toe joint's height (a low percentile, not the minimum: a mocap foot dips through the
    floor in single frames).

    Parameters
    ----------
    positions : np.ndarray [shape=(T, J, 3)]
    feet : list of int
    """
    return float(np.percentile(positions[:, feet, 1].min(axis=1), percentile))


def _indices(prof: dict, joint_names, what: str) -> dict:
    names = list(joint_names)
    missing = [n for n in prof["joints"].values() if n not in names]
    if missing:
        raise InputError(f"{what} lacks joints of skeleton profile {prof['name']!r}: {', '.join(missing[:8])}")
    return {r: names.index(n) for r, n in prof["joints"].items()}


def resolve_profiles(clip, target, source_profile=None, target_profile=None) -> tuple[dict, dict]:
    """The source and target skeleton profiles of a retargeting: each given one (a profile, or
    a name or path spelled for the clip's joints, :func:`spelled_for`), else detected.

    Parameters
    ----------
    clip, target : MotionClip-like
        The source dance and a clip on the target skeleton.
    source_profile, target_profile : dict, str, Path or None

    Returns
    -------
    source, target : dict

    Raises
    ------
    InputError
        No profile fits one of the skeletons: names the clip, its first joints and the shipped
        profiles.
    """
    profs = []
    for prof, c, what in ((source_profile, clip, "source"), (target_profile, target, "target")):
        if prof is None:
            prof = detect_profile(c.joint_names)
            if prof is None:
                raise InputError(f"clip {c.name!r} ({what}): no skeleton profile fits its joints "
                                 f"({', '.join(list(c.joint_names)[:6])} ...); profiles: {', '.join(profiles())}; "
                                 f"give one (nodes/motion/profiles/*.yaml)")
        elif isinstance(prof, (str, Path)):
            prof = spelled_for(load_profile(prof), c.joint_names)
        profs.append(prof)
    return profs[0], profs[1]


def retarget(clip, target, source_profile=None, target_profile=None, floor_height: float | None = None,
             scale: float | None = None):
    """Put ``clip``'s motion on ``target``'s skeleton by bone directions.

    Parameters
    ----------
    clip : MotionClip-like
        The source dance.
    target : MotionClip-like
        A clip on the target skeleton (its joints, parents and offsets are used; when
        ``floor_height`` is None its feet give the floor).
    source_profile, target_profile : dict, str or None
        Profiles (:func:`load_profile`) or names; None detects them from the joint names.
    floor_height : float or None
        Height the lowest foot or toe joint has on the floor (:func:`lowest_foot_height`);
        None: the target clip's.
    scale : float or None
        Root path scale; None: target leg length / source leg length.

    Returns
    -------
    clip : MotionClip-like
        On the target skeleton (no per-joint translations), ``meta["retarget"]``: source and
        target profiles, scale, floor height.

    Raises
    ------
    InputError
        No profile fits one of the skeletons (naming it and the shipped profiles), or a given
        profile's joints are missing.
    """
    sp, tp = resolve_profiles(clip, target, source_profile, target_profile)
    si = _indices(sp, clip.joint_names, f"clip {clip.name!r}")
    ti = _indices(tp, target.joint_names, f"clip {target.name!r}")
    src = clip_positions(clip)                                   # (T, Js, 3)
    T = len(src)
    J = len(target.joint_names)
    parents = np.asarray(target.parents)
    offsets = np.asarray(target.offsets, dtype=float)
    _, rest = forward_kinematics(parents, offsets, np.zeros(3), quat.identity((J,)))
    if scale is None:
        scale = leg_length(rest[None], ti) / leg_length(src, si)

    def lateral_up(p, idx):
        hip = 0.5 * (p[..., idx["l_upper_leg"], :] + p[..., idx["r_upper_leg"], :])
        return p[..., idx["r_upper_leg"], :] - p[..., idx["l_upper_leg"], :], p[..., idx["chest"], :] - hip

    # the hips: the rotation taking the target's rest frame onto the source's frame now
    h = ti["hips"]
    r_src = _frame(*lateral_up(src, si))
    r_rest = _frame(*lateral_up(rest, ti))
    hips_world = quat.from_matrix(r_src @ np.swapaxes(r_rest, -1, -2)[None])   # (T, 4)
    world = np.broadcast_to(quat.identity(), (T, J, 4)).copy()
    local = quat.identity((T, J))
    # the first bone of a joint wins: a rig without clavicles maps its shoulders to the chest,
    # which follows the chest -> neck line, not an arm
    bone_of = {}
    for a, b in BONES:
        bone_of.setdefault(ti[a], (si[a], si[b], ti[b]))
    for j in range(J):
        p = int(parents[j])
        pw = world[:, p] if p >= 0 else quat.identity((T,))
        if j == h:
            world[:, j] = hips_world
        elif j in bone_of:
            sa, sb, tb = bone_of[j]
            # the target bone's direction if this joint were at rest under its parent now (joints
            # between it and the bone's end are unmapped, so at rest), swung onto the source's
            rest_dir = rest[tb] - rest[j]
            now = quat.rotate(pw, np.broadcast_to(rest_dir, (T, 3)))
            world[:, j] = quat.mul(swing(now, src[:, sb] - src[:, sa]), pw)
        else:
            world[:, j] = pw
        local[:, j] = quat.mul(quat.inv(pw), world[:, j])
    # the root path: the source's hips, scaled; joints above the hips at rest
    hips_src = src[:, si["hips"]] * scale
    root = hips_src - (rest[h] - rest[0])
    out = dataclasses.replace(
        clip, joint_names=list(target.joint_names), parents=parents.copy(), offsets=offsets.copy(),
        root_translation=root, rotations=quat.normalize(local), translations=None,
        meta={k: v for k, v in (clip.meta or {}).items() if k not in ("translations", "channels", "end_sites")})
    feet = [list(target.joint_names).index(n) for n in tp["feet"] + tp["toes"]]
    _, pos = forward_kinematics(parents, offsets, root, out.rotations)
    if floor_height is None:
        floor_height = lowest_foot_height(clip_positions(target), feet)
    root = root + np.array([0.0, floor_height - lowest_foot_height(pos, feet), 0.0])
    for key in ("channels", "end_sites"):
        if key in (target.meta or {}):
            out.meta[key] = target.meta[key]
    out.meta["retarget"] = {"source_profile": sp["name"], "target_profile": tp["name"], "scale": float(scale),
                            "floor_height": float(floor_height)}
    return dataclasses.replace(out, root_translation=root)


def bone_direction_error(source, retargeted, source_profile, target_profile) -> np.ndarray:
    """Angle in degrees between each mapped bone of the source and of the retargeted clip, per frame.

    Returns
    -------
    angles : np.ndarray [shape=(T, len(BONES))]
    """
    sp, tp = (spelled_for(load_profile(p), c.joint_names) if isinstance(p, (str, Path)) else p
              for p, c in ((source_profile, source), (target_profile, retargeted)))
    si = _indices(sp, source.joint_names, "source")
    ti = _indices(tp, retargeted.joint_names, "retargeted")
    ps, pt = clip_positions(source), clip_positions(retargeted)
    out = []
    for a, b in BONES:
        u = ps[:, si[b]] - ps[:, si[a]]
        v = pt[:, ti[b]] - pt[:, ti[a]]
        c = np.sum(u * v, axis=-1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
        out.append(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
    return np.stack(out, axis=-1)
