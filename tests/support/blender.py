"""Run a real Blender (bpy as a module) in its own virtual environment and read its answer.

bpy pins numpy<2, so it lives in ``.venv-blender`` (made by ``make test``) beside the main
``.venv``. A test passes a script; the script prints one JSON document as its last stdout
line, which :func:`run_blender` returns as a dict.

Helpers available to scripts (prepended): ``import_usd(path)`` imports a stage with Blender's
default options and returns the new objects; ``shape_key_fcurves(obj)`` returns
{shape name: fcurve} of the mesh's shape-key action (Blender 4.x and 5.x APIs).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BLENDER_PYTHON = Path(os.environ.get("KAGURA_BLENDER_PYTHON", REPO / ".venv-blender" / "bin" / "python"))

_PRELUDE = textwrap.dedent('''
    import json, sys
    import bpy

    def import_usd(path):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        before = set(bpy.data.objects)
        result = bpy.ops.wm.usd_import(filepath=str(path))
        if "FINISHED" not in result:
            raise RuntimeError(f"usd_import returned {result}")
        return [o for o in bpy.data.objects if o not in before]

    def shape_key_fcurves(obj):
        key = obj.data.shape_keys
        if key is None or key.animation_data is None or key.animation_data.action is None:
            return {}
        ad = key.animation_data
        try:
            from bpy_extras.anim_utils import action_get_channelbag_for_slot
            curves = action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves
        except ImportError:
            curves = ad.action.fcurves
        out = {}
        for fc in curves:
            # data_path is key_blocks["name"].value
            if fc.data_path.startswith('key_blocks["'):
                out[fc.data_path.split('"')[1]] = fc
        return out
''')


def run_blender(script: str, *args, timeout: float = 300) -> dict:
    """Run `script` under Blender's Python with `args` in sys.argv[1:]; return its JSON answer."""
    if not BLENDER_PYTHON.exists():
        pytest.fail(f"Blender's venv is missing ({BLENDER_PYTHON}): run `make test`, which creates it "
                    "(pip install bpy in .venv-blender)")
    code = _PRELUDE + "\n" + textwrap.dedent(script)
    proc = subprocess.run([str(BLENDER_PYTHON), "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONNOUSERSITE": "1"})
    if proc.returncode != 0:
        raise AssertionError(f"Blender script failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    lines = [l for l in proc.stdout.splitlines() if l.strip().startswith(("{", "["))]
    if not lines:
        raise AssertionError(f"Blender script printed no JSON:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return json.loads(lines[-1])
