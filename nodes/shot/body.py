"""A demo body for any skeleton: tubes swept along its joint chains, skinned smoothly.

The body is one mesh: every chain of the skeleton (a joint, its first child, that child's
first child ... ; every other child starts a new chain at its parent) is swept by a tube of
rings whose radius tapers along the chain, closed by a cap at each end. Skin weights are
smooth, not rigid: a vertex is weighted by inverse distance to its nearest bones (a bone
being the segment from a joint to its child, driven by the joint), so the skin bends over a
joint instead of breaking like bone proxies (:func:`kagura.nodes.motion.usd_io.bone_proxies`).
Like the other demo assets it is generated, deterministic and needs no file.
"""
from __future__ import annotations

import numpy as np

from kagura.nodes.usd.skel import local_matrices, world_matrices

__all__ = ["joint_chains", "tube_mesh", "smooth_weights", "demo_body"]


def joint_chains(parents) -> list[list[int]]:
    """Chains of joint indices that cover every bone once: [[0, 1, 2, ...], [2, 9, 10], ...].

    A chain follows the first child of each joint; every other child starts a chain at its
    parent, so the tubes of a limb and of the torso meet at the shared joint.
    """
    parents = np.asarray(parents)
    children = {j: [c for c in range(len(parents)) if parents[c] == j] for j in range(len(parents))}
    chains, todo = [], [(int(r), None) for r in np.flatnonzero(parents < 0)]
    while todo:
        j, start = todo.pop(0)
        chain = [start, j] if start is not None else [j]
        while children[j]:
            first, *rest = children[j]
            todo += [(c, j) for c in rest]
            chain.append(first)
            j = first
        if len(chain) > 1:
            chains.append(chain)
    return chains


def tube_mesh(polyline: np.ndarray, radii: np.ndarray, *, segments: int = 12, rings_per_bone: int = 4):
    """A closed tube along a polyline, its radius interpolated between the polyline's points.

    Parameters
    ----------
    polyline : np.ndarray [shape=(N, 3)], N >= 2
    radii : np.ndarray [shape=(N,)]
    segments : int
        Vertices per ring.
    rings_per_bone : int
        Rings per polyline segment (its end ring shared with the next).

    Returns
    -------
    points : np.ndarray [shape=(V, 3)]
    face_counts : np.ndarray [shape=(P,)]
    face_indices : np.ndarray [shape=(sum(face_counts),)], counter-clockwise seen from outside
    """
    polyline = np.asarray(polyline, dtype=np.float64)
    u = np.concatenate([np.linspace(k, k + 1, rings_per_bone, endpoint=False) for k in range(len(polyline) - 1)]
                       + [[len(polyline) - 1.0]])
    k = np.minimum(u.astype(int), len(polyline) - 2)
    t = (u - k)[:, None]
    centres = polyline[k] * (1 - t) + polyline[k + 1] * t
    r = np.asarray(radii, float)[k] * (1 - t[:, 0]) + np.asarray(radii, float)[k + 1] * t[:, 0]
    # one frame for the whole tube, carried along by parallel transport, so rings do not twist
    tangents = np.gradient(centres, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    helper = np.array([0.0, 0.0, 1.0]) if abs(tangents[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, tangents[0])
    x /= np.linalg.norm(x)
    frames = []
    for tan in tangents:
        x = x - tan * (x @ tan)
        x /= np.linalg.norm(x)
        frames.append((x, np.cross(tan, x)))
    ang = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(ang), np.sin(ang)], 1)
    pts = [c + rr * (ring[:, :1] * fx + ring[:, 1:] * fy) for c, rr, (fx, fy) in zip(centres, r, frames)]
    R, S = len(centres), segments
    points = np.vstack(pts + [centres[:1], centres[-1:]])
    start_cap, end_cap = R * S, R * S + 1
    counts, idx = [], []
    for i in range(R - 1):
        for s in range(S):
            a, b = i * S + s, i * S + (s + 1) % S
            # the ring runs counter-clockwise about the tangent: (a, b, b', a') faces outward
            idx += [a, b, b + S, a + S]
            counts.append(4)
    for s in range(S):
        idx += [start_cap, (s + 1) % S, s]
        idx += [end_cap, (R - 1) * S + s, (R - 1) * S + (s + 1) % S]
        counts += [3, 3]
    return points, np.asarray(counts, dtype=np.int32), np.asarray(idx, dtype=np.int32)


def smooth_weights(points: np.ndarray, joint_positions: np.ndarray, parents, *, influences: int = 4,
                   power: float = 4.0):
    """Skin weights by inverse distance to the bones.

    Parameters
    ----------
    points : np.ndarray [shape=(V, 3)]
    joint_positions : np.ndarray [shape=(J, 3)], rest pose, skeleton space
    parents : np.ndarray [shape=(J,)]
    influences : int
        Joints per vertex (K).
    power : float
        ``w ~ 1 / d**power`` of the distance d to a bone: higher is a sharper bend.

    Returns
    -------
    joint_indices : np.ndarray [shape=(V, K), int32]
    joint_weights : np.ndarray [shape=(V, K), float32], rows sum to 1
    """
    parents = np.asarray(parents)
    bones = [(int(p), j) for j, p in enumerate(parents) if p >= 0]
    a = joint_positions[[p for p, _ in bones]]
    b = joint_positions[[j for _, j in bones]]
    ab = b - a
    t = np.clip(np.einsum("vbc,bc->vb", points[:, None] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    d = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=2)
    # a joint's influence is its nearest bone (the segments it drives)
    J = len(parents)
    dj = np.full((len(points), J), np.inf)
    for k, (p, _) in enumerate(bones):
        dj[:, p] = np.minimum(dj[:, p], d[:, k])
    K = min(influences, J)
    idx = np.argsort(dj, axis=1)[:, :K]
    w = 1.0 / np.maximum(np.take_along_axis(dj, idx, 1), 1e-6) ** power
    w[~np.isfinite(np.take_along_axis(dj, idx, 1))] = 0.0
    w /= w.sum(1, keepdims=True)
    return idx.astype(np.int32), w.astype(np.float32)


def demo_body(joint_names, parents, rest_translations, rest_rotations=None, *, head: str = "Head",
              segments: int = 12, rings_per_bone: int = 4):
    """A tube body around a skeleton (see the module docstring).

    The head joint's chain stops at the head: the face rig rides on it instead. Radii scale
    with the skeleton's height: 7 % of it at the root, 2.5 % at the root's limbs, tapering to
    60 % at a chain's end.

    Parameters
    ----------
    joint_names : list of str [length J]; parents : np.ndarray [shape=(J,)]
    rest_translations : np.ndarray [shape=(J, 3)], parent-local
    rest_rotations : np.ndarray [shape=(J, 4)] or None
    head : str

    Returns
    -------
    dict
        ``points`` [shape=(V, 3)], ``face_counts``, ``face_indices``, ``joint_indices``
        [shape=(V, 4)], ``joint_weights`` [shape=(V, 4)].
    """
    parents = np.asarray(parents)
    pos = world_matrices(local_matrices(rest_translations, rest_rotations), parents)[:, 3, :3]
    height = max(float(np.ptp(pos[:, 1])), 1e-6)
    pts, counts, idx = [], [], []
    for chain in joint_chains(parents):
        if len(chain) > 2 and joint_names[chain[-1]] != head and head in [joint_names[j] for j in chain]:
            chain = chain[:[joint_names[j] for j in chain].index(head) + 1]
        base = 0.07 if parents[chain[0]] < 0 else 0.025
        radii = height * base * np.linspace(1.0, 0.6, len(chain))
        p, c, i = tube_mesh(pos[chain], radii, segments=segments, rings_per_bone=rings_per_bone)
        idx.append(i + sum(len(q) for q in pts))
        pts.append(p)
        counts.append(c)
    points = np.vstack(pts)
    ji, jw = smooth_weights(points, pos, parents)
    return {"points": points, "face_counts": np.concatenate(counts), "face_indices": np.concatenate(idx),
            "joint_indices": ji, "joint_weights": jw}
