"""Readers check what a file's header claims against what the file holds, and name the file."""
import json

import numpy as np
import pytest

from .conftest import kagura, one_line_error, write_graph

pytestmark = pytest.mark.timeout(120)


def _run_reader(tmp_path, node_type, path, **params):
    extra = "".join(f", {k}: {v}" for k, v in params.items())
    g = write_graph(tmp_path / "g.yaml", f"""\
        kagura: 1
        nodes:
          r: {{type: {node_type}, params: {{path: "{path}"{extra}}}}}
        """)
    r = kagura("run", g, "--no-cache", "--out", tmp_path / "o")
    return r, json.loads((tmp_path / "o" / "run.json").read_text())


def _failed_with(r, report, *needles):
    """The node failed as the user's mistake (no traceback anywhere), its error holding every needle."""
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    (rec,) = report["nodes"]
    assert rec["status"] == "failed" and "traceback" not in rec, rec
    assert all(n in rec["error"] for n in needles), rec["error"]
    return rec["error"]


def _wav(path, seconds=1.0, sr=16000):
    import soundfile as sf

    t = np.arange(int(seconds * sr)) / sr
    sf.write(str(path), (0.5 * np.sin(2 * np.pi * 220 * t)).astype(np.float32), sr, subtype="PCM_16")
    return path


def test_a_truncated_wav_is_refused_by_name(tmp_path):
    full = _wav(tmp_path / "full.wav").read_bytes()
    cut = tmp_path / "cut.wav"
    cut.write_bytes(full[:44 + 8 * 2])          # the header says 1 s; 8 samples are there
    r, report = _run_reader(tmp_path, "audio.load", cut)
    _failed_with(r, report, str(cut), "truncated WAV file", "declares 16000 frames (1.000 s)", "holds 8 ")


def test_a_whole_wav_and_one_with_trailing_bytes_are_read(tmp_path):
    from kagura.nodes.audio.io import check_wav_length, load_audio

    path = _wav(tmp_path / "a.wav")
    path.write_bytes(path.read_bytes() + b"LIST\x04\x00\x00\x00abcd")   # a chunk after the data
    check_wav_length(path)
    y, info = load_audio(path, sr=16000)
    assert y.shape == (16000,) and info["duration_s"] == 1.0


BVH = """\
HIERARCHY
ROOT hip
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  End Site
  {{
    OFFSET 0 1 0
  }}
}}
MOTION
Frames: {frames}
Frame Time: 0.033333
{rows}"""


@pytest.mark.parametrize("declared, present, needles", [
    (5, 3, ("dance.bvh:16", "truncated MOTION block", "declares 5 frames", "holds 3")),
    (2, 3, ("dance.bvh:16", "holds more lines than the 2 frames its header declares")),
])
def test_a_bvh_frame_count_is_checked_against_the_motion_lines(tmp_path, declared, present, needles):
    path = tmp_path / "dance.bvh"
    path.write_text(BVH.format(frames=declared, rows="0 0 0 0 0 0\n" * present))
    r, report = _run_reader(tmp_path, "motion.read_bvh", path)
    _failed_with(r, report, *needles)


@pytest.mark.parametrize("faces, needles", [
    ("f 1 2 3\nf 2 4 9\n", ("bad.obj:6", "a face uses vertex 9 but the file defines 4 vertices")),
    ("f 1 2 0\n", ("bad.obj:5", "vertex 0")),                   # trimesh took the last vertex
    ("f -1 -2 -7\n", ("bad.obj:5", "vertex -7", "4 vertices before it")),
    ("f 1 2 x\n", ("bad.obj:5", "a face index must be a whole number")),
])
def test_obj_face_indices_out_of_range_are_refused_with_their_line(tmp_path, faces, needles):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n" + faces)
    r, report = _run_reader(tmp_path, "mesh.read_mesh", path)
    _failed_with(r, report, *needles)


def test_obj_indices_relative_and_with_texture_coordinates_are_read(tmp_path):
    from kagura.nodes.mesh.meshio import read_mesh_file

    path = tmp_path / "ok.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf -1 -2 -3\n")
    _, tris, _ = read_mesh_file(path)
    assert tris.tolist() == [[0, 1, 2], [3, 2, 1]]
