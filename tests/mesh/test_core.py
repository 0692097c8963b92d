"""Deformation gradients, the factorised solve, Deformation Transfer, blending, segmentation
and Character Transfer on small meshes whose answers are known."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla
from scipy.linalg import expm, logm
from scipy.linalg import polar as scipy_polar
from scipy.spatial import Delaunay
from scipy.spatial.transform import Rotation

import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from kagura.nodes.mesh import blending, character, gradient, segmentation, solver, transfer
from kagura.nodes.mesh.correspondence import triangle_adjacency


def bumpy_sheet(n=400, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1, 1, (n, 2))
    tri = Delaunay(uv).simplices
    e1, e2 = uv[tri[:, 1]] - uv[tri[:, 0]], uv[tri[:, 2]] - uv[tri[:, 0]]
    flip = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    keep = gradient.triangle_areas(np.c_[uv, np.zeros(n)], tri) > 1e-4
    pts = np.c_[uv, 0.3 * np.sin(2 * uv[:, 0]) * np.cos(uv[:, 1])]
    return pts, tri[keep]


def test_gradient_of_rotation_and_uniform_scale_is_exact():
    pts, tri = bumpy_sheet()
    R = Rotation.from_euler("xyz", [30, -50, 70], degrees=True).as_matrix()
    J = gradient.deformation_gradients(pts, 1.7 * pts @ R.T + [1, 2, 3], tri)
    assert np.abs(J - 1.7 * R).max() < 1e-10


def test_vertex_only_operator_equals_sumner_popovic_with_free_fourth_vertices():
    # eliminating v4 (module docstring of gradient.py) must not change the solved vertices
    pts, tri = bumpy_sheet(200)
    rng = np.random.default_rng(1)
    G = np.eye(3) + 0.3 * rng.normal(size=(len(tri), 3, 3))
    pins = [0]
    s = solver.GradientSolver(pts, tri, pins=pins)
    x_vertex_only = s.solve(G)
    A, _ = gradient.frame_operator(pts, tri)
    B = G.transpose(0, 2, 1).reshape(-1, 3)
    free = np.setdiff1d(np.arange(A.shape[1]), pins)
    Af, Ap = A[:, free], A[:, pins]
    rhs = Af.T @ (B - Ap @ pts[pins])
    y = spla.spsolve((Af.T @ Af).tocsc(), rhs)
    full = np.empty((A.shape[1], 3))
    full[free], full[pins] = y, pts[pins]
    assert np.abs(full[: len(pts)] - x_vertex_only).max() < 1e-8


def test_solver_reuses_one_factorisation_and_matches_a_direct_solve():
    pts, tri = bumpy_sheet()
    s = solver.GradientSolver(pts, tri, pins=[3])
    rng = np.random.default_rng(2)
    for _ in range(3):
        G = np.eye(3) + 0.2 * rng.normal(size=(len(tri), 3, 3))
        x = s.solve(G)
        A = s.A
        free = s.free
        B = s.rhs(G) - A[:, s.pins] @ pts[s.pins]
        ref = spla.spsolve((A[:, free].T @ A[:, free]).tocsc(), A[:, free].T @ B)
        assert np.abs(x[free] - ref).max() < 1e-8
        assert np.array_equal(x[s.pins], pts[s.pins])


def test_every_connected_component_gets_a_pin():
    pts, tri = bumpy_sheet(100)
    pts2 = np.concatenate([pts, pts + [5, 0, 0]])
    tri2 = np.concatenate([tri, tri + len(pts)])
    s = solver.GradientSolver(pts2, tri2, pins=[7])
    labels, n = solver.connected_components(len(pts2), tri2)
    assert n == 2 and sorted(labels[s.pins]) == [0, 1] and 7 in s.pins
    # a translation of each component is reproduced once its pin is placed
    G = np.tile(np.eye(3), (len(tri2), 1, 1))
    moved = s.solve(G, pin_positions=pts2[s.pins] + [[0, 1, 0], [0, 0, 2]][: len(s.pins)])
    assert np.allclose(moved[: len(pts)], pts + [0, 1, 0]) and np.allclose(moved[len(pts):], pts + [5, 0, 2])


def test_deformation_transfer_to_the_same_mesh_reproduces_the_shapes():
    pts, tri = bumpy_sheet()
    r2 = (pts[:, :2] ** 2).sum(1)
    off = np.zeros((2,) + pts.shape)
    off[0, :, 2] = 0.3 * np.exp(-6 * r2)
    off[1] = (Rotation.from_rotvec([0, 0, 0.4]).as_matrix() @ pts.T).T - pts   # a rigid turn
    pin = int(np.argmax(r2 * (np.abs(pts[:, 0]) < 0.2)))      # far out, little motion in shape 0
    s = solver.GradientSolver(pts, tri, pins=[pin])
    out = transfer.deformation_transfer(pts, off, tri, s, transfer.identity_pairs(len(tri)))
    # up to the translation the pin fixes
    assert np.abs(out[0] - off[0]).max() < 2 * np.abs(off[0, pin]).max() + 1e-9
    assert np.abs(out[1] + off[1, pin] - off[1]).max() < 1e-9


def test_correspondence_matrix_averages_and_flags_unmatched():
    M, matched = transfer.correspondence_matrix(np.array([[0, 0], [0, 1], [2, 1]]), 3, 2)
    assert np.allclose(M.toarray(), [[0.5, 0.5], [0, 0], [0, 1]])
    assert matched.tolist() == [True, False, True]
    g = transfer.transfer_gradients(np.stack([2 * np.eye(3), 4 * np.eye(3)]), M, matched)
    assert np.allclose(g[0], 3 * np.eye(3)) and np.allclose(g[1], np.eye(3)) and np.allclose(g[2], 4 * np.eye(3))


# --------------------------------------------------------------------------- blending
def random_mappings(n, seed=0):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    A = rng.normal(size=(n, 3, 3)) * 0.3
    S = np.eye(3) + 0.5 * (A @ A.transpose(0, 2, 1))           # SPD
    return R @ S


def test_polar_matches_scipy():
    f = random_mappings(20)
    R, V, s = blending.polar(f)
    for i in range(20):
        r, p = scipy_polar(f[i])
        assert np.abs(R[i] - r).max() < 1e-10
        assert np.abs(V[i] @ np.diag(s[i]) @ V[i].T - p).max() < 1e-10


def test_polar_blending_is_eq_3_18_to_3_20():
    f = np.stack([random_mappings(30, 1), random_mappings(30, 2)])
    w = np.random.default_rng(3).uniform(0, 1, (30, 2))
    q, logs, n_inv = blending.decompose(f)
    out = blending.blend_polar(q, logs, w)
    assert n_inv == 0
    for i in range(30):
        r0, s0 = scipy_polar(f[0, i])
        r1, s1 = scipy_polar(f[1, i])
        rot = (Rotation.from_matrix(r0) ** w[i, 0] * Rotation.from_matrix(r1) ** w[i, 1]).as_matrix()
        ref = rot @ expm(w[i, 0] * logm(s0) + w[i, 1] * logm(s1)).real
        assert np.abs(out[i] - ref).max() < 1e-8
    assert np.abs(blending.blend_polar(q, logs, np.zeros((30, 2))) - np.eye(3)).max() < 1e-12
    one_hot = np.tile([0.0, 1.0], (30, 1))
    assert np.abs(blending.blend_polar(q, logs, one_hot) - f[1]).max() < 1e-10


def test_linear_blending_inverts_where_polar_does_not():
    # two curls of +-150 degrees about the x axis, half and half (the seed's fig. 3.5 case)
    R = Rotation.from_rotvec([[np.deg2rad(150), 0, 0], [-np.deg2rad(100), 0, 0]]).as_matrix()
    f = R[:, None]                                              # (M=2, F=1, 3, 3)
    w = np.array([[0.5, 0.5]])
    lin = blending.blend_linear(f, w)
    q, logs, _ = blending.decompose(f)
    pol = blending.blend_polar(q, logs, w)
    # a triangle in the xy plane: its y edge must not turn upside down
    assert (lin[0] @ [0, 1, 0])[1] < 0 and abs(np.linalg.det(lin[0])) < 0.5
    assert np.allclose(pol[0], Rotation.from_rotvec([np.deg2rad(25), 0, 0]).as_matrix())
    assert blending.count_inverted(pol) == 0


# --------------------------------------------------------------------------- segmentation
def test_two_means_is_deterministic_and_splits_two_blobs():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 0.1, (50, 3)), rng.normal(3, 0.1, (40, 3))])
    a, b = segmentation.two_means(x), segmentation.two_means(x)
    assert np.array_equal(a, b)
    assert len(set(a[:50])) == 1 and len(set(a[50:])) == 1 and a[0] != a[-1]


def test_regions_are_connected_patches():
    pts, tri = bumpy_sheet(600)
    off = np.zeros((2,) + pts.shape)
    off[0, :, 2] = np.exp(-8 * ((pts[:, :2] - [0.5, 0.5]) ** 2).sum(1))
    off[1, :, 1] = np.exp(-8 * ((pts[:, :2] + [0.5, 0.5]) ** 2).sum(1))
    lab = segmentation.hierarchical_segmentation(pts, tri, off, depth=3)
    assert lab.min() == 0 and 4 <= lab.max() + 1 <= 12
    adj = triangle_adjacency(tri)
    for r in range(lab.max() + 1):
        a = adj[(lab[adj[:, 0]] == r) & (lab[adj[:, 1]] == r)]
        members = np.flatnonzero(lab == r)
        g = sp.coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(len(tri), len(tri)))
        _, comp = csgraph.connected_components(g, directed=False)
        assert len(np.unique(comp[members])) == 1, f"region {r} is not connected"


# --------------------------------------------------------------------------- character transfer
def test_character_transfer_reproduces_a_training_example_and_zero_weights_give_dt():
    pts, tri = bumpy_sheet()
    rng = np.random.default_rng(4)
    r2 = (pts[:, :2] ** 2).sum(1)
    rough = np.zeros((3,) + pts.shape)
    rough[0, :, 2] = 0.3 * np.exp(-5 * r2)
    rough[1, :, 0] = 0.2 * np.exp(-5 * ((pts[:, :2] - 0.4) ** 2).sum(1))
    rough[2] = 0.5 * rough[0] + 0.5 * rough[1]
    artist = rough[:2] + 0.05 * rng.normal(size=(2,) + pts.shape) * np.exp(-3 * r2)[None, :, None]
    pin = int(np.argmin(np.abs(rough).sum(axis=(0, 2))))  # where no expression moves
    artist[:, pin] = rough[:2, pin]
    s = solver.GradientSolver(pts, tri, pins=[pin])
    labels = np.zeros(len(tri), dtype=np.int64)
    out, info = character.character_transfer(s, rough, rough[:2], artist, labels)
    assert np.array_equal(out[:2], artist)                      # the sculpts, as sculpted
    # the seed's method alone: zero weights give DT (but for the training shapes, still the sculpts)
    zero, _ = character.character_transfer(s, rough, rough[:2], artist, labels, weights=np.zeros((3, 1, 2)),
                                           local=False, vertex="none")
    dt_again = np.stack([s.solve(gradient.deformation_gradients(pts, pts + r, tri)) - pts for r in rough])
    assert np.abs(zero[2] - dt_again[2]).max() < 1e-10 and np.array_equal(zero[:2], artist)
    assert info["weights"].shape == (3, 1, 2) and (info["weights"] >= 0).all() and (info["weights"] <= 1).all()


def _two_bumps():
    pts, tri = bumpy_sheet()
    rough = np.zeros((3,) + pts.shape)
    rough[0, :, 2] = 0.3 * np.exp(-5 * ((pts[:, :2] - 0.1) ** 2).sum(1))
    rough[1, :, 2] = 0.3 * np.exp(-5 * ((pts[:, :2] + 0.1) ** 2).sum(1))
    rough[2, :, 2] = 0.3 * np.exp(-5 * (pts[:, :2] ** 2).sum(1))    # held out, between the two
    return pts, tri, rough


def test_the_local_map_learns_an_exaggeration_the_examples_share_and_carries_it_to_a_held_out_shape():
    pts, tri, rough = _two_bumps()
    labels = np.zeros(len(tri), dtype=np.int64)
    A, alpha = character.local_mappings(pts, tri, rough[:2], 1.5 * rough[:2], labels)
    assert alpha.tolist() == [1.0]
    pin = int(np.argmin(np.abs(rough).sum(axis=(0, 2))))
    s = solver.GradientSolver(pts, tri, pins=[pin])
    J = gradient.deformation_gradients(pts, pts + rough[2], tri)
    held = s.solve(character.apply_local(A, J, rough[2])) - pts
    dt = s.solve(J) - pts
    truth = 1.5 * rough[2]
    assert np.abs(held - truth).max() < 0.25 * np.abs(dt - truth).max()


def test_the_local_map_falls_back_to_dt_where_the_examples_disagree():
    pts, tri, rough = _two_bumps()
    labels = np.zeros(len(tri), dtype=np.int64)
    artist = np.stack([1.5 * rough[0], 0.6 * rough[1]])      # one exaggerates, the other damps
    A, alpha = character.local_mappings(pts, tri, rough[:2], artist, labels)
    J = gradient.deformation_gradients(pts, pts + rough[2], tri)
    assert alpha[0] == 0.0 and np.array_equal(character.apply_local(A, J, rough[2]), J)


def test_the_guard_leaves_a_motion_no_example_is_like_to_dt():
    # the examples lift two bumps; the held-out shape slides the middle one sideways: no
    # example moves that way, so its gradients stay exactly DT's (the unguarded map would not)
    pts, tri, rough = _two_bumps()
    labels = np.zeros(len(tri), dtype=np.int64)
    A, _ = character.local_mappings(pts, tri, rough[:2], 1.5 * rough[:2], labels, guard=True)
    side = np.zeros_like(rough[2])
    side[:, 0] = rough[2][:, 2]
    J = gradient.deformation_gradients(pts, pts + side, tri)
    assert np.array_equal(character.apply_local(A, J, side), J)
    assert np.abs(character.apply_local(A, J) - J).max() > 1e-3
    A["guard"] = False
    assert np.abs(character.apply_local(A, J, side) - J).max() > 1e-3


def test_pool_smooth_keeps_a_constant_and_a_linear_field_and_averages_noise_away():
    from kagura.nodes.mesh.character import pool_smooth
    rng = np.random.default_rng(3)
    p = rng.uniform(0.0, 10.0, (4000, 3))
    const = np.full(len(p), 2.5)
    lin = p @ np.array([0.3, -0.2, 0.1])
    noise = rng.standard_normal(len(p))
    out = pool_smooth(p, np.stack([const, lin, noise]), 1.0)
    assert np.allclose(out[0], 2.5, rtol=0, atol=1e-12)
    inner = (p > 2.0).all(axis=1) & (p < 8.0).all(axis=1)
    # a tent kernel is symmetric: a linear field survives inside, up to the points' unevenness
    assert np.abs(out[1] - lin)[inner].max() < 0.15
    assert out[2][inner].std() < 0.5 * noise.std()


def test_vertex_maps_carry_an_exaggeration_to_a_direction_no_example_moves():
    from kagura.nodes.mesh.character import character_transfer
    from kagura.nodes.mesh.solver import GradientSolver
    u, v = np.meshgrid(np.linspace(-1, 1, 25), np.linspace(-1, 1, 25))
    rest = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)
    tri = Delaunay(rest[:, :2]).simplices
    bump = np.exp(-(rest[:, :2] ** 2).sum(axis=1) / 0.2)[:, None]
    up = bump * [0.0, 0.0, 0.3]                         # the one example: the middle rises
    side = bump * [0.2, 0.0, 0.0]                       # held out: the middle moves sideways
    solver = GradientSolver(rest, tri)
    rough = np.stack([up, side])
    truth = 1.5 * rough                                 # the character exaggerates every motion by half
    out, info = character_transfer(solver, rough, up[None], truth[:1], np.zeros(len(tri), dtype=np.int64),
                                   vertex="only")
    assert np.array_equal(out[0], truth[0])
    dt_err = np.linalg.norm(rough[1] - truth[1])
    # measured 0.14 of DT's error; the gradient-domain map, pulled toward the identity, 0.69
    grad, _ = character_transfer(solver, rough, up[None], truth[:1], np.zeros(len(tri), dtype=np.int64),
                                 vertex="none")
    assert np.linalg.norm(out[1] - truth[1]) < 0.3 * dt_err < 0.5 * np.linalg.norm(grad[1] - truth[1])
    assert info["vertex_maps"]["radius"] > 0
