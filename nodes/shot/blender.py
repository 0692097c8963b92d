"""Blender delivery: the kagura_shot add-on (kagura_shot/), its zip, and running it in bpy.

The add-on is plain files next to this module that import bpy (and pxr when Blender has it)
only, so it runs on Blender's own Python, where kagura and its dependencies are not
installed. :func:`blender_import` runs it in a separate Blender process: a Blender
executable (``blender --background``) or a Python that has the bpy module (kagura's tests
use ``.venv-blender``; bpy pins numpy<2 and so never shares kagura's environment).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

from kagura.runner.errors import InputError

__all__ = ["addon_dir", "build_addon_zip", "find_blender", "blender_import"]

_FILES = ("__init__.py", "shotinfo.py", "blender_manifest.toml")


def addon_dir() -> Path:
    """The add-on's folder (kagura_shot/, installed with kagura)."""
    return Path(__file__).resolve().parent / "kagura_shot"


def build_addon_zip(path) -> Path:
    """Write the add-on as a zip that Blender 4.2+ installs (Preferences > Add-ons > Install
    from Disk): one top folder ``kagura_shot/`` with bl_info and a blender_manifest.toml."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name in _FILES:
            z.write(addon_dir() / name, f"kagura_shot/{name}")
    return path


def find_blender(blender: str | None = None) -> str:
    """The Blender to run: `blender`, else $KAGURA_BLENDER_PYTHON, else a ``.venv-blender``
    beside the working folder, else ``blender`` on the PATH."""
    for candidate in (blender, os.environ.get("KAGURA_BLENDER_PYTHON"),
                      str(Path.cwd() / ".venv-blender" / "bin" / "python"), shutil.which("blender")):
        if candidate and (Path(candidate).is_file() or shutil.which(candidate)):
            return candidate
    raise InputError("no Blender found: pass --blender (a Blender executable or a Python with bpy), set "
                     "KAGURA_BLENDER_PYTHON, or make .venv-blender (make test does)")


_SCRIPT = """
import json, os, sys
sys.path.insert(0, {addon_parent!r})
import bpy
import kagura_shot
bpy.ops.wm.read_factory_settings(use_empty=True)
info = kagura_shot.import_shot({shot!r})
save = {save!r}
if save:
    bpy.ops.wm.save_as_mainfile(filepath=save)
scene = bpy.context.scene
ed = scene.sequence_editor
strips = (ed.strips if hasattr(ed, "strips") else ed.sequences) if ed else []
info["scene"] = {{"fps": scene.render.fps / scene.render.fps_base, "frame_start": scene.frame_start,
                 "frame_end": scene.frame_end,
                 "sounds": [{{"name": s.name, "file": os.path.normpath(bpy.path.abspath(s.sound.filepath)), "frame_start": s.frame_start,
                             "frame_final_end": s.frame_final_end}} for s in strips if s.type == "SOUND"]}}
print("KAGURA_SHOT " + json.dumps(info))
"""


def blender_import(shot, *, blender: str | None = None, save=None, timeout: float = 600) -> dict:
    """Import `shot` into a fresh Blender scene with the add-on; optionally save it as a .blend.

    Returns
    -------
    dict
        What the add-on read (fps, start, end, audio, objects) and the scene it made
        (``scene``: fps, frame range, sound strips).
    """
    shot = Path(shot).resolve()
    if not shot.is_file():
        raise InputError(f"{shot}: no such USD file")
    exe = find_blender(blender)
    script = _SCRIPT.format(addon_parent=str(addon_dir().parent), shot=str(shot),
                            save=str(Path(save).resolve()) if save else "")
    is_python = Path(exe).name.startswith("python")
    cmd = [exe, "-c", script] if is_python else [exe, "--background", "--factory-startup", "--python-expr", script]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONNOUSERSITE": "1"})
    lines = [l for l in proc.stdout.splitlines() if l.startswith("KAGURA_SHOT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"Blender ({exe}) could not import {shot} (exit {proc.returncode}):\n"
                           f"{(proc.stderr or proc.stdout)[-3000:]}")
    return json.loads(lines[-1][len("KAGURA_SHOT "):])
