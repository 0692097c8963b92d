"""What Blender's USD importer leaves out of a shot: its fps, frame range and song.

Pure Python: pxr when Blender's Python has it (Blender bundles USD), else a reading of the
shot's own .usda text (stage metadata and SpatialAudio prims are authored in the shot layer).
"""
from __future__ import annotations

import os
import re

__all__ = ["shot_info"]


def shot_info(path: str) -> dict:
    """``{"fps", "start", "end", "audio": [{"name", "file", "start"}]}`` of a USD stage.

    Audio files are absolute paths, resolved against the layer that names them.
    """
    try:
        from pxr import Usd, UsdMedia
    except ImportError:
        return _from_text(path)
    stage = Usd.Stage.Open(str(path))
    audio = []
    for prim in stage.Traverse():
        if prim.IsA(UsdMedia.SpatialAudio):
            a = UsdMedia.SpatialAudio(prim)
            asset = a.GetFilePathAttr().Get()
            file = asset.resolvedPath if asset and asset.resolvedPath else (asset.path if asset else "")
            audio.append({"name": prim.GetName(), "file": file, "start": float(a.GetStartTimeAttr().Get() or 0.0)})
    return {"fps": float(stage.GetTimeCodesPerSecond()), "start": float(stage.GetStartTimeCode()),
            "end": float(stage.GetEndTimeCode()), "audio": audio}


def _number(text: str, key: str, default: float) -> float:
    m = re.search(rf"\b{key}\s*=\s*([-+0-9.eE]+)", text)
    return float(m.group(1)) if m else default


def _from_text(path: str) -> dict:
    with open(path, "rb") as f:
        head = f.read(8)
        if not head.startswith(b"#usda"):
            raise RuntimeError(f"{path}: a binary USD file needs pxr, which this Python lacks; "
                               "export the shot as .usda")
        text = (head + f.read()).decode("utf-8")
    # the layer's metadata: the parenthesised block after the first line, closed by ")" alone on a line
    rest = text.split("\n", 1)[1] if "\n" in text else ""
    header = rest[:rest.find("\n)")] if rest.lstrip().startswith("(") else ""
    tcps = _number(header, "timeCodesPerSecond", 24.0)
    fps = _number(header, "framesPerSecond", tcps) if "timeCodesPerSecond" not in header else tcps
    audio = []
    for m in re.finditer(r'def\s+SpatialAudio\s+"([^"]+)"[^{]*\{([^}]*)\}', text):
        body = m.group(2)
        fm = re.search(r"asset\s+filePath\s*=\s*@([^@]*)@", body)
        file = fm.group(1) if fm else ""
        if file and not os.path.isabs(file):
            file = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(path)), file))
        audio.append({"name": m.group(1), "file": file, "start": _number(body, "startTime", 0.0)})
    return {"fps": fps, "start": _number(header, "startTimeCode", 0.0), "end": _number(header, "endTimeCode", 0.0),
            "audio": audio}
