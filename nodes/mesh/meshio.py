"""Reading meshes and rigs from OBJ/PLY files (via trimesh), with checks that name the file.

A rig on disk is a folder with one file per shape: the neutral (``neutral.obj`` by default)
and one file per blendshape, named after it (``jawOpen.obj``). Every shape must have the
neutral's vertex count and faces; only its vertex positions are used, so the neutral's
triangulation serves every shape and quads and n-gons are triangulated the same way for all.

Decisions
---------
- Polygons are triangulated as fans ``(0, i, i+1)`` (trimesh's and USD's order), and
  ``tri_to_face`` records the polygon of every triangle.
- Zero-area triangles make Deformation Transfer undefined: the readers raise, or with
  ``repair="drop_degenerate"`` drop them (vertices that then belong to no triangle stay in
  place in every solve).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kagura.runner.errors import InputError

from .gradient import degenerate_triangles

__all__ = ["triangulate", "check_mesh", "check_obj_indices", "read_mesh_file", "read_rig_folder", "obj_vertex_line"]

MESH_SUFFIXES = (".obj", ".ply")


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


def _load(path):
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
    return pts, tri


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
    """Read a rig from a folder of OBJ/PLY files, one per shape.

    Parameters
    ----------
    folder : str or Path
    neutral : str
        Stem of the neutral mesh file.
    names : list of str or None
        Blendshapes to read, in this order; None: every other mesh file, sorted by name.

    Returns
    -------
    points : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int64]
    names : list of str
    offsets : np.ndarray [shape=(K, V, 3)]
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of mesh files")
    files = {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in MESH_SUFFIXES}
    if neutral not in files:
        raise InputError(f"{folder}: no neutral mesh {neutral}.obj or {neutral}.ply "
                         f"(found: {', '.join(sorted(files)) or 'no mesh files'})")
    raw_pts, raw_tri = _load(files[neutral])
    pts, tri, _ = check_mesh(raw_pts, raw_tri, where=str(files[neutral]), repair=repair)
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
                             f"{files[neutral].name} has {len(pts)}")
        if t.shape != raw_tri.shape or not np.array_equal(t, raw_tri):
            raise InputError(f"{files[n]}: blendshape {n!r} has different faces than the neutral "
                             f"{files[neutral].name}; shapes must share the neutral's topology")
        bad = np.argwhere(~np.isfinite(p))
        if len(bad):
            v = int(bad[0, 0])
            raise InputError(f"{_where(files[n], v)}: vertex {v} of blendshape {n!r} has a non-finite coordinate")
        offsets[k] = p - pts
    return pts, tri, list(names), offsets
