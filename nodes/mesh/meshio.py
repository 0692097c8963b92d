"""Reading meshes and rigs from OBJ/PLY files (via trimesh), with checks that name the file,
and writing rigs as OBJ files (one per shape, polygons kept).

A rig on disk is a folder with one file per shape: the neutral (``neutral.obj`` by default)
and one file per blendshape, named after it (``jawOpen.obj``). Every shape must have the
neutral's vertex count and faces; only its vertex positions are used, so the neutral's
triangulation serves every shape and quads and n-gons are triangulated the same way for all.
A folder of artist examples may leave the neutral out when the target mesh is given (its
neutral is used); one it holds must be the target's (:func:`read_rig`).

Decisions
---------
- Polygons are triangulated as fans ``(0, i, i+1)`` (trimesh's and USD's order), and
  ``tri_to_face`` records the polygon of every triangle; an OBJ's polygons are kept in
  ``Mesh.face_counts`` / ``face_indices`` (read from its ``f`` lines), a PLY's are not.
- OBJ and PLY carry no unit: the readers take it as a parameter (``meters_per_unit``, kept
  in ``meta``; 0.01, centimetres, by default, the unit of the demo and of ICT FaceKit).
- Two neutrals are the same when no vertex differs by more than 1e-5 of the mesh's bounding
  box diagonal (an OBJ's 6 decimals, a PLY's float32).
- Zero-area triangles make Deformation Transfer undefined: the readers raise, or with
  ``repair="drop_degenerate"`` drop them (vertices that then belong to no triangle stay in
  place in every solve).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError

from .gradient import degenerate_triangles

__all__ = ["triangulate", "check_mesh", "check_obj_indices", "read_mesh_file", "read_rig_folder", "obj_vertex_line",
           "obj_polygons", "polygon_mesh", "load_mesh", "read_rig", "UNITS", "unit_name", "meters_per_unit_of",
           "same_points", "write_obj_rig", "polygons_of"]

MESH_SUFFIXES = (".obj", ".ply")
#: length units of the readers' ``units`` parameter, in metres
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
SAME_POINTS_TOLERANCE = 1e-5


def unit_name(meters_per_unit):
    """``"cm"`` for 0.01 (the names of :data:`UNITS`), else ``"<x> m"``."""
    mpu = float(meters_per_unit)
    for name, v in UNITS.items():
        if abs(mpu - v) <= 1e-9 * v:
            return name
    return f"{mpu:g} m"


def meters_per_unit_of(obj, default=0.01):
    """The length unit of a Mesh or Rig (its meta, or its neutral's), in metres."""
    for meta in (getattr(obj, "meta", None), getattr(getattr(obj, "neutral", None), "meta", None)):
        if meta and meta.get("meters_per_unit"):
            return float(meta["meters_per_unit"])
    return float(default)


def same_points(a, b, *, where_a, where_b, units="cm"):
    """Raise :class:`InputError` unless two neutrals have the same vertices (to 1e-5 of the
    mesh size), naming both and where they differ most."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise InputError(f"{where_a} has {len(a)} vertices but {where_b} has {len(b)}")
    d = np.linalg.norm(a - b, axis=1)
    size = float(np.linalg.norm(b.max(axis=0) - b.min(axis=0))) if len(b) else 0.0
    v = int(np.argmax(d)) if len(d) else 0
    if len(d) and d[v] > SAME_POINTS_TOLERANCE * size:
        raise InputError(f"{where_a} is not the neutral of {where_b}: the vertices differ by up to "
                         f"{d[v]:.4g} {units} (vertex {v}; {int((d > SAME_POINTS_TOLERANCE * size).sum())} of "
                         f"{len(d)} differ); leave the neutral out to use the target's, or give the right one")


def triangulate(face_counts, face_indices):
    """Fan-triangulate polygons.

    Parameters
    ----------
    face_counts : np.ndarray [shape=(P,), int], vertices per polygon
    face_indices : np.ndarray [shape=(sum(face_counts),), int]

    Returns
    -------
    triangles : np.ndarray [shape=(F, 3), int64]
    tri_to_face : np.ndarray [shape=(F,), int64]
    """
    counts = np.asarray(face_counts, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    if counts.sum() != len(idx):
        raise InputError(f"face vertex counts add up to {int(counts.sum())} but there are {len(idx)} indices")
    if (counts < 3).any():
        bad = int(np.flatnonzero(counts < 3)[0])
        raise InputError(f"face {bad} has {int(counts[bad])} vertices; a face needs at least 3")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    n_tri = counts - 2
    face = np.repeat(np.arange(len(counts)), n_tri)
    k = np.arange(n_tri.sum()) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)   # 0..n-3 within a face
    s = start[face]
    tris = np.stack([idx[s], idx[s + k + 1], idx[s + k + 2]], axis=1)
    return tris, face


def obj_vertex_line(path, vertex):
    """1-based line of the `vertex`-th ``v`` record of an OBJ file (None if not found)."""
    try:
        with open(path, errors="replace") as f:
            seen = -1
            for i, line in enumerate(f, 1):
                if line.startswith("v ") or line.startswith("v\t"):
                    seen += 1
                    if seen == vertex:
                        return i
    except OSError:
        return None
    return None


def check_obj_indices(path) -> None:
    """Refuse an OBJ file whose faces use a vertex it does not define.

    OBJ vertex indices are 1-based; a negative one counts back from the latest ``v`` line
    (-1 is the last vertex so far). 0, or an index past either end, names no vertex: trimesh
    would fail with an IndexError, or for 0 quietly take the last vertex.

    Parameters
    ----------
    path : str or Path

    Raises
    ------
    InputError
        ``path:line: a face uses vertex K but the file defines N vertices`` (K as written).
    """
    n = 0
    highest = (0, 0)            # (largest positive index, its line): checked against all v lines
    with open(path, errors="replace") as f:
        for i, line in enumerate(f, 1):
            if line.startswith(("v ", "v\t")):
                n += 1
            elif line.startswith(("f ", "f\t")):
                try:
                    ks = [int(tok.partition("/")[0]) for tok in line.split()[1:]]
                except ValueError:
                    raise InputError(f"{path}:{i}: a face index must be a whole number") from None
                low, high = min(ks, default=1), max(ks, default=1)
                if low <= 0 and (0 in ks or -low > n):
                    k = 0 if 0 in ks else low
                    raise InputError(f"{path}:{i}: a face uses vertex {k} but the file defines "
                                     f"{n} vertices before it (indices start at 1, -1 is the latest)")
                if high > highest[0]:
                    highest = (high, i)
    if highest[0] > n:
        raise InputError(f"{path}:{highest[1]}: a face uses vertex {highest[0]} but the file defines {n} vertices")


def _where(path, vertex):
    line = obj_vertex_line(path, vertex) if str(path).lower().endswith(".obj") else None
    return f"{path}:{line}" if line else f"{path}"


def check_mesh(points, triangles, *, where="mesh", repair="error"):
    """Validate a triangle mesh; return ``(points, triangles, n_dropped)``.

    Raises :class:`InputError` on an empty mesh, non-finite coordinates, indices out of range
    and (unless ``repair="drop_degenerate"``) zero-area triangles.
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3) if np.size(triangles) else np.zeros((0, 3), np.int64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0 or len(t) == 0:
        raise InputError(f"{where}: the mesh is empty ({len(p)} vertices, {len(t)} triangles)")
    bad = np.argwhere(~np.isfinite(p))
    if len(bad):
        v = int(bad[0, 0])
        raise InputError(f"{_where(where, v)}: vertex {v} has a non-finite coordinate {p[v].tolist()}")
    if t.min() < 0 or t.max() >= len(p):
        raise InputError(f"{where}: a face uses vertex {int(t.max() if t.max() >= len(p) else t.min())} "
                         f"but the mesh has {len(p)} vertices")
    if repair not in ("error", "drop_degenerate"):
        raise InputError(f"repair must be 'error' or 'drop_degenerate', got {repair!r}")
    deg = degenerate_triangles(p, t)
    if len(deg):
        if repair == "error":
            raise InputError(f"{where}: {len(deg)} triangle(s) have zero area (first: triangle {int(deg[0])}, "
                             f"vertices {t[deg[0]].tolist()}); fix the mesh or read it with "
                             "repair='drop_degenerate'")
        t = np.delete(t, deg, axis=0)
        if len(t) == 0:
            raise InputError(f"{where}: every triangle has zero area")
    return p, t, len(deg)


def obj_polygons(path):
    """The polygons of an OBJ file's ``f`` lines, 0-based (negative indices resolved).

    Returns
    -------
    face_counts : np.ndarray [shape=(P,), int64]
    face_indices : np.ndarray [shape=(sum(face_counts),), int64]
    n_vertices : int, the file's ``v`` lines
    """
    counts, idx, n = [], [], 0
    with open(path, errors="replace") as f:
        for line in f:
            if line.startswith(("v ", "v\t")):
                n += 1
            elif line.startswith(("f ", "f\t")):
                ks = [int(tok.partition("/")[0]) for tok in line.split()[1:]]
                counts.append(len(ks))
                idx.extend(k - 1 if k > 0 else n + k for k in ks)
    return np.asarray(counts, dtype=np.int64), np.asarray(idx, dtype=np.int64), n


def polygon_mesh(points, face_counts, face_indices, *, where="mesh", repair="error", name="", meta=None):
    """A checked :class:`~kagura.nodes.core.types.Mesh` from polygons: fan-triangulated,
    ``tri_to_face`` of the triangles kept, the polygons themselves kept for writing back."""
    from kagura.nodes.core.types import Mesh

    counts = np.asarray(face_counts, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    try:
        tri, tri_to_face = triangulate(counts, idx)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    p, t, dropped = check_mesh(points, tri, where=where, repair=repair)
    if dropped:
        tri_to_face = np.delete(tri_to_face, degenerate_triangles(np.asarray(points, dtype=np.float64), tri))
    return Mesh(points=p, triangles=t, name=name, tri_to_face=tri_to_face, face_counts=counts, face_indices=idx,
                meta=dict(meta or {}))


def load_mesh(path, *, repair="error", meters_per_unit=0.01, name=None):
    """Read an OBJ or PLY mesh as a :class:`~kagura.nodes.core.types.Mesh`, an OBJ's
    polygons kept, ``meta`` holding ``meters_per_unit`` and ``source`` (the path)."""
    from kagura.nodes.core.types import Mesh

    pts, tri, polys = _load(path, polygons=True)
    meta = {"meters_per_unit": float(meters_per_unit), "source": str(path)}
    name = Path(path).name if name is None else name
    p, t, dropped = check_mesh(pts, tri, where=str(path), repair=repair)
    if polys is None:
        return Mesh(points=p, triangles=t, name=name, meta=meta)
    counts, idx, t2f = polys
    if dropped:
        t2f = np.delete(t2f, degenerate_triangles(pts, tri))
    return Mesh(points=p, triangles=t, name=name, tri_to_face=t2f, face_counts=counts, face_indices=idx, meta=meta)


def _load(path, polygons=False):
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{path}: unsupported mesh format {path.suffix!r} (use .obj or .ply; .usd* with usd.read_mesh)")
    if path.suffix.lower() == ".obj":
        check_obj_indices(path)
    try:
        m = trimesh.load(str(path), process=False, maintain_order=True, force="mesh")
    except Exception as e:     # trimesh raises many types on malformed files
        raise InputError(f"{path}: cannot read the mesh ({type(e).__name__}: {e})") from None
    pts = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    if not polygons:
        return pts, tri
    polys = None
    if path.suffix.lower() == ".obj":
        counts, idx, n = obj_polygons(path)
        if n == len(pts) and len(counts) and (counts >= 3).all():
            polys = _polygons_of_triangles(counts, idx, tri)
    return pts, tri, polys


def _polygons_of_triangles(counts, idx, tri):
    """``(counts, idx, tri_to_face)`` when trimesh's triangles are the polygons' fans (in its
    own order and corner rotation: all first triangles of the polygons, then all second ...),
    else None."""
    fan, face = triangulate(counts, idx)
    if len(fan) != len(tri):
        return None
    V = int(max(fan.max(), tri.max())) + 1

    def key(t):
        t = np.sort(t, axis=1)
        return (t[:, 0] * V + t[:, 1]) * V + t[:, 2]

    kf, kt = key(fan), key(tri)
    order = np.argsort(kf, kind="stable")
    pos = np.searchsorted(kf[order], kt)
    pos = np.minimum(pos, len(kf) - 1)
    hit = order[pos]
    if not np.array_equal(kf[hit], kt) or len(np.unique(hit)) != len(hit):
        return None
    return counts, idx, face[hit]


def read_mesh_file(path, *, repair="error"):
    """Read an OBJ or PLY mesh.

    Returns
    -------
    points : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int64]
    n_dropped : int, degenerate triangles dropped (``repair="drop_degenerate"``)
    """
    pts, tri = _load(path)
    return check_mesh(pts, tri, where=str(path), repair=repair)


def read_rig_folder(folder, *, neutral="neutral", names=None, repair="error"):
    """Read a rig from a folder of OBJ/PLY files, one per shape (:func:`read_rig` as arrays).

    Returns
    -------
    points : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int64]
    names : list of str
    offsets : np.ndarray [shape=(K, V, 3)]
    """
    rig = read_rig(folder, neutral=neutral, names=names, repair=repair)
    return rig.neutral.points, rig.neutral.triangles, list(rig.names), rig.offsets


def read_rig(folder, *, neutral="neutral", names=None, repair="error", base=None, meters_per_unit=None):
    """Read a rig from a folder of OBJ/PLY files, one per shape.

    Parameters
    ----------
    folder : str or Path
    neutral : str
        Stem of the neutral mesh file.
    names : list of str or None
        Blendshapes to read, in this order; None: every other mesh file, sorted by name.
    base : Mesh or None
        The mesh the shapes are sculpted on (the target, for artist examples): its neutral is
        the rig's, and the folder may leave the neutral file out; one it holds must have the
        base's vertices (:func:`same_points`), else an :class:`InputError` names both files
        and the largest difference (a copy of the source's neutral would otherwise run
        silently, every example then carrying the difference of the two faces).
    meters_per_unit : float or None
        Length unit of the files; None: the base's, else 0.01 (cm).

    Returns
    -------
    Rig, ``meta`` with ``source`` (the folder) and ``meters_per_unit``
    """
    from kagura.nodes.core.types import Rig

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of mesh files")
    if meters_per_unit is None:
        meters_per_unit = meters_per_unit_of(base) if base is not None else 0.01
    files = {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in MESH_SUFFIXES}
    if neutral not in files and base is None:
        raise InputError(f"{folder}: no neutral mesh {neutral}.obj or {neutral}.ply "
                         f"(found: {', '.join(sorted(files)) or 'no mesh files'}); or give the target mesh, "
                         "whose neutral is then used")
    if base is not None:
        where_base = f"the target mesh {base.meta.get('source') or base.name or ''}".rstrip()
        if neutral in files:
            same_points(_load(files[neutral])[0], base.points, where_a=str(files[neutral]), where_b=where_base,
                        units=unit_name(meters_per_unit))
        mesh, ref_tri, ref_name = base, None, where_base
    else:
        mesh = load_mesh(files[neutral], repair=repair, meters_per_unit=meters_per_unit, name=neutral)
        ref_tri, ref_name = _load(files[neutral])[1], files[neutral].name
    pts = np.asarray(mesh.points, dtype=np.float64)
    if names is None:
        names = [n for n in files if n != neutral]
    missing = [n for n in names if n not in files]
    if missing:
        raise InputError(f"{folder}: no mesh file for blendshape(s) {missing}")
    offsets = np.empty((len(names), len(pts), 3))
    for k, n in enumerate(names):
        p, t = _load(files[n])
        if len(p) != len(pts):
            raise InputError(f"{files[n]}: blendshape {n!r} has {len(p)} vertices but the neutral "
                             f"{ref_name} has {len(pts)}")
        if ref_tri is None:                 # no neutral file: the shapes share the first one's faces
            ref_tri, ref_name = t, files[n].name
        if t.shape != ref_tri.shape or not np.array_equal(t, ref_tri):
            raise InputError(f"{files[n]}: blendshape {n!r} has different faces than {ref_name}; "
                             "shapes must share the neutral's topology")
        bad = np.argwhere(~np.isfinite(p))
        if len(bad):
            v = int(bad[0, 0])
            raise InputError(f"{_where(files[n], v)}: vertex {v} of blendshape {n!r} has a non-finite coordinate")
        offsets[k] = p - pts
    return Rig(neutral=mesh, names=list(names), offsets=offsets,
               meta={"source": str(folder), "meters_per_unit": float(meters_per_unit)})


def write_obj_rig(folder, rig, *, neutral="neutral", precision=6):
    """Write a rig as OBJ files, one per shape (``neutral.obj`` and ``<name>.obj``), the
    neutral's polygons kept (its triangles where it has none): what sculpting tools import
    and :func:`read_rig` reads back.

    Returns
    -------
    list of pathlib.Path, the files written
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    counts, idx = polygons_of(rig.neutral)
    starts = np.concatenate([[0], np.cumsum(counts)])
    faces = "".join("f " + " ".join(str(i + 1) for i in idx[a:b]) + "\n" for a, b in zip(starts[:-1], starts[1:]))
    unit = unit_name(meters_per_unit_of(rig))
    paths = []
    for name, off in [(neutral, None), *zip(rig.names, rig.offsets)]:
        pts = np.asarray(rig.neutral.points, dtype=np.float64) + (0.0 if off is None else off)
        path = folder / f"{name}.obj"
        with open(path, "w") as f:
            f.write(f"# kagura rig shape {name}, units {unit}\n")
            np.savetxt(f, pts, fmt=f"v %.{precision}f %.{precision}f %.{precision}f")
            f.write(faces)
        paths.append(path)
    return paths


def polygons_of(mesh):
    """``(face_counts, face_indices)`` of a Mesh: its polygons where they are consistent with
    its triangles (every triangle's polygon known), else the triangles."""
    tri = np.asarray(mesh.triangles, dtype=np.int64)
    counts, idx, t2f = mesh.face_counts, mesh.face_indices, mesh.tri_to_face
    if counts is not None and idx is not None and t2f is not None and len(t2f) == len(tri) and len(counts) \
            and int(np.sum(counts)) == len(idx) and (len(idx) == 0 or int(np.max(idx)) < len(mesh.points)):
        return np.asarray(counts, dtype=np.int64), np.asarray(idx, dtype=np.int64)
    return np.full(len(tri), 3, dtype=np.int64), tri.reshape(-1)
