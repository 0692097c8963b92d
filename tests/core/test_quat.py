"""kagura.nodes.core.quat against scipy's Rotation (an independent implementation)."""
import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kagura.nodes.core import quat as Q

ORDERS = [a + b + c for a, b, c in itertools.product("xyz", repeat=3) if a != b and b != c]
ORDERS += [o.upper() for o in ORDERS]


@pytest.fixture(scope="module")
def qs():
    return Q.normalize(np.random.default_rng(0).normal(size=(500, 4)))


def _scipy(q):
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matches_scipy_both_ways(qs, order):
    ours = Q.to_euler(qs, order)
    theirs = _scipy(qs).as_euler(order)
    # Same angles (mod 2 pi), not merely the same rotation.
    np.testing.assert_allclose(np.angle(np.exp(1j * (ours - theirs))), 0.0, atol=1e-9)
    back = Rotation.from_euler(order, ours).as_quat()[:, [3, 0, 1, 2]]
    assert Q.angle_between(qs, back).max() < 1e-9
    assert Q.angle_between(qs, Q.from_euler(ours, order)).max() < 1e-9


@pytest.mark.parametrize("order", ORDERS)
def test_euler_gimbal_lock_round_trips(order):
    proper = order[0].lower() == order[2].lower()
    mids = [0.0, np.pi] if proper else [np.pi / 2, -np.pi / 2]
    angles = np.array([[0.3, m, -0.7] for m in mids])
    q = Q.from_euler(angles, order)
    e = Q.to_euler(q, order)
    assert Q.angle_between(q, Q.from_euler(e, order)).max() < 1e-7
    np.testing.assert_allclose(e[:, 2], 0.0)


def test_bvh_channel_order_is_intrinsic_matrix_product():
    a, b, c = np.deg2rad([30.0, -50.0, 70.0])
    rz = Rotation.from_euler("z", a).as_matrix()
    ry = Rotation.from_euler("y", b).as_matrix()
    rx = Rotation.from_euler("x", c).as_matrix()
    m = Q.to_matrix(Q.from_euler([30.0, -50.0, 70.0], "ZYX", degrees=True))
    np.testing.assert_allclose(m, rz @ ry @ rx, atol=1e-12)


def test_matrix_rotate_mul(qs):
    m = Q.to_matrix(qs)
    np.testing.assert_allclose(m, _scipy(qs).as_matrix(), atol=1e-12)
    assert Q.angle_between(Q.from_matrix(m), qs).max() < 1e-9
    v = np.random.default_rng(1).normal(size=(500, 3))
    np.testing.assert_allclose(Q.rotate(qs, v), np.einsum("nij,nj->ni", m, v), atol=1e-12)
    a, b = qs[:250], qs[250:]
    np.testing.assert_allclose(Q.to_matrix(Q.mul(a, b)), Q.to_matrix(a) @ Q.to_matrix(b), atol=1e-12)
    np.testing.assert_allclose(Q.mul(a, Q.inv(a)), Q.identity(250), atol=1e-12)


def test_log_exp_rotvec(qs):
    np.testing.assert_allclose(Q.exp(Q.log(qs)), qs, atol=1e-12)
    np.testing.assert_allclose(Q.to_rotvec(qs), _scipy(qs).as_rotvec(), atol=1e-12)
    np.testing.assert_allclose(Q.exp(np.zeros(3)), [1, 0, 0, 0])
    np.testing.assert_allclose(Q.log(Q.identity()), 0.0)


def test_slerp_constant_speed_shortest_arc(qs):
    a, b = qs[:250], qs[250:]
    total = Q.angle_between(a, b)
    for t in (0.0, 0.25, 0.5, 1.0):
        s = Q.slerp(a, b, t)
        np.testing.assert_allclose(Q.angle_between(a, s), t * total, atol=1e-9)
        np.testing.assert_allclose(Q.angle_between(s, b), (1 - t) * total, atol=1e-9)
    # -b is the same rotation: the path must not change.
    np.testing.assert_allclose(Q.angle_between(Q.slerp(a, -b, 0.5), Q.slerp(a, b, 0.5)), 0.0, atol=1e-9)
    # nearly equal inputs take the LERP branch without NaN
    near = Q.normalize(a + 1e-9)
    assert np.isfinite(Q.slerp(a, near, 0.5)).all()
    # per-element t broadcasts
    assert Q.slerp(a, b, np.linspace(0, 1, 250)).shape == (250, 4)


def test_yaw_and_continuity():
    q = Q.mul(Q.from_axis_angle([0, 1, 0], 2.5), Q.from_axis_angle([1, 0, 0], 0.4))
    assert Q.yaw(q) == pytest.approx(2.5)
    seq = Q.from_axis_angle(np.tile([0.0, 0.0, 1.0], (50, 1)), np.linspace(0, 6 * np.pi, 50))
    cont = Q.make_continuous(seq)
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=-1) > 0)
    assert Q.angle_between(cont, seq).max() < 1e-9


def test_bad_order_is_a_clear_error():
    with pytest.raises(ValueError, match="Euler order"):
        Q.from_euler([0, 0, 0], "XXY")
    with pytest.raises(ValueError, match="upper case"):
        Q.to_euler(Q.identity(), "XyZ")


def test_small_and_large_array_paths_agree():
    # mul/rotate switch from one small matrix product to component formulas above a size
    rng = np.random.default_rng(5)
    a = Q.normalize(rng.normal(size=(3000, 4)))
    b = Q.normalize(rng.normal(size=(3000, 4)))
    v = rng.normal(size=(3000, 3))
    big_mul, big_rot = Q.mul(a, b), Q.rotate(a, v)
    small_mul = np.concatenate([Q.mul(a[k:k + 10], b[k:k + 10]) for k in range(0, 3000, 10)])
    small_rot = np.concatenate([Q.rotate(a[k:k + 10], v[k:k + 10]) for k in range(0, 3000, 10)])
    np.testing.assert_allclose(big_mul, small_mul, atol=1e-14)
    np.testing.assert_allclose(big_rot, small_rot, atol=1e-13)
    np.testing.assert_allclose(big_rot, np.einsum("nij,nj->ni", Q.to_matrix(a), v), atol=1e-12)


def test_the_tuple_forms_equal_the_array_functions():
    # one rotation as 4-tuples of floats (reach_foot's IK) must be the same rotation as the arrays'
    rng = np.random.default_rng(7)
    for _ in range(50):
        a, b = (Q.normalize(rng.normal(size=4)) for _ in range(2))
        v, u = rng.normal(size=3), rng.normal(size=3)
        ang = float(rng.uniform(-3, 3))
        assert np.allclose(Q.mul_t(tuple(a), tuple(b)), Q.mul(a, b), atol=1e-14)
        assert np.allclose(Q.conj_t(tuple(a)), Q.conj(a), atol=0)
        assert np.allclose(Q.rotate_t(tuple(a), tuple(v)), Q.rotate(a, v), atol=1e-12)
        assert np.allclose(Q.from_axis_angle_t(tuple(u), ang), Q.from_axis_angle(u / np.linalg.norm(u), ang), atol=1e-14)
        r = Q.arc_t(tuple(u), tuple(v))
        assert np.allclose(Q.rotate(np.array(r), u / np.linalg.norm(u)), v / np.linalg.norm(v), atol=1e-12)
    # opposite directions: half a turn that still takes u onto v
    r = Q.arc_t((0.0, 1.0, 0.0), (0.0, -2.0, 0.0))
    assert np.allclose(Q.rotate(np.array(r), np.array([0.0, 1.0, 0.0])), [0.0, -1.0, 0.0], atol=1e-12)
