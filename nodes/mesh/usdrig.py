"""Blendshape rigs and meshes in USD: the readers and the rig writer (their nodes are in
:mod:`kagura.nodes.mesh.nodes`, under the names ``usd.read_mesh``, ``usd.read_rig`` and
``usd.write_rig``).

They sit in the mesh domain, above usd: reading a rig triangulates and checks the mesh with
mesh's own I/O, and writing one labels regions, both mesh concepts; usd itself stays a layer
of stage helpers that every domain can use.

Reading: a ``UsdGeom.Mesh`` (the first one, or the prim at `prim`) with its points and
polygons (fan-triangulated, :func:`kagura.nodes.mesh.meshio.triangulate`), and for a rig the
``UsdSkel.BlendShape`` targets bound to it through ``skel:blendShapes`` /
``skel:blendShapeTargets``, dense or sparse (``pointIndices``). Points are read in the mesh's
local space at the default time; ``metersPerUnit`` is kept in the mesh's and the rig's meta
(``meters_per_unit``), so tables name the unit.

Writing: the rig as a UsdSkel stage through the one writer of the project
(:func:`kagura.nodes.usd.skel.write_skel_stage`): a single-joint skeleton, the mesh with one
BlendShape per shape (names kept, ARKit names included), the region segmentation as the
per-face primvar ``kagura:region`` (plus KaguraRegionsAPI with the region names) and an
optional preview animation that plays every blendshape in turn.
"""
from __future__ import annotations

import numpy as np

from kagura.nodes.core.types import Mesh, Rig
from kagura.runner.errors import InputError

__all__ = ["read_usd_mesh", "read_usd_rig", "write_rig_stage", "preview_weights"]


def _open(path):
    from kagura.nodes.usd.stage import open_stage

    return open_stage(path)


def _find_mesh(stage, path, prim):
    from pxr import UsdGeom

    if prim:
        p = stage.GetPrimAtPath(prim)
        if not p or not p.IsA(UsdGeom.Mesh):
            raise InputError(f"{path}: no Mesh prim at {prim}")
        return UsdGeom.Mesh(p)
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise InputError(f"{path}: the stage has no Mesh prim")
    return meshes[0]


def _mesh_arrays(mesh, path, repair):
    from pxr import UsdGeom

    from .meshio import polygon_mesh

    where = f"{path}:{mesh.GetPath()}"
    pts = np.asarray(mesh.GetPointsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
    if len(pts) == 0 or len(counts) == 0:
        raise InputError(f"{where}: the mesh is empty ({len(pts)} points, {len(counts)} faces)")
    meta = {"meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(mesh.GetPrim().GetStage())),
            "source": str(path)}
    return polygon_mesh(pts, counts, idx, where=where, repair=repair, name=str(mesh.GetPrim().GetName()), meta=meta)


def read_usd_mesh(path, *, prim="", repair="error"):
    """Read a mesh from a USD file (first Mesh prim, or the one at `prim`).

    Returns
    -------
    Mesh
    """
    stage = _open(path)
    return _mesh_arrays(_find_mesh(stage, path, prim), path, repair)


def read_usd_rig(path, *, prim="", repair="error"):
    """Read a blendshape rig (neutral mesh + UsdSkel BlendShapes) from a USD file.

    The mesh is the first Mesh with ``skel:blendShapes``, or the one at `prim`.

    Returns
    -------
    Rig
    """
    from pxr import UsdGeom, UsdSkel

    stage = _open(path)
    if not prim:
        for p in stage.Traverse():
            if p.IsA(UsdGeom.Mesh) and UsdSkel.BindingAPI(p).GetBlendShapesAttr().HasAuthoredValue():
                prim = str(p.GetPath())
                break
    geom = _find_mesh(stage, path, prim)
    mesh = _mesh_arrays(geom, path, repair)
    where = f"{path}:{geom.GetPath()}"
    binding = UsdSkel.BindingAPI(geom.GetPrim())
    tokens = list(binding.GetBlendShapesAttr().Get() or [])
    targets = list(binding.GetBlendShapeTargetsRel().GetTargets() or [])
    if len(tokens) != len(targets):
        raise InputError(f"{where}: skel:blendShapes has {len(tokens)} names but skel:blendShapeTargets "
                         f"{len(targets)} targets")
    V = mesh.n_vertices
    offsets = np.zeros((len(tokens), V, 3))
    for k, (name, target) in enumerate(zip(tokens, targets)):
        bs = UsdSkel.BlendShape(stage.GetPrimAtPath(target))
        if not bs:
            raise InputError(f"{where}: blendshape {name!r} targets {target}, which is not a BlendShape")
        off = np.asarray(bs.GetOffsetsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
        ind = bs.GetPointIndicesAttr().Get()
        if ind is not None and len(ind):
            ind = np.asarray(ind, dtype=np.int64)
            if len(ind) != len(off):
                raise InputError(f"{target}: {len(off)} offsets for {len(ind)} pointIndices")
            if ind.min() < 0 or ind.max() >= V:
                raise InputError(f"{target}: pointIndices reach {int(ind.max())} but the mesh has {V} points")
            offsets[k, ind] = off
        else:
            if len(off) != V:
                raise InputError(f"{target}: blendshape {name!r} has {len(off)} offsets but the mesh has "
                                 f"{V} points (and no pointIndices)")
            offsets[k] = off
        bad = np.argwhere(~np.isfinite(offsets[k]))
        if len(bad):
            raise InputError(f"{target}: blendshape {name!r} has a non-finite offset at point {int(bad[0, 0])}")
    return Rig(neutral=mesh, names=[str(t) for t in tokens], offsets=offsets,
               meta={"source": str(path), "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage))})


def preview_weights(n_shapes, *, frames_per_shape=12):
    """Weights [shape=(n_shapes * frames_per_shape, n_shapes)]: each shape rises and falls in turn."""
    t = np.linspace(0, np.pi, frames_per_shape)
    w = np.zeros((n_shapes * frames_per_shape, n_shapes))
    for k in range(n_shapes):
        w[k * frames_per_shape:(k + 1) * frames_per_shape, k] = np.sin(t)
    return w


def write_rig_stage(path, rig, *, regions=None, region_names=None, region_depth=0, preview=False, fps=24.0,
                    meters_per_unit=None, frames_per_shape=12, sparse=None, prov=None, report=None):
    """Write `rig` as a UsdSkel stage (see the module docstring).

    The mesh is written with the neutral's polygons where it has them (quads stay quads,
    :func:`kagura.nodes.mesh.meshio.polygons_of`), else its triangles.

    Parameters
    ----------
    path : str or Path
    rig : Rig
    regions : np.ndarray [shape=(F,), int] or None
        Region of every triangle, written as the per-face primvar ``kagura:region`` (a
        polygon takes its first triangle's).
    region_names : list of str or None
    region_depth : int
        Levels of the hierarchical segmentation (0: hand-made), for KaguraRegionsAPI.
    preview : bool
        Add a SkelAnimation that plays every blendshape in turn.
    meters_per_unit : float or None
        The stage's unit; None: the rig's (its meta or its neutral's), else 0.01.
    sparse : bool or None
        Write only the moving points of every blendshape (``pointIndices``); None: where that
        is smaller: under 3/4 of the offsets moving in .usdc (an index costs a third of an
        offset), under 60 % in .usda (where a zero offset is the short text ``(0, 0, 0)``; the
        ICT face, 71 % moving: .usdc 4.5 MB sparse vs 6.2 MB dense, .usda 16.5 vs 16.0). An
        offset that leaves the point's float32 coordinates as they are is zero (it is not
        stored, and the shape is the same).
    report : dict or None
        Filled with ``sparse``, ``stored_offsets``, ``dense_offsets``, ``polygons``, ``bytes``.

    Returns
    -------
    pathlib.Path
    """
    from pathlib import Path

    from kagura.nodes.usd.skel import SkelAnimation, Skeleton, SkinnedMesh, write_skel_stage

    from .meshio import meters_per_unit_of, polygons_of

    tri = np.asarray(rig.neutral.triangles, dtype=np.int64)
    counts, idx = polygons_of(rig.neutral)
    polygons = len(counts) != len(tri) or not np.array_equal(idx, tri.reshape(-1))
    face_primvars, reg = {}, None
    if regions is not None:
        labels = np.asarray(regions, dtype=np.int64)
        if labels.shape != (len(tri),):
            raise InputError(f"regions label {len(labels)} triangles but the rig's mesh has {len(tri)}")
        if polygons:
            per_face = np.zeros(len(counts), dtype=np.int64)
            t2f = np.asarray(rig.neutral.tri_to_face, dtype=np.int64)
            per_face[t2f[::-1]] = labels[::-1]               # the first triangle of a polygon wins
            face_primvars["kagura:region"] = per_face
        else:
            face_primvars["kagura:region"] = labels
        names = list(region_names) if region_names is not None else [f"region{r}" for r in range(int(labels.max()) + 1)]
        reg = {"mesh": "Face", "names": names, "depth": int(region_depth)}
    pts = np.asarray(rig.neutral.points)
    offsets = np.asarray(rig.offsets)
    p32 = pts.astype(np.float32)
    moving = ((p32 + offsets.astype(np.float32)) != p32).any(axis=-1) if offsets.size else np.zeros((0, len(pts)), bool)
    if sparse is None:
        sparse = bool(moving.size) and moving.mean() < (0.6 if str(path).endswith(".usda") else 0.75)
    if sparse:
        offsets = np.where(moving[..., None], offsets, 0.0)
    mesh = SkinnedMesh(name="Face", points=pts, face_counts=counts, face_indices=idx,
                       blendshape_names=list(rig.names), blendshape_offsets=offsets, face_primvars=face_primvars,
                       sparse_blendshapes=bool(sparse))
    skeleton = Skeleton(names=["root"], parents=np.array([-1]), rest_translations=np.zeros((1, 3)))
    anim = None
    if preview and len(rig.names):
        w = preview_weights(len(rig.names), frames_per_shape=frames_per_shape)
        anim = SkelAnimation(n_frames=len(w), blendshape_names=list(rig.names), blendshape_weights=w)
    if meters_per_unit is None:
        meters_per_unit = meters_per_unit_of(rig)
    out = write_skel_stage(path, skeleton=skeleton, meshes=[mesh], animation=anim, fps=fps,
                           meters_per_unit=meters_per_unit, provenance=prov, regions=reg)
    if report is not None:
        report.update(sparse=bool(sparse), stored_offsets=int(moving.sum()) if sparse else int(moving.size),
                      dense_offsets=int(moving.size), polygons=int(len(counts)), triangles=int(len(tri)),
                      bytes=Path(out).stat().st_size)
    return out
