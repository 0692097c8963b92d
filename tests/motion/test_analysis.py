"""The transition function's pieces (seed 5.4): Weight Effort, motion beats, E_beat, E_pose."""
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from kagura.runner.errors import InputError
from kagura.nodes.core import quat
from kagura.nodes.motion import analysis


def test_weight_effort_of_a_constant_spin():
    # two joints spinning at 2 and 3 rad/s about fixed axes: WE = 5 rad/s on every frame
    fps = 50.0
    t = np.arange(100) / fps
    rot = np.stack([quat.from_axis_angle([0, 1, 0], 2.0 * t), quat.from_axis_angle([1, 0, 0], -3.0 * t)], axis=1)
    np.testing.assert_allclose(analysis.weight_effort(rot, fps), 5.0, rtol=1e-9)
    with pytest.raises(InputError, match="at least 2 frames"):
        analysis.weight_effort(rot[:1], fps)


def test_motion_beats_are_window_minima():
    fps = 100.0
    t = np.arange(1000) / fps
    period = 0.5
    # minima every 0.5 s at t = 0.2 + k/2, plus shallower local minima in between that a
    # one-period window must reject
    x = np.mod(2 * np.pi * (t - 0.2) / period, 2 * np.pi)
    we = 2 - np.cos(x) - 0.5 * np.exp(-((x - np.pi) ** 2) / 0.05)
    frames = analysis.motion_beats(we, fps, period)
    np.testing.assert_allclose(frames / fps, 0.2 + period * np.arange(1, 20), atol=1.01 / fps)


def test_beat_curve_is_a_gaussian_in_beats():
    beats = 0.5 + 0.5 * np.arange(20)          # 120 BPM
    motion = beats[2:18].copy()
    motion[5] += 0.05                          # 0.1 beat late
    g = analysis.beat_curve(beats, motion, beats, sigma_beats=0.1)
    assert g[:2].max() < 1e-6                  # no motion beat within a beat: ~0
    np.testing.assert_allclose(g[2:7], 1.0, atol=1e-12)
    assert g[7] == pytest.approx(np.exp(-0.5))  # one sigma away
    e = analysis.e_beat(g[:4], g[5:9])
    assert e.shape == (4, 4) and e.min() >= 0 and e.max() <= 1
    assert e[2, 0] == pytest.approx(1 - g[2] * g[5])


def test_time_to_beat_extrapolates_with_end_periods():
    beats = np.array([1.0, 1.5, 2.5])
    np.testing.assert_allclose(analysis.time_to_beat(np.array([0.5, 1.25, 2.0, 3.5]), beats), [-1, 0.5, 1.5, 3.0])


def _brute_force(a, b):
    """min over yaw and floor translation of the RMS distance, numerically."""
    def cost(th):
        c, s = np.cos(th), np.sin(th)
        r = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        bb = b @ r.T
        d = a - bb
        d[:, [0, 2]] -= d[:, [0, 2]].mean(0)  # the best floor translation is the centroid offset
        return np.sqrt((d ** 2).sum(1).mean())
    grid = np.linspace(-np.pi, np.pi, 73)
    th0 = grid[np.argmin([cost(g) for g in grid])]
    res = minimize_scalar(cost, bounds=(th0 - 0.1, th0 + 0.1), method="bounded", options={"xatol": 1e-10})
    return res.fun, res.x


def test_pose_distance_closed_form_matches_numerical_optimum():
    rng = np.random.default_rng(3)
    T, J = 30, 7
    pa = rng.normal(size=(T, J, 3)) * [30, 50, 30]
    pb = rng.normal(size=(T, J, 3)) * [30, 50, 30]
    starts_a, starts_b = np.array([0, 5, 12]), np.array([3, 20])
    xa, ya, w = analysis.pose_windows(pa, starts_a, window=6, samples=3)
    xb, yb, _ = analysis.pose_windows(pb, starts_b, window=6, samples=3)
    d, yaw = analysis.pose_distance(xa, ya, xb, yb, w, return_yaw=True, dtype=np.complex128)
    offs = np.round(np.linspace(0, 5, 3)).astype(int)
    for i, sa in enumerate(starts_a):
        for j, sb in enumerate(starts_b):
            ca = pa[sa + offs].reshape(-1, 3)
            cb = pb[np.minimum(sb + offs, T - 1)].reshape(-1, 3)
            best, th = _brute_force(ca, cb)
            assert d[i, j] == pytest.approx(best, rel=1e-5)
            assert np.angle(np.exp(1j * (yaw[i, j] - th))) == pytest.approx(0.0, abs=1e-4)


def test_pose_distance_is_zero_for_a_moved_copy():
    rng = np.random.default_rng(4)
    pa = rng.normal(size=(10, 5, 3)) * 40
    q = quat.from_axis_angle([0, 1, 0], 1.1)
    pb = quat.rotate(q, pa) + np.array([120.0, 0.0, -45.0])   # turned and moved on the floor
    pc = pb + np.array([0.0, 10.0, 0.0])                      # lifted: not a floor motion
    xa, ya, w = analysis.pose_windows(pa, np.array([0, 4]), 4, 4)
    xb, yb, _ = analysis.pose_windows(pb, np.array([0, 4]), 4, 4)
    xc, yc, _ = analysis.pose_windows(pc, np.array([0]), 4, 4)
    d = analysis.pose_distance(xa, ya, xb, yb, w, dtype=np.complex128)
    # the closed form |a|^2 + |b|^2 - 2|a*b| cancels to zero here, so float64 leaves a floor of
    # sqrt(eps * |a|^2 / w) (about 1e-6 cm on these 40 cm clouds, whichever BLAS sums it)
    floor = np.sqrt(64 * np.finfo(np.float64).eps * ((np.abs(xa) ** 2).sum(1) + (ya ** 2).sum(1)).max() / w)
    assert floor < 1e-4
    assert d[0, 0] < floor and d[1, 1] < floor and d[0, 1] > 1.0
    assert analysis.pose_distance(xa, ya, xc, yc, w, dtype=np.complex128)[0, 0] == pytest.approx(10.0)


def test_e_trans_weights_and_ranking():
    eb = np.array([[0.0, 0.5, 1.0]])
    ep = np.array([[1.0, 0.0, 0.2]])
    np.testing.assert_allclose(analysis.e_trans(eb, ep, 1.0, 0.0), eb)
    np.testing.assert_allclose(analysis.e_trans(eb, ep, 0.5, 0.5), [[0.5, 0.25, 0.6]])
    idx, cost = analysis.rank_candidates(analysis.e_trans(eb, ep)[0], k=2)
    assert list(idx) == [1, 0] and cost[0] <= cost[1]
    idx, _ = analysis.rank_candidates(np.array([3.0, 1.0, 2.0]), k=5, exclude=np.array([False, True, False]))
    assert list(idx) == [2, 0]
    with pytest.raises(InputError, match=r"\[0, 1\]"):
        analysis.e_trans(eb, ep, 1.5, 0.0)


def test_tempo_from_motion_alone():
    fps = 60.0
    t = np.arange(int(20 * fps)) / fps
    we = 1.0 - np.cos(2 * np.pi * (t - 0.3) * 110 / 60)   # minima at 110 BPM from 0.3 s
    bpm, beats = analysis.beats_from_motion(we, fps)
    assert bpm == pytest.approx(110, rel=0.02)
    assert np.abs(np.angle(np.exp(2j * np.pi * (beats - 0.3) * 110 / 60))).max() < 0.3
    with pytest.raises(InputError, match="without movement"):
        analysis.beats_from_motion(np.ones(100), fps)
