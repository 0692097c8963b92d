"""Blending per-triangle 3x3 mappings: polar (seed eq. 3.18-3.20) and linear (fig. 3.5).

A mapping ``f = R S`` is split by polar decomposition (Shoemake & Duff 1992) into a rotation
``R`` and a symmetric positive definite stretch ``S``. Blended with per-triangle weights
``w_m`` (NOTES.md section 1, step 7):

    Rot = prod_m slerp(identity, q(R_m), w_m)        (eq. 3.18)
    Sym = expm(sum_m w_m logm(S_m))                  (eq. 3.19, without the typo)
    F   = Rot Sym                                    (eq. 3.20)

All weights zero gives the identity. Linear blending ``I + sum_m w_m (f_m - I)`` is the
baseline the seed shows collapsing and flipping triangles.

Decisions
---------
- The product in eq. 3.18 runs over the examples in their given order (rotations do not
  commute; the order only matters when two examples rotate the same triangle).
- ``slerp(identity, q, w)`` takes the shorter arc (``q`` with a non-negative real part).
- An inverted mapping (det <= 0: the artist or DT folded a triangle) has no SPD stretch; it is
  blended through its nearest rotation and its absolute singular values, and counted
  (:func:`decompose`'s ``n_inverted``) so a caller can warn.
- Everything is closed-form and vectorised over triangles as rows of numbers (SoA, below), no
  per-matrix LAPACK call (speed matters at 100K vertices): the polar parts from the closed-form
  eigendecomposition of ``f^T f`` (:func:`eigh_sym3`) once per CT call (:class:`PolarParts`),
  and per blended shape only elementwise work: SLERP from the identity in closed form, ``expm``
  by scaling and squaring on the 6 entries of the symmetric log-stretch (:func:`expm_sym`).
  tests/mesh/test_speed_equivalence.py and test_sym3.py hold them to the SVD/eigh forms
  within 1e-9.

Quaternions are (w, x, y, z), real part first, from :mod:`kagura.nodes.core.quat` (the one
SLERP of the project).
"""
from __future__ import annotations

import numpy as np

from kagura.nodes.core import quat

__all__ = [
    "polar",
    "decompose",
    "PolarParts",
    "polar_parts",
    "blend_polar",
    "blend_polar_soa",
    "expm_sym",
    "eigh3",
    "eigh_sym3",
    "blend_linear",
    "count_inverted",
    "to_soa",
    "from_soa",
    "sym_full",
    "mul3",
    "inv3",
    "inv_sym3",
    "det3",
    "gram3",
]

# Batched 3x3 work is done on "structure of arrays" (SoA): a batch of N matrices is an array
# [shape=(3, 3, N)] whose entries are rows of N numbers, a symmetric one its 6 distinct entries
# [shape=(6, N)] (xx, yy, zz, xy, xz, yz). An elementwise numpy operation on N numbers costs
# ~1 ns a number, numpy's batched (N, 3, 3) matmul ~80 ns a matrix and a batched LAPACK call
# (inv, solve, eigh) 1-5 us a matrix (measured, N = 10K-200K), so a 3x3 product (45 row
# operations) is 4-6x faster as SoA and an inverse or an eigendecomposition 20-100x.

#: a symmetric 3x3 matrix as its 6 entries (xx, yy, zz, xy, xz, yz): _SYM[i, j] is entry (i, j)
_SYM = np.array([[0, 3, 4], [3, 1, 5], [4, 5, 2]])
_UPPER = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]


def sym_full(s6):
    """A symmetric matrix's 6 entries [shape=(6, N)] as the SoA matrix [shape=(3, 3, N)]."""
    return s6[_SYM]


def to_soa(m):
    """(..., 3, 3) matrices -> SoA [shape=(3, 3, N)], N the product of the leading axes."""
    m = np.asarray(m, dtype=np.float64)
    return np.ascontiguousarray(m.reshape(-1, 3, 3).transpose(1, 2, 0))


def from_soa(a, shape=None):
    """SoA [shape=(3, 3, N)] -> matrices [shape=(N, 3, 3)] (or `shape` + (3, 3))."""
    out = np.ascontiguousarray(np.moveaxis(a, -1, 0))
    return out if shape is None else out.reshape(tuple(shape) + (3, 3))


def mul3(a, b):
    """``a @ b`` of SoA matrices [shape=(3, 3, N)] (either may be a symmetric [shape=(6, N)])."""
    a = a[_SYM] if len(a) == 6 else a
    b = b[_SYM] if len(b) == 6 else b
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for i in range(3):
        for k in range(3):
            o = out[i, k]
            np.multiply(a[i, 0], b[0, k], out=o)
            o += a[i, 1] * b[1, k]
            o += a[i, 2] * b[2, k]
    return out


def gram3(f):
    """``f^T f`` of SoA matrices [shape=(3, 3, N)] as its 6 entries [shape=(6, N)]."""
    out = np.empty((6,) + f.shape[2:])                   # rows written in place: no stacked copy
    for p, (i, j) in enumerate(_UPPER):
        o = out[p]
        np.multiply(f[0, i], f[0, j], out=o)
        o += f[1, i] * f[1, j]
        o += f[2, i] * f[2, j]
    return out


def _sym_from_eig(V, g):
    """``V diag(g) V^T`` [shape=(6, N)] of SoA eigenvectors [shape=(3, 3, N)] and values [shape=(3, N)]."""
    out = np.empty((6,) + V.shape[2:])
    for p, (i, j) in enumerate(_UPPER):
        out[p] = V[i, 0] * g[0] * V[j, 0] + V[i, 1] * g[1] * V[j, 1] + V[i, 2] * g[2] * V[j, 2]
    return out


def inv_sym3(s6):
    """Inverses of symmetric SoA matrices given as their 6 entries [shape=(6, N)] -> [shape=(6, N)]:
    :func:`inv3`'s adjugate formula on the 6 distinct cofactors (a symmetric matrix's adjugate is
    symmetric, and each of its entries is the same two products as inv3's, so the result is
    inv3's to the last bit) without expanding to 9 entries."""
    adj = np.empty_like(s6)
    for p, (i, j) in enumerate(_UPPER):
        r0, r1 = [k for k in range(3) if k != j]
        c0, c1 = [k for k in range(3) if k != i]
        sign = 1.0 if (i + j) % 2 == 0 else -1.0
        adj[p] = sign * (s6[_SYM[r0, c0]] * s6[_SYM[r1, c1]] - s6[_SYM[r0, c1]] * s6[_SYM[r1, c0]])
    det = s6[0] * adj[0] + s6[3] * adj[3] + s6[4] * adj[4]
    with np.errstate(divide="ignore", invalid="ignore"):
        return adj * (1.0 / det)


def det3(m):
    """Determinants of SoA matrices [shape=(3, 3, ...)] -> [shape=(...)]."""
    return (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
            - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))


def inv3(m):
    """Inverses of SoA matrices [shape=(3, 3, N)] by the adjugate, and their determinants.

    ``inv(m) = adj(m) / det(m)``: the same as LAPACK's LU inverse to ``cond(m)`` times the
    rounding (the matrices here are triangle frames and gradients, cond below ~1e3), and ~50x
    faster on 3x3 matrices. A singular matrix gives inf/nan entries, as a division by zero.

    Returns
    -------
    inv : np.ndarray [shape=(3, 3, N)]
    det : np.ndarray [shape=(N,)]
    """
    adj = np.empty_like(m)
    for i in range(3):
        for j in range(3):
            r0, r1 = [k for k in range(3) if k != j]    # rows of the minor of entry (j, i)
            c0, c1 = [k for k in range(3) if k != i]
            sign = 1.0 if (i + j) % 2 == 0 else -1.0
            adj[i, j] = sign * (m[r0, c0] * m[r1, c1] - m[r0, c1] * m[r1, c0])
    det = m[0, 0] * adj[0, 0] + m[0, 1] * adj[1, 0] + m[0, 2] * adj[2, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return adj * (1.0 / det), det


def _cross(a, b):
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


#: residual ``|(A - lambda I) w|`` of the first eigenvector (relative to the matrix's largest
#: entry) above which :func:`eigh_sym3` hands a matrix to LAPACK; the closed form stays below
#: ~1e-15 on random, repeated and nearly repeated eigenvalues (tests/mesh/test_sym3.py), so
#: this is a guard, not a path
_EIGH_FALLBACK = 1e-12


def eigh_sym3(s):
    """Eigendecomposition of symmetric 3x3 matrices in closed form, vectorised.

    Smith (1961)'s trigonometric solution of the characteristic cubic gives the eigenvalues,
    of which only the one farthest from the other two is kept (the sign of ``det(B) / 2``
    says which: it is accurate to rounding, while near a repeated pair the other two lose up
    to half their digits through the ``arccos``). Its eigenvector is the largest cross product
    of two rows of ``A - lambda I`` (Kopp 2008; Eberly 2014's robust variant), and the other
    two come from the 2x2 matrix that ``A`` leaves on the orthogonal complement, by one Jacobi
    rotation (its cosine and sine algebraically, without cancellation): their eigenvalues ``mean +- hypot`` are accurate whatever the gap, and the three
    vectors are orthonormal by construction, so ``V diag(g(lambda)) V^T`` is accurate even
    where the eigenvectors themselves are not unique (repeated eigenvalues). Any matrix whose
    first eigenvector's residual exceeds 1e-12 of its largest entry, or whose cross products
    underflow, is redone by ``numpy.linalg.eigh`` (the fallback; no random or degenerate
    matrix of the tests needs it but the underflowing one).

    Parameters
    ----------
    s : np.ndarray [shape=(6, N)], the entries (xx, yy, zz, xy, xz, yz)

    Returns
    -------
    lam : np.ndarray [shape=(3, N)], ascending
    V : np.ndarray [shape=(3, 3, N)], ``V[:, k]`` the unit eigenvector of ``lam[k]``
    """
    s = np.asarray(s, dtype=np.float64)
    N = s.shape[1]
    c = np.abs(s).max(axis=0)
    c = np.where(c > 0, c, 1.0)                           # scaled: no overflow or underflow
    a = s / c
    q = (a[0] + a[1] + a[2]) / 3.0
    b = a.copy()
    b[:3] -= q                                            # B = A - q I
    p = np.sqrt(((b[:3] ** 2).sum(axis=0) + 2.0 * (b[3:] ** 2).sum(axis=0)) / 6.0)
    flat = p == 0                                         # A = q I: any basis
    ps = np.where(flat, 1.0, p)
    bn = b / ps
    half_det = 0.5 * (bn[0] * (bn[1] * bn[2] - bn[5] * bn[5]) - bn[3] * (bn[3] * bn[2] - bn[5] * bn[4])
                      + bn[4] * (bn[3] * bn[5] - bn[1] * bn[4]))
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) / 3.0
    top = half_det >= 0                                   # the largest is the farthest; else the smallest
    beta = np.where(top, 2.0 * np.cos(phi), 2.0 * np.cos(phi + 2.0 * np.pi / 3.0))
    mu = p * beta                                         # that eigenvalue of B
    Bm = b[_SYM]                                          # (3, 3, N)
    rows = Bm.copy()
    rows[0, 0] -= mu
    rows[1, 1] -= mu
    rows[2, 2] -= mu
    cands = [_cross(rows[0], rows[1]), _cross(rows[0], rows[2]), _cross(rows[1], rows[2])]
    norms = np.stack([(x ** 2).sum(axis=0) for x in cands])
    best = np.argmax(norms, axis=0)
    w = np.where(best == 0, cands[0], np.where(best == 1, cands[1], cands[2]))
    wn = np.sqrt(norms.max(axis=0))
    lost = ~flat & ~(wn > 0)                              # underflow: to LAPACK
    w = np.where(flat | lost, np.array([[1.0], [0.0], [0.0]]), w / np.where(wn > 0, wn, 1.0))
    # an orthonormal basis U, W x U of the complement (Eberly's ComputeOrthogonalComplement)
    big0 = np.abs(w[0]) > np.abs(w[1])
    l0 = np.sqrt(w[0] ** 2 + w[2] ** 2)
    l1 = np.sqrt(w[1] ** 2 + w[2] ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(big0, np.stack([-w[2], np.zeros(N), w[0]]) / l0, np.stack([np.zeros(N), w[2], -w[1]]) / l1)
    v = _cross(w, u)
    Bu = np.stack([Bm[i, 0] * u[0] + Bm[i, 1] * u[1] + Bm[i, 2] * u[2] for i in range(3)])
    Bv = np.stack([Bm[i, 0] * v[0] + Bm[i, 1] * v[1] + Bm[i, 2] * v[2] for i in range(3)])
    m00, m01, m11 = (u * Bu).sum(axis=0), (u * Bv).sum(axis=0), (v * Bv).sum(axis=0)
    half = 0.5 * (m00 - m11)
    r = np.hypot(half, m01)
    mean = 0.5 * (m00 + m11)
    # the Jacobi rotation (cos, sin) of the 2x2 block, without trigonometry: (half + r, m01) and
    # (m01, r - half) both point along the eigenvector of mean + r; the first has no
    # cancellation where half >= 0, the second where half < 0 (a repeated pair, r = 0: any)
    pos = half >= 0
    ct = np.where(pos, half + r, m01)
    st = np.where(pos, m01, r - half)
    n = np.hypot(ct, st)
    none = n == 0
    n[none] = 1.0
    ct[none] = 1.0
    ct /= n
    st /= n
    e_hi = ct * u + st * v                                # eigenvalue mean + r
    e_lo = ct * v - st * u                                # mean - r
    lam = np.empty((3, N))
    lam[0] = np.where(top, mean - r, mu)
    lam[1] = np.where(top, mean + r, mean - r)
    lam[2] = np.where(top, mu, mean + r)
    lam += q
    V = np.empty((3, 3, N))
    V[:, 0] = np.where(top, e_lo, w)
    V[:, 1] = np.where(top, e_hi, e_lo)
    V[:, 2] = np.where(top, w, e_hi)
    # the cross product is the one step that can fail (rows nearly parallel after rounding);
    # given w, the 2x2 block is exact
    res = np.abs(rows[:, 0] * w[0] + rows[:, 1] * w[1] + rows[:, 2] * w[2]).max(axis=0)
    lam *= c
    redo = np.flatnonzero(lost | ~(res <= _EIGH_FALLBACK))
    if len(redo):
        l2, V2 = np.linalg.eigh(s[_SYM][:, :, redo].transpose(2, 0, 1))
        lam[:, redo] = l2.T
        V[:, :, redo] = V2.transpose(1, 2, 0)
    return lam, V


def eigh3(a):
    """:func:`eigh_sym3` for matrices [shape=(..., 3, 3)] (the upper triangle is read), shaped
    as ``numpy.linalg.eigh``'s result: ``lam`` [shape=(..., 3)] ascending, ``V`` [shape=(..., 3, 3)]."""
    a = np.asarray(a, dtype=np.float64)
    lead = a.shape[:-2]
    s = np.stack([a[..., i, j].reshape(-1) for i, j in _UPPER])
    lam, V = eigh_sym3(s)
    return lam.T.reshape(lead + (3,)), from_soa(V, lead)


#: matrices per block of the closed-form SoA work that runs once over many (the polar parts
#: of M F mappings): its ~30 rows of 8-byte numbers stay in the cache
BLOCK = 16384


def _polar_soa(f):
    """Polar parts of SoA matrices [shape=(3, 3, N)]: ``R`` [shape=(3, 3, N)], ``V``, ``sigma``
    [shape=(3, N)] as in :func:`polar` (from the closed-form eigendecomposition of ``f^T f``),
    block by block."""
    N = f.shape[-1]
    if N > BLOCK:
        R, V, s = np.empty((3, 3, N)), np.empty((3, 3, N)), np.empty((3, N))
        for lo in range(0, N, BLOCK):
            sl = slice(lo, lo + BLOCK)
            R[:, :, sl], V[:, :, sl], s[:, sl] = _polar_soa(f[:, :, sl])
        return R, V, s
    lam, V = eigh_sym3(gram3(f))
    s = np.sqrt(np.maximum(lam, 0.0))
    s[0] *= np.where(det3(f) < 0, -1.0, 1.0)
    inv_s = np.divide(1.0, s, out=np.zeros_like(s), where=s != 0)
    return mul3(f, _sym_from_eig(V, inv_s)), V, s


def polar(f):
    """Polar decomposition ``f = R S`` of a batch of 3x3 matrices.

    From the symmetric eigendecomposition ``f^T f = V diag(sigma^2) V^T`` (in closed form,
    :func:`eigh_sym3`: ~20x a batched LAPACK eigh on 3x3 matrices, measured) and
    ``R = f V diag(d / sigma) V^T``, ``d`` flipping the smallest singular value when
    ``det f < 0`` so that ``det R = +1`` (the SVD form ``R = U diag(1, 1, d) V^T``).

    Parameters
    ----------
    f : np.ndarray [shape=(..., 3, 3)]

    Returns
    -------
    R : np.ndarray [shape=(..., 3, 3)], rotations (det +1)
    V : np.ndarray [shape=(..., 3, 3)], right singular vectors as columns
    sigma : np.ndarray [shape=(..., 3)], singular values, ascending; the first is negative
        when ``det f < 0``. ``S = V diag(sigma) V^T``.
    """
    f = np.asarray(f, dtype=np.float64)
    lead = f.shape[:-2]
    R, V, s = _polar_soa(to_soa(f))
    return from_soa(R, lead), from_soa(V, lead), s.T.reshape(lead + (3,))


class PolarParts:
    """What polar blending needs of M mappings of F triangles, as SoA, computed once.

    Attributes
    ----------
    quats : np.ndarray [shape=(M, 4, F)], ``q(R_m)`` (w >= 0)
    log_sym : np.ndarray [shape=(M, 6, F)], ``logm(S_m)``'s 6 entries
    theta, vec, inv_sin, small : what SLERP from the identity needs whatever the weight
        (``cos(theta) = |q_w|``): the arc [shape=(M, F)], ``sign(q_w) q_xyz`` [shape=(M, 3, F)],
        ``1 / sin(theta)`` (0 where `small`) [shape=(M, F)] and where ``sin(theta) < 1e-6``
        [shape=(M, F), bool]
    n_inverted : int, mappings with det <= 0 (see the module docstring)
    """

    def __init__(self, quats, log_sym, n_inverted=0):
        self.quats = np.ascontiguousarray(quats)
        self.log_sym = np.ascontiguousarray(log_sym)
        self.n_inverted = int(n_inverted)
        q = self.quats
        sign = np.where(q[:, 0] < 0.0, -1.0, 1.0)
        self.theta = np.arccos(np.minimum(np.abs(q[:, 0]), 1.0))
        s = np.sin(self.theta)
        self.small = s < quat._SLERP_EPS
        self.inv_sin = np.where(self.small, 0.0, 1.0 / np.where(self.small, 1.0, s))
        self.vec = sign[:, None] * q[:, 1:]

    @classmethod
    def of(cls, quats, log_sym):
        """From :func:`decompose`'s AoS ``quats`` [shape=(M, F, 4)] and ``log_sym`` [shape=(M, F, 3, 3)]."""
        q = np.moveaxis(np.asarray(quats, dtype=np.float64), -1, 1)
        L = np.asarray(log_sym, dtype=np.float64)
        return cls(q, np.stack([L[:, :, i, j] for i, j in _UPPER], axis=1))

    def take(self, idx):
        """The parts of the triangles `idx` (a slice: views; indices: copies) only."""
        out = object.__new__(PolarParts)
        out.n_inverted = 0
        for name in ("quats", "log_sym", "theta", "vec", "inv_sin", "small"):
            a = getattr(self, name)
            # np.take along the last axis, not a[..., idx]: ~6x faster for an index array (measured)
            setattr(out, name, a[..., idx] if isinstance(idx, slice) else np.take(a, idx, axis=-1))
        return out


def polar_parts(mappings, *, soa_of=None):
    """:class:`PolarParts` of M mappings of F triangles [shape=(M, F, 3, 3)], or with `soa_of`
    = M of SoA mappings [shape=(3, 3, M F)] (example-major)."""
    m = np.asarray(mappings, dtype=np.float64)
    if soa_of is None:
        M, F = m.shape[:2]
        m = to_soa(m)
    else:
        M, F = soa_of, m.shape[-1] // max(soa_of, 1)
    R, V, s = _polar_soa(m)
    n_inverted = int((s[0] <= 0).sum())
    log_sym = _sym_from_eig(V, np.log(np.maximum(np.abs(s), 1e-12)))
    q = _quat_of_rotations(R)                              # (4, M F)
    return PolarParts(q.reshape(4, M, F).transpose(1, 0, 2), log_sym.reshape(6, M, F).transpose(1, 0, 2),
                      n_inverted)


def _quat_of_rotations(R):
    """Unit quaternions (w >= 0) [shape=(4, N)] of SoA rotations [shape=(3, 3, N)], as quat.from_matrix.

    ``w = sqrt(1 + tr R) / 2`` and the vector part from the antisymmetric part over ``4 w``,
    which divides by nothing small while the rotation is below ~145 degrees (``w > 0.3``: the
    mappings of a face); the others go to quat.from_matrix (Shepperd's method)."""
    w = 0.5 * np.sqrt(np.maximum(1.0 + R[0, 0] + R[1, 1] + R[2, 2], 0.0))
    direct = w > 0.3
    d = 0.25 / np.where(direct, w, 1.0)
    q = np.stack([w, (R[2, 1] - R[1, 2]) * d, (R[0, 2] - R[2, 0]) * d, (R[1, 0] - R[0, 1]) * d])
    q /= np.sqrt((q * q).sum(axis=0))
    other = np.flatnonzero(~direct)
    if len(other):
        q[:, other] = quat.from_matrix(from_soa(np.take(R, other, axis=-1))).T
    return q


def decompose(mappings):
    """Pre-compute what polar blending needs from M mappings of F triangles.

    Parameters
    ----------
    mappings : np.ndarray [shape=(M, F, 3, 3)]

    Returns
    -------
    quats : np.ndarray [shape=(M, F, 4)], q(R_m) of every mapping
    log_sym : np.ndarray [shape=(M, F, 3, 3)], logm(S_m)
    n_inverted : int, mappings with det <= 0 (see the module docstring)
    """
    parts = polar_parts(mappings)
    return (np.moveaxis(parts.quats, 1, -1), np.moveaxis(parts.log_sym[:, _SYM], (1, 2), (-2, -1)),
            parts.n_inverted)


def blend_polar(quats, log_sym, weights):
    """Polar blending of mappings (eq. 3.18-3.20), :func:`blend_polar_soa` on AoS arrays.

    Parameters
    ----------
    quats, log_sym : from :func:`decompose` [shape=(M, F, 4)], [shape=(M, F, 3, 3)]
    weights : np.ndarray [shape=(F, M)], each triangle's blending weights

    Returns
    -------
    F : np.ndarray [shape=(F, 3, 3)]
    """
    return from_soa(blend_polar_soa(PolarParts.of(quats, log_sym), weights))


def _qmul_soa(a, b):
    """Hamilton product of SoA quaternions [shape=(4, N)] (``b`` first, as quat.mul)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def _qmatrix_soa(q):
    """Rotation matrices [shape=(3, 3, N)] of SoA unit quaternions [shape=(4, N)] (quat.to_matrix)."""
    w, x, y, z = q
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    out = np.empty((3, 3) + q.shape[1:])
    out[0, 0], out[0, 1], out[0, 2] = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
    out[1, 0], out[1, 1], out[1, 2] = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
    out[2, 0], out[2, 1], out[2, 2] = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
    return out.reshape(3, 3, -1)


def blend_polar_soa(parts, weights):
    """Polar blending of mappings (eq. 3.18-3.20) on SoA arrays.

    ``Rot = prod_m slerp(I, q_m, w_m)`` in the examples' order, ``Sym = expm(sum_m w_m L_m)``,
    ``F = Rot Sym``; an example that no triangle takes is skipped (``slerp(I, q, 0) = I``).

    Parameters
    ----------
    parts : PolarParts of M mappings of F triangles
    weights : np.ndarray [shape=(F, M)]

    Returns
    -------
    F : np.ndarray [shape=(3, 3, F)]
    """
    w = np.asarray(weights, dtype=np.float64)
    rot = None
    for m in range(parts.quats.shape[0]):
        if not w[:, m].any():
            continue
        step = _slerp_soa(parts, m, w[:, m])
        rot = step if rot is None else _qmul_soa(rot, step)
    L = w[:, 0] * parts.log_sym[0]
    for m in range(1, w.shape[1]):
        L += w[:, m] * parts.log_sym[m]
    sym = _expm6(L)
    return sym[_SYM] if rot is None else mul3(_qmatrix_soa(rot), sym)


def _slerp_soa(parts, m, t):
    """``quat.slerp(identity, q_m, t)`` [shape=(4, F)] on SoA: ``(cos(t theta), r q_xyz)`` with
    ``r = sin(t theta) / sin(theta)`` (the general SLERP's weight ``sin((1 - t) theta) / sin(theta)``
    on the identity reduces to this), and ``r = t`` where
    ``sin(theta) < 1e-6``: there this and quat.slerp's normalised LERP differ by O(theta^3),
    below 1e-17 (one vectorised formula, no gather of the near-identity triangles, which are
    most of an unmoved face)."""
    tt = t * parts.theta[m]
    out = np.empty((4, len(t)))
    np.cos(tt, out=out[0])
    out[1:] = np.where(parts.small[m], t, np.sin(tt) * parts.inv_sin[m]) * parts.vec[m]
    return out


#: Taylor coefficients 1/k! of the matrix exponential, to degree 6 (see :func:`expm_sym`)
_EXP_COEF = [1.0 / np.prod(np.arange(1, k + 1, dtype=np.float64)) for k in range(7)]
#: :func:`expm_sym` scales every matrix to at most this infinity norm
_EXP_NORM = 1.0 / 64.0


def _sym_mul(a, b):
    """``a @ b`` of symmetric 3x3 matrices that commute (powers of one matrix), as their 6
    entries [shape=(6, F)]: the product is symmetric too, so 6 of its 9 entries are computed."""
    out = np.empty_like(a)
    for p, (i, j) in enumerate(_UPPER):
        r, c = _SYM[i], _SYM[j]
        out[p] = a[r[0]] * b[c[0]] + a[r[1]] * b[c[1]] + a[r[2]] * b[c[2]]
    return out


def expm_sym(L):
    """Matrix exponential of a batch of symmetric 3x3 matrices [shape=(F, 3, 3)].

    Scaling and squaring around a degree-6 Taylor polynomial, evaluated Paterson-Stockmeyer
    style as ``P0(X) + X^3 P1(X)`` (three products), on the 6 distinct entries of each matrix
    as rows of one array: each matrix is scaled by ``2^-s`` so that its infinity norm is at
    most 1/64, where the truncation error is below ``(1/64)^7 / 7! < 1e-16`` relative, then
    squared ``s`` times. A face's blended log-stretches are small (demo: median norm 1e-3,
    5 % above 1/16), so most need no squaring, and this costs 3 products where a degree-16
    polynomial at norm 1 needs 6. About 10x faster than a batched eigh on 3x3
    matrices, and equal to ``Q exp(Lambda) Q^T`` to rounding (tests/mesh/test_speed_equivalence.py).
    """
    L = np.asarray(L, dtype=np.float64)
    if not len(L):
        return L.copy()
    return from_soa(_expm6(np.stack([L[:, i, j] for i, j in _UPPER]))[_SYM])


def _expm6(x):
    """:func:`expm_sym` of symmetric matrices as their 6 entries [shape=(6, F)] -> [shape=(6, F)]."""
    if not x.shape[1]:
        return x.copy()
    norm = np.abs(x[:3])
    norm[0] += np.abs(x[3]) + np.abs(x[4])
    norm[1] += np.abs(x[3]) + np.abs(x[5])
    norm[2] += np.abs(x[4]) + np.abs(x[5])
    norm = norm.max(axis=0)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / _EXP_NORM))).astype(np.int64)
    if s.any():
        x = x * np.exp2(-s.astype(np.float64))
    c = _EXP_COEF
    x2 = _sym_mul(x, x)
    x3 = _sym_mul(x2, x)
    p0 = c[1] * x + c[2] * x2                              # c0 + c1 X + c2 X^2
    p0[:3] += c[0]
    p1 = c[4] * x + c[5] * x2 + c[6] * x3                  # c3 + c4 X + c5 X^2 + c6 X^3
    p1[:3] += c[3]
    e = p0 + _sym_mul(x3, p1)
    idx = np.flatnonzero(s > 0)
    for i in range(int(s.max())):
        idx = idx[s[idx] > i]
        e[:, idx] = _sym_mul(e[:, idx], e[:, idx])
    return e


def blend_linear(mappings, weights):
    """Linear blending ``I + sum_m w_m (f_m - I)`` (the seed's fig. 3.5 baseline).

    Parameters
    ----------
    mappings : np.ndarray [shape=(M, F, 3, 3)]
    weights : np.ndarray [shape=(F, M)]

    Returns
    -------
    F : np.ndarray [shape=(F, 3, 3)]
    """
    eye = np.eye(3)
    return eye + np.einsum("fm,mfij->fij", np.asarray(weights, dtype=np.float64), mappings - eye)


def count_inverted(mappings, *, tol=0.0):
    """Number of 3x3 mappings that invert or collapse a triangle (``det <= tol``)."""
    return int((det3(np.moveaxis(np.asarray(mappings), (-2, -1), (0, 1))) <= tol).sum())
