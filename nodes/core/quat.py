"""Unit quaternions for the whole project: real part first (w, x, y, z), vectorised.

Every function takes arrays of shape ``(..., 4)`` (and ``(..., 3)`` for vectors,
``(..., 3, 3)`` for matrices) and broadcasts over the leading axes, so one call handles
one joint, a pose ``(J, 4)`` or a clip ``(T, J, 4)``. Rotations act on column vectors:
``rotate(q, v) == to_matrix(q) @ v`` and ``mul(a, b)`` applies ``b`` first, then ``a``.

Conventions that the rest of kagura relies on
- wxyz order, as USD's ``Gf.Quatf(w, x, y, z)``; unit norm is assumed, not checked, except
  by :func:`normalize`.
- Euler orders are three letters. Upper case is intrinsic (rotating axes), the BVH and
  Maya reading: ``"ZYX"`` means ``R = Rz(a0) @ Ry(a1) @ Rx(a2)``. Lower case is extrinsic
  (fixed axes): ``"xyz"`` applies x first about the fixed frame, i.e. the same matrix as
  intrinsic ``"ZYX"`` with the angles reversed. Proper Euler orders (``"ZXZ"``) work too.
- The quaternion logarithm is the pure quaternion ``axis * angle / 2`` (3 numbers);
  :func:`to_rotvec` gives ``axis * angle``.

The seed interpolates dance joints by SLERP (seed ch. 5.3); this module is the one place
that implements it.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    "identity",
    "normalize",
    "mul",
    "conj",
    "inv",
    "rotate",
    "slerp",
    "from_axis_angle",
    "from_rotvec",
    "to_rotvec",
    "log",
    "exp",
    "angle",
    "angle_between",
    "from_matrix",
    "to_matrix",
    "from_euler",
    "to_euler",
    "canonical",
    "make_continuous",
    "twist",
    "yaw",
    "mul_t",
    "conj_t",
    "rotate_t",
    "from_axis_angle_t",
    "arc_t",
    "cross_t",
    "dot_t",
]

_AXES = {"x": 0, "y": 1, "z": 2}
# Below this |sin(theta)| SLERP falls back to normalised LERP: the two agree to
# O(theta^3) there and the division would lose all precision.
_SLERP_EPS = 1e-6


def identity(shape=()) -> np.ndarray:
    """Identity rotations.

    Parameters
    ----------
    shape : tuple of int
        Leading shape.

    Returns
    -------
    q : np.ndarray [shape=(*shape, 4)]
    """
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    q = np.zeros(shape + (4,))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit norm.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    q_unit : np.ndarray [shape=(..., 4)]

    Raises
    ------
    ValueError
        If a quaternion has (near) zero norm: it encodes no rotation.
    """
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def _hamilton_tensor() -> np.ndarray:
    # (a b)_i = sum_jk C[j, k, i] a_j b_k: the structure constants of the product.
    c = np.zeros((4, 4, 4))
    e = np.eye(4)
    for j in range(4):
        for k in range(4):
            c[j, k] = _mul_direct(e[j], e[k])
    return c.reshape(16, 4)


def _mul_direct(a, b):
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


# Below this many elements one outer product and one small matrix product beat sixteen
# separate multiplications: numpy's per-call overhead dominates (the mixer's 0.5 ms frame).
_SMALL = 4096
_C16 = None
_R48 = None


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``).

    Parameters
    ----------
    a, b : np.ndarray [shape=(..., 4)]
        Broadcast against each other.

    Returns
    -------
    ab : np.ndarray [shape=(..., 4)]
    """
    global _C16
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.size + b.size > _SMALL:
        return _mul_direct(a, b)
    if _C16 is None:
        _C16 = _hamilton_tensor()
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(outer.shape[:-2] + (16,)) @ _C16


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)``; the inverse of a unit quaternion.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    q_conj : np.ndarray [shape=(..., 4)]
    """
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def inv(q: np.ndarray) -> np.ndarray:
    """Inverse of (not necessarily unit) quaternions.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    q_inv : np.ndarray [shape=(..., 4)]
    """
    q = np.asarray(q, dtype=float)
    return conj(q) / np.sum(q * q, axis=-1, keepdims=True)


def _rotation_tensor() -> np.ndarray:
    # v'_i = sum_{j,k,l} D[j, k, l, i] q_j q_k v_l, read off to_matrix's quadratic entries.
    d = np.zeros((4, 4, 3, 3))
    e = np.eye(4)
    for j in range(4):
        for k in range(4):
            # symmetric part of the bilinear map (q_j q_k + q_k q_j) / 2
            m = 0.5 * (_quadratic_matrix(e[j], e[k]) + _quadratic_matrix(e[k], e[j]))
            d[j, k] = m.T  # d[j, k, l, i] = M[i, l]
    return d.reshape(48, 3)


def _quadratic_matrix(p, r):
    """The rotation matrix's polynomial evaluated bilinearly on two quaternions."""
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = r
    return np.array([
        [w1 * w2 + x1 * x2 - y1 * y2 - z1 * z2, 2 * (x1 * y2 - w1 * z2), 2 * (x1 * z2 + w1 * y2)],
        [2 * (x1 * y2 + w1 * z2), w1 * w2 - x1 * x2 + y1 * y2 - z1 * z2, 2 * (y1 * z2 - w1 * x2)],
        [2 * (x1 * z2 - w1 * y2), 2 * (y1 * z2 + w1 * x2), w1 * w2 - x1 * x2 - y1 * y2 + z1 * z2]])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors by unit quaternions: ``q v q*``.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]
    v : np.ndarray [shape=(..., 3)]
        Broadcast against ``q[..., :3]``.

    Returns
    -------
    v_rot : np.ndarray [shape=(..., 3)]
    """
    global _R48
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    if q.size + v.size <= _SMALL:
        if _R48 is None:
            _R48 = _rotation_tensor()
        qq = q[..., :, None] * q[..., None, :]
        qqv = qq.reshape(qq.shape[:-2] + (16, 1)) * v[..., None, :]
        return qqv.reshape(qqv.shape[:-2] + (48,)) @ _R48
    w = q[..., 0]
    x, y, z = q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # v' = v + 2w (u x v) + 2 u x (u x v), written out to avoid np.cross's overhead
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(np.broadcast_shapes(q.shape[:-1] + (3,), v.shape))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


def slerp(a: np.ndarray, b: np.ndarray, t) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc.

    Parameters
    ----------
    a, b : np.ndarray [shape=(..., 4)]
        Unit quaternions; ``t = 0`` gives ``a``, ``t = 1`` gives ``b`` (or ``-b``: the same
        rotation, chosen so the path is the shorter one).
    t : float or np.ndarray [shape=(...)]
        Interpolation parameter, broadcast against the leading axes.

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]

    Notes
    -----
    Shoemake 1985. Used per joint by the DanceDJ crossfader (seed ch. 5.3).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    t = np.asarray(t, dtype=float)
    d = np.sum(a * b, axis=-1)
    sign = np.where(d < 0.0, -1.0, 1.0)
    theta = np.arccos(np.minimum(np.abs(d), 1.0))
    s = np.sin(theta)
    small = s < _SLERP_EPS
    if small.any():
        safe = np.where(small, 1.0, s)
        wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
        wb = np.where(small, t, np.sin(t * theta) / safe) * sign
        q = wa[..., None] * a + wb[..., None] * b
        # the LERP fallback leaves the unit sphere by O(theta^2)
        return q / np.linalg.norm(q, axis=-1, keepdims=True)
    inv_s = 1.0 / s
    wa = np.sin((1.0 - t) * theta) * inv_s
    wb = np.sin(t * theta) * (inv_s * sign)
    return wa[..., None] * a + wb[..., None] * b


def from_axis_angle(axis: np.ndarray, angle_rad) -> np.ndarray:
    """Rotation by ``angle_rad`` about ``axis``.

    Parameters
    ----------
    axis : np.ndarray [shape=(..., 3)]
        Need not be unit length; must not be zero.
    angle_rad : float or np.ndarray [shape=(...)]

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]
    """
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle_rad, dtype=float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def exp(v: np.ndarray) -> np.ndarray:
    """Quaternion exponential of pure quaternions ``v = axis * angle / 2``.

    Parameters
    ----------
    v : np.ndarray [shape=(..., 3)]

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]
        Unit quaternions.
    """
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    # sin(n)/n -> 1 - n^2/6 near 0; np.sinc(x) = sin(pi x)/(pi x) is exact there.
    k = np.sinc(n / np.pi)
    return np.concatenate([np.cos(n), k * v], axis=-1)


def log(q: np.ndarray) -> np.ndarray:
    """Quaternion logarithm of unit quaternions: ``axis * angle / 2``.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    v : np.ndarray [shape=(..., 3)]
        ``exp(log(q)) == q``; ``q`` and ``-q`` give different logs (angles differ by 2 pi).
    """
    q = np.asarray(q, dtype=float)
    w = np.clip(q[..., :1], -1.0, 1.0)
    u = q[..., 1:]
    s = np.linalg.norm(u, axis=-1, keepdims=True)
    half = np.arctan2(s, w)
    k = np.where(s < 1e-12, 1.0 / np.where(np.abs(w) < 1e-300, 1.0, w), half / np.where(s < 1e-12, 1.0, s))
    return k * u


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """Quaternions from rotation vectors ``axis * angle`` (radians).

    Parameters
    ----------
    r : np.ndarray [shape=(..., 3)]

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]
    """
    return exp(0.5 * np.asarray(r, dtype=float))


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors ``axis * angle`` with angle in [0, pi].

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    r : np.ndarray [shape=(..., 3)]
    """
    return 2.0 * log(canonical(q))


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle in radians, in [0, pi].

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    theta : np.ndarray [shape=(...)]
    """
    q = np.asarray(q, dtype=float)
    # atan2 of |u| and |w| is accurate at small angles, where arccos(w) is not.
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in radians of the rotation taking ``a`` to ``b`` (in [0, pi]).

    Parameters
    ----------
    a, b : np.ndarray [shape=(..., 4)]

    Returns
    -------
    theta : np.ndarray [shape=(...)]
    """
    return angle(mul(conj(a), b))


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    m : np.ndarray [shape=(..., 3, 3)]
        Acting on column vectors.
    """
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        [
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ],
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (w >= 0) of rotation matrices.

    Parameters
    ----------
    m : np.ndarray [shape=(..., 3, 3)]
        Proper rotations (orthonormal, det +1).

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]

    Notes
    -----
    Shepperd 1978: builds the quaternion from the largest of w, x, y, z, so no branch
    divides by a small number.
    """
    m = np.asarray(m, dtype=float)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack(
        [
            np.stack([1 + trace, m21 - m12, m02 - m20, m10 - m01], axis=-1),
            np.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], axis=-1),
            np.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], axis=-1),
            np.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], axis=-1),
        ],
        axis=-2,
    )
    diag = np.stack([trace, m00, m11, m22], axis=-1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    return canonical(normalize(q))


def _axis_quat(axis: int, a: np.ndarray) -> np.ndarray:
    q = np.zeros(a.shape + (4,))
    q[..., 0] = np.cos(0.5 * a)
    q[..., 1 + axis] = np.sin(0.5 * a)
    return q


def _parse_order(order: str) -> tuple[list[int], bool]:
    if not isinstance(order, str) or len(order) != 3 or not (order.isupper() or order.islower()):
        raise ValueError(f"Euler order must be three letters of x/y/z, all upper case "
                         f"(intrinsic) or all lower case (extrinsic); got {order!r}")
    axes = [_AXES.get(c.lower(), -1) for c in order]
    if -1 in axes or axes[0] == axes[1] or axes[1] == axes[2]:
        raise ValueError(f"Euler order {order!r} is not a valid rotation sequence")
    return axes, order.isupper()


def from_euler(angles: np.ndarray, order: str = "ZYX", degrees: bool = False) -> np.ndarray:
    """Quaternions from Euler angles in any of the 12 orders.

    Parameters
    ----------
    angles : np.ndarray [shape=(..., 3)]
        ``angles[..., k]`` is the rotation about axis ``order[k]``.
    order : str
        Upper case intrinsic (BVH: the channel order as listed), lower case extrinsic.
    degrees : bool
        Angles in degrees rather than radians.

    Returns
    -------
    q : np.ndarray [shape=(..., 4)]

    Examples
    --------
    >>> from_euler([90, 0, 0], "ZYX", degrees=True).round(4)
    array([0.7071, 0.    , 0.    , 0.7071])
    """
    axes, intrinsic = _parse_order(order)
    a = np.asarray(angles, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"Euler angles need a last axis of 3, got shape {a.shape}")
    if degrees:
        a = np.deg2rad(a)
    q0, q1, q2 = (_axis_quat(axes[k], a[..., k]) for k in range(3))
    return mul(mul(q0, q1), q2) if intrinsic else mul(mul(q2, q1), q0)


def to_euler(q: np.ndarray, order: str = "ZYX", degrees: bool = False) -> np.ndarray:
    """Euler angles of unit quaternions in any of the 12 orders.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]
    order : str
        As in :func:`from_euler`.
    degrees : bool
        Return degrees rather than radians.

    Returns
    -------
    angles : np.ndarray [shape=(..., 3)]
        First and last angle in (-pi, pi]; the middle one in [-pi/2, pi/2] for Tait-Bryan
        orders, [0, pi] for proper Euler orders. At gimbal lock the last angle is 0.

    Notes
    -----
    Bernardes & Viollet 2022, "Quaternion to Euler angles conversion: a direct, general
    and computationally efficient method" (PLoS ONE 17(11)), which works on the quaternion
    directly for all sequences.
    """
    axes, intrinsic = _parse_order(order)
    q = np.asarray(q, dtype=float)
    # The method is written for extrinsic sequences; an intrinsic order equals the reversed
    # extrinsic one with the angles reversed.
    i, j, k = axes[::-1] if intrinsic else axes
    proper = i == k
    if proper:
        k = 3 - i - j
    sign = (i - j) * (j - k) * (k - i) // 2
    w = q[..., 0]
    qi, qj, qk = q[..., 1 + i], q[..., 1 + j], q[..., 1 + k]
    if proper:
        a, b, c, d = w, qi, qj, qk * sign
    else:
        a, b, c, d = w - qj, qi + qk * sign, qj + w, qk * sign - qi
    out = np.empty(q.shape[:-1] + (3,))
    theta2 = 2.0 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    half_sum = np.arctan2(b, a)
    half_diff = np.arctan2(d, c)
    eps = 1e-9
    at_zero = np.abs(theta2) <= eps
    at_pi = np.abs(theta2 - np.pi) <= eps
    regular = ~(at_zero | at_pi)
    # At gimbal lock only the sum (middle angle 0) or the difference (middle angle pi) of
    # the outer angles is defined: zero the angle applied last and give the other the rest.
    if intrinsic:
        first = np.where(regular, half_sum - half_diff, 0.0)
        third = np.where(regular, half_sum + half_diff, np.where(at_zero, 2.0 * half_sum, 2.0 * half_diff))
    else:
        first = np.where(regular, half_sum - half_diff, np.where(at_zero, 2.0 * half_sum, -2.0 * half_diff))
        third = np.where(regular, half_sum + half_diff, 0.0)
    if not proper:
        third = third * sign
        theta2 = theta2 - 0.5 * np.pi
    out[..., 0] = first
    out[..., 1] = theta2
    out[..., 2] = third
    if intrinsic:
        out = out[..., ::-1].copy()
    # Wrap the outer angles to (-pi, pi]; the middle one is already in range.
    for c in (0, 2):
        out[..., c] = np.pi - (np.pi - out[..., c]) % (2.0 * np.pi)
    return np.rad2deg(out) if degrees else out


def canonical(q: np.ndarray) -> np.ndarray:
    """Pick the sign with w >= 0 (``q`` and ``-q`` are the same rotation).

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]

    Returns
    -------
    q_canon : np.ndarray [shape=(..., 4)]
    """
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0.0, -q, q)


def make_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along a time axis so consecutive quaternions lie in the same hemisphere.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]
    axis : int
        The time axis (not the last one).

    Returns
    -------
    q_cont : np.ndarray [shape=(..., 4)]
        Same rotations; component curves without sign jumps (what linear key
        interpolation in a DCC needs).
    """
    q = np.moveaxis(np.asarray(q, dtype=float), axis, 0)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([np.zeros((1,) + dots.shape[1:], bool), dots < 0.0])
    sign = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)[..., None]
    return np.moveaxis(q * sign, 0, axis)


def twist(q: np.ndarray, axis) -> np.ndarray:
    """Twist part of a swing-twist decomposition ``q = swing * twist`` about ``axis``.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]
    axis : np.ndarray [shape=(3,)]
        Unit twist axis.

    Returns
    -------
    q_twist : np.ndarray [shape=(..., 4)]
        Rotation about ``axis`` only; identity where ``q`` is a half turn about a
        perpendicular axis (the twist is undefined there).
    """
    q = np.asarray(q, dtype=float)
    axis = np.asarray(axis, dtype=float)
    p = np.sum(q[..., 1:] * axis, axis=-1, keepdims=True) * axis
    t = np.concatenate([q[..., :1], p], axis=-1)
    n = np.linalg.norm(t, axis=-1, keepdims=True)
    ident = np.zeros_like(t)
    ident[..., 0] = 1.0
    return np.where(n < 1e-12, ident, t / np.where(n < 1e-12, 1.0, n))


def yaw(q: np.ndarray, up: int = 1) -> np.ndarray:
    """Heading angle (radians) of rotations about the vertical axis.

    Parameters
    ----------
    q : np.ndarray [shape=(..., 4)]
    up : int
        Index of the vertical axis (1 = Y up, kagura's stage convention).

    Returns
    -------
    heading : np.ndarray [shape=(...)]
        In (-pi, pi]: the angle of the twist of ``q`` about the up axis.
    """
    axis = np.zeros(3)
    axis[up] = 1.0
    t = canonical(twist(q, axis))
    return 2.0 * np.arctan2(t[..., 1 + up], t[..., 0])


# ------------------------------------------------------------------ one rotation as a tuple
# The same operations on one quaternion (a 4-tuple of floats) and one vector (a 3-tuple): a
# few dozen of them, as Python floats, cost a fraction of numpy's per-call overhead (a leg's
# IK in the mixer's frame, kagura.nodes.motion.skeleton.reach_foot).

def mul_t(a, b):
    """:func:`mul` of two 4-tuples (``b`` first, then ``a``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def conj_t(q):
    """:func:`conj` of a 4-tuple."""
    return (q[0], -q[1], -q[2], -q[3])


def cross_t(u, v):
    """The cross product of two 3-tuples."""
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def dot_t(u, v):
    """The dot product of two 3-tuples."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def rotate_t(q, v):
    """:func:`rotate` of a 3-tuple by a unit 4-tuple."""
    w, x, y, z = q
    t = cross_t((x, y, z), v)
    t = (2.0 * t[0], 2.0 * t[1], 2.0 * t[2])
    c = cross_t((x, y, z), t)
    return (v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2])


def from_axis_angle_t(n, angle):
    """:func:`from_axis_angle` of a 3-tuple axis (any length) and an angle in radians."""
    s = math.sin(0.5 * angle) / math.sqrt(dot_t(n, n))
    return (math.cos(0.5 * angle), n[0] * s, n[1] * s, n[2] * s)


def arc_t(u, v):
    """The shortest rotation taking direction ``u`` to ``v`` (3-tuples), a unit 4-tuple."""
    nu, nv = math.sqrt(dot_t(u, u)), math.sqrt(dot_t(v, v))
    c = dot_t(u, v) / (nu * nv)
    if c < -1.0 + 1e-9:
        # opposite: half a turn about any axis across u
        return from_axis_angle_t(cross_t(u, (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 * nu else (0.0, 1.0, 0.0)), math.pi)
    x = cross_t(u, v)
    q = (1.0 + c, x[0] / (nu * nv), x[1] / (nu * nv), x[2] / (nu * nv))
    n = math.sqrt(dot_t(q[1:], q[1:]) + q[0] * q[0])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
