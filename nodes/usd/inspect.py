"""What a USD file holds, for a person or a script (``kagura inspect FILE [--json]``).

Read from the composed stage: prims by type, each Skeleton's joints, each mesh's blendshapes,
the time range and fps, the layer stack and the files it references, audio prims (with
whether their file exists), and kagura's applied schemas (provenance, music, regions).
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

__all__ = ["inspect_stage", "format_inspection"]


def inspect_stage(path) -> dict:
    """A JSON-ready description of the composed stage at `path` (see the module docstring).

    Raises
    ------
    InputError
        The file is missing or USD cannot read it.
    """
    from pxr import Usd, UsdGeom, UsdMedia, UsdSkel

    from .stage import open_stage

    stage = open_stage(path)
    prims = [p for p in stage.Traverse()]
    info = {
        "file": str(path),
        "default_prim": str(stage.GetDefaultPrim().GetPath()) if stage.GetDefaultPrim() else "",
        "up_axis": str(UsdGeom.GetStageUpAxis(stage)),
        "meters_per_unit": float(UsdGeom.GetStageMetersPerUnit(stage)),
        "fps": float(stage.GetTimeCodesPerSecond()),
        "start": float(stage.GetStartTimeCode()),
        "end": float(stage.GetEndTimeCode()),
        "seconds": float((stage.GetEndTimeCode() - stage.GetStartTimeCode()) / (stage.GetTimeCodesPerSecond() or 1)),
        "prims_by_type": dict(sorted(Counter(str(p.GetTypeName()) or "(untyped)" for p in prims).items())),
        "layers": [_layer_name(layer, path) for layer in stage.GetUsedLayers() if not layer.anonymous],
        "skeletons": [], "meshes": [], "animations": [], "audio": [], "kagura": [],
    }
    for p in prims:
        if p.IsA(UsdSkel.Skeleton):
            joints = list(UsdSkel.Skeleton(p).GetJointsAttr().Get() or [])
            src = UsdSkel.BindingAPI(p).GetAnimationSourceRel().GetTargets() if p.HasAPI(UsdSkel.BindingAPI) else []
            info["skeletons"].append({"path": str(p.GetPath()), "joints": len(joints),
                                      "joint_names": [j.rsplit("/", 1)[-1] for j in joints],
                                      "animation": str(src[0]) if src else ""})
        elif p.IsA(UsdGeom.Mesh):
            shapes = list(UsdSkel.BindingAPI(p).GetBlendShapesAttr().Get() or [])
            info["meshes"].append({"path": str(p.GetPath()),
                                   "points": len(UsdGeom.Mesh(p).GetPointsAttr().Get() or []),
                                   "faces": len(UsdGeom.Mesh(p).GetFaceVertexCountsAttr().Get() or []),
                                   "blendshapes": len(shapes), "skinned": p.HasAPI(UsdSkel.BindingAPI)})
        elif p.IsA(UsdSkel.Animation):
            a = UsdSkel.Animation(p)
            times = sorted(set(a.GetRotationsAttr().GetTimeSamples()) | set(a.GetBlendShapeWeightsAttr().GetTimeSamples()))
            info["animations"].append({"path": str(p.GetPath()), "joints": len(a.GetJointsAttr().Get() or []),
                                       "blendshapes": len(a.GetBlendShapesAttr().Get() or []),
                                       "samples": len(times), "first": times[0] if times else None,
                                       "last": times[-1] if times else None})
        elif p.IsA(UsdMedia.SpatialAudio):
            au = UsdMedia.SpatialAudio(p)
            asset = au.GetFilePathAttr().Get()
            resolved = asset.resolvedPath if asset else ""
            info["audio"].append({"path": str(p.GetPath()), "file": asset.path if asset else "",
                                  "resolved": resolved, "exists": bool(resolved) and Path(resolved).is_file(),
                                  "start": float(au.GetStartTimeAttr().Get() or 0.0)})
        applied = [s for s in p.GetAppliedSchemas() if s.startswith("Kagura")]
        if applied:
            values = {}
            for attr in p.GetAttributes():
                if attr.GetName().startswith("kagura:") and attr.HasAuthoredValue():
                    v = attr.Get()
                    values[attr.GetName()] = list(v) if hasattr(v, "__len__") and not isinstance(v, str) else v
            info["kagura"].append({"path": str(p.GetPath()), "schemas": applied,
                                   "values": {k: (float(v) if isinstance(v, float) else v) for k, v in values.items()}})
    info["blendshapes"] = sum(m["blendshapes"] for m in info["meshes"])
    return info


def _layer_name(layer, anchor) -> str:
    import os

    real = layer.realPath or layer.identifier
    try:
        return os.path.relpath(real, Path(anchor).resolve().parent)
    except ValueError:
        return real


def format_inspection(info: dict) -> str:
    """The inspection as text, one section per kind of thing."""
    lines = [f"{info['file']}",
             f"  default prim {info['default_prim'] or '(none)'}, {info['up_axis']} up, "
             f"{info['meters_per_unit']:g} m per unit",
             f"  time codes {info['start']:g} .. {info['end']:g} at {info['fps']:g} fps ({info['seconds']:.3f} s)",
             "  prims: " + ", ".join(f"{t} {n}" for t, n in info["prims_by_type"].items()),
             "  layers: " + ", ".join(info["layers"])]
    for s in info["skeletons"]:
        names = ", ".join(s["joint_names"][:8]) + (" ..." if s["joints"] > 8 else "")
        lines.append(f"  skeleton {s['path']}: {s['joints']} joints ({names})"
                     + (f", animated by {s['animation']}" if s["animation"] else ", no animation"))
    for m in info["meshes"]:
        lines.append(f"  mesh {m['path']}: {m['points']} points, {m['faces']} faces, {m['blendshapes']} blendshapes"
                     + (", skinned" if m["skinned"] else ""))
    for a in info["animations"]:
        rng = f"{a['first']:g} .. {a['last']:g}" if a["samples"] else "no samples"
        lines.append(f"  animation {a['path']}: {a['joints']} joints, {a['blendshapes']} blendshapes, "
                     f"{a['samples']} samples ({rng})")
    for au in info["audio"]:
        lines.append(f"  audio {au['path']}: {au['file']} from time code {au['start']:g}"
                     + ("" if au["exists"] else "  (FILE MISSING)"))
    for k in info["kagura"]:
        lines.append(f"  {k['path']}: {', '.join(k['schemas'])}")
        for name, v in k["values"].items():
            text = f"{len(v)} values" if isinstance(v, list) and len(v) > 6 else repr(v)
            lines.append(f"      {name} = {text}")
    return "\n".join(lines)
