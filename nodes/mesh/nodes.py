"""Node declarations of the mesh domain (Character Transfer, seed chapter 3).

Thin typed wrappers over the domain modules; heavy imports happen inside the functions.
"""
from __future__ import annotations

import time
from typing import Annotated, Literal, NamedTuple

import numpy as np

from kagura.runner.errors import InputError
from kagura.runner import InputDir, InputFile, OutputFile, Param, atomic_path, node, note, progress, provenance
from kagura.runner.types import File, Stage, Table
from kagura.nodes.core.types import Mesh, Rig

from .types import BlendedMappings, Correspondence, Regions

Repair = Annotated[Literal["error", "drop_degenerate"],
                   Param("what to do with zero-area triangles: raise, or drop them")]


# --------------------------------------------------------------------------- readers
UnitName = Literal["m", "cm", "mm", "in", "ft"]
Units = Annotated[UnitName, Param("length unit of the file's coordinates (OBJ and PLY carry none)")]


def _units_of(obj) -> str:
    """The unit name of a Mesh or Rig ("cm" when none is recorded)."""
    from .meshio import meters_per_unit_of, unit_name

    return unit_name(meters_per_unit_of(obj))


@node("mesh.read_mesh", version=2, output="mesh")
def read_mesh(*, path: Annotated[str, InputFile("an .obj or .ply mesh")], repair: Repair = "error",
              units: Units = "cm") -> Mesh:
    """Read a mesh from OBJ/PLY (quads and n-gons fan-triangulated; an OBJ's polygons kept)."""
    from .meshio import UNITS, load_mesh

    return load_mesh(path, repair=repair, meters_per_unit=UNITS[units])


@node("mesh.read_rig", version=2, output="rig")
def read_rig(target: Mesh | None = None, *,
             folder: Annotated[str, InputDir("folder with one .obj/.ply per shape (hashed by names and "
                                             "content: an edited sculpt reruns the reader)")],
             neutral: Annotated[str, Param("file stem of the neutral mesh")] = "neutral",
             names: Annotated[list[str] | None, Param("blendshapes to read, in order; None: every other "
                                                      "file")] = None,
             repair: Repair = "error",
             units: Annotated[UnitName | None,
                              Param("length unit of the files; None: the target's, else cm")] = None) -> Rig:
    """Read a blendshape rig from a folder of OBJ/PLY files (one per shape, same topology).

    With `target` (the mesh the shapes were sculpted on: artist examples) the folder need
    not hold a neutral, the target's is used; a neutral it holds that is not the target's is
    an error naming both files and how far they differ.
    """
    from .meshio import UNITS, read_rig as read_folder

    return read_folder(folder, neutral=neutral, names=names, repair=repair, base=target,
                       meters_per_unit=None if units is None else UNITS[units])


@node("mesh.read_regions", version=1, output="regions")
def read_regions(*, path: Annotated[str, InputFile("JSON/YAML: {region name: [triangle, ...]} or {labels: [...]}")],
                 n_triangles: Annotated[int | None, Param("triangle count to check against", ge=1)] = None) -> Regions:
    """Read hand-made regions (the seed's "regions defined subjectively")."""
    from .segmentation import read_regions_file

    labels, names = read_regions_file(path, n_triangles=n_triangles)
    return Regions(labels=labels, names=names, depth=0, meta={"source": str(path)})


# --------------------------------------------------------------------------- USD readers and writer
# named usd.* since they read and write USD; declared here because they are mesh I/O (see usdrig.py)
@node("usd.read_mesh", version=2, output="mesh")
def usd_read_mesh(*, path: Annotated[str, InputFile("a .usd/.usda/.usdc file")],
              prim: Annotated[str, Param("path of the Mesh prim; empty: the first Mesh")] = "",
              repair: Repair = "error") -> Mesh:
    """Read a mesh from USD (polygons fan-triangulated)."""
    from .usdrig import read_usd_mesh

    return read_usd_mesh(path, prim=prim, repair=repair)


@node("usd.read_rig", version=2, output="rig")
def usd_read_rig(*, path: Annotated[str, InputFile("a .usd/.usda/.usdc file with UsdSkel BlendShapes")],
             prim: Annotated[str, Param("path of the Mesh prim; empty: the first with blendshapes")] = "",
             repair: Repair = "error") -> Rig:
    """Read a blendshape rig (neutral + named UsdSkel BlendShapes, dense or sparse) from USD."""
    from .usdrig import read_usd_rig

    return read_usd_rig(path, prim=prim, repair=repair)


@node("usd.write_rig", version=2, output="stage")
def usd_write_rig(rig: Rig, regions: Regions | None = None, *,
              path: Annotated[str, OutputFile("the .usda/.usdc to write")] = "rig.usda",
              preview: Annotated[bool, Param("add an animation that plays every blendshape in turn")] = True,
              fps: Annotated[float, Param("frames per second of the preview", gt=0)] = 24.0,
              meters_per_unit: Annotated[float | None, Param("stage metersPerUnit; None: the rig's unit (cm when "
                                                             "it has none)", gt=0)] = None,
              sparse: Annotated[bool | None, Param("write only the moving points of each blendshape "
                                                   "(pointIndices); None: where that is smaller")] = None
              ) -> Stage:
    """Write a rig as a UsdSkel stage: neutral (its polygons kept), every blendshape, regions as
    a face primvar."""
    from .usdrig import write_rig_stage

    labels = names = None
    depth = 0
    if regions is not None:
        labels, names, depth = regions.labels, regions.names, regions.depth
    rep = {}
    write_rig_stage(path, rig, regions=labels, region_names=names, region_depth=depth, preview=preview, fps=fps,
                    meters_per_unit=meters_per_unit, sparse=sparse, prov=provenance(), report=rep)
    note(f"{path}: {len(rig.names)} blendshapes, {rep['polygons']} faces ({rep['triangles']} triangles), "
         + (f"sparse: {rep['stored_offsets']} of {rep['dense_offsets']} offsets stored "
            f"({100 * rep['stored_offsets'] / max(rep['dense_offsets'], 1):.1f}%), " if rep["sparse"] else "dense, ")
         + f"{rep['bytes'] / 1e6:.2f} MB")
    return Stage(str(path))


@node("mesh.write_obj", version=1, output="neutral")
def write_obj(rig: Rig, *,
              folder: Annotated[str, OutputFile("folder to write one .obj per shape into")] = "rig_obj",
              neutral: Annotated[str, Param("name the neutral is written under")] = "neutral") -> File:
    """Write a rig as OBJ files for sculpting tools: the neutral and one file per blendshape,
    polygons kept (mesh.read_rig reads the folder back). Returns the neutral's file."""
    from .meshio import write_obj_rig

    paths = write_obj_rig(folder, rig, neutral=neutral)
    note(f"{folder}: {len(paths)} OBJ files ({paths[0].stat().st_size * len(paths) / 1e6:.1f} MB)")
    return File(str(paths[0]))


# --------------------------------------------------------------------------- demo assets
class DemoAssets(NamedTuple):
    source: Rig
    target: Mesh
    artist: Rig
    markers: list
    hand_regions: Regions


@node("mesh.demo_assets", version=2)
def demo_assets(*, seed: Annotated[int, Param("seed of the target's triangulation jitter", ge=0)] = 0,
                target_spacing: Annotated[float | None, Param("target triangulation spacing in (u, v) "
                                                              "units; smaller = more vertices", gt=0)] = None
                ) -> DemoAssets:
    """Generate the demo: a human source rig (16 ARKit shapes), a ~5K-vertex character of a
    different topology, the artist's sculpt of every expression on it, markers and hand regions.

    Deterministic; nothing is downloaded. See kagura.nodes.mesh.demo for the individuality
    the artist sculpts carry (curling lips, an asymmetric smile, lids that follow the eye).
    """
    from . import demo

    d = demo.make_demo(seed=seed, target_spacing=target_spacing)
    cm = {"meters_per_unit": 0.01}
    source = Rig(neutral=Mesh(points=d["source_points"], triangles=d["source_triangles"], name="human", meta=cm),
                 names=d["names"], offsets=d["source_offsets"], meta={"source": "demo human"})
    target = Mesh(points=d["target_points"], triangles=d["target_triangles"], name="character", meta=dict(cm))
    artist = Rig(neutral=target, names=d["names"], offsets=d["artist_offsets"],
                 meta={"source": "demo artist", "relatives": demo.RELATIVES,
                       "default_training": list(demo.DEFAULT_TRAINING)})
    hand = Regions(labels=d["hand_regions"], names=d["hand_region_names"], depth=0, meta={"source": "demo hand"})
    return DemoAssets(source, target, artist, d["markers"].tolist(), hand)


# --------------------------------------------------------------------------- correspondence, DT
@node("mesh.correspondence", version=2, output="correspondence")
def correspondence(source: Rig, target: Mesh, markers: list | None = None, *,
                   markers_file: Annotated[str | None, InputFile("marker pairs: lines source:target, or YAML/JSON "
                                                                 "[[source_vertex, target_vertex], ...]")] = None,
                   method: Annotated[Literal["auto", "identity", "markers"],
                                     Param("auto: identity when the vertices match (whatever the triangulation), "
                                           "else markers")] = "auto",
                   align: Annotated[Literal["auto", "similarity", "rigid", "none"],
                                    Param("carry the source into the target's frame and scale from the markers (or "
                                          "the shared vertices) first; auto: where that at least halves their "
                                          "distance")] = "auto",
                   fill: Annotated[bool, Param("give every unmatched target triangle its closest valid source "
                                               "triangle")] = True,
                   iterations: Annotated[int, Param("deformation solves (the first without closest points)",
                                                    ge=1)] = 5,
                   max_distance: Annotated[float | None, Param("largest centroid distance of a pair; "
                                                               "None: 2.5 mean edge lengths", gt=0)] = None
                   ) -> Correspondence:
    """Triangle correspondence source -> target (Sumner & Popovic 2004, sec. 5), after a
    rigid or similarity alignment when the meshes are not in one frame and scale."""
    from . import correspondence as corr
    from .transfer import identity_pairs

    sp_, tp = np.asarray(source.neutral.points), np.asarray(target.points)
    src_t, tgt_t = source.neutral.triangles, target.triangles
    Vs, Vt = len(sp_), len(tp)
    exact = src_t.shape == tgt_t.shape and np.array_equal(src_t, tgt_t) and Vs == Vt
    share = 1.0 if exact else (corr.shared_edge_share(src_t, tgt_t, Vt) if Vs == Vt else 0.0)
    if method == "identity" and Vs != Vt:
        raise InputError(f"identity correspondence needs the same vertices: the source has {Vs} vertices, "
                         f"the target {Vt}")
    # same vertex order: half the edges shared at least (other diagonals of the same polygons)
    by_vertices = method == "identity" or (method == "auto" and share >= 0.5)
    units = _units_of(target)
    if by_vertices:
        anchors, where, m = (sp_, tp), "the shared vertices", None
    else:
        lines, where = None, "markers"
        if markers_file is not None:
            m, lines = corr.read_markers(markers_file)
            where = str(markers_file)
        elif markers is not None:
            m = np.asarray(markers, dtype=np.int64).reshape(-1, 2) if len(markers) else np.zeros((0, 2), np.int64)
        else:
            raise InputError(f"the meshes differ (source {Vs} vertices / {len(src_t)} triangles, target {Vt} / "
                             f"{len(tgt_t)}, {100 * share:.0f}% of the edges shared): give marker pairs (the "
                             "markers input or markers_file)")
        m = corr.check_markers(m, Vs, Vt, where=where, lines=lines)
        anchors = (sp_[m[:, 0]], tp[m[:, 1]])
    alignment, (before, after) = corr.choose_alignment(*anchors, align, where=where)
    meta = {"residual_before": before, "residual_after": after, "units": units, "shared_edges": share}
    if alignment is not None:
        note(f"alignment ({align}) from {where}: {corr.describe_alignment(alignment)}; RMS distance "
             f"{before:.4g} -> {after:.4g} {units}")
    if by_vertices:
        if exact:
            return Correspondence(pairs=identity_pairs(len(tgt_t)), n_target=len(tgt_t), n_source=len(src_t),
                                  unmatched=0.0, method="identity", alignment=alignment,
                                  meta={**meta, "unmatched_before_fill": 0.0})
        pairs, deformed, kind = corr.vertex_identity_pairs(tp, src_t, tgt_t), tp, "vertices"
    else:
        src_aligned = sp_ if alignment is None else corr.apply_alignment(alignment, sp_)[0]
        pairs, _, deformed = corr.marker_correspondence(src_aligned, src_t, tp, tgt_t, m, iterations=iterations,
                                                        max_distance=max_distance, fill=False)
        kind = "markers"
        meta["markers"] = int(len(m))
    before_fill = corr.unmatched_share(pairs, len(tgt_t))
    if fill:
        pairs, _ = corr.fill_unmatched(pairs, deformed, src_t, tp, tgt_t)
    unmatched = corr.unmatched_share(pairs, len(tgt_t))
    note(f"correspondence ({kind}): {len(pairs)} pairs, {100 * before_fill:.2f}% of target triangles unmatched"
         + (f", {100 * unmatched:.2f}% after filling" if fill else ""))
    return Correspondence(pairs=pairs, n_target=len(tgt_t), n_source=len(src_t), unmatched=unmatched,
                          method=kind, deformed_source=None if kind == "vertices" else deformed,
                          alignment=alignment, meta={**meta, "unmatched_before_fill": before_fill})


def _check_corr(c: Correspondence | None, source: Rig, target: Mesh):
    """The pairs of `c` and the source rig in the target's frame (its alignment applied)."""
    from .correspondence import apply_alignment
    from .transfer import identity_pairs

    if c is None:
        if len(source.neutral.points) != len(target.points) or \
                not np.array_equal(source.neutral.triangles, target.triangles):
            raise InputError("no correspondence given and the meshes differ: add a mesh.correspondence node")
        return identity_pairs(len(target.triangles)), source
    if c.n_target != len(target.triangles) or c.n_source != len(source.neutral.triangles):
        raise InputError(f"the correspondence pairs {c.n_target} target / {c.n_source} source triangles, but the "
                         f"meshes have {len(target.triangles)} / {len(source.neutral.triangles)}")
    if c.alignment is None:
        return c.pairs, source
    pts, offs = apply_alignment(c.alignment, source.neutral.points, source.offsets)
    neutral = Mesh(points=pts, triangles=source.neutral.triangles, name=source.neutral.name,
                   tri_to_face=source.neutral.tri_to_face, face_counts=source.neutral.face_counts,
                   face_indices=source.neutral.face_indices)
    return c.pairs, Rig(neutral=neutral, names=list(source.names), offsets=offs, meta=dict(source.meta))


def _dt(source: Rig, target: Mesh, pairs, pins, on_progress=None):
    """One factorisation on the target, DT of every source shape; returns (solver, offsets)."""
    from .solver import GradientSolver
    from .transfer import check_shapes, correspondence_matrix, deformation_transfer, pin_scores

    check_shapes(source.neutral.points, source.offsets, source.names, what=f"source rig {source.neutral.name!r}")
    M, matched = correspondence_matrix(pairs, len(target.triangles), len(source.neutral.triangles))
    scores = pin_scores(target.triangles, len(target.points), source.neutral.points, source.offsets,
                        source.neutral.triangles, M, matched)
    solver = GradientSolver(target.points, target.triangles, pins=pins, pin_scores=scores)
    return solver, deformation_transfer(source.neutral.points, source.offsets, source.neutral.triangles,
                                        solver, pairs, on_progress=on_progress)


@node("mesh.deformation_transfer", version=2, output="rig")
def deformation_transfer(rig: Rig, target: Mesh, correspondence: Correspondence | None = None, *,
                         pins: Annotated[list[int] | None, Param("target vertices held at rest; None: one per "
                                                                 "component where the source moves least")] = None
                         ) -> Rig:
    """Transfer every blendshape of `rig` onto `target` (Sumner & Popovic 2004), factorising once."""
    from .meshio import check_mesh

    check_mesh(target.points, target.triangles, where=f"target mesh {target.name!r}")
    pairs, rig = _check_corr(correspondence, rig, target)
    bar = progress.callback("deformation transfer", len(rig.names))
    t0 = time.perf_counter()
    solver, offsets = _dt(rig, target, pairs, pins, on_progress=bar)
    return Rig(neutral=target, names=list(rig.names), offsets=offsets,
               meta={"method": "deformation_transfer", "pins": solver.pins.tolist(), "backend": solver.backend,
                     "seconds": time.perf_counter() - t0})


# --------------------------------------------------------------------------- character transfer
# Three stages a TD can see and swap: mesh.segment -> mesh.blend_map -> mesh.solve_transfer,
# after mesh.deformation_transfer; mesh.character_transfer composes them in one node.
Training = Annotated[list[str] | None, Param("names of the artist examples to learn from; None: every shape "
                                             "of `examples`")]
Depth = Annotated[int, Param("levels of the region segmentation (2**depth leaves)", ge=0, le=8)]
LevelWeights = Annotated[list[list[float]] | None, Param("[geometry, motion] weight per level; None: the "
                                                         "defaults")]
Blend = Annotated[Literal["polar", "linear"], Param("mapping blending: polar (eq. 3.18-3.20) or the linear "
                                                    "baseline of fig. 3.5")]
Confidence = Annotated[Literal["explained", "none"], Param("scale region weights by the share of motion they "
                                                           "explain, or not (the seed)")]
Ridge = Annotated[float, Param("ridge weight of the region fits", ge=0)]
Local = Annotated[bool, Param("learn a per-triangle linear individuality map from all examples first, trusted "
                              "per region as far as it predicts a left-out example (beyond the seed); false: "
                              "the seed's method alone")]
Vertex = Annotated[Literal["none", "only", "mean", "agree"],
                   Param("per-vertex individuality maps on DT's offsets (beyond the seed): agree (the default: "
                         "their mean with the gradient domain's result, pulled back to DT where the two "
                         "disagree), mean, only, or none (the gradient domain alone, as the split stages); see "
                         "docs/character_transfer.md")]


def _training(training, examples: Rig) -> list:
    names = list(training) if training is not None else list(examples.names)
    if not names:
        raise InputError("no training examples: give at least one artist example")
    return names


def _artist(examples: Rig, names: list, target: Mesh):
    """The artist's sculpts of the training expressions [shape=(M, V, 3)], checked against the target."""
    from .character import training_indices
    from .meshio import same_points
    from .transfer import check_shapes

    ex_idx = training_indices(examples.names, names, where="artist examples")
    if examples.offsets.shape[1] != len(target.points):
        raise InputError(f"the artist examples have {examples.offsets.shape[1]} vertices but the target has "
                         f"{len(target.points)}; sculpt them on the target mesh")
    if examples.neutral is not target:
        # offsets from another neutral (the source's, a copy of an older target) would carry
        # the difference of the two faces into every example
        same_points(examples.neutral.points, target.points, units=_units_of(target),
                    where_a=f"the artist examples' neutral {_where_mesh(examples.neutral, examples)}",
                    where_b=f"the target mesh {_where_mesh(target)}")
    check_shapes(target.points, examples.offsets, examples.names, what="artist examples")
    return examples.offsets[ex_idx]


def _where_mesh(mesh: Mesh, rig: Rig | None = None) -> str:
    """How messages name a mesh: its file, else its rig's, else its name."""
    src = mesh.meta.get("source") or (rig.meta.get("source") if rig is not None else None)
    return f"({src})" if src else repr(mesh.name)


def _segment(target: Mesh, artist, depth, level_weights) -> Regions:
    from .segmentation import DEFAULT_LEVEL_WEIGHTS, hierarchical_segmentation

    lw = [tuple(w) for w in level_weights] if level_weights is not None else DEFAULT_LEVEL_WEIGHTS
    labels = hierarchical_segmentation(target.points, target.triangles, artist, depth=depth, level_weights=lw)
    return Regions(labels=labels, names=[f"region{r:02d}" for r in range(int(labels.max()) + 1)], depth=depth,
                   meta={"level_weights": [list(w) for w in lw]})


def _check_regions(regions: Regions, target: Mesh) -> Regions:
    if regions.labels.shape != (len(target.triangles),):
        raise InputError(f"the regions label {len(regions.labels)} triangles but the target has "
                         f"{len(target.triangles)}")
    return regions


def _ct_rig(dt: Rig, offsets, *, training, blend, confidence, info, solver, t_dt, t_ct) -> Rig:
    """The refined rig, with the meta mesh.evaluate and the USD writer read."""
    meta = {"method": "character_transfer", "training": list(training), "blend": blend, "confidence": confidence,
            "pins": solver.pins.tolist(), "backend": solver.backend, "seconds_dt": t_dt, "seconds_ct": t_ct}
    # vertex="only" neither blends nor solves: no region weights, no blended mappings to count
    for k in ("weights", "inverted_mappings"):
        if k in info:
            meta[k] = info[k]
    if "inverted_examples" in info:
        meta["inverted_examples"] = int(info["inverted_examples"])
    return Rig(neutral=dt.neutral, names=list(dt.names), offsets=offsets, meta=meta)


@node("mesh.segment", version=1, output="regions")
def segment(target: Mesh, examples: Rig, *, training: Training = None, depth: Depth = 4,
            level_weights: LevelWeights = None) -> Regions:
    """Hierarchical region segmentation of the target from the artist's examples (seed eq.
    3.11-3.15, fig. 3.4): 2-means splits of triangle features (rest positions, the examples'
    displacements), geometry first, motion in the later levels; connected patches.

    `examples` is a rig on the target's mesh holding the artist's sculpts.
    """
    from .meshio import check_mesh

    check_mesh(target.points, target.triangles, where=f"target mesh {target.name!r}")
    return _segment(target, _artist(examples, _training(training, examples), target), depth, level_weights)


@node("mesh.blend_map", version=1, output="mappings")
def blend_map(dt: Rig, examples: Rig, regions: Regions, *, training: Training = None, blend: Blend = "polar",
              confidence: Confidence = "explained", ridge: Ridge = 1e-4, local: Local = True) -> BlendedMappings:
    """The individuality of the artist's examples, blended per region for every rough blendshape.

    Learns ``f_m = t_m s_m^-1`` per example and triangle (eq. 3.10), fits each region's weights
    ``v_r ~= B_r w_r`` by bounded least squares (eq. 3.16-3.17) and blends the mappings, polar
    (eq. 3.18-3.20: ``Rot = prod_m slerp(I, q(R_m), w_m)``, ``Sym = expm(sum_m w_m logm S_m)``,
    ``F = Rot Sym``) or linear (``I + sum_m w_m (f_m - I)``, fig. 3.5). `dt` is the rough rig
    on the target (mesh.deformation_transfer), `regions` any segmentation of its triangles.
    """
    from .character import blended_mappings, training_indices

    names = _training(training, examples)
    rough_idx = training_indices(dt.names, names, where="rough rig")
    artist = _artist(examples, names, dt.neutral)
    _check_regions(regions, dt.neutral)
    active, maps, starts, info = blended_mappings(
        dt.neutral.points, dt.neutral.triangles, dt.offsets, dt.offsets[rough_idx], artist, regions.labels,
        blend=blend, ridge=ridge, confidence=confidence, local=local,
        on_progress=progress.callback("blending mappings", len(dt.names)))
    return BlendedMappings(names=list(dt.names), n_triangles=len(dt.neutral.triangles), active=active,
                           mappings=maps, starts=starts, weights=info["weights"], training=names, blend=blend,
                           inverted=info["inverted_mappings"], inverted_examples=int(info["inverted_examples"]),
                           local=info["local"], examples=artist, example_of=info["example_of"],
                           meta={"confidence": confidence, "ridge": ridge, "regions": regions.n_regions,
                                 "local": local})


@node("mesh.solve_transfer", version=1, output="rig")
def solve_transfer(dt: Rig, mappings: BlendedMappings, *,
                   pins: Annotated[list[int] | None, Param("target vertices held at rest; None: those "
                                                           "Deformation Transfer held (dt's meta)")] = None
                   ) -> Rig:
    """The global solve of Character Transfer (seed eq. 3.21-3.23): per blendshape, the vertex
    positions whose gradients best match ``B_i = F_i J_i``, the blended mapping times the
    rough gradient, with the target's one factorisation. Continuous across region borders."""
    from .character import solve_blended
    from .solver import GradientSolver

    if list(mappings.names) != list(dt.names) or mappings.n_triangles != len(dt.neutral.triangles):
        raise InputError(f"the blended mappings are of {len(mappings.names)} blendshapes on {mappings.n_triangles} "
                         f"triangles, the rough rig has {len(dt.names)} on {len(dt.neutral.triangles)}")
    solver = GradientSolver(dt.neutral.points, dt.neutral.triangles,
                            pins=pins if pins is not None else dt.meta.get("pins"))
    t0 = time.perf_counter()
    offsets = solve_blended(solver, dt.offsets, (mappings.of(k) for k in range(len(dt.names))),
                            local=mappings.local, examples=mappings.examples, example_of=mappings.example_of,
                            on_progress=progress.callback("character transfer solve", len(dt.names)))
    t_ct = time.perf_counter() - t0
    note(f"character transfer solve ({mappings.blend}, {len(mappings.training)} examples): {t_ct:.2f} s for "
         f"{len(dt.names)} shapes")
    info = {"weights": mappings.weights, "inverted_mappings": mappings.inverted,
            "inverted_examples": mappings.inverted_examples}
    return _ct_rig(dt, offsets, training=mappings.training, blend=mappings.blend,
                   confidence=mappings.meta.get("confidence", "explained"), info=info, solver=solver,
                   t_dt=dt.meta.get("seconds"), t_ct=t_ct)


class CharacterTransferResult(NamedTuple):
    rig: Rig
    dt: Rig
    regions: Regions


@node("mesh.character_transfer", version=3)
def character_transfer(rig: Rig, target: Mesh, examples: Rig, correspondence: Correspondence | None = None,
                       regions: Regions | None = None, *, training: Training = None, blend: Blend = "polar",
                       depth: Depth = 4, level_weights: LevelWeights = None, confidence: Confidence = "explained",
                       ridge: Ridge = 1e-4, local: Local = True, vertex: Vertex = "agree",
                       pins: Annotated[list[int] | None, Param("target vertices held at rest")] = None
                       ) -> CharacterTransferResult:
    """Character Transfer: refine Deformation-Transferred blendshapes with the individuality of
    a few artist examples (seed ch. 3). One factorisation serves DT and the final solve.

    `examples` is a rig on the target's mesh holding the artist's sculpts (named after source
    shapes); `regions` (optional) replaces the automatic segmentation with hand-made regions.
    The stages as nodes: mesh.deformation_transfer, mesh.segment, mesh.blend_map,
    mesh.solve_transfer (this node blends and solves one blendshape at a time, so it never
    holds every blended mapping at once). `vertex` (the per-vertex maps) exists on this node
    only: the split stages carry gradient-domain mappings.
    """
    from . import character as ct
    from .meshio import check_mesh

    check_mesh(target.points, target.triangles, where=f"target mesh {target.name!r}")
    names = _training(training, examples)
    src_idx = ct.training_indices(rig.names, names, where="source rig")
    artist = _artist(examples, names, target)
    pairs, rig = _check_corr(correspondence, rig, target)
    t0 = time.perf_counter()
    solver, rough = _dt(rig, target, pairs, pins)
    t_dt = time.perf_counter() - t0
    seg = _check_regions(regions, target) if regions is not None else _segment(target, artist, depth, level_weights)
    bar = progress.callback("character transfer", len(rig.names))
    t1 = time.perf_counter()
    offsets, info = ct.character_transfer(solver, rough, rough[src_idx], artist, seg.labels, blend=blend,
                                          ridge=ridge, confidence=confidence, local=local, vertex=vertex,
                                          on_progress=bar)
    t_ct = time.perf_counter() - t1
    note(f"character transfer ({blend}{'' if vertex == 'none' else f', vertex maps {vertex}'}, {seg.n_regions} regions, {len(names)} examples): "
         f"DT {t_dt:.2f} s, CT {t_ct:.2f} s for {len(rig.names)} shapes")
    dt_rig = Rig(neutral=target, names=list(rig.names), offsets=rough,
                 meta={"method": "deformation_transfer", "pins": solver.pins.tolist()})
    return CharacterTransferResult(_ct_rig(dt_rig, offsets, training=names, blend=blend, confidence=confidence,
                                           info=info, solver=solver, t_dt=t_dt, t_ct=t_ct), dt_rig, seg)


# --------------------------------------------------------------------------- evaluation
class Evaluation(NamedTuple):
    table_3_1: Table
    table_3_2: Table
    inversions: Table


@node("mesh.evaluate", version=2)
def evaluate(truth: Rig, dt: Rig, ct: Rig, ct_hand: Rig | None = None, ct_linear: Rig | None = None, *,
             frames: Annotated[int, Param("frames of the random animation (Table 3.2)", ge=1)] = 270,
             seed: Annotated[int, Param("seed of the random animation", ge=0)] = 0) -> Evaluation:
    """The seed's Tables 3.1 (held-out RMSE) and 3.2 (random animation RMSE), and inverted
    triangles, against the artist's sculpts of every expression (`truth`)."""
    from . import evaluation as ev

    methods = {"DT (Sumner 2004)": dt}
    if ct_hand is not None:
        methods["CT, hand regions"] = ct_hand
    methods["Character Transfer"] = ct
    if ct_linear is not None:
        methods["CT, linear blend"] = ct_linear
    names = list(truth.names)
    for label, r in methods.items():
        if list(r.names) != names or r.offsets.shape != truth.offsets.shape:
            raise InputError(f"{label}: its shapes {list(r.names)[:4]}... do not match the ground truth's")
    training = list(ct.meta.get("training", []))
    heldout = [n for n in names if n not in training]
    offs = {k: r.offsets for k, r in methods.items()}
    rows, mean = ev.heldout_table(names, heldout, truth.offsets, offs)
    relatives = truth.meta.get("relatives", {})
    body = [r + [("yes" if r[0] in relatives else "no") if relatives else ""] for r in rows]
    body.append(["mean (held-out)"] + [mean[m] for m in offs] + [""])
    if relatives:
        for label, sel in (("mean (has a relative)", [n for n in heldout if n in relatives]),
                           ("mean (no relative)", [n for n in heldout if n not in relatives])):
            if sel:
                _, mm = ev.heldout_table(names, sel, truth.offsets, offs)
                body.append([label] + [mm[m] for m in offs] + [""])
    units = _units_of(truth)
    t31 = Table(title=f"Table 3.1: RMSE ({units}) over all vertices, held-out expressions vs. the artist",
                columns=["expression", *offs, "relative of a training example"], rows=body,
                notes=f"training examples: {', '.join(training)}; seed (cm, its own characters): DT 3.629, regions by "
                      "hand 0.764, CT 0.611")
    W = ev.random_animation(len(names), n_frames=frames, seed=seed)
    t32 = Table(title=f"Table 3.2: RMSE ({units}) over all vertices of a {frames}-frame random animation of "
                      f"{len(names)} blendshapes", columns=list(offs),
                rows=[[ev.animation_rmse(o, truth.offsets, W) for o in offs.values()]],
                notes="seed (cm): DT 1.032, CT 0.726")
    inv_rows = []
    for label, r in methods.items():
        fl = sum(int(ev.flipped_triangles(truth.neutral.points, truth.neutral.triangles, r.offsets[names.index(n)],
                                          truth.offsets[names.index(n)]).sum()) for n in heldout)
        co = sum(int(ev.collapsed_triangles(truth.neutral.points, truth.neutral.triangles, r.offsets[names.index(n)],
                                            truth.offsets[names.index(n)]).sum()) for n in heldout)
        inv = r.meta.get("inverted_mappings")
        inv_rows.append([label, fl, co, int(np.sum(inv)) if inv is not None else ""])
    t_inv = Table(title="Inverted triangles over the held-out expressions",
                  columns=["method", "flipped vs. artist", "collapsed (<20% area)", "blended mappings det<=0"],
                  rows=inv_rows)
    return Evaluation(t31, t32, t_inv)


class BlendingStudy(NamedTuple):
    table: Table
    figure: File


@node("mesh.blending_study", version=1)
def blending_study(dt: Rig, examples: Rig, regions: Regions, *,
                   training: Annotated[list[str], Param("names of the artist examples")],
                   seed: Annotated[int, Param("seed the demo assets were made with", ge=0)] = 0,
                   target_spacing: Annotated[float | None, Param("as in mesh.demo_assets", gt=0)] = None,
                   figure: Annotated[str, OutputFile("PNG of linear vs polar blending (fig. 3.5)")] = "fig3_5_blending.png"
                   ) -> BlendingStudy:
    """Linear vs polar blending on in-between mixes of two training examples (demo only: the
    artist's sculpt of a mix comes from the demo character's rules). Seed fig. 3.5."""
    from . import demo, evaluation as ev, figures
    from .character import character_transfer as ct_fn, training_indices
    from .solver import GradientSolver

    d = demo.make_demo(seed=seed, target_spacing=target_spacing)
    pts, tri = d["target_points"], d["target_triangles"]
    if len(pts) != len(dt.neutral.points):
        raise InputError("blending_study needs the demo assets made with the same seed and target_spacing")
    idx = training_indices(dt.names, training, where="rough rig")
    ex = training_indices(examples.names, training, where="artist examples")
    solver = GradientSolver(pts, tri, pins=dt.meta.get("pins"))
    rows, worst = [], None
    for combo in demo.COMBINATIONS:
        if not all(n in training for n in combo):
            continue
        truth = demo.artist_combination(demo.CHARACTER, combo, pts, d["target_uv"], d["target_part"])
        rough = sum(w * dt.offsets[dt.names.index(n)] for n, w in combo.items())
        row = [" + ".join(f"{w:g} {n}" for n, w in combo.items()), ev.rmse(rough, truth)]
        outs = {}
        for blend in ("polar", "linear"):
            # the seed's blending alone, the comparison of fig. 3.5
            o, info = ct_fn(solver, rough[None], dt.offsets[idx], examples.offsets[ex], regions.labels, blend=blend,
                            local=False)
            outs[blend] = o[0]
            row += [ev.rmse(o[0], truth), int(ev.flipped_triangles(pts, tri, o[0], truth).sum()),
                    int(ev.collapsed_triangles(pts, tri, o[0], truth).sum()), int(info["inverted_mappings"][0])]
        rows.append(row)
        bad = sum(row[3:6]) + sum(row[7:10])
        if worst is None or bad > worst[0]:
            worst = (bad, row[0], rough, outs, truth)
    if worst is None:
        raise InputError(f"none of the demo's mixes uses only the training examples {training}")
    _, label, rough, outs, truth = worst
    flips = {f"{b} blending": ev.flipped_triangles(pts, tri, o, truth) | ev.collapsed_triangles(pts, tri, o, truth)
             for b, o in outs.items()}
    with atomic_path(figure) as tmp:
        figures.plot_blending(tmp, pts, tri, {"artist": truth, "linear blending": outs["linear"],
                                             "polar blending": outs["polar"]},
                              {"linear blending": flips["linear blending"], "polar blending": flips["polar blending"]},
                              title=f"{label}: flipped or collapsed triangles in red")
    table = Table(title=f"Linear vs polar blending on mixes of two training examples (RMSE {_units_of(dt)}, "
                        "triangle counts)",
                  columns=["mix", "DT RMSE", "polar RMSE", "polar flipped", "polar collapsed", "polar det<=0",
                           "linear RMSE", "linear flipped", "linear collapsed", "linear det<=0"], rows=rows)
    return BlendingStudy(table, File(str(figure)))


class Figures(NamedTuple):
    error_maps: File
    regions_figure: File


@node("mesh.figures", version=1)
def figures_node(truth: Rig, dt: Rig, ct: Rig, regions: Regions, ct_hand: Rig | None = None,
                 hand_regions: Regions | None = None, *,
                 expression: Annotated[str | None, Param("expression of the heat maps; None: the held-out one "
                                                         "where DT errs most")] = None,
                 error_maps: Annotated[str, OutputFile("PNG of per-method error heat maps (fig. 3.7)")] = "fig3_7_error_maps.png",
                 regions_figure: Annotated[str, OutputFile("PNG of the segmentation (fig. 3.4)")] = "fig3_4_regions.png"
                 ) -> Figures:
    """Error heat maps per method (seed fig. 3.7) and the region segmentation (fig. 3.4)."""
    from . import evaluation as ev, figures

    names = list(truth.names)
    training = list(ct.meta.get("training", []))
    if expression is None:
        held = [n for n in names if n not in training] or names
        expression = max(held, key=lambda n: ev.rmse(dt.offsets[names.index(n)], truth.offsets[names.index(n)]))
    if expression not in names:
        raise InputError(f"expression {expression!r} is not in the rig ({', '.join(names[:6])} ...)")
    k = names.index(expression)
    results = {"DT": dt.offsets[k]}
    if ct_hand is not None:
        results["CT hand regions"] = ct_hand.offsets[k]
    results["CT"] = ct.offsets[k]
    with atomic_path(error_maps) as tmp:
        figures.plot_error_maps(tmp, truth.neutral.points, truth.neutral.triangles, results, truth.offsets[k],
                                title=f"{expression} (held-out): error vs. the artist's sculpt")
    panels = {"automatic": regions.labels}
    if hand_regions is not None:
        panels["hand-made"] = hand_regions.labels
    with atomic_path(regions_figure) as tmp:
        figures.plot_regions(tmp, truth.neutral.points, truth.neutral.triangles, panels,
                             title="hierarchical region segmentation")
    return Figures(File(str(error_maps)), File(str(regions_figure)))


class Suggestion(NamedTuple):
    ranking: Table
    check: Table
    figure: File


@node("mesh.suggest_next", version=1)
def suggest_next(dt: Rig, regions: Regions, truth: Rig | None = None, *,
                 training: Annotated[list[str], Param("names of the examples already sculpted")],
                 count: Annotated[int, Param("how many suggestions", ge=1)] = 4,
                 n_random: Annotated[int, Param("random orders to compare with (needs truth)", ge=0)] = 4,
                 seed: Annotated[int, Param("seed of the random orders", ge=0)] = 0,
                 figure: Annotated[str, OutputFile("PNG of the error curve")] = "suggest_next.png") -> Suggestion:
    """Rank the expressions the artist should sculpt next by how much of the motion the current
    examples leave unexplained they would explain (beyond the seed). With `truth`, check the
    ranking against random orders."""
    from . import figures, suggest
    from .character import training_indices
    from .segmentation import region_vertices
    from .solver import GradientSolver

    idx = training_indices(dt.names, training, where="rough rig")
    members = region_vertices(regions.labels, dt.neutral.triangles, len(dt.neutral.points))
    order, shares = suggest.rank_next_examples(dt.offsets, idx, members, n=count)
    ranking = Table(title="What to sculpt next", columns=["rank", "expression", "share of unexplained motion explained"],
                    rows=[[i + 1, dt.names[k], s] for i, (k, s) in enumerate(zip(order, shares))])
    rows = []
    if truth is not None and n_random > 0:
        solver = GradientSolver(dt.neutral.points, dt.neutral.triangles, pins=dt.meta.get("pins"))
        sug, rnd = suggest.evaluate_order(solver, dt.offsets, truth.offsets, idx, order, regions.labels,
                                          steps=count, n_random=n_random, seed=seed,
                                          on_progress=progress.callback("checking the ranking",
                                                                        (1 + n_random) * count + 1))
        rows = [[j, float(sug[j]), float(rnd[:, j].mean()), float(rnd[:, j].min()), float(rnd[:, j].max())]
                for j in range(len(sug))]
        x = np.arange(len(sug))
        curves = {"suggested order": (x, sug, None, None),
                  f"random orders (n={n_random})": (x, rnd.mean(0), rnd.min(0), rnd.max(0))}
        with atomic_path(figure) as tmp:
            figures.plot_suggestion_curve(tmp, curves, ylabel=f"mean RMSE over all expressions ({_units_of(dt)})",
                                          title="Character Transfer error as examples are added")
    else:
        curves = {"greedy ranking": (np.arange(1, len(shares) + 1), np.asarray(shares), None, None)}
        with atomic_path(figure) as tmp:
            figures.plot_suggestion_curve(tmp, curves, ylabel="share of unexplained motion explained",
                                          title="what to sculpt next")
    check = Table(title=f"Mean RMSE ({_units_of(dt)}) over all expressions after adding examples",
                  columns=["examples added", "suggested order", "random mean", "random min", "random max"],
                  rows=rows, notes="" if rows else "no ground truth given: ranking not checked")
    return Suggestion(ranking, check, File(str(figure)))
