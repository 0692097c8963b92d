"""The stage helper every kagura writer uses, kagura's USD schemas, and validation.

Every stage kagura writes is Y up, has metersPerUnit, timeCodesPerSecond = the animation's fps,
start/end time codes and a default prim carrying ``KaguraProvenanceAPI`` (graph, node, cache
key, kagura version). Stages are written atomically: a previous file is never half-replaced.
"""
from __future__ import annotations

import re
from pathlib import Path

__all__ = ["register_schemas", "open_stage", "new_stage", "stamp_provenance", "apply_music",
           "save_stage", "validate_stage", "reference_layers", "relative_asset", "define_song"]

_registered = False


def _schema_dir() -> Path:
    import kagura.usd_schemas as pkg

    return Path(pkg.__file__).resolve().parent


def register_schemas() -> None:
    """Register kagura's codeless API schemas (usd_schemas/plugInfo.json) with USD, once."""
    global _registered
    if _registered:
        return
    from pxr import Plug

    Plug.Registry().RegisterPlugins(str(_schema_dir()))
    _registered = True


def open_stage(path):
    """Open a USD file for reading; a missing, unreadable or corrupt file is an InputError
    naming it (USD itself raises a Tf error from deep inside the C++ library)."""
    from pxr import Tf, Usd

    from kagura.runner.errors import InputError

    register_schemas()
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such USD file")
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        last = (str(e).strip().splitlines() or ["unknown error"])[-1]
        reason = re.sub(r"^.*? in file \S+ : ", "", last.strip()).strip("'")
        raise InputError(f"{path}: USD cannot read it ({reason})") from None
    if stage is None:
        raise InputError(f"{path}: USD cannot open it")
    return stage


def new_stage(*, fps: float = 24.0, start: float = 0.0, end: float = 0.0, up_axis: str = "Y",
              meters_per_unit: float = 0.01, root: str = "Root", root_type: str = "Xform"):
    """An in-memory stage with kagura's conventions and a default prim at ``/<root>``.

    Parameters
    ----------
    fps : float
        timeCodesPerSecond and framesPerSecond: one time code per animation frame.
    start, end : float
        startTimeCode and endTimeCode (frame numbers).
    up_axis : {"Y", "Z"}
    meters_per_unit : float
        0.01 for centimetres (kagura's meshes and BVH dances), 1.0 for metres.
    root, root_type : str
        Name and type of the default prim (``SkelRoot`` for skinned characters).

    Returns
    -------
    (stage, root_prim)
    """
    from pxr import Usd, UsdGeom

    register_schemas()
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(end)
    prim = stage.DefinePrim(f"/{root}", root_type)
    stage.SetDefaultPrim(prim)
    return stage, prim


def stamp_provenance(prim, info: dict) -> None:
    """Apply KaguraProvenanceAPI to `prim` with `info` (see kagura.runner.provenance())."""
    register_schemas()
    prim.ApplyAPI("KaguraProvenanceAPI")
    fields = {"graph": "graph", "graphFile": "graph_file", "node": "node", "nodeType": "node_type",
              "cacheKey": "cache_key", "version": "version"}
    for attr, key in fields.items():
        prim.GetAttribute(f"kagura:provenance:{attr}").Set(str(info.get(key, "")))


def apply_music(prim, *, bpm: float, beat_times, downbeat_times=(), source: str = "") -> None:
    """Apply KaguraMusicAPI: the tempo and beat times (seconds) the animation is timed to."""
    from pxr import Vt

    register_schemas()
    prim.ApplyAPI("KaguraMusicAPI")
    prim.GetAttribute("kagura:music:bpm").Set(float(bpm))
    prim.GetAttribute("kagura:music:beatTimes").Set(Vt.DoubleArray([float(t) for t in beat_times]))
    prim.GetAttribute("kagura:music:downbeatTimes").Set(Vt.DoubleArray([float(t) for t in downbeat_times]))
    prim.GetAttribute("kagura:music:source").Set(str(source))


def save_stage(stage, path, provenance: dict | None = None) -> Path:
    """Stamp provenance on the default prim and write `stage` to `path` atomically.

    `stage` may also be an Sdf layer (written as it is; provenance must then be stamped
    before). The format follows the extension (.usda text, .usdc binary). Returns the path.
    """
    from kagura.runner import atomic_path

    path = Path(path)
    if provenance is not None:
        stamp_provenance(stage.GetDefaultPrim(), provenance)
    layer = stage.GetRootLayer() if hasattr(stage, "GetRootLayer") else stage
    with atomic_path(path) as tmp:
        if not layer.Export(str(tmp)):
            raise OSError(f"USD could not write {path}")
    return path


def validate_stage(path_or_stage) -> list[str]:
    """Every problem UsdValidation finds in a stage (all registered validators); [] when clean."""
    from pxr import Usd, UsdValidation

    register_schemas()
    if isinstance(path_or_stage, (str, Path)):
        from kagura.runner.errors import InputError

        try:
            stage = open_stage(path_or_stage)
        except InputError as e:
            return [str(e)]
    else:
        stage = path_or_stage
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    out = []
    for e in ctx.Validate(stage):
        if e.HasNoError():
            continue
        sites = ", ".join(str(s.GetPrim().GetPath()) for s in e.GetSites() if s.GetPrim()) if e.GetSites() else ""
        out.append(f"{e.GetName()}: {e.GetMessage()}" + (f" ({sites})" if sites else ""))
    return out


def reference_layers(layer, prim_path, layers, *, anchor) -> list[str]:
    """Reference `layers` (files, strongest first) on the prim spec at `prim_path` of the Sdf
    `layer`, each by its path relative to the folder of `anchor` (the file the layer is saved
    as), so a shot folder moves as a whole.

    It authors the layer, not a stage: an in-memory stage would try to compose the references
    against its anonymous layer, where relative paths resolve to nothing (and USD warns). Each
    layer's default prim is referenced: layers written under one root name (``/Performer``)
    land on the prim whatever it is called.

    Returns
    -------
    list of str
        The relative asset paths, in the order given.
    """
    from pxr import Sdf

    spec = layer.GetPrimAtPath(Sdf.Path(str(prim_path))) or Sdf.CreatePrimInLayer(layer, Sdf.Path(str(prim_path)))
    rel = [relative_asset(f, anchor) for f in layers]
    spec.referenceList.prependedItems = [Sdf.Reference(r) for r in rel]
    return rel


def relative_asset(file, anchor) -> str:
    """`file` as an asset path relative to the folder of `anchor` ("./song.wav", "../rig.usda")."""
    import os

    rel = Path(os.path.relpath(Path(file).resolve(), Path(anchor).resolve().parent)).as_posix()
    return rel if rel.startswith(".") else f"./{rel}"


def define_song(stage, prim_path, file, *, anchor, start_time: float = 0.0, end_time: float | None = None):
    """A UsdMedia SpatialAudio prim playing `file` once, non-spatially, from time code `start_time`.

    The file is written as a path relative to `anchor`'s folder (the layer the prim is saved
    in). `end_time` (time code) is the song's end; None leaves it to the file's length.

    Returns
    -------
    UsdMedia.SpatialAudio
    """
    from pxr import Sdf, UsdMedia

    audio = UsdMedia.SpatialAudio.Define(stage, prim_path)
    audio.CreateFilePathAttr(Sdf.AssetPath(relative_asset(file, anchor)))
    audio.CreateAuralModeAttr(UsdMedia.Tokens.nonSpatial)
    audio.CreatePlaybackModeAttr(UsdMedia.Tokens.onceFromStartToEnd if end_time is not None
                                 else UsdMedia.Tokens.onceFromStart)
    audio.CreateStartTimeAttr(float(start_time))
    if end_time is not None:
        audio.CreateEndTimeAttr(float(end_time))
    return audio
