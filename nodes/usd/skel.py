"""The one UsdSkel writer of kagura: blendshape faces and skeletal bodies alike.

It writes what ../shared/notes/usd_and_blender.md found DCCs (Blender, usdview) need to import
a character with everything animated::

    /<Root>                      SkelRoot, default prim, KaguraProvenanceAPI
        Skeleton                 joints, bindTransforms, restTransforms, BindingAPI
                                 (skel:animationSource -> Animation)
        Animation                SkelAnimation: translations, rotations, scales,
                                 blendShapes, blendShapeWeights (time-sampled)
        <Mesh>                   Mesh with BindingAPI applied: skel:skeleton,
                                 joint indices/weights primvars, geomBindTransform,
                                 skel:blendShapes + skel:blendShapeTargets
            <shape> ...          BlendShape prims (offsets, optional pointIndices)

A shot splits this into layers (:mod:`kagura.nodes.shot.performer`): the rig is this stage
without an Animation, and :func:`write_animation_layer` writes ``/<Root>/Animation`` alone
(joint channels, blendshape channels or both) for USD to compose over it. Channels held at
rest are written once as default values, not sampled per frame. :func:`skinned_points` is
UsdSkel's own deformation of a bound mesh, the reference a DCC import is checked against.

Conventions: quaternions are numpy (w, x, y, z); USD matrices are row-vector (translation in
the last row); one time code per frame, timeCodesPerSecond = fps; time code of frame f is
``start + f``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .stage import apply_music, new_stage, save_stage

__all__ = ["Skeleton", "SkinnedMesh", "SkelAnimation", "write_skel_stage", "write_animation_layer",
           "define_animation", "apply_music_dict", "skinned_points", "joint_paths",
           "local_matrices", "world_matrices", "valid_identifier"]


def valid_identifier(name: str) -> str:
    """A USD-legal prim/joint name for `name` (invalid characters become _)."""
    from pxr import Tf

    return Tf.MakeValidIdentifier(str(name))


@dataclass
class Skeleton:
    """A joint hierarchy at rest.

    names : list[str] [length J]; parents : np.ndarray [shape=(J,)], -1 for roots, parents first
    rest_translations : np.ndarray [shape=(J, 3)], parent-local
    rest_rotations : np.ndarray [shape=(J, 4)] or None, parent-local (w, x, y, z); None = identity
    """

    names: list
    parents: np.ndarray
    rest_translations: np.ndarray
    rest_rotations: np.ndarray | None = None


@dataclass
class SkinnedMesh:
    """A polygon mesh bound to the skeleton, with optional blendshapes.

    points : np.ndarray [shape=(V, 3)]
    face_counts : np.ndarray [shape=(P,)]; face_indices : np.ndarray [shape=(sum(face_counts),)]
    joint_indices, joint_weights : np.ndarray [shape=(V, K)] (K influences per vertex), or
        None to bind every vertex rigidly to `rigid_joint`
    blendshape_names : list[str] [length S]; blendshape_offsets : np.ndarray [shape=(S, V, 3)]
    face_primvars : {name: np.ndarray [shape=(P,)]} written as uniform int/float primvars
    """

    name: str
    points: np.ndarray
    face_counts: np.ndarray
    face_indices: np.ndarray
    joint_indices: np.ndarray | None = None
    joint_weights: np.ndarray | None = None
    rigid_joint: int = 0
    blendshape_names: list = field(default_factory=list)
    blendshape_offsets: np.ndarray | None = None
    sparse_blendshapes: bool = False
    face_primvars: dict = field(default_factory=dict)
    display_color: tuple | None = None


@dataclass
class SkelAnimation:
    """Time-sampled joint transforms and blendshape weights, one sample per frame.

    translations : np.ndarray [shape=(T, J, 3)] or None (rest translations held)
    rotations : np.ndarray [shape=(T, J, 4)] (w, x, y, z) or None (rest rotations held)
    scales : np.ndarray [shape=(T, J, 3)] or None (ones)
    blendshape_names : list[str]; blendshape_weights : np.ndarray [shape=(T, S)]
    """

    n_frames: int
    translations: np.ndarray | None = None
    rotations: np.ndarray | None = None
    scales: np.ndarray | None = None
    blendshape_names: list = field(default_factory=list)
    blendshape_weights: np.ndarray | None = None


def joint_paths(names, parents) -> list[str]:
    """UsdSkel joint paths ("root/spine/head") from names and parent indices (parents first)."""
    names = [valid_identifier(n) for n in names]
    paths = []
    for j, p in enumerate(np.asarray(parents)):
        if p >= j:
            raise ValueError(f"joint {j} ({names[j]}) comes before its parent {p}: order parents first")
        paths.append(names[j] if p < 0 else f"{paths[p]}/{names[j]}")
    return paths


def _quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 3, 3) column-vector rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def local_matrices(translations: np.ndarray, rotations: np.ndarray | None) -> np.ndarray:
    """USD (row-vector) 4x4 matrices [shape=(..., 4, 4)] from translations (..., 3) and wxyz quats."""
    t = np.asarray(translations, dtype=np.float64)
    m = np.zeros(t.shape[:-1] + (4, 4))
    m[..., :3, :3] = np.eye(3) if rotations is None else np.swapaxes(_quat_to_rotmat(rotations), -1, -2)
    m[..., 3, :3] = t
    m[..., 3, 3] = 1.0
    return m


def world_matrices(local: np.ndarray, parents) -> np.ndarray:
    """Skeleton-space matrices [shape=(..., J, 4, 4)] from parent-local ones (row-vector: child @ parent)."""
    world = np.empty_like(local)
    for j, p in enumerate(np.asarray(parents)):
        world[..., j, :, :] = local[..., j, :, :] if p < 0 else local[..., j, :, :] @ world[..., p, :, :]
    return world


def _xyzw(q: np.ndarray) -> np.ndarray:
    # Vt.QuatfArray.FromNumpy reads (x, y, z, w): Gf stores the imaginary part first.
    q = np.asarray(q, dtype=np.float32)
    return np.ascontiguousarray(q[..., [1, 2, 3, 0]])


def write_skel_stage(path, *, skeleton: Skeleton, meshes=(), animation: SkelAnimation | None = None,
                     fps: float = 30.0, start: float = 0.0, meters_per_unit: float = 0.01,
                     root: str = "Character", provenance: dict | None = None, music: dict | None = None,
                     regions: dict | None = None):
    """Write a skinned character (and its animation) as one UsdSkel stage, atomically.

    Parameters
    ----------
    path : str or Path
        .usda or .usdc file to write.
    skeleton : Skeleton
    meshes : sequence of SkinnedMesh
    animation : SkelAnimation, optional
        Without one the stage holds the rest pose (a rig).
    fps : float
        timeCodesPerSecond.
    provenance : dict, optional
        From kagura.runner.provenance(); stamped as KaguraProvenanceAPI on the SkelRoot.
    music : dict, optional
        ``{"bpm": ..., "beat_times": [...], "downbeat_times": [...], "source": ...}`` applied as
        KaguraMusicAPI on the SkelRoot.
    regions : dict, optional
        ``{"mesh": name, "names": [...], "depth": d}``: KaguraRegionsAPI on that mesh (its
        per-face indices go in SkinnedMesh.face_primvars["kagura:region"]).

    Returns
    -------
    pathlib.Path
    """
    from pxr import Gf, Sdf, UsdGeom, UsdSkel, Vt

    n_frames = animation.n_frames if animation is not None else 1
    stage, root_prim = new_stage(fps=fps, start=start, end=start + max(n_frames - 1, 0),
                                 meters_per_unit=meters_per_unit, root=valid_identifier(root), root_type="SkelRoot")
    root_path = root_prim.GetPath()
    parents = np.asarray(skeleton.parents, dtype=np.int64)
    paths = joint_paths(skeleton.names, parents)
    n_joints = len(paths)
    rest_local = local_matrices(skeleton.rest_translations, skeleton.rest_rotations)
    bind_world = world_matrices(rest_local, parents)

    skel = UsdSkel.Skeleton.Define(stage, root_path.AppendChild("Skeleton"))
    skel.CreateJointsAttr(Vt.TokenArray(paths))
    skel.CreateJointNamesAttr(Vt.TokenArray([p.rsplit("/", 1)[-1] for p in paths]))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(bind_world)))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(rest_local)))
    skel_binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())

    for mesh in meshes:
        _write_mesh(stage, root_path, skel, mesh, n_joints, regions)

    if animation is not None:
        anim = define_animation(stage, root_path.AppendChild("Animation"), animation, skeleton=skeleton, start=start)
        skel_binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    if music:
        apply_music_dict(root_prim, music)
    return save_stage(stage, path, provenance)


def write_animation_layer(path, *, animation: SkelAnimation, skeleton: Skeleton | None = None,
                          joints: bool = True, blendshapes: bool = True, bind: bool = False, fps: float = 30.0,
                          start: float = 0.0, meters_per_unit: float = 0.01, root: str = "Character",
                          provenance: dict | None = None, music: dict | None = None):
    """Write an animation-only layer: ``/<root>/Animation`` and nothing of the rig.

    The layer is meant to be composed over a rig written by :func:`write_skel_stage` (with no
    animation) under the same root name: referenced together, USD merges the layers' opinions
    on ``/<root>/Animation``, so joint motion and blendshape weights can live in separate
    layers that an artist swaps one at a time. With `bind`, the layer also points the rig's
    Skeleton at this animation (``skel:animationSource``, an ``over``: the Skeleton itself
    is the rig's). KaguraMusicAPI goes on the animation prim.

    Parameters
    ----------
    path : str or Path
    animation : SkelAnimation
    skeleton : Skeleton
        Needed when `joints`.
    joints, blendshapes, bind : bool
    fps, start : float
        timeCodesPerSecond and the time code of frame 0.

    Returns
    -------
    pathlib.Path
    """
    from pxr import UsdSkel

    stage, root_prim = new_stage(fps=fps, start=start, end=start + max(animation.n_frames - 1, 0),
                                 meters_per_unit=meters_per_unit, root=valid_identifier(root), root_type="SkelRoot")
    anim = define_animation(stage, root_prim.GetPath().AppendChild("Animation"), animation, skeleton=skeleton,
                            start=start, joints=joints, blendshapes=blendshapes)
    if bind:
        over = stage.OverridePrim(root_prim.GetPath().AppendChild("Skeleton"))
        UsdSkel.BindingAPI(over).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    if music:
        apply_music_dict(anim.GetPrim(), music)
    return save_stage(stage, path, provenance)


def apply_music_dict(prim, music: dict) -> None:
    """KaguraMusicAPI from a music dict (``bpm``, ``beat_times``, ``downbeat_times``, ``source``)."""
    apply_music(prim, bpm=music.get("bpm", 0.0), beat_times=music.get("beat_times", ()),
                downbeat_times=music.get("downbeat_times", ()), source=music.get("source", ""))


def define_animation(stage, prim_path, animation: SkelAnimation, *, skeleton: Skeleton | None = None,
                     start: float = 0.0, joints: bool = True, blendshapes: bool = True):
    """Define a SkelAnimation at `prim_path`: its joint channels, its blendshape channels, or both.

    A channel held constant (None in `animation`: the rest translations or rotations, unit
    scales) is written once as the attribute's default value, not as one sample per frame:
    UsdSkel reads it the same at every time and the file stays a fraction of the size.

    Parameters
    ----------
    prim_path : Sdf.Path or str
    animation : SkelAnimation
    skeleton : Skeleton
        The joints the animation drives (needed when `joints`).
    joints, blendshapes : bool
        Write the joint transforms, the blendshape weights. An animation layer of a shot
        writes one part each, and USD composes both parts onto one SkelAnimation prim.

    Returns
    -------
    UsdSkel.Animation
    """
    from pxr import UsdSkel, Vt

    anim = UsdSkel.Animation.Define(stage, prim_path)
    T = animation.n_frames
    if joints:
        if skeleton is None:
            raise ValueError("define_animation: the joint channels need the skeleton")
        paths = joint_paths(skeleton.names, skeleton.parents)
        J = len(paths)
        anim.CreateJointsAttr(Vt.TokenArray(paths))
        rest_q = (np.tile([1.0, 0, 0, 0], (J, 1)) if skeleton.rest_rotations is None
                  else np.asarray(skeleton.rest_rotations))
        for what, values, rest, width, make in (
                ("translations", animation.translations, skeleton.rest_translations, 3,
                 lambda a: Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32))),
                ("rotations", animation.rotations, rest_q, 4, lambda a: Vt.QuatfArray.FromNumpy(_xyzw(a))),
                ("scales", animation.scales, np.ones((J, 3)), 3,
                 lambda a: Vt.Vec3hArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float16)))):
            attr = getattr(anim, f"Create{what.capitalize()}Attr")()
            if values is None:
                attr.Set(make(np.asarray(rest)))
                continue
            _check_shape(f"animation {what}", values, (T, J, width))
            values = np.asarray(values)
            for f in range(T):
                attr.Set(make(values[f]), start + f)
    if blendshapes and animation.blendshape_names:
        w = np.ascontiguousarray(animation.blendshape_weights, dtype=np.float32)
        _check_shape("blendshape weights", w, (T, len(animation.blendshape_names)))
        anim.CreateBlendShapesAttr(Vt.TokenArray([valid_identifier(n) for n in animation.blendshape_names]))
        a_w = anim.CreateBlendShapeWeightsAttr()
        for f in range(T):
            a_w.Set(Vt.FloatArray.FromNumpy(w[f]), start + f)
    return anim


def _check_shape(what, arr, shape):
    if tuple(np.shape(arr)) != tuple(shape):
        raise ValueError(f"{what}: expected shape {tuple(shape)}, got {tuple(np.shape(arr))}")


def _write_mesh(stage, root_path, skel, mesh: SkinnedMesh, n_joints: int, regions):
    from pxr import Gf, Sdf, UsdGeom, UsdSkel, Vt

    pts = np.ascontiguousarray(mesh.points, dtype=np.float32)
    V = len(pts)
    prim_path = root_path.AppendChild(valid_identifier(mesh.name))
    geom = UsdGeom.Mesh.Define(stage, prim_path)
    geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(mesh.face_counts, dtype=np.int32)))
    geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(mesh.face_indices, dtype=np.int32)))
    # subdivision off: kagura's meshes are the final cage, and a DCC that subdivides would
    # no longer match kagura's own deformation
    geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    lo, hi = pts.min(0), pts.max(0)
    if mesh.blendshape_offsets is not None and len(mesh.blendshape_names):
        moved = pts[None] + np.asarray(mesh.blendshape_offsets, dtype=np.float32)
        lo, hi = np.minimum(lo, moved.min((0, 1))), np.maximum(hi, moved.max((0, 1)))
    geom.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    if mesh.display_color is not None:
        geom.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*mesh.display_color)]))
    pv_api = UsdGeom.PrimvarsAPI(geom)
    for name, values in mesh.face_primvars.items():
        values = np.asarray(values)
        if len(values) != len(mesh.face_counts):
            raise ValueError(f"face primvar {name}: {len(values)} values for {len(mesh.face_counts)} faces")
        if np.issubdtype(values.dtype, np.integer):
            pv = pv_api.CreatePrimvar(name, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform)
            pv.Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(values, dtype=np.int32)))
        else:
            pv = pv_api.CreatePrimvar(name, Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.uniform)
            pv.Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(values, dtype=np.float32)))
    if regions and regions.get("mesh") == mesh.name:
        from .stage import register_schemas

        register_schemas()
        geom.GetPrim().ApplyAPI("KaguraRegionsAPI")
        geom.GetPrim().GetAttribute("kagura:regions:names").Set(Vt.StringArray([str(n) for n in regions["names"]]))
        geom.GetPrim().GetAttribute("kagura:regions:depth").Set(int(regions.get("depth", 0)))

    binding = UsdSkel.BindingAPI.Apply(geom.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    if mesh.joint_indices is None:
        idx = np.full((V, 1), mesh.rigid_joint, dtype=np.int32)
        wts = np.ones((V, 1), dtype=np.float32)
    else:
        idx = np.asarray(mesh.joint_indices, dtype=np.int32).reshape(V, -1)
        wts = np.asarray(mesh.joint_weights, dtype=np.float32).reshape(V, -1)
    if idx.size and (idx.min() < 0 or idx.max() >= n_joints):
        raise ValueError(f"mesh {mesh.name}: joint index out of range 0..{n_joints - 1}")
    k = idx.shape[1]
    binding.CreateJointIndicesPrimvar(False, k).Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(idx.ravel())))
    binding.CreateJointWeightsPrimvar(False, k).Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(wts.ravel())))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))

    if mesh.blendshape_names:
        offsets = np.asarray(mesh.blendshape_offsets, dtype=np.float32)
        _check_shape(f"mesh {mesh.name} blendshape offsets", offsets, (len(mesh.blendshape_names), V, 3))
        tokens, targets = [], []
        for name, off in zip(mesh.blendshape_names, offsets):
            token = valid_identifier(name)
            bs = UsdSkel.BlendShape.Define(stage, prim_path.AppendChild(token))
            if mesh.sparse_blendshapes:
                moved = np.flatnonzero(np.abs(off).max(1) > 0)
                bs.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(off[moved])))
                bs.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moved.astype(np.int32)))
            else:
                bs.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(off)))
            tokens.append(token)
            targets.append(bs.GetPath())
        binding.CreateBlendShapesAttr(Vt.TokenArray(tokens))
        binding.CreateBlendShapeTargetsRel().SetTargets(targets)


def skinned_points(stage, mesh_path, time: float) -> np.ndarray:
    """UsdSkel's own deformation of a bound mesh at a time code: blendshapes, then skinning.

    What a DCC should show, computed by USD itself (UsdSkel.Cache, BlendShapeQuery,
    SkinningQuery) on the composed stage, in skeleton space (the SkelRoot's frame).

    Returns
    -------
    np.ndarray [shape=(V, 3)]
    """
    from pxr import Usd, UsdGeom, UsdSkel, Vt

    prim = stage.GetPrimAtPath(str(mesh_path))
    root = UsdSkel.Root.Find(prim)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.PrimDefaultPredicate)
    skinning = cache.GetSkinningQuery(prim)
    skel_query = cache.GetSkelQuery(UsdSkel.BindingAPI(prim).GetInheritedSkeleton())
    points = UsdGeom.Mesh(prim).GetPointsAttr().Get(time)
    if skinning.HasBlendShapes():
        weights = skel_query.GetAnimQuery().ComputeBlendShapeWeights(time)
        weights = skinning.GetBlendShapeMapper().Remap(weights)
        shapes = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim))
        sub_w, bs_idx, sub_idx = shapes.ComputeSubShapeWeights(weights)
        points = Vt.Vec3fArray(points)
        shapes.ComputeDeformedPoints(sub_w, bs_idx, sub_idx, shapes.ComputeBlendShapePointIndices(),
                                     shapes.ComputeSubShapePointOffsets(), points)
    xforms = skel_query.ComputeSkinningTransforms(time)
    points = Vt.Vec3fArray(points)
    if not skinning.ComputeSkinnedPoints(xforms, points, time):
        raise ValueError(f"UsdSkel could not skin {mesh_path} at time {time}")
    return np.asarray(points, dtype=np.float64)
