"""kagura shot importer for Blender 4.2+: a USD shot with its fps, frame range and song.

Blender's own USD importer brings in the armature, the skinned meshes, the shape keys and
their animation, but keeps the scene at 24 fps and turns a UsdMedia SpatialAudio prim into an
empty. This add-on imports with it, then sets the scene's fps and frame range from the stage
and puts every audio prim's file on the sequencer at its start time. It needs bpy (and pxr
when Blender has it) only: none of kagura's own dependencies.

File > Import > kagura shot (.usd, .usda, .usdc); from a script: ``kagura_shot.import_shot(path)``.
"""
from __future__ import annotations

import os

try:
    import bpy
    from bpy_extras.io_utils import ImportHelper
except ImportError:  # read outside Blender (packaging, kagura's tests): only shotinfo is usable
    bpy = None

from .shotinfo import shot_info

bl_info = {
    "name": "kagura shot",
    "author": "kagura",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "File > Import > kagura shot",
    "description": "Import a kagura USD shot with its fps, frame range and song",
    "category": "Import-Export",
}

__all__ = ["import_shot", "shot_info", "register", "unregister"]


def import_shot(path: str, *, scene=None) -> dict:
    """Import the stage at `path` and set up the scene to play it as kagura wrote it.

    Returns
    -------
    dict
        The stage's ``fps``, ``start``, ``end``, ``audio`` and the names of the new objects.
    """
    info = shot_info(path)
    before = set(bpy.data.objects)
    result = bpy.ops.wm.usd_import(filepath=str(path))
    if "FINISHED" not in result:
        raise RuntimeError(f"Blender's USD import of {path} returned {result}")
    scene = scene or bpy.context.scene
    fps = info["fps"]
    # Blender's fps is an integer over a float base: 29.97 is 30 / 1.001
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
    # keys land on frame = time code, so the range is the stage's time codes
    scene.frame_start = int(round(info["start"]))
    scene.frame_end = int(round(info["end"]))
    if info["audio"]:
        ed = scene.sequence_editor or scene.sequence_editor_create()
        # Blender 5 renamed `sequences` to `strips`; an empty collection is falsy, so test the name
        strips = ed.strips if hasattr(ed, "strips") else ed.sequences
        for k, a in enumerate(info["audio"]):
            if not os.path.isfile(a["file"]):
                raise FileNotFoundError(f"{path}: audio prim {a['name']} names {a['file']}, which does not exist")
            strips.new_sound(a["name"], a["file"], channel=1 + k, frame_start=int(round(a["start"])))
    info["objects"] = sorted(o.name for o in set(bpy.data.objects) - before)
    return info


if bpy is not None:
    class IMPORT_OT_kagura_shot(bpy.types.Operator, ImportHelper):
        """Import a kagura USD shot (fps, frame range and song included)"""

        bl_idname = "import_scene.kagura_shot"
        bl_label = "Import kagura shot"
        bl_options = {"REGISTER", "UNDO"}
        filter_glob: bpy.props.StringProperty(default="*.usd;*.usda;*.usdc", options={"HIDDEN"})

        def execute(self, context):
            try:
                info = import_shot(self.filepath, scene=context.scene)
            except (RuntimeError, FileNotFoundError) as e:
                self.report({"ERROR"}, str(e))
                return {"CANCELLED"}
            self.report({"INFO"}, f"kagura shot: {info['fps']:g} fps, frames {info['start']:g}-{info['end']:g}, "
                                  f"{len(info['audio'])} sound strip(s)")
            return {"FINISHED"}

    def _menu(self, context):
        self.layout.operator(IMPORT_OT_kagura_shot.bl_idname, text="kagura shot (.usd, .usda, .usdc)")


def register():
    bpy.utils.register_class(IMPORT_OT_kagura_shot)
    bpy.types.TOPBAR_MT_file_import.append(_menu)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(_menu)
    bpy.utils.unregister_class(IMPORT_OT_kagura_shot)
