"""A skinned glTF 2.0 character read into kagura's Character and MotionClip (through pygltflib).

glTF skins a vertex ``v`` of a mesh by its joints' scene transforms and inverse bind matrices
(glTF 2.0 specification, section 3.7.3 "Skins"; row ``k`` of JOINTS_0/WEIGHTS_0)::

    v' = sum_k  w_k  G[j_k]  IBM[j_k]  v

``G[j]`` being the joint node's global transform (its ancestors' included: a root node that
turns a Z-up armature into glTF's Y up is part of it). UsdSkel skins the same vertex as
``sum_k w_k A[j_k] B[j_k]^-1 p`` with the skeleton-space animated (A) and bind (B) transforms
and the mesh's bind-pose points p. Choosing skeleton space = the glTF scene (Y up), scaled to
kagura's centimetres, and

    M = G_rest[root] IBM[root],   B[j] = M IBM[j]^-1,   p = M v,   A[j] = G[j]

makes the two equal for every joint and frame (``A B^-1 p = G IBM M^-1 M v``): the rest pose
comes from the inverse bind matrices, the motion from the joints' node channels, and the
Z-up-to-Y-up turn is whatever the armature's ancestor nodes hold. kagura's skeletons have
rigid joints (rotation and translation): a uniform scale shared by every joint (an armature
scaled by 0.01) is folded into the units; other scales are refused by name.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from kagura.nodes.core import quat
from kagura.nodes.core.types import MotionClip
from kagura.runner.errors import InputError

from .types import Character

__all__ = ["read_gltf", "sample_channel", "node_matrix", "accessor"]

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def accessor(gltf, index: int, where: str = "") -> np.ndarray:
    """An accessor's elements [shape=(count, width)] (normalized integers as floats in [0, 1])."""
    a = gltf.accessors[index]
    if a.sparse is not None:
        raise InputError(f"{where}: accessor {index} is sparse, which kagura's glTF reader does not read")
    dtype = np.dtype(_COMPONENTS[a.componentType])
    width = _WIDTH[a.type]
    if a.bufferView is None:
        return np.zeros((a.count, width), dtype=np.float64)
    view = gltf.bufferViews[a.bufferView]
    data = gltf.binary_blob()
    if data is None:
        raise InputError(f"{where}: accessor {index}: its buffer could not be read")
    start = (view.byteOffset or 0) + (a.byteOffset or 0)
    stride = view.byteStride or width * dtype.itemsize
    end = start + stride * (a.count - 1) + width * dtype.itemsize
    if a.count and end > (view.byteOffset or 0) + view.byteLength:
        raise InputError(f"{where}: accessor {index} reads past its buffer view ({end} > "
                         f"{(view.byteOffset or 0) + view.byteLength} bytes)")
    # interleaved views: each element starts `stride` bytes after the previous one
    rows = np.lib.stride_tricks.as_strided(np.frombuffer(data, dtype=np.uint8, offset=start),
                                           shape=(a.count, width * dtype.itemsize), strides=(stride, 1))
    out = np.ascontiguousarray(rows).view(dtype).reshape(a.count, width)
    if a.normalized and dtype.kind in "iu":
        return out.astype(np.float64) / np.iinfo(dtype).max
    return out


def node_matrix(node) -> np.ndarray:
    """A glTF node's local transform [shape=(4, 4)] (column vectors: translation in the last column)."""
    if node.matrix is not None:
        return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T
    return _trs(node.translation, node.rotation, node.scale)


def _trs(t, r, s) -> np.ndarray:
    m = np.eye(4)
    if r is not None:
        x, y, z, w = r
        m[:3, :3] = quat.to_matrix(quat.normalize(np.array([w, x, y, z], dtype=np.float64)))
    if s is not None:
        m[:3, :3] = m[:3, :3] * np.asarray(s, dtype=np.float64)[None]
    if t is not None:
        m[:3, 3] = t
    return m


def sample_channel(times: np.ndarray, values: np.ndarray, interpolation: str, t: np.ndarray,
                   rotation: bool = False) -> np.ndarray:
    """An animation sampler evaluated at times `t` (glTF 2.0 section 3.11, appendix C).

    Parameters
    ----------
    times : np.ndarray [shape=(K,)], increasing key times in seconds
    values : np.ndarray [shape=(K, C)], or [shape=(3K, C)] for CUBICSPLINE (in-tangent, value,
        out-tangent per key); rotations as glTF stores them, (x, y, z, w)
    interpolation : "LINEAR", "STEP" or "CUBICSPLINE"
    t : np.ndarray [shape=(N,)]
    rotation : bool
        LINEAR is a spherical interpolation and the result is normalised.

    Returns
    -------
    np.ndarray [shape=(N, C)]; before the first key the first value, after the last the last.
    """
    times = np.asarray(times, dtype=np.float64).ravel()
    values = np.asarray(values, dtype=np.float64)
    cubic = interpolation == "CUBICSPLINE"
    keys = values.reshape(len(times), 3, -1)[:, 1] if cubic else values
    tc = np.clip(t, times[0], times[-1])
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(times) - 1)
    j = np.minimum(i + 1, len(times) - 1)
    span = np.where(j > i, times[j] - times[i], 1.0)
    a = np.where(j > i, (tc - times[i]) / span, 0.0)
    if interpolation == "STEP":
        out = keys[i]
    elif cubic:
        tang = values.reshape(len(times), 3, -1)
        a2, a3 = a * a, a * a * a
        out = ((2 * a3 - 3 * a2 + 1)[:, None] * keys[i] + (span * (a3 - 2 * a2 + a))[:, None] * tang[i, 2]
               + (-2 * a3 + 3 * a2)[:, None] * keys[j] + (span * (a3 - a2))[:, None] * tang[j, 0])
    elif rotation:
        wxyz = keys[:, [3, 0, 1, 2]]
        out = quat.slerp(wxyz[i], wxyz[j], a)[:, [1, 2, 3, 0]]
    else:
        out = (1 - a)[:, None] * keys[i] + a[:, None] * keys[j]
    if rotation:
        out = out / np.linalg.norm(out, axis=1, keepdims=True)
    return out


def _rigid(m: np.ndarray, names, where: str):
    """Uniform scale s, rotation R [shape=(..., J, 3, 3)] and translation of joint matrices m [shape=(..., J, 4, 4)]."""
    lin = m[..., :3, :3]
    s = np.cbrt(np.linalg.det(lin))
    rot = lin / s[..., None, None]
    err = np.abs(np.swapaxes(rot, -1, -2) @ rot - np.eye(3)).max(axis=(-1, -2))
    if (s <= 0).any() or (err > 1e-4).any():
        k = int(np.argmax(np.where(s <= 0, np.inf, err)))
        joint = names[np.unravel_index(k, err.shape)[-1]]
        raise InputError(f"{where}: joint {joint!r} has a mirror, shear or non-uniform scale "
                         f"(kagura's joints rotate and translate only)")
    return s, rot, m[..., :3, 3]


def _local(rot: np.ndarray, pos: np.ndarray, parents: np.ndarray):
    """Parent-local (w, x, y, z) rotations and translations from skeleton-space rotations
    [shape=(..., J, 3, 3)] and positions [shape=(..., J, 3)]."""
    lr, lt = rot.copy(), pos.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            rp = np.swapaxes(rot[..., p, :, :], -1, -2)
            lr[..., j, :, :] = rp @ rot[..., j, :, :]
            lt[..., j, :] = (rp @ (pos[..., j, :] - pos[..., p, :])[..., None])[..., 0]
    return quat.from_matrix(lr), lt


def _pick_head(names, head, where):
    if head:
        if head not in names:
            raise InputError(f"{where}: no joint {head!r} for the face (joints: {list(names)})")
        return head
    for n in names:
        if "head" in n.lower():
            return n
    necks = [n for n in names if "neck" in n.lower()]
    if necks:
        return necks[-1]
    raise InputError(f"{where}: no joint named like a head or neck among {list(names)}: "
                     f"name the face's joint (head=...)")


def read_gltf(path, *, skin: int = 0, animation: int | str | None = 0, head: str | None = None,
              fps: float | None = None, unit: float = 100.0, name: str | None = None):
    """A skinned glTF 2.0 character (.glb or .gltf): its body, skeleton at the bind pose, and one animation.

    Parameters
    ----------
    path : path
    skin : int
        Which skin of the file; its meshes are the body (every triangle primitive of every
        node bound to it, concatenated).
    animation : int, str or None
        An animation's index or name; None, or a file without animations: a one-frame clip
        of the bind pose.
    head : str or None
        The joint the face rides on; None: the first joint named like "head", else the last
        named like "neck".
    fps : float or None
        Frame rate of the clip the animation is sampled at; None: its keys' spacing (24 keys a
        second: 24 fps).
    unit : float
        Scene units per metre of the result: glTF is metres, kagura's characters centimetres.
    name : str or None
        Character name; None: the file's stem.

    Returns
    -------
    character : Character
        Skeleton space is the glTF scene (Y up, +Z forward) in `unit`; joints parents first.
    clip : MotionClip
        The animation on the character's joints (absolute parent-local rotations; per-frame
        translations), frame f at the animation's time f / fps.
    """
    import pygltflib

    path = Path(path)
    where = str(path)
    try:
        gltf = pygltflib.GLTF2().load(str(path))
    except Exception as e:  # pygltflib raises whatever its JSON or binary parsing hits
        raise InputError(f"{where}: not a readable glTF 2.0 file ({type(e).__name__}: {e})") from None
    if gltf is None:
        raise InputError(f"{where}: not a readable glTF 2.0 file")
    uris = [b.uri for b in gltf.buffers or [] if b.uri]
    if uris:
        # .gltf with .bin files or data: URIs: pygltflib joins them into one blob, views re-based
        try:
            with warnings.catch_warnings():
                # "will leave x.bin orphaned": about saving the file back, which kagura never does
                warnings.simplefilter("ignore", UserWarning)
                gltf.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)
        except (OSError, ValueError) as e:
            raise InputError(f"{where}: a buffer could not be read ({e})") from None
        if gltf.binary_blob() is None:
            names = [u if not u.startswith("data:") else "a data: URI" for u in uris]
            raise InputError(f"{where}: its buffers {names} could not be read (is the .bin beside the .gltf?)")
    if not gltf.skins or not 0 <= skin < len(gltf.skins):
        raise InputError(f"{where}: no skin {skin} (the file has {len(gltf.skins or [])}): kagura needs a skinned character")
    nodes = gltf.nodes
    parent_node = {c: i for i, n in enumerate(nodes) for c in (n.children or [])}
    sk = gltf.skins[skin]
    joints = list(sk.joints)
    joint_set = set(joints)

    def skel_parent(n):
        while n in parent_node:
            n = parent_node[n]
            if n in joint_set:
                return n
        return None

    def depth(n):
        return 0 if n not in parent_node else 1 + depth(parent_node[n])

    # parents first, in the skin's order where it already is (it need not be)
    order = list(range(len(joints)))
    if any(skel_parent(n) is not None and joints.index(skel_parent(n)) > k for k, n in enumerate(joints)):
        order.sort(key=lambda k: depth(joints[k]))
    nodes_in_order = [joints[k] for k in order]
    parents = np.array([-1 if skel_parent(n) is None else nodes_in_order.index(skel_parent(n))
                        for n in nodes_in_order], dtype=np.int64)
    roots = [nodes[n].name for n, p in zip(nodes_in_order, parents) if p < 0]
    if len(roots) != 1:
        raise InputError(f"{where}: skin {skin} has {len(roots)} root joints {roots}; kagura's skeletons have one")
    names = [nodes[n].name or f"joint{n}" for n in nodes_in_order]
    remap = np.empty(len(joints), dtype=np.int64)
    remap[order] = np.arange(len(joints))

    ibm = (np.tile(np.eye(4), (len(joints), 1, 1)) if sk.inverseBindMatrices is None else
           accessor(gltf, sk.inverseBindMatrices, where).reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64))
    ibm = ibm[order]

    # the root's non-joint ancestors (e.g. a Z-up armature's turn into Y up) are part of G
    above = np.eye(4)
    n = parent_node.get(nodes_in_order[0])
    while n is not None:
        above = node_matrix(nodes[n]) @ above
        n = parent_node.get(n)

    def globals_(local):
        g = np.empty_like(local)
        for j, p in enumerate(parents):
            g[..., j, :, :] = (above @ local[..., j, :, :]) if p < 0 else g[..., p, :, :] @ local[..., j, :, :]
        return g

    rest_local = np.stack([node_matrix(nodes[n]) for n in nodes_in_order])
    g_rest = globals_(rest_local)
    scale, _, _ = _rigid(g_rest, names, where)
    s0 = float(scale[0])
    if np.abs(scale / s0 - 1).max() > 1e-4:
        k = int(np.argmax(np.abs(scale / s0 - 1)))
        raise InputError(f"{where}: joint {names[k]!r} is scaled by {scale[k] / s0:.6g} relative to the root "
                         f"(kagura's joints rotate and translate only)")
    # G = G' s with G' rigid: fold the shared scale into the inverse bind matrices
    fold = np.diag([s0, s0, s0, 1.0])
    M = g_rest[0] @ ibm[0]
    bind = M @ np.linalg.inv(fold @ ibm)
    _, bind_rot, bind_pos = _rigid(bind, names, where)
    rest_q, rest_t = _local(bind_rot, bind_pos, parents)

    points, counts, indices, ji, jw = _body(gltf, skin, remap, where)
    points = (points @ M[:3, :3].T + M[:3, 3]) * unit
    rest_t = rest_t * unit
    character = Character(
        name=name or path.stem, joint_names=names, parents=parents, rest_translations=rest_t,
        rest_rotations=rest_q, points=points, face_counts=counts, face_indices=indices, joint_indices=ji,
        joint_weights=jw, head=_pick_head(names, head, where), meters_per_unit=1.0 / unit,
        meta={"source": path.name, "format": "glTF 2.0", "skin": skin, "joint_nodes": nodes_in_order})

    anim, times, clip_fps, label, ignored = _animation_locals(gltf, animation, nodes_in_order, rest_local, fps, where)
    g = globals_(anim)
    s, rot, pos = _rigid(g, names, where)
    if np.abs(s / s0 - 1).max() > 1e-3:
        k = np.unravel_index(int(np.argmax(np.abs(s / s0 - 1))), s.shape)
        raise InputError(f"{where}: joint {names[k[1]]!r} scales by {s[k] / s0:.6g} at {times[k[0]]:.4f} s "
                         f"(kagura's joints rotate and translate only)")
    q, t = _local(rot, pos, parents)
    clip = MotionClip(name=f"{name or path.stem}_{label}", joint_names=names,
                      parents=parents, offsets=rest_t.copy(), root_translation=t[:, 0] * unit,
                      rotations=quat.make_continuous(q, axis=0), fps=clip_fps, translations=t * unit,
                      meta={"source": path.name, "units": "cm" if unit == 100.0 else f"1/{unit:g} m",
                            "ignored_channels": ignored})
    return character, clip


def _body(gltf, skin, remap, where):
    """Every triangle primitive of the nodes bound to `skin`, one mesh."""
    pts, counts, idx, ji, jw = [], [], [], [], []
    for node in gltf.nodes:
        if node.skin != skin or node.mesh is None:
            continue
        for k, prim in enumerate(gltf.meshes[node.mesh].primitives):
            here = f"{where}: mesh {gltf.meshes[node.mesh].name or node.mesh} primitive {k}"
            if prim.mode not in (None, 4):
                raise InputError(f"{here}: mode {prim.mode} is not triangles")
            at = prim.attributes
            if at.JOINTS_0 is None or at.WEIGHTS_0 is None:
                raise InputError(f"{here}: no JOINTS_0/WEIGHTS_0 skin weights")
            p = accessor(gltf, at.POSITION, here).astype(np.float64)
            tri = (np.arange(len(p)) if prim.indices is None else accessor(gltf, prim.indices, here).ravel())
            if len(tri) % 3 or (len(tri) and (tri.max() >= len(p))):
                raise InputError(f"{here}: {len(tri)} indices are not whole triangles of its {len(p)} vertices")
            j = accessor(gltf, at.JOINTS_0, here).astype(np.int64)
            w = accessor(gltf, at.WEIGHTS_0, here).astype(np.float64)
            if j.max() >= len(remap):
                raise InputError(f"{here}: joint index {j.max()} past the skin's {len(remap)} joints")
            total = w.sum(1, keepdims=True)
            if (total <= 0).any():
                raise InputError(f"{here}: vertex {int(np.flatnonzero(total[:, 0] <= 0)[0])} has no skin weight")
            idx.append(tri.astype(np.int64) + sum(len(q) for q in pts))
            pts.append(p)
            counts.append(np.full(len(tri) // 3, 3, dtype=np.int32))
            ji.append(remap[j].astype(np.int32))
            jw.append((w / total).astype(np.float32))
    if not pts:
        raise InputError(f"{where}: no mesh is bound to skin {skin}")
    return (np.vstack(pts), np.concatenate(counts), np.concatenate(idx).astype(np.int32), np.vstack(ji),
            np.vstack(jw))


def _animation_locals(gltf, animation, joint_nodes, rest_local, fps, where):
    """One animation sampled at `fps`: the joints' local matrices [shape=(T, J, 4, 4)], the times
    [shape=(T,)], the fps, the animation's name and the channels left out (not on a joint, or morph weights)."""
    anims = gltf.animations or []
    if animation is None or not anims:
        return rest_local[None], np.zeros(1), float(fps or 30.0), "bind_pose", []
    if isinstance(animation, str):
        found = [k for k, a in enumerate(anims) if a.name == animation]
        if not found:
            raise InputError(f"{where}: no animation {animation!r} (it has {[a.name for a in anims]})")
        animation = found[0]
    if not 0 <= animation < len(anims):
        raise InputError(f"{where}: no animation {animation} (it has {len(anims)})")
    anim = anims[animation]
    chans, ignored, t_max, spacing = {}, [], 0.0, []
    for c in anim.channels:
        node = c.target.node
        if node not in joint_nodes or c.target.path not in ("translation", "rotation", "scale"):
            ignored.append(f"{gltf.nodes[node].name if node is not None else '?'}.{c.target.path}")
            continue
        smp = anim.samplers[c.sampler]
        keys = accessor(gltf, smp.input, where).ravel().astype(np.float64)
        if len(keys) == 0 or np.any(np.diff(keys) <= 0):
            raise InputError(f"{where}: animation {animation} sampler {c.sampler}: key times not increasing")
        chans[(node, c.target.path)] = (keys, accessor(gltf, smp.output, where), smp.interpolation or "LINEAR")
        t_max = max(t_max, float(keys[-1]))
        spacing.append(np.median(np.diff(keys)) if len(keys) > 1 else np.inf)
    if fps is None:
        step = min(spacing) if spacing else np.inf
        fps = float(np.round(1.0 / step)) if np.isfinite(step) and abs(1.0 / step - np.round(1.0 / step)) < 0.01 \
            else (1.0 / step if np.isfinite(step) else 30.0)
    times = np.arange(int(np.floor(t_max * fps + 1e-4)) + 1) / fps
    local = np.broadcast_to(rest_local, (len(times),) + rest_local.shape).copy()
    for j, node in enumerate(joint_nodes):
        n = gltf.nodes[node]
        if n.matrix is not None and any((node, p) in chans for p in ("translation", "rotation", "scale")):
            raise InputError(f"{where}: joint {n.name!r} is animated but has a matrix (glTF allows TRS only)")
        trs = []
        for p, rest in (("translation", n.translation or [0, 0, 0]), ("rotation", n.rotation or [0, 0, 0, 1]),
                        ("scale", n.scale or [1, 1, 1])):
            if (node, p) in chans:
                keys, vals, interp = chans[(node, p)]
                trs.append(sample_channel(keys, vals, interp, times, rotation=p == "rotation"))
            else:
                trs.append(np.tile(np.asarray(rest, dtype=np.float64), (len(times), 1)))
        if any((node, p) in chans for p in ("translation", "rotation", "scale")):
            local[:, j] = [_trs(a, b, c) for a, b, c in zip(*trs)]
    return local, times, fps, anim.name or f"animation{animation}", ignored
