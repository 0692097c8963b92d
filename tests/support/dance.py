"""A dance stage in a real Blender against kagura's own forward kinematics (tests only)."""
from __future__ import annotations

import numpy as np

from kagura.nodes.motion.usd_io import bone_proxies, deform_proxies

from .blender import run_blender

_SCRIPT = '''
    import bpy
    objs = import_usd(sys.argv[1])
    frames = [int(f) for f in sys.argv[2].split(",")]
    mesh = next(o for o in objs if o.type == "MESH")
    arm = next(o for o in objs if o.type == "ARMATURE")
    out = {"bones": len(arm.data.bones), "end": bpy.context.scene.frame_end, "frames": {}}
    for f in frames:
        bpy.context.scene.frame_set(f)
        ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
        out["frames"][str(f)] = [list(ev.matrix_world @ v.co) for v in ev.data.vertices]
    print(json.dumps(out))
'''


def blender_dance(path, frames) -> dict:
    """Import the stage at `path` into Blender; ``{"bones", "end", "frames": {f: [[x, y, z], ...]}}``
    with the deformed body's world vertices at each of `frames`."""
    return run_blender(_SCRIPT, path, ",".join(map(str, frames)))


def assert_blender_deforms_like_kagura(got: dict, clip, frames, atol: float = 2e-5) -> None:
    """The body Blender deformed equals kagura's bone proxies posed by `clip` at `frames`."""
    assert got["bones"] == len(clip.joint_names)
    pts, _, _, joint = bone_proxies(clip.parents, clip.offsets)
    pts = pts - np.asarray(clip.offsets[0]) + clip.root_translation[0]
    offs = np.asarray(clip.offsets).copy()
    offs[0] = clip.root_translation[0]
    expected = deform_proxies(pts, joint, clip.parents, offs, clip.root_translation[frames], clip.rotations[frames])
    for k, f in enumerate(frames):
        e = expected[k]
        # Blender converts the stage's centimetres to metres and Y up to Z up at import
        np.testing.assert_allclose(np.array(got["frames"][str(f)]), np.c_[e[:, 0], -e[:, 2], e[:, 1]] * 0.01,
                                   atol=atol, err_msg=f"frame {f}")
