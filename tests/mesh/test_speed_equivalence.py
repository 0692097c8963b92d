"""The fast forms of Character Transfer's pieces (issue 12, speed) against the plain ones they
replaced: batched SVD polar, eigh-based matrix exponential, the general SLERP, the per-region
dense fit and LAPACK's batched inverse. Each must agree within
1e-9 relative."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from kagura.nodes.core import quat
from kagura.nodes.mesh import blending
from kagura.nodes.mesh.character import _WEIGHT_EPS, region_weights

REL = 1e-9


def close(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() <= REL * max(np.abs(b).max(), 1.0)


def mappings(n, seed, *, inverted=0):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    A = rng.normal(size=(n, 3, 3)) * 0.3
    f = R @ (np.eye(3) + 0.5 * (A @ A.transpose(0, 2, 1)))
    f[:inverted, :, 0] *= -1.0                    # folded triangles: det < 0
    return f


def svd_decompose(f):
    """The batched-SVD decomposition the fast one replaced."""
    U, s, Vt = np.linalg.svd(f)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    s[..., 2] *= d
    logs = np.log(np.maximum(np.abs(s), 1e-12))
    return quat.from_matrix(U @ Vt), np.einsum("...ji,...j,...jk->...ik", Vt, logs, Vt), int((s[..., 2] <= 0).sum())


def eigh_expm(L):
    lam, Q = np.linalg.eigh(L)
    return (Q * np.exp(lam)[:, None, :]) @ Q.transpose(0, 2, 1)


def reference_blend(quats, log_sym, w):
    one = quat.identity(quats.shape[1:2])
    rot = one
    for m in range(len(quats)):
        rot = quat.mul(rot, quat.slerp(one, quats[m], w[:, m]))
    L = np.einsum("fm,mfij->fij", w, log_sym)
    return quat.to_matrix(rot) @ eigh_expm(0.5 * (L + L.transpose(0, 2, 1)))


def test_decompose_equals_the_svd_form_with_inverted_mappings():
    f = np.stack([mappings(300, 1, inverted=7), mappings(300, 2)])
    q, logs, n_inv = blending.decompose(f)
    q0, logs0, n_inv0 = svd_decompose(f)
    assert n_inv == n_inv0 == 7
    assert close(quat.canonical(q), quat.canonical(q0)) and close(logs, logs0)
    R, V, s = blending.polar(f)
    assert np.allclose(np.linalg.det(R), 1.0) and close(R @ (V * s[..., None, :]) @ np.swapaxes(V, -1, -2), f)


def test_expm_sym_equals_eigh_exponential_over_scales():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(600, 3, 3))
    L = (A + A.transpose(0, 2, 1)) * np.repeat(10.0 ** np.arange(-9, 2), 600 // 11 + 1)[:600, None, None]
    L[:5] = 0.0
    E = blending.expm_sym(L)
    ref = eigh_expm(L)
    rel = np.abs(E - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))
    assert rel.max() < REL, rel.max()
    assert np.array_equal(E[:5], np.broadcast_to(np.eye(3), (5, 3, 3)))


def test_slerp_from_identity_equals_general_slerp():
    rng = np.random.default_rng(5)
    q = quat.canonical(quat.normalize(rng.normal(size=(400, 4))))
    q[:50] = quat.canonical(quat.from_rotvec(rng.normal(size=(50, 3)) * 1e-8))   # the LERP branch
    q[50] = [1.0, 0, 0, 0]
    q[51] = quat.canonical(quat.from_rotvec(np.array([0.0, 0.0, 3.1])))         # near half a turn
    t = rng.uniform(0, 1, 400)
    t[:3] = [0.0, 1.0, 0.5]
    parts = blending.PolarParts(q.T[None], np.zeros((1, 6, 400)))
    assert parts.small[0, :50].all() and not parts.small[0, 52:].any()
    assert close(blending._slerp_soa(parts, 0, t).T, quat.slerp(quat.identity((400,)), q, t))


def test_blend_polar_equals_the_reference_blend():
    f = np.stack([mappings(200, 6, inverted=3), mappings(200, 7), mappings(200, 8), mappings(200, 9)])
    f[:, :20] = np.eye(3)                                  # unmoved triangles: SLERP's LERP branch
    q, logs, _ = blending.decompose(f)
    w = np.random.default_rng(10).uniform(0, 1, (200, 4)) * (np.random.default_rng(11).uniform(0, 1, (200, 4)) < 0.6)
    assert close(blending.blend_polar(q, logs, w), reference_blend(q, logs, w))
    w[:, 1] = 0.0                                          # an example no triangle takes
    parts = blending.polar_parts(f)
    assert close(blending.from_soa(blending.blend_polar_soa(parts, w)), reference_blend(q, logs, w))
    sub = np.arange(5, 150, 3)
    assert close(blending.from_soa(blending.blend_polar_soa(parts.take(sub), w[sub])),
                 reference_blend(q[:, sub], logs[:, sub], w[sub]))


def test_soa_products_and_inverses_equal_numpy():
    rng = np.random.default_rng(13)
    a, b = rng.normal(size=(500, 3, 3)), rng.normal(size=(500, 3, 3))
    assert close(blending.from_soa(blending.mul3(blending.to_soa(a), blending.to_soa(b))), a @ b)
    sym = a + a.transpose(0, 2, 1)
    six = np.stack([sym[:, i, j] for i, j in blending._UPPER])
    assert close(blending.from_soa(blending.mul3(six, blending.to_soa(b))), sym @ b)
    frames = mappings(500, 14)                              # well conditioned, as triangle frames are
    inv, det = blending.inv3(blending.to_soa(frames))
    assert close(blending.from_soa(inv), np.linalg.inv(frames)) and close(det, np.linalg.det(frames))


def dense_region_weights(v, B, members, ridge=1e-4):
    """The per-region gather-and-fit form the batched one replaced (confidence 'explained')."""
    M = len(B)
    out = np.zeros((len(members), M))
    for r, idx in enumerate(members):
        Br = B[:, idx].reshape(M, -1).T
        vr = v[idx].reshape(-1)
        col = (Br ** 2).sum(axis=0)
        if col.sum() <= 0 or not np.any(vr):
            continue
        G = Br.T @ Br + np.diag(ridge * np.maximum(col, 1e-3 * col.mean()))
        c = Br.T @ vr
        L = np.linalg.cholesky(G)
        w = lsq_linear(L.T, np.linalg.solve(L, c), bounds=(0.0, 1.0), method="bvls").x
        w[w < _WEIGHT_EPS] = 0.0
        vv = float(vr @ vr)
        w = w * max(0.0, 1.0 - (vv - 2.0 * float(c @ w) + float(w @ (Br.T @ Br) @ w)) / vv)
        out[r] = w
    return out


@pytest.mark.parametrize("M", [4, 6])                     # enumerated active sets; BVLS beyond 5
def test_batched_region_weights_equal_the_dense_fit(M):
    rng = np.random.default_rng(12)
    V, K = 400, 6
    B = rng.normal(size=(M, V, 3)) * (rng.uniform(0, 1, (M, V, 1)) < 0.5)
    B[2, :200] = 0.0                                       # an example that moves half the mesh
    mix = rng.uniform(-0.3, 1.2, (K, M))
    v = np.einsum("km,mvc->kvc", mix, B) + 0.05 * rng.normal(size=(K, V, 3))
    v[3, :] = 0.0                                          # an input that moves nothing
    members = [np.arange(0, 150), np.arange(100, 260), np.arange(250, 400), np.arange(0, 200)]
    w = region_weights(v, B, members)
    assert w.shape == (K, len(members), M)
    for k in range(K):
        ref = dense_region_weights(v[k], B, members)
        assert close(w[k], ref)
        assert close(region_weights(v[k], B, members), ref)
    assert not w[3].any()                                  # nothing moves: identity
    assert (w[:, :, 2][:, [0]] == 0).all()                 # example 2 does not move region 0


def pool_smooth_reference(points, values, radius):
    """The per-row splat and gather (bincount per corner) that pool_operator's sparse products replaced."""
    import itertools
    u = (points - points.min(axis=0)) / radius
    base = np.floor(u).astype(np.int64)
    frac = u - base
    dims = base.max(axis=0) + 2
    cells, weights = [], []
    for corner in itertools.product((0, 1), repeat=3):
        c = np.asarray(corner)
        cells.append(np.ravel_multi_index((base + c).T, dims))
        weights.append(np.prod(np.where(c, frac, 1.0 - frac), axis=1))
    n = int(np.prod(dims))
    grid = np.zeros((len(values) + 1, n))
    for cell, w in zip(cells, weights):
        for k, v in enumerate(values):
            grid[k] += np.bincount(cell, w * v, minlength=n)
        grid[-1] += np.bincount(cell, w, minlength=n)
    out = sum(grid[:, cell] * w for cell, w in zip(cells, weights))
    return out[:-1] / np.maximum(out[-1], 1e-300)


@pytest.mark.parametrize("radius", [0.05, 0.7, 3.0])
def test_pool_operator_equals_the_per_row_splat_and_gather(radius):
    from kagura.nodes.mesh.character import pool_operator, pool_smooth
    rng = np.random.default_rng(11)
    p = rng.normal(size=(3000, 3)) * [4.0, 3.0, 1.0]
    v = rng.normal(size=(5, len(p)))
    ref = pool_smooth_reference(p, v, radius)
    assert close(pool_smooth(p, v, radius), ref)
    pool = pool_operator(p, radius)                     # built once, any number of rows
    assert close(pool(v[:2]), ref[:2])
    assert close(pool.columns(np.ascontiguousarray(v.T)).T, ref)


def test_vertex_agree_equals_the_agreement_of_the_gradient_domain_and_the_vertex_maps_shape_by_shape():
    """vertex='agree' (vertex maps learnt once, combined inside the shape loop, pooled by the
    sparse operator) against its definition composed of the plain modes: CT ('none') and the
    vertex maps alone ('only'), their changes over DT averaged and scaled per vertex by
    (1 + cos) / 2 of the changes pooled with the reference splat and gather."""
    from kagura.nodes.mesh import demo
    from kagura.nodes.mesh.character import character_transfer
    from kagura.nodes.mesh.segmentation import hierarchical_segmentation
    from kagura.nodes.mesh.solver import GradientSolver
    from kagura.nodes.mesh.transfer import deformation_transfer
    d = demo.make_demo(seed=0)
    tp, tt = d["target_points"], d["target_triangles"]
    solver = GradientSolver(tp, tt)
    pairs = np.stack([np.arange(len(tt))] * 2, axis=1)   # any correspondence does: the same for every mode
    rough = deformation_transfer(tp, d["artist_offsets"] * 0.8, tt, solver, pairs)
    train = [d["names"].index(n) for n in demo.DEFAULT_TRAINING]
    art = d["artist_offsets"][train]
    labels = hierarchical_segmentation(tp, tt, art)
    args = (solver, rough, rough[train], art, labels)
    ct, _ = character_transfer(*args, vertex="none")
    vm, vinfo = character_transfer(*args, vertex="only")
    out, info = character_transfer(*args, vertex="agree")
    mean, _ = character_transfer(*args, vertex="mean")
    radius = info["vertex_maps"]["radius"]
    assert radius > 0 and radius == vinfo["vertex_maps"]["radius"]
    for k in range(len(rough)):
        if k in train:
            assert np.array_equal(out[k], d["artist_offsets"][k]) and np.array_equal(mean[k], out[k])
            continue
        da, db = ct[k] - rough[k], vm[k] - rough[k]
        stats = pool_smooth_reference(tp, np.stack([(da * db).sum(1), (da ** 2).sum(1), (db ** 2).sum(1)]), radius)
        cos = np.clip(stats[0] / np.sqrt(np.maximum(stats[1] * stats[2], 1e-300)), -1.0, 1.0)
        assert close(out[k], rough[k] + (0.25 * (1.0 + cos))[:, None] * (da + db))
        assert close(mean[k], 0.5 * (ct[k] + vm[k]))
