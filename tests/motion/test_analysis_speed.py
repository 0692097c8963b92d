"""The vectorised analysis and transition table (issue 17) against the forms they replaced.

Each reference below is the replaced code path, kept here as the slow baseline: per-frame
Hamilton products for Weight Effort, per-frame loops for motion beats, a full correlation
for the motion tempo, whole-clip forward kinematics and a rectangular complex64 product for
the table, np.percentile on a float64 copy for its scale. Stated tolerances:

- Weight Effort: 1e-12 relative (float64 both ways; the chord form avoids the product).
- motion beats, tempo, beat goodness, stances, contact height: equal.
- positions from the joint-major FK: 1e-9 cm.
- pose distances: the squared distance of both float32 forms within
  ``2e-6 (|a|^2 + |b|^2) / w`` of a complex128 reference (float32's rounding in the
  product, relative to the clouds' own size; measured up to 7e-7 for the old form, 2e-7 for
  the new), and the new form no further from it than the old one (in the max).
- pose scale: equal to np.percentile's on the same distances.
"""
import dataclasses

import numpy as np
import pytest

from kagura.nodes.core import quat
from kagura.nodes.core.types import MotionClip
from kagura.nodes.motion import analysis
from kagura.nodes.motion.library import build_library, transition_table
from kagura.nodes.motion.skeleton import (clip_positions, floor_contact_height, foot_joints, forward_kinematics,
                                          local_translations)
from kagura.nodes.motion.types import MotionLibrary

from .conftest import shared_bvh


# --------------------------------------------------------------------------- the replaced forms
def old_weight_effort(rotations, fps):
    step = quat.angle_between(rotations[:-1], rotations[1:]).sum(axis=1) * fps
    we = np.empty(len(rotations))
    we[0], we[-1] = step[0], step[-1]
    we[1:-1] = 0.5 * (step[:-1] + step[1:])
    return we


def old_motion_beats(we, fps, beat_period_s):
    T = len(we)
    half = np.broadcast_to(np.maximum(np.round(np.asarray(beat_period_s, dtype=float) * fps / 2), 1), (T,)).astype(int)
    lo = np.array([we[max(f - h, 0):f + h + 1].min() for f, h in enumerate(half)])
    f = np.arange(T)
    is_min = (we <= lo + 1e-12) & (f - half >= 0) & (f + half < T)
    out, run = [], []
    for k in np.flatnonzero(is_min):
        if run and k != run[-1] + 1:
            out.append(run[len(run) // 2])
            run = []
        run.append(k)
    if run:
        out.append(run[len(run) // 2])
    return np.asarray(out, dtype=np.int64)


def old_beats_from_motion(we, fps, bpm_range=(60.0, 180.0)):
    x = we - we.mean()
    ac = np.correlate(x, x, mode="full")[len(x) - 1:]
    lags = np.arange(len(ac))
    lo = int(np.ceil(60.0 / bpm_range[1] * fps))
    hi = min(int(np.floor(60.0 / bpm_range[0] * fps)), len(ac) - 1)
    r = ac[lo:hi + 1] / (len(x) - lags[lo:hi + 1])
    peaks = np.flatnonzero((r[1:-1] > r[:-2]) & (r[1:-1] >= r[2:])) + 1
    k = int(peaks[np.argmax(r[peaks])])
    den = r[k - 1] - 2 * r[k] + r[k + 1]
    frac = 0.5 * (r[k - 1] - r[k + 1]) / den if den < 0 else 0.0
    period = (lo + k + frac) / fps
    t = np.arange(len(we)) / fps
    phases = np.arange(0.0, period, 1.0 / fps)
    cost = [np.interp(p + period * np.arange(int(np.floor((t[-1] - p) / period)) + 1), t, we).mean() for p in phases]
    phase = float(phases[int(np.argmin(cost))])
    return 60.0 / period, phase + period * np.arange(int(np.floor((t[-1] - phase) / period)) + 1)


def old_pose_distance(xz_a, y_a, xz_b, y_b, total_weight, dtype=np.complex64, block=2048):
    na = (np.abs(xz_a) ** 2).sum(axis=1) + (y_a ** 2).sum(axis=1)
    nb = (np.abs(xz_b) ** 2).sum(axis=1) + (y_b ** 2).sum(axis=1)
    B = np.ascontiguousarray(xz_b.T.astype(dtype))
    YB = np.ascontiguousarray(y_b.T.astype(np.float32 if dtype == np.complex64 else float))
    out = np.empty((len(xz_a), len(xz_b)), dtype=np.float32 if dtype == np.complex64 else float)
    for s in range(0, len(xz_a), block):
        C = np.conj(xz_a[s:s + block]).astype(dtype) @ B
        cost = na[s:s + block, None] + nb[None, :] - 2.0 * np.abs(C) - 2.0 * (y_a[s:s + block].astype(YB.dtype) @ YB)
        out[s:s + block] = np.sqrt(np.maximum(cost, 0.0) / total_weight)
    return out


def old_clouds(library, window_s=1.0 / 3.0, samples=5):
    """Whole-clip FK (:func:`forward_kinematics`), the window clouds, the stances and the contact."""
    fps = library.meta["fps"]
    window = max(int(round(window_s * fps)), 1)
    feet = foot_joints(library.clips[0].joint_names, library.meta.get("feet"))[:2]
    all_pos = []
    for clip in library.clips:
        tr = local_translations(clip)
        all_pos.append(forward_kinematics(clip.parents, clip.offsets, clip.root_translation, clip.rotations, tr)[1])
    contact = float(np.percentile(np.concatenate([p[::4][:, feet, 1].ravel() for p in all_pos]), 5) + 2.0)
    xz, y, stance = [], [], []
    for pos, beats in zip(all_pos, library.beat_times):
        starts = np.round(np.asarray(beats) * fps).astype(int)
        stance.append(analysis.stance_feet(pos[np.clip(starts, 0, len(pos) - 1)][:, feet, 1], contact))
        offs = np.round(np.linspace(0, max(window - 1, 0), samples)).astype(int)
        frames = np.clip(starts[:, None] + offs[None, :], 0, len(pos) - 1)
        cloud = pos[frames].reshape(len(frames), -1, 3)
        c = cloud[..., 0] + 1j * cloud[..., 2]
        xz.append(c - c.mean(axis=1, keepdims=True))
        y.append(cloud[..., 1])
    return np.concatenate(xz), np.concatenate(y), float(xz[0].shape[1]), np.concatenate(stance), contact


# --------------------------------------------------------------------------- fixtures
def _bench():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_dance.py"
    spec = importlib.util.spec_from_file_location("bench_dance", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def synthetic_library():
    """Four 20 s clips of the benchmark's 100-joint synthetic dances (96-140 BPM)."""
    bd = _bench()
    names, parents, offsets = bd.skeleton_100()
    rng = np.random.default_rng(5)
    clips = [bd.synthetic_clip(f"d{c}", names, parents, offsets, 20.0, 60.0, bpm, rng)
             for c, bpm in enumerate((96.0, 111.0, 127.0, 140.0))]
    return MotionLibrary(**build_library(clips, name="synthetic"))


# --------------------------------------------------------------------------- tests
def test_weight_effort_matches_the_hamilton_product(synthetic_library, demo_clips):
    for clip in list(synthetic_library.clips[:2]) + list(demo_clips):
        ref = old_weight_effort(clip.rotations, clip.fps)
        np.testing.assert_allclose(analysis.weight_effort(clip.rotations, clip.fps), ref, rtol=1e-12, atol=1e-12)
    # all the way to a half turn, and on both quaternion hemispheres
    rng = np.random.default_rng(1)
    q = rng.normal(size=(600, 1, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    # every other frame a small turn of the one before (1e-7 to 1e-2 rad), every third negated
    small = quat.from_axis_angle(rng.normal(size=(300, 1, 3)), np.geomspace(1e-7, 1e-2, 300)[:, None])
    q[1::2] = quat.mul(q[0::2], small)
    q[::3] *= -1.0
    got = analysis.frame_rotation_angles(q)
    ref = quat.angle_between(q[:-1], q[1:])[:, 0]
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    assert ref.max() > 3.0 and ref.min() < 0.1        # near half turns and small angles


def test_motion_beats_and_tempo_match_the_loops(synthetic_library):
    lib = synthetic_library
    fps = lib.meta["fps"]
    for c, clip in enumerate(lib.clips):
        we = lib.weight_effort[c]
        np.testing.assert_allclose(we, old_weight_effort(clip.rotations, fps), rtol=1e-12)
        beats = np.asarray(lib.beat_times[c])
        per = np.interp(np.arange(len(we)) / fps, 0.5 * (beats[1:] + beats[:-1]), np.diff(beats))
        np.testing.assert_array_equal(lib.motion_beats[c], old_motion_beats(we, fps, per))
        # a tempo that drifts: per-frame windows of several widths
        drift = np.linspace(0.4, 0.65, len(we))
        np.testing.assert_array_equal(analysis.motion_beats(we, fps, drift), old_motion_beats(we, fps, drift))
        bpm, grid = analysis.beats_from_motion(we, fps)
        bpm0, grid0 = old_beats_from_motion(we, fps)
        assert bpm == pytest.approx(bpm0, rel=1e-12)
        np.testing.assert_allclose(grid, grid0, rtol=1e-12)
    # runs of equal minima still report their middle frame
    flat = np.r_[np.linspace(3, 0, 20), np.zeros(5), np.linspace(0, 3, 20), np.linspace(3, 0, 20), np.zeros(4),
                 np.linspace(0, 3, 20)]
    np.testing.assert_array_equal(analysis.motion_beats(flat, 10.0, 3.0), old_motion_beats(flat, 10.0, 3.0))


def test_periodicity_from_a_given_weight_effort_is_the_same(synthetic_library):
    clip = synthetic_library.clips[1]
    we = analysis.weight_effort(clip.rotations, clip.fps)
    for period in (None, 60.0 / 111.0):
        a = analysis.motion_periodicity(clip.rotations, clip.fps, 0.0, period_s=period)
        b = analysis.motion_periodicity(clip.rotations, clip.fps, 0.0, period_s=period, we_raw=we)
        assert a == b


def test_joint_major_fk_gives_the_same_positions(synthetic_library, demo_clips):
    for clip in [synthetic_library.clips[0], demo_clips[1]]:
        frames = np.random.default_rng(2).integers(0, len(clip.rotations), 300)
        ref = forward_kinematics(clip.parents, clip.offsets, clip.root_translation[frames], clip.rotations[frames])[1]
        np.testing.assert_allclose(clip_positions(clip, frames), ref, atol=1e-9, rtol=0)
        feet = foot_joints(clip.joint_names)
        np.testing.assert_allclose(clip_positions(clip, frames, joints=feet[::-1]), ref[:, feet[::-1]], atol=1e-9, rtol=0)


@pytest.mark.parametrize("which", ["synthetic", "demo", "cmu"])
def test_transition_table_matches_the_replaced_path(which, synthetic_library, demo_lib):
    if which == "cmu":
        from kagura.nodes.motion.bvh import read_bvh

        clips = [MotionClip(**read_bvh(shared_bvh(n))) for n in ("cmu_005_02.bvh", "cmu_005_05.bvh")]
        lib = MotionLibrary(**build_library(clips, smooth_s=0.04, name="cmu"))
    else:
        lib = synthetic_library if which == "synthetic" else demo_lib
    tab = transition_table(lib)
    xz, y, w, stance, contact = old_clouds(lib)
    assert tab["meta"]["contact_height"] == pytest.approx(contact, rel=1e-12)
    np.testing.assert_array_equal(tab["stance"], stance)
    old = old_pose_distance(xz, y, xz, y, w)
    exact = old_pose_distance(xz, y, xz, y, w, dtype=np.complex128)
    norm = (np.abs(xz) ** 2).sum(axis=1) + (y ** 2).sum(axis=1)
    size = (norm[:, None] + norm[None, :]) / w
    new = tab["pose_distance"]
    assert new.dtype == np.float32 and new.shape == old.shape
    np.testing.assert_array_equal(new, new.T)
    err_new = np.abs(new.astype(float) ** 2 - exact ** 2) / size
    err_old = np.abs(old.astype(float) ** 2 - exact ** 2) / size
    assert err_new.max() <= 2e-6 and err_old.max() <= 2e-6, (err_new.max(), err_old.max())
    assert np.abs(new - exact).max() <= np.abs(old - exact).max()
    assert tab["pose_scale"] == float(np.percentile(new.astype(float), 95.0))
    # the scale the old table had, within the distances' tolerance there
    p95 = float(np.percentile(old.astype(float), 95.0))
    assert abs(tab["pose_scale"] ** 2 - p95 ** 2) <= 2e-6 * size.max()


def old_e_pose_scale(distances, percentile=95.0):
    d = np.asarray(distances, dtype=float).ravel()
    d = d[np.isfinite(d)]
    s = float(np.percentile(d, percentile)) if len(d) else 0.0
    return s if s > 0 else 1.0


def test_pose_scale_is_np_percentile():
    rng = np.random.default_rng(7)
    for n in (1, 2, 7, 1000, 12345):
        d = rng.gamma(2.0, 10.0, size=n).astype(np.float32)
        for q in (0.0, 33.3, 50.0, 95.0, 100.0):
            assert analysis.e_pose_scale(d, q) == old_e_pose_scale(d, q)
    # non-finite values left out, negative values ordered below zero, a chunk boundary crossed
    d = (rng.normal(size=3000) * 10.0).astype(np.float32)
    d[::7], d[::11], d[5] = np.nan, np.inf, -np.inf
    d[:40] = -0.0
    for q in (0.0, 10.0, 60.0, 95.0, 100.0):
        assert analysis.e_pose_scale(d, q) == old_e_pose_scale(d, q)
        assert analysis._float32_order_statistics(d, lambda n: [0, n // 2, n - 1], chunk=256)[1] == \
            [float(v) for v in np.sort(d[np.isfinite(d)])[[0, (np.isfinite(d).sum()) // 2, np.isfinite(d).sum() - 1]]]
    assert analysis.e_pose_scale(np.zeros(4, np.float32)) == 1.0
    assert analysis.e_pose_scale(np.full(3, np.nan, np.float32)) == 1.0
    assert analysis.e_pose_scale(np.arange(10.0)) == old_e_pose_scale(np.arange(10.0))


def test_cross_pose_distance_is_unchanged_by_the_height_centring():
    rng = np.random.default_rng(8)
    pa = rng.normal(size=(40, 9, 3)) * 30 + [0, 100, 0]
    pb = rng.normal(size=(50, 9, 3)) * 30 + [0, 100, 0]
    xa, ya, w = analysis.pose_windows(pa, np.arange(0, 36, 3), 4, 3)
    xb, yb, _ = analysis.pose_windows(pb, np.arange(0, 45, 4), 4, 3)
    np.testing.assert_allclose(analysis.pose_distance(xa, ya, xb, yb, w, dtype=np.complex128),
                               old_pose_distance(xa, ya, xb, yb, w, dtype=np.complex128), rtol=1.2e-7)  # float32 out
    # the symmetric shortcut is taken only for the very same arrays and agrees with the full product
    full = analysis.pose_distance(xa, ya, xa.copy(), ya.copy(), w, dtype=np.complex128)
    np.testing.assert_allclose(analysis.pose_distance(xa, ya, xa, ya, w, dtype=np.complex128, block=5), full,
                               rtol=1e-9, atol=1e-6)
