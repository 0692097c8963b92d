"""kagura's BVH reading and writing against Blender's own importer, on the real CMU and Bandai
Namco files (../shared/data/bvh): joint world positions equal at sampled frames."""
import numpy as np
import pytest

from kagura.nodes.core.types import MotionClip
from kagura.nodes.motion.bvh import read_bvh, write_bvh
from kagura.nodes.motion.skeleton import clip_positions

from .blender_bvh import blender_bvh_positions, blender_bvh_positions_of
from .conftest import shared_bvh

FILES = ["cmu_005_02.bvh", "bandai/dataset-1_walk_musical_001.bvh"]
TOL_CM = 1e-3


def _frames(clip, n=6):
    return np.linspace(0, clip.n_frames - 1, n).astype(int)


def _compare(path, clip, frames):
    return _error(clip, frames, *blender_bvh_positions(path, frames))


def _error(clip, frames, names, theirs):
    """The largest distance (cm) of kagura's FK of `clip` at `frames` from Blender's joints."""
    assert sorted(names) == sorted(clip.joint_names)
    ours = clip_positions(clip, frames)[:, [clip.joint_names.index(n) for n in names]]
    return float(np.linalg.norm(ours - theirs, axis=-1).max())


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """{(file name, "source" | "written"): (clip, frames, Blender's bone names, Blender's joint
    positions)}: each of FILES and kagura's writing of it, imported by one Blender process."""
    d = tmp_path_factory.mktemp("bvh_blender")
    jobs, keys = [], []
    for i, name in enumerate(FILES):
        path = shared_bvh(name)
        clip = MotionClip(**read_bvh(path))
        written = d / f"written{i}.bvh"
        write_bvh(clip, written)
        for kind, p in (("source", path), ("written", written)):
            jobs.append((p, _frames(clip)))
            keys.append((name, kind, clip))
    return {(name, kind): (clip, frames, *ans)
            for (name, kind, clip), (_, frames), ans in zip(keys, jobs, blender_bvh_positions_of(jobs))}


@pytest.mark.parametrize("name", FILES)
def test_fk_equals_blender_import(imported, name):
    err = _error(*imported[name, "source"])
    assert err < TOL_CM, f"{name}: kagura's FK is {err:.2e} cm from Blender's import"


@pytest.mark.parametrize("name", FILES)
def test_written_file_imports_as_the_source(imported, name):
    err = _error(*imported[name, "written"])
    assert err < TOL_CM, f"{name}: Blender's import of the written file is {err:.2e} cm from the source's FK"


def test_bandai_keeps_its_joint_translations(tmp_path):
    clip = MotionClip(**read_bvh(shared_bvh("bandai/dataset-1_walk_musical_001.bvh")))
    # position channels replace the OFFSETs: joints from toes to the head joint of a walking
    # performer span 1.2-1.7 m (added to the OFFSETs they made a 2.5 m skeleton)
    pos = clip_positions(clip)
    assert 120 < np.median(np.ptp(pos[..., 1], axis=1)) < 170
    hips = clip.joint_names.index("Hips")
    hip_height = pos[:, hips, 1]
    assert hip_height.std() > 0.5, "the walk's hip bob is lost"
    out = tmp_path / "rt.bvh"
    write_bvh(clip, out)
    back = MotionClip(**read_bvh(out))
    assert back.meta["channels"] == clip.meta["channels"]
    np.testing.assert_allclose(back.translations[:, 1:], clip.translations[:, 1:], atol=1e-6)
    np.testing.assert_allclose(clip_positions(back)[:, hips, 1], hip_height, atol=1e-5)


def test_translations_get_position_channels_when_the_layout_has_none(tmp_path):
    # a translating joint written with a rotation-only layout must gain position channels
    clip = MotionClip(**read_bvh(shared_bvh("bandai/dataset-1_walk_musical_001.bvh")))
    J = len(clip.joint_names)
    meta = {**clip.meta, "channels": [clip.meta["channels"][0]] + [["Zrotation", "Xrotation", "Yrotation"]] * (J - 1)}
    out = tmp_path / "rot_only.bvh"
    write_bvh(MotionClip(**{**clip.__dict__, "meta": meta}), out)
    back = MotionClip(**read_bvh(out))
    np.testing.assert_allclose(clip_positions(back), clip_positions(clip), atol=1e-4)


def test_bandai_set_keeps_translations_and_imports_in_blender(tmp_path):
    from kagura.nodes.motion.library import build_library
    from kagura.nodes.motion.sets import inline_set, render_set_clip
    from kagura.nodes.motion.types import MotionLibrary

    clips = [MotionClip(**read_bvh(shared_bvh(f"bandai/{n}.bvh")))
             for n in ("dataset-1_walk_musical_001", "dataset-1_kick_normal_001")]
    # the kick has no periodic motion to take a tempo from: give both clips a 100 BPM grid
    grid = {"bpm": 100.0, "beat_times": (0.6 * np.arange(12)).tolist()}
    lib = MotionLibrary(**build_library(clips, [grid, grid], name="bandai"))
    a, b = (c.name for c in lib.clips)
    spec = inline_set([{"beat": 0, "do": "load", "deck": "A", "clip": a}, {"beat": 0, "do": "play", "deck": "A"},
                       {"beat": 3, "do": "load", "deck": "B", "clip": b}, {"beat": 3, "do": "play", "deck": "B"},
                       {"beat": 4, "do": "crossfader", "value": 1.0, "over_beats": 2}])
    mix = render_set_clip(spec, lib, None, None, duration=6.0)
    assert mix.translations is not None
    hips = mix.joint_names.index("Hips")
    assert clip_positions(mix)[:, hips, 1].std() > 0.5, "the mix lost the joints' translations"
    out = tmp_path / "set.bvh"
    write_bvh(mix, out)
    err = _compare(out, mix, _frames(mix, 8))
    assert err < TOL_CM, f"Blender's import of the written set is {err:.2e} cm from kagura's FK"
