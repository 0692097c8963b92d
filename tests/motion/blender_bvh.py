"""Blender's own BVH import as the reference for kagura's reading and writing of BVH."""
from __future__ import annotations

import json

import numpy as np

from tests.support.blender import run_blender

_SCRIPT = '''
answers = []
for path, frames in json.loads(sys.argv[1]):
    # each file into factory settings, as a Blender started for it alone would
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_anim.bvh(filepath=path)
    if "FINISHED" not in result:
        raise RuntimeError(f"import_anim.bvh of {path} returned {result}")
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    out = {"names": [b.name for b in arm.pose.bones], "positions": []}
    for f in frames:
        # the importer keys file frame f on scene frame 1 + f (frame_start 1, no fps scaling)
        scene.frame_set(1 + f)
        out["positions"].append([list(arm.matrix_world @ b.head) for b in arm.pose.bones])
    answers.append(out)
print(json.dumps(answers))
'''


def blender_bvh_positions(path, frames) -> tuple[list, np.ndarray]:
    """Joint world positions of Blender's import of a BVH file, in the file's Y-up frame.

    Parameters
    ----------
    path : str or Path
    frames : sequence of int
        Frames of the file (0 = its first MOTION line).

    Returns
    -------
    names : list of str
        Bone names, in Blender's order.
    positions : np.ndarray [shape=(F, J, 3)]
        Blender's Z-up world coordinates taken back to the file's Y up (the importer's
        default axis conversion maps x, y, z to x, -z, y).
    """
    return blender_bvh_positions_of([(path, frames)])[0]


def blender_bvh_positions_of(jobs) -> list[tuple[list, np.ndarray]]:
    """:func:`blender_bvh_positions` of each ``(path, frames)`` of `jobs`, in one Blender
    process (Blender's start is most of an import's time): each file is imported into
    factory settings."""
    ans = run_blender(_SCRIPT, json.dumps([[str(p), [int(f) for f in frames]] for p, frames in jobs]))
    out = []
    for a in ans:
        p = np.asarray(a["positions"], dtype=float)
        out.append((a["names"], np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)))
    return out
