"""The closed-form symmetric 3x3 eigendecomposition (blending.eigh_sym3, issue 12 speed) against
LAPACK's (numpy.linalg.eigh) on random matrices and on the ones a closed form gets wrong:
repeated and nearly repeated eigenvalues, a multiple of the identity, diagonal and zero
matrices, wide scales, and a near-identity whose deviation underflows (the LAPACK fallback).
Eigenvalues, reconstructions and matrix functions within 1e-9 of the largest entry; eigenvectors
orthonormal (they are not unique where eigenvalues repeat, so they are compared through what
uses them)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kagura.nodes.mesh import blending

REL = 1e-9


def with_eigenvalues(values, seed):
    """Symmetric matrices Q diag(values) Q^T [shape=(N, 3, 3)], Q random rotations."""
    values = np.asarray(values, dtype=np.float64)
    Q = Rotation.random(len(values), random_state=seed).as_matrix()
    a = Q @ (values[:, :, None] * Q.transpose(0, 2, 1))
    return 0.5 * (a + a.transpose(0, 2, 1))


def check(a):
    """eigh3 of `a` against numpy's: the largest error relative to each matrix's largest entry."""
    lam, V = blending.eigh3(a)
    lam0, V0 = np.linalg.eigh(a)
    scale = np.maximum(np.abs(a).max(axis=(1, 2)), 1e-300)
    assert (np.diff(lam, axis=1) >= 0).all()                                   # ascending
    assert np.abs(V.transpose(0, 2, 1) @ V - np.eye(3)).max() < 1e-12          # orthonormal
    assert (np.abs(lam - lam0).max(axis=1) / scale).max() < REL
    rebuilt = (V * lam[:, None, :]) @ V.transpose(0, 2, 1)
    assert (np.abs(rebuilt - a).max(axis=(1, 2)) / scale).max() < REL
    # a matrix function of it (what polar and logm use): unique even where V is not
    g = (V * np.exp(lam / scale[:, None])[:, None, :]) @ V.transpose(0, 2, 1)
    g0 = (V0 * np.exp(lam0 / scale[:, None])[:, None, :]) @ V0.transpose(0, 2, 1)
    assert np.abs(g - g0).max() < REL


def test_random_symmetric_matrices():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5000, 3, 3))
    check(a + a.transpose(0, 2, 1))


@pytest.mark.parametrize("values", [
    [1.0, 2.0, 2.0],                  # a repeated largest pair
    [1.0, 1.0, 2.0],                  # a repeated smallest pair
    [3.0, 3.0, 3.0],                  # a multiple of the identity
    [1.0, 2.0, 2.0 + 1e-9],           # nearly repeated: the trigonometric form loses digits here
    [1.0 - 1e-12, 1.0, 1.0 + 1e-12],  # nearly a multiple of the identity (unmoved triangles)
    [-1.0, -1.0, 5.0],                # negative
    [1e-8, 1.0, 1e8],                 # wide scale
    [0.0, 0.0, 1e-300],               # tiny
])
def test_repeated_and_degenerate_eigenvalues(values):
    check(with_eigenvalues(np.tile(values, (500, 1)), seed=1))


def test_diagonal_zero_and_identity_matrices():
    a = np.zeros((4, 3, 3))
    a[1] = np.diag([3.0, 1.0, 2.0])
    a[2] = np.eye(3)
    a[3] = np.diag([0.0, -2.0, 0.0])
    check(a)
    lam, V = blending.eigh3(a)
    assert np.array_equal(lam[1], [1.0, 2.0, 3.0]) and np.array_equal(lam[0], np.zeros(3))


def test_an_underflowing_deviation_goes_to_lapack():
    """I + 1e-160 N: the cross products of the rows of A - lambda I underflow to zero, so the
    closed form has no eigenvector; numpy's eigh gives it."""
    rng = np.random.default_rng(2)
    n = rng.normal(size=(50, 3, 3))
    a = np.eye(3) + 1e-160 * (n + n.transpose(0, 2, 1))
    lam, V = blending.eigh3(a)
    lam0, _ = np.linalg.eigh(a)
    assert np.array_equal(lam, lam0)                       # LAPACK's own answer
    check(a)


def test_polar_from_it_equals_the_svd_polar():
    rng = np.random.default_rng(3)
    f = Rotation.random(2000, random_state=3).as_matrix() @ (np.eye(3) + 0.3 * rng.normal(size=(2000, 3, 3)))
    f[:5] = np.eye(3)
    f[5:10] = 2.0 * np.eye(3)                              # isotropic: f^T f a multiple of I
    f[10:15, :, 0] *= -1.0                                 # inverted
    U, s, Vt = np.linalg.svd(f)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    R, V, sigma = blending.polar(f)
    # R's error grows as 1 / sigma_min (both forms): compare where f is not nearly singular
    ok = s[:, 2] > 1e-3
    assert np.abs(R - U @ Vt)[ok].max() < REL and np.allclose(np.linalg.det(R), 1.0)
    assert np.abs(np.sort(np.abs(sigma), axis=1) - s[:, ::-1]).max() < REL * s.max()
