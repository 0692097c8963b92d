"""Delivering the shot: kagura inspect, kagura env for other USD processes, and Blender."""
import json
import os
import subprocess
import sys
import zipfile

import numpy as np

from .conftest import blender_vs_usdskel

KAGURA = [sys.executable, "-m", "kagura.runner.cli"]


def _kagura(*args, env=None):
    return subprocess.run([*KAGURA, *map(str, args)], capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})})


def test_inspect_lists_what_the_shot_holds(shot):
    proc = _kagura("inspect", shot.paths["shot"], "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    n = len(shot.rotations)
    assert info["fps"] == shot.fps and (info["start"], info["end"]) == (0, n - 1)
    assert info["prims_by_type"]["BlendShape"] == 52 and info["prims_by_type"]["SpatialAudio"] == 1
    assert info["blendshapes"] == 52
    assert info["skeletons"][0]["joints"] == shot.character.n_joints
    assert info["skeletons"][0]["animation"] == "/Shot/Performer/Animation"
    assert sorted(info["layers"]) == ["body_anim.usda", "face_anim.usda", "rig.usda", "shot.usda"]
    assert info["audio"][0]["exists"] and info["audio"][0]["file"] == "./song.wav"
    assert info["animations"][0]["samples"] == n
    schemas = {k["path"]: k["schemas"] for k in info["kagura"]}
    assert schemas["/Shot"] == ["KaguraProvenanceAPI"] and "KaguraMusicAPI" in schemas["/Shot/Performer/Animation"]
    text = _kagura("inspect", shot.paths["shot"])
    assert text.returncode == 0 and "21 joints" in text.stdout and "./song.wav" in text.stdout


def test_inspect_of_a_missing_file_is_a_clear_error(tmp_path):
    proc = _kagura("inspect", tmp_path / "nope.usda")
    assert proc.returncode == 2 and "nope.usda: no such USD file" in proc.stderr


_SCHEMAS = ("from pxr import Usd; import sys; s = Usd.Stage.Open(sys.argv[1]); "
            "print(','.join(s.GetPrimAtPath('/Shot/Performer/Animation').GetAppliedSchemas()))")


def test_a_fresh_usd_process_sees_kaguras_schemas_through_kagura_env(shot):
    env = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    bare = subprocess.run([sys.executable, "-c", _SCHEMAS, str(shot.paths["shot"])], capture_output=True,
                          text=True, env=env, timeout=120)
    assert bare.returncode == 0 and "KaguraMusicAPI" not in bare.stdout   # what the plugin path fixes
    exports = _kagura("env", env={"PXR_PLUGINPATH_NAME": ""}).stdout
    line = next(l for l in exports.splitlines() if l.startswith("export PXR_PLUGINPATH_NAME="))
    proc = subprocess.run(["bash", "-c", f'{line}; exec "$0" -c "$1" "$2"', sys.executable, _SCHEMAS,
                           str(shot.paths["shot"])], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "KaguraMusicAPI" in proc.stdout.strip().split(",")


def test_the_addon_zip_is_a_blender_addon(tmp_path):
    proc = _kagura("blender-addon", "-o", tmp_path / "kagura_shot.zip")
    assert proc.returncode == 0, proc.stderr
    names = zipfile.ZipFile(tmp_path / "kagura_shot.zip").namelist()
    assert sorted(names) == ["kagura_shot/__init__.py", "kagura_shot/blender_manifest.toml", "kagura_shot/shotinfo.py"]
    src = zipfile.ZipFile(tmp_path / "kagura_shot.zip").read("kagura_shot/__init__.py").decode()
    assert '"blender": (4, 2, 0)' in src and "import kagura" not in src.replace("import kagura_shot", "")


def test_the_addon_reads_a_usda_shot_without_pxr(shot):
    from kagura.nodes.shot.kagura_shot.shotinfo import _from_text, shot_info

    assert _from_text(str(shot.paths["shot"])) == shot_info(str(shot.paths["shot"]))


def test_blender_import_sets_fps_range_song_and_deforms_like_usdskel(shot, tmp_path):
    n = len(shot.rotations)
    frames = [0, n // 3, 2 * n // 3, n - 1]
    info, got, worst = blender_vs_usdskel(shot.paths["shot"], frames, shot.character.height, tmp_path / "shot.blend")
    sc = info["scene"]
    assert sc["fps"] == shot.fps and (sc["frame_start"], sc["frame_end"]) == (0, n - 1)
    # the range is the song's length at the shot's fps
    assert sc["frame_end"] - sc["frame_start"] == int(np.floor(shot.duration * shot.fps + 1e-6))
    assert [s["file"] for s in sc["sounds"]] == [str(shot.folder / "song.wav")]
    assert sc["sounds"][0]["frame_start"] == 0 and sc["sounds"][0]["frame_final_end"] == round(shot.duration * shot.fps)
    assert sorted(got["bones"]) == sorted(shot.character.joint_names)
    assert got["keys"] == ["Basis"] + shot.face["names"]
    assert max(worst.values()) < 1e-4, worst
    print(f"worst Blender vs UsdSkel deviation: {max(worst.values()):.2e} of the character's height")
