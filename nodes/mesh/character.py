"""Character Transfer: example-based individuality retargeting (seed chapter 3).

Given the rough, Deformation-Transferred blendshapes of a target and a few artist-sculpted
training examples of the same target, refine every rough blendshape with the character's
individuality (NOTES.md section 1, steps 4, 6, 7, 8):

0. a local linear individuality map per triangle, learnt from all examples at once (beyond the
   seed, see below), that turns the rough gradient ``J`` into ``I + A (J - I)``;
1. individuality mappings ``f_m = t_m s_m^-1`` per training example and triangle (eq. 3.10),
   ``s_m`` the rough gradient after step 0;
2. per-region blending weights: bounded least squares ``v_r ~= B_r w_r`` (eq. 3.16-3.17);
3. blended mapping per triangle: polar (eq. 3.18-3.20) or linear (the fig. 3.5 baseline);
4. global solve ``min ||A X - [F_i J_i]||`` with the target's factorised normal matrix
   (eq. 3.21-3.23).

Region segmentation (eq. 3.11-3.15) lives in :mod:`kagura.nodes.mesh.segmentation`.

Decisions where the seed is silent
----------------------------------
- The seed's region weights pick examples by how much the input expression looks like them
  (eq. 3.16); an expression that is no mix of the four examples (most of a 52-shape rig) gets
  weights near 0 and comes out as plain DT, whatever the examples say about the *region*. So
  before the seed's blending every triangle learns from all examples how this character
  reshapes a local motion: a 3x3 ``A_i`` with ``t_m - I ~= A_i (s_m - I)`` (the displacement
  gradient, left-multiplied: the gradient-domain form of a per-vertex linear offset map, and
  independent of the topology), by ridge regression toward the identity. Where no example
  moves a triangle, ``A_i = I``: plain DT. Per region the map is trusted only as far as it
  predicts a held-out example (leave-one-out over the examples), so a region whose examples
  carry expression-specific individuality (a smile that only one expression has) falls back
  to DT. The map is fitted again for every input, each example weighed by how much its local
  motion is like the input's (direction and size, :func:`likeness`; ``guard=True``): the guard against
  carrying what a big jaw opening teaches to a small frown of the same lips. The seed's
  per-region blending then adds, on top, what each
  example does beyond that map (``f_m = t_m (I + A (s_m - I))^-1``), so a training expression
  given as input is still reproduced exactly.
- A blendshape that *is* a training example (its rough offsets equal the example's) gets the
  one-hot weight of its example exactly, so the rig holds the artist's sculpt as sculpted.
- Weights are scaled by the share of the region's input motion the fit explains
  (``confidence="explained"``, the default; ``"none"`` is the bounded fit alone). Beyond the
  seed, whose future work asks for better coefficient estimation: on the demo it cuts the
  held-out RMSE where the training examples move a region differently from the input.
- Weights are bounded to ``[0, 1]`` (the seed's future work names out-of-range coefficients
  as the source of its artefacts) and lightly ridge-regularised (``ridge`` times each column's
  squared norm, with a floor) so that a training example that does not move a region gets weight 0
  there instead of an arbitrary one.
- ``J_i`` of eq. 3.21 is the gradient from the target's rest mesh to its rough blendshape,
  the same construction as ``s_m`` in eq. 3.5, so a training expression given as input is
  reproduced exactly (its weights are one-hot and ``f_m s_m = t_m``).
"""
from __future__ import annotations

import itertools

import numpy as np
import scipy.sparse as sp
from scipy.optimize import lsq_linear

from kagura.runner.errors import InputError

from .blending import (blend_linear, blend_polar_soa, det3, from_soa, gram3, inv3, inv_sym3, mul3, polar_parts,
                       sym_full, to_soa)
from .gradient import triangle_frames_soa
from .segmentation import region_vertices
from .solver import GradientSolver, for_each_shape, shape_threads, thin_blas

#: region weights below this are zero: they would change a mapping by less than 0.1% of its
#: rotation and stretch, and skipping them skips the blending of those triangles
_WEIGHT_EPS = 1e-3

#: defaults of the local linear individuality map (see the module docstring)
LOCAL_RIDGE = 0.03

__all__ = [
    "local_mappings",
    "likeness",
    "apply_local",
    "individuality_mappings",
    "region_weights",
    "blend_mappings",
    "blended_mappings",
    "solve_blended",
    "character_transfer",
    "training_indices",
    "vertex_maps",
    "pool_smooth",
]


def training_indices(names, training_names, *, where="rig"):
    """Positions of `training_names` in `names`; :class:`InputError` names the missing ones."""
    names = list(names)
    missing = [n for n in training_names if n not in names]
    if missing:
        raise InputError(f"{where}: training example(s) {missing} are not blendshapes of the source "
                         f"rig (it has {len(names)}: {', '.join(names[:8])}{' ...' if len(names) > 8 else ''})")
    if len(set(training_names)) != len(training_names):
        raise InputError(f"{where}: training example names repeat: {list(training_names)}")
    return [names.index(n) for n in training_names]


def local_mappings(rest, triangles, rough_examples, artist_offsets, labels=None, *, ridge=LOCAL_RIDGE,
                   rest_inverse=None, guard=False, gradients=None, displacements=None):
    """Per-triangle linear individuality map learnt from every example (beyond the seed).

    Per triangle ``i``, ridge regression toward the identity,

        A_i = argmin sum_m k_mi ||A D_mi - E_mi||^2 + lam ||A - I||^2
            = I + (sum_m k_mi (E_mi - D_mi) D_mi^T)(sum_m k_mi D_mi D_mi^T + lam I)^-1

    with ``D_mi = s_mi - I`` the rough displacement gradient (eq. 3.5), ``E_mi = t_mi - I`` the
    artist's and ``lam = ridge * c``, ``c`` the mean over triangles of ``sum_m |D_mi|^2``. The
    weights ``k_mi`` are 1 here (the map of the examples themselves); :func:`apply_local` sets
    them per input (the guard). Then, per region, the map is trusted as far as it predicts an
    example it was not learnt from: ``A_i <- I + alpha_r (A_i - I)``, with ``alpha_r`` in [0, 1]
    the least-squares scale of the leave-one-out change over DT,
    ``alpha_r = -sum_m <s_m - t_m, (A^(-m) - I) D_m> / sum_m |(A^(-m) - I) D_m|^2`` over the
    region's triangles. A region that only one example moves cannot be checked that way; it
    keeps ``alpha = 1`` (its one example is all the artist said there).

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    rough_examples, artist_offsets : np.ndarray [shape=(M, V, 3)], offsets from `rest`
    labels : np.ndarray [shape=(F,), int] or None
        Regions of the leave-one-out trust; None: trust everywhere.
    ridge : float
    guard : bool
        Fit the map again for every input (:func:`likeness`); False: one map for all inputs.
    gradients : (np.ndarray [shape=(M, 3, 3, F)], np.ndarray [shape=(M, 3, 3, F)]) or None
        The rough and artist examples' gradients as SoA (:func:`_example_gradients`) when the
        caller has them.
    displacements : the :func:`_displacements` of `gradients` when the caller has them

    Returns
    -------
    local : dict
        What :func:`apply_local` needs: ``G`` and ``C`` [shape=(M, F, 3, 3)] (``D D^T`` and
        ``(E - D) D^T`` per example), ``norms`` [shape=(M, F)] (``|D_mi|``), ``motion``
        [shape=(M, F, 3)] (the rough example's mean offset over the triangle's corners),
        ``trust`` [shape=(F,)] (``alpha`` of the triangle's region), ``lam`` (float), ``triangles``,
        ``guard`` (bool), ``change`` [shape=(F, 3, 3)] (the unguarded ``alpha (A - I)``).
    alpha : np.ndarray [shape=(R,)], the trust of every region (empty without `labels`)
    """
    rest = np.asarray(rest, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    F = len(tri)
    rough_examples = np.asarray(rough_examples, dtype=np.float64)
    # SoA throughout (blending's module notes): D, E [shape=(M, 3, 3, F)]
    if displacements is None:
        if gradients is None:
            gradients = _example_gradients(rest, tri, _rest_inverse_soa(rest, tri, rest_inverse), rough_examples,
                                           artist_offsets)
        displacements = _displacements(gradients)
    D, E, DD, RD = displacements
    G, C = DD.sum(axis=0), RD.sum(axis=0)
    c = float((G[0] + G[1] + G[2]).mean())
    local = {"norms": np.sqrt((D ** 2).sum(axis=(1, 2))), "trust": np.zeros(F), "lam": 0.0,
             "triangles": tri, "guard": bool(guard), "change": np.zeros((F, 3, 3))}
    if guard:                                             # the per-example statistics the guard refits from
        local.update(G=from_soa(sym_full(DD.transpose(1, 0, 2).reshape(6, -1))).reshape(len(D), F, 3, 3),
                     C=np.moveaxis(RD, -1, 1).copy(), motion=rough_examples[:, tri].mean(axis=2))
    if not c > 0:
        return local, np.zeros(0)
    lam = ridge * c
    local["lam"] = lam
    local["trust"][:] = 1.0

    def change(g, cc):                                    # A - I = C (G + lam)^-1, G symmetric
        g = g.copy()
        g[:3] += lam
        return mul3(cc, inv3(sym_full(g))[0])

    ch = change(G, C)
    if labels is not None and len(D) >= 2:
        labels = np.asarray(labels, dtype=np.int64)
        R = int(labels.max()) + 1
        num, den, dt_err = np.zeros(R), np.zeros(R), np.zeros(R)
        for m in range(len(D)):
            delta = mul3(change(G - DD[m], C - RD[m]), D[m])   # change over DT, A learnt without m
            resid = D[m] - E[m]                                # DT's error on example m
            num += np.bincount(labels, (resid * delta).sum(axis=(0, 1)), minlength=R)
            den += np.bincount(labels, (delta ** 2).sum(axis=(0, 1)), minlength=R)
            dt_err += np.bincount(labels, (resid ** 2).sum(axis=(0, 1)), minlength=R)
        # a region where leaving an example out changes (almost) nothing: no check, full trust
        checked = den > 1e-6 * np.maximum(dt_err, 1e-300)
        alpha = np.where(checked, np.clip(-num / np.where(checked, den, 1.0), 0.0, 1.0), 1.0)
        local["trust"] = alpha[labels]
        ch *= local["trust"]
    else:
        alpha = np.zeros(0)
    local["change"] = from_soa(ch)
    return local, alpha


def _example_gradients(rest, tri, W, rough_examples, artist_offsets):
    """The rough and the artist examples' gradients from the rest mesh (eq. 3.5), SoA
    [shape=(M, 3, 3, F)] each, `W` the rest frames' inverse [shape=(3, 3, F)]."""
    return tuple(np.stack([_gradients_soa(rest + x, tri, W) for x in np.asarray(X, dtype=np.float64)])
                 for X in (rough_examples, artist_offsets))


def _displacements(gradients):
    """What the per-triangle maps learn from, of the examples' gradients ``(s, t)``
    (:func:`_example_gradients`): the displacement gradients ``D = s - I``, ``E = t - I``
    [shape=(M, 3, 3, F)], ``D D^T``'s 6 entries [shape=(M, 6, F)] and ``(E - D) D^T``
    [shape=(M, 3, 3, F)], all SoA; shared by :func:`local_mappings` and :func:`vertex_maps`."""
    D, E = gradients[0].copy(), gradients[1].copy()
    for X in (D, E):
        X[:, [0, 1, 2], [0, 1, 2]] -= 1.0
    DD = np.stack([gram3(d.transpose(1, 0, 2)) for d in D])
    RD = np.stack([mul3(e - d, d.transpose(1, 0, 2)) for d, e in zip(D, E)])
    return D, E, DD, RD


def _rest_inverse_soa(rest, tri, rest_inverse=None):
    """``inv(triangle_frames(rest))`` as SoA [shape=(3, 3, F)], from `rest_inverse` [shape=(F, 3, 3)] if given."""
    if rest_inverse is not None:
        return to_soa(rest_inverse)
    return inv3(triangle_frames_soa(rest, tri))[0]


def _gradients_soa(deformed, tri, W):
    """Deformation gradients ``V' V^-1`` (eq. 3.2) as SoA [shape=(3, 3, F)], ``W`` the rest
    frames' inverse [shape=(3, 3, F)]."""
    return mul3(triangle_frames_soa(deformed, tri), W)


def likeness(local, gradients, offsets):
    """How much each example's local motion is like an input's, per triangle: the guard.

    ``k_mi = |cos(x_i, d_mi)| * min(rho, 1 / rho)``, ``rho = |J_i - I| / |D_mi|``: the mean
    offsets of the triangle's corners point the same way (or the opposite way: a linear map
    treats both alike), and the displacement gradients are of the same size. A map learnt from
    a 3 cm jaw opening says little about a 2 mm frown of the same lips (a lip that responds
    nonlinearly to the size of its motion) or about a sideways motion no example shows, so
    there the fit weighs that example less and shrinks toward the identity (plain DT).

    Parameters
    ----------
    local : dict from :func:`local_mappings`
    gradients : np.ndarray [shape=(F, 3, 3)], the input's rough gradients ``J``
    offsets : np.ndarray [shape=(V, 3)], the input's rough offsets

    Returns
    -------
    k : np.ndarray [shape=(M, F)] in [0, 1]
    """
    n = np.sqrt(((gradients - np.eye(3)) ** 2).sum(axis=(1, 2)))
    x = np.asarray(offsets, dtype=np.float64)[local["triangles"]].mean(axis=1)
    d = local["motion"]
    cos = np.abs((d * x).sum(axis=-1)) / np.maximum(np.linalg.norm(d, axis=-1) * np.linalg.norm(x, axis=-1),
                                                    1e-300)
    big = np.maximum(n, local["norms"])
    return np.minimum(cos, 1.0) * np.divide(np.minimum(n, local["norms"]), big, out=np.zeros_like(big),
                                             where=big > 0)


def apply_local(local, gradients, offsets=None):
    """``I + A (J - I)`` per triangle [shape=(F, 3, 3)]; `local` None leaves `gradients` as they are.

    Parameters
    ----------
    local : dict from :func:`local_mappings`, or None
    gradients : np.ndarray [shape=(F, 3, 3)]
    offsets : np.ndarray [shape=(V, 3)] or None
        The input's offsets: with ``local["guard"]`` the map is fitted for this input
        (:func:`likeness`); None or no guard: the map of the examples themselves (every weight 1).
    """
    if local is None:
        return gradients
    X = gradients - np.eye(3)
    if offsets is None or not local.get("guard"):
        return gradients + local["change"] @ X
    k = likeness(local, gradients, offsets)
    G, C = np.einsum("mf,mfij->fij", k, local["G"]), np.einsum("mf,mfij->fij", k, local["C"])
    Y = np.linalg.solve(G + local["lam"] * np.eye(3), X)
    return gradients + local["trust"][:, None, None] * (C @ Y)


def _apply_local_soa(local, change, J, offsets):
    """:func:`apply_local` on SoA gradients [shape=(3, 3, F)]; `change` is ``local["change"]``
    as SoA (converted once per call, not per shape)."""
    if local is None:
        return J
    if local.get("guard") and offsets is not None:
        return to_soa(apply_local(local, from_soa(J), offsets))
    X = J.copy()
    X[[0, 1, 2], [0, 1, 2]] -= 1.0
    return J + mul3(change, X)


def individuality_mappings(rest, triangles, rough, artist, *, rest_inverse=None, local=None):
    """Individuality mapping of every training example and triangle (eq. 3.5-3.10).

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
        Target rest (neutral) mesh T0.
    triangles : np.ndarray [shape=(F, 3), int]
    rough : np.ndarray [shape=(M, V, 3)]
        Deformation Transfer of the training expressions (positions, not offsets).
    artist : np.ndarray [shape=(M, V, 3)]
        The artist's sculpts of the same expressions (positions).

    Returns
    -------
    f : np.ndarray [shape=(M, F, 3, 3)], ``t_m (s_m)^-1``
    s : np.ndarray [shape=(M, F, 3, 3)], gradients T0 -> rough (eq. 3.5), through `local`
    local : np.ndarray [shape=(F, 3, 3)] or None
        The local individuality map (:func:`local_mappings`) the rough gradients go through first.
    """
    tri = np.asarray(triangles, dtype=np.int64)
    rest = np.asarray(rest, dtype=np.float64)
    f, s = _mappings_soa(*_example_gradients(rest, tri, _rest_inverse_soa(rest, tri, rest_inverse),
                                             np.asarray(rough) - rest, np.asarray(artist) - rest), local)
    return np.moveaxis(f, -1, 1).copy(), np.moveaxis(s, -1, 1).copy()


def _mappings_soa(rough_gradients, artist_gradients, local):
    """:func:`individuality_mappings` on SoA gradients [shape=(M, 3, 3, F)]: ``f``, ``s`` [shape=(M, 3, 3, F)]."""
    change = None if local is None else to_soa(local["change"])
    s = np.stack([_apply_local_soa(local, change, J, None) for J in rough_gradients])
    return np.stack([mul3(tm, inv3(sm)[0]) for tm, sm in zip(artist_gradients, s)]), s


def region_weights(input_offsets, example_offsets, members, *, ridge=1e-4, bounds=(0.0, 1.0),
                   confidence="explained"):
    """Blending weights of every region by bounded least squares (eq. 3.16-3.17).

    Parameters
    ----------
    input_offsets : np.ndarray [shape=(V, 3)] or [shape=(K, V, 3)]
        The rough input expression(s) as displacements from the rest mesh (``v_r``).
    example_offsets : np.ndarray [shape=(M, V, 3)]
        The rough training expressions as displacements (``B_r``'s columns).
    members : list of np.ndarray
        Vertices of every region (:func:`~kagura.nodes.mesh.segmentation.region_vertices`).
    ridge : float
        Ridge weight of each column relative to its own squared norm (floored at 1e-3 of
        the mean, so that a column that does not move the region gets weight 0).
    bounds : (float, float)
    confidence : {"explained", "none"}
        ``"explained"`` scales a region's weights by the share of the input's motion there
        that the fit explains, ``1 - |v_r - B_r w_r|^2 / |v_r|^2``: where the training
        examples move a region differently from the input, their individuality is not
        the input's and the mapping falls back towards the identity (plain DT). ``"none"``
        is the seed's bounded least squares alone.

    Returns
    -------
    weights : np.ndarray [shape=(R, M)] or [shape=(K, R, M)]
    """
    if confidence not in ("explained", "none"):
        raise InputError(f"confidence must be 'explained' or 'none', got {confidence!r}")
    v = np.asarray(input_offsets, dtype=np.float64)
    one = v.ndim == 2
    v = v[None] if one else v
    B = np.asarray(example_offsets, dtype=np.float64)
    K, M, R = len(v), len(B), len(members)
    out = np.zeros((K, R, M))
    if not R or not K:
        return out[0] if one else out
    # every region's B_r^T B_r, B_r^T v_r and |v_r|^2 for all K inputs at once, as sums of
    # per-vertex products over the region's vertices (one sparse product, not K R gathers of
    # a 3n x M block: a region of a 100K-vertex face has tens of thousands of rows)
    V = B.shape[1]
    P = sp.csr_matrix((np.ones(sum(len(m) for m in members)),
                       np.concatenate([np.asarray(m, dtype=np.int64) for m in members]),
                       np.r_[0, np.cumsum([len(m) for m in members])]), shape=(R, V))
    gram = (P @ np.einsum("mvc,nvc->vmn", B, B).reshape(V, M * M)).reshape(R, M, M)
    cross = np.empty((R, K, M))
    vv = np.empty((R, K))
    for k in range(K):                                    # per input: V x M, not V x K x M at once
        cross[:, k] = P @ np.einsum("mvc,vc->vm", B, v[k])
        vv[:, k] = P @ (v[k] ** 2).sum(axis=1)
    col = np.diagonal(gram, axis1=1, axis2=2)
    moving = col.sum(axis=1) > 0                          # else nothing moves here: identity mapping
    # each column's penalty scales with its own size, so a small motion (a blink) is shrunk
    # as little as a big one (the jaw); the floor pins unused columns to 0
    lam = ridge * np.maximum(col, 1e-3 * col.mean(axis=1, keepdims=True))
    normal = gram + lam[:, :, None] * np.eye(M)
    fit = vv > 0                                          # (R, K)
    fit[~moving] = False
    if np.isfinite(bounds).all() and M <= _BOX_ENUM_MAX:
        W = _box_qp(normal[moving], cross[moving], *bounds)
        W = np.where(fit[moving][:, :, None], W, 0.0)
        rows = np.flatnonzero(moving)
    else:
        W, rows = np.zeros((int(moving.sum()), K, M)), np.flatnonzero(moving)
        for i, r in enumerate(rows):
            # the same bounded fit on the M x M Cholesky factor of the normal matrix: M rows
            # instead of 3n
            L = np.linalg.cholesky(normal[r])
            for k in np.flatnonzero(fit[r]):
                W[i, k] = lsq_linear(L.T, np.linalg.solve(L, cross[r, k]), bounds=bounds, method="bvls").x
    W[W < _WEIGHT_EPS] = 0.0
    if confidence == "explained":
        c = cross[rows]
        Gw = np.einsum("rmn,rkn->rkm", gram[rows], W)
        share = vv[rows]
        resid = share - 2.0 * (c * W).sum(axis=-1) + (W * Gw).sum(axis=-1)
        W = W * np.maximum(0.0, 1.0 - resid / np.where(share > 0, share, 1.0))[:, :, None]
    out[:, rows] = W.transpose(1, 0, 2)
    return out[0] if one else out


#: :func:`_box_qp` enumerates 3^M active sets; beyond this many examples, scipy's BVLS per fit
_BOX_ENUM_MAX = 5


def _box_qp(G, c, lo, hi):
    """``argmin_w 0.5 w^T G w - c^T w`` subject to ``lo <= w <= hi``, for many fits at once.

    The same minimiser as bounded least squares on the Cholesky factor of ``G`` (BVLS, Stark &
    Parker 1995), found by enumeration: every one of the 3^M patterns (each weight free, at
    ``lo`` or at ``hi``) gives the stationary point of its free weights, and the optimum is the
    feasible candidate of least objective (the true active set is one of the patterns; ``G``
    positive definite makes the minimiser unique). The inverses of the free blocks are per
    region, shared by every input: 81 small products for M = 4 instead of a BVLS call per
    region and input (scipy's lsq_linear costs ~0.5 ms a call).

    Parameters
    ----------
    G : np.ndarray [shape=(R, M, M)], symmetric positive definite
    c : np.ndarray [shape=(R, K, M)]
    lo, hi : float

    Returns
    -------
    w : np.ndarray [shape=(R, K, M)]
    """
    R, K, M = c.shape
    best = np.full((R, K), np.inf)
    out = np.zeros((R, K, M))
    span = max(hi - lo, 1.0)
    # by free set (2^M of them), every lo/hi assignment of the fixed weights at once: one
    # inverse of the free block per free set, not per pattern
    for n_free in range(M, -1, -1):
        for free in itertools.combinations(range(M), n_free):
            free = list(free)
            fixed = [m for m in range(M) if m not in free]
            vals = np.array(list(itertools.product((lo, hi), repeat=len(fixed))), dtype=np.float64)
            n = len(vals)                                      # (n, |fixed|)
            w = np.empty((n, R, K, M))
            w[:, :, :, fixed] = vals[:, None, None, :]
            if free:
                rhs = c[None][:, :, :, free] - np.einsum("rij,nj->nri", G[:, free][:, :, fixed], vals)[:, :, None, :]
                w[:, :, :, free] = np.einsum("rij,nrkj->nrki", np.linalg.inv(G[:, free][:, :, free]), rhs)
                ok = ((w[..., free] >= lo - 1e-12 * span) & (w[..., free] <= hi + 1e-12 * span)).all(axis=-1)
            else:
                ok = np.ones((n, R, K), dtype=bool)
            obj = ((0.5 * np.einsum("rij,nrkj->nrki", G, w) - c[None]) * w).sum(axis=-1)
            obj = np.where(ok, obj, np.inf)
            i = np.argmin(obj, axis=0)                         # the best assignment of this free set
            o = np.take_along_axis(obj, i[None], axis=0)[0]
            take = o < best
            best[take] = o[take]
            out[take] = np.take_along_axis(w, i[None, :, :, None], axis=0)[0][take]
    return np.clip(out, lo, hi)


def blend_mappings(mappings, weights, *, blend="polar", decomposed=None):
    """Per-triangle blended mapping (eq. 3.18-3.20, or linear).

    Parameters
    ----------
    mappings : np.ndarray [shape=(M, F, 3, 3)]
    weights : np.ndarray [shape=(F, M)]
    blend : {"polar", "linear"}
    decomposed : :class:`~kagura.nodes.mesh.blending.PolarParts` of `mappings`, or None
        Computed once when the same mappings are blended for many shapes.

    Returns
    -------
    F : np.ndarray [shape=(F, 3, 3)]
    """
    if blend == "linear":
        return blend_linear(mappings, weights)
    if blend != "polar":
        raise InputError(f"blend must be 'polar' or 'linear', got {blend!r}")
    parts = decomposed if decomposed is not None else polar_parts(mappings)
    return from_soa(blend_polar_soa(parts, weights))


def _checked_examples(rest, tri, rough_examples, artist_offsets, labels):
    """The examples and region labels as float64 / int64 arrays, their shapes checked against the
    rest mesh [shape=(V, 3)] and triangles [shape=(F, 3)]: (rough [shape=(M, V, 3)], artist
    [shape=(M, V, 3)], labels [shape=(F,)])."""
    rough_ex = np.asarray(rough_examples, dtype=np.float64)
    artist_offsets = np.asarray(artist_offsets, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.int64)
    M = len(rough_ex)
    if rough_ex.shape != (M,) + rest.shape:
        raise InputError(f"expected {M} rough examples of shape {rest.shape}, got {rough_ex.shape}")
    if artist_offsets.shape != (M,) + rest.shape:
        raise InputError(f"expected {M} artist examples of shape {rest.shape}, got {artist_offsets.shape}")
    if labels.shape != (len(tri),):
        raise InputError(f"regions label {labels.shape[0] if labels.ndim else 0} triangles but the "
                         f"target has {len(tri)}")
    return rough_ex, artist_offsets, labels


def _learn(rest, triangles, rough_offsets, rough_examples, artist_offsets, labels, *, blend, ridge,
           confidence, weights, local, guard=False):
    """What every blended mapping needs: the learnt mappings (eq. 3.10) [shape=(M, 3, 3, F)], SoA,
    their polar parts and the region weights (eq. 3.16-3.17), after checking the arrays' shapes;
    last, the examples' gradients (:func:`_example_gradients`) and, with `local`, their
    :func:`_displacements`, which the vertex maps reuse."""
    rest = np.asarray(rest, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    rough_offsets = np.asarray(rough_offsets, dtype=np.float64)
    if blend not in ("polar", "linear"):
        raise InputError(f"blend must be 'polar' or 'linear', got {blend!r}")
    rough_ex, artist_offsets, labels = _checked_examples(rest, tri, rough_examples, artist_offsets, labels)
    K, M = len(rough_offsets), len(rough_ex)
    W = _rest_inverse_soa(rest, tri)
    grads = _example_gradients(rest, tri, W, rough_ex, artist_offsets)
    disp = _displacements(grads) if local else None
    A = local_mappings(rest, tri, rough_ex, artist_offsets, labels, guard=guard, displacements=disp)[0] if local else None
    f, _ = _mappings_soa(*grads, A)
    parts = _polar_parts_soa(f) if blend == "polar" else None
    members = region_vertices(labels, tri, len(rest))
    R = len(members)
    # a training expression as input: its own example, exactly (the bounded ridge fit gives
    # 1 - O(ridge)); solve_blended then puts the sculpt itself in the rig
    example_of = _example_of(rough_offsets, rough_ex)
    if weights is None:                                   # each input's fit is its own: the held-out ones only
        held = np.flatnonzero(example_of < 0)
        weights = np.zeros((K, R, M))
        with thin_blas():
            weights[held] = region_weights(rough_offsets[held], rough_ex, members, ridge=ridge,
                                           confidence=confidence)
    weights = np.array(weights, dtype=np.float64)
    for k in np.flatnonzero(example_of >= 0):
        if weights.shape[1:] == (R, M):
            weights[k] = 0.0
            weights[k, :, example_of[k]] = 1.0
    if weights.shape != (K, R, M):
        raise InputError(f"blending weights have shape {weights.shape}, expected {(K, R, M)}")
    return f, parts, weights, labels, A, example_of, W, grads, disp


def _polar_parts_soa(f):
    """:class:`PolarParts` of SoA mappings [shape=(M, 3, 3, F)]."""
    M, F = f.shape[0], f.shape[-1]
    return polar_parts(f.transpose(1, 2, 0, 3).reshape(3, 3, M * F), soa_of=M)


def _n_inverted(f):
    """Mappings with det <= 0 among SoA matrices [shape=(..., 3, 3, N)]."""
    return int((det3(np.moveaxis(f, (-3, -2), (0, 1))) <= 0).sum())


def _blend_one(f, parts, triangle_weights, blend):
    """Blended mapping of the triangles whose region takes something from the examples.

    Triangles whose region has all weights (near) zero keep the identity mapping, i.e. plain
    DT; only the others are blended (for a local expression, most keep the identity).

    Parameters
    ----------
    f : np.ndarray [shape=(M, 3, 3, F)], the learnt mappings (SoA)
    parts : PolarParts of `f`, or None (linear blending)

    Returns
    -------
    active : np.ndarray [shape=(n,), int64], the blended triangles
    F : np.ndarray [shape=(3, 3, n)], their mappings (SoA)
    """
    on = (triangle_weights > _WEIGHT_EPS).any(axis=1)
    if on.all():
        act, w = np.arange(len(on)), triangle_weights
    else:
        act = np.flatnonzero(on)
        if not len(act):
            return act, np.zeros((3, 3, 0))
        w = triangle_weights[act]
        f = np.take(f, act, axis=-1) if parts is None else None
        parts = None if parts is None else parts.take(act)
    if parts is not None:
        return act, blend_polar_soa(parts, w)
    out = np.zeros(f.shape[1:])                           # linear: I + sum_m w_m (f_m - I)
    for m in range(len(f)):
        out += w[:, m] * f[m]
    out[[0, 1, 2], [0, 1, 2]] += 1.0 - w.sum(axis=1)
    return act, out


def blended_mappings(rest, triangles, rough_offsets, rough_examples, artist_offsets, labels, *,
                     blend="polar", ridge=1e-4, confidence="explained", weights=None, local=True,
                     guard=False, on_progress=None):
    """The individuality of the artist examples, blended per region for every rough blendshape.

    Learns ``f_m = t_m s_m^-1`` per example and triangle (eq. 3.10), fits region weights
    ``v_r ~= B_r w_r`` (eq. 3.16-3.17) and blends per triangle, polar (eq. 3.18-3.20:
    ``Rot = prod_m slerp(I, q(R_m), w_m)``, ``Sym = expm(sum_m w_m logm(S_m))``,
    ``F = Rot Sym``) or linear (``I + sum_m w_m (f_m - I)``, the fig. 3.5 baseline).

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
        Target rest mesh T0.
    triangles : np.ndarray [shape=(F, 3), int]
    rough_offsets : np.ndarray [shape=(K, V, 3)]
        Every rough blendshape (Deformation Transfer) as offsets from `rest`.
    rough_examples : np.ndarray [shape=(M, V, 3)]
        The rough versions of the M training expressions, as offsets.
    artist_offsets : np.ndarray [shape=(M, V, 3)]
        The artist's training examples as offsets.
    labels : np.ndarray [shape=(F,), int]
        Region of every target triangle.
    blend : {"polar", "linear"}
    ridge, confidence :
        See :func:`region_weights`.
    weights : np.ndarray [shape=(K, R, M)] or None
        Blending weights given by hand; None estimates them.
    local : bool
        Learn the local individuality map first (:func:`local_mappings`); False is the seed's
        method alone.
    guard : bool
        Fit the local map for every input by how much the examples' motion is like it
        (:func:`likeness`).
    on_progress : callable or None

    Returns
    -------
    active : np.ndarray [shape=(N,), int64]
        Triangle of every stored mapping; blendshape k's are rows ``starts[k]:starts[k+1]``
        (a triangle not listed keeps the identity).
    mappings : np.ndarray [shape=(N, 3, 3)]
    starts : np.ndarray [shape=(K + 1,), int64]
    info : dict
        ``weights`` [shape=(K, R, M)], ``inverted_mappings`` [shape=(K,)] (blended mappings
        with det <= 0 per blendshape), ``inverted_examples`` (learnt mappings with det <= 0),
        ``local`` [shape=(F, 3, 3)] or None (the local map, which :func:`solve_blended` needs),
        ``example_of`` [shape=(K,)] (the training example each blendshape is, or -1).
    """
    f, parts, weights, labels, A, example_of, _, _, _ = _learn(
        rest, triangles, rough_offsets, rough_examples, artist_offsets, labels, blend=blend, ridge=ridge,
        confidence=confidence, weights=weights, local=local, guard=guard)
    K = len(weights)
    acts, maps = [], []
    inverted = np.zeros(K, dtype=np.int64)
    for k in range(K):
        act, Fa = _blend_one(f, parts, weights[k][labels], blend)
        inverted[k] = _n_inverted(Fa)
        acts.append(act)
        maps.append(from_soa(Fa))
        if on_progress is not None:
            on_progress(k + 1)
    starts = np.zeros(K + 1, dtype=np.int64)
    starts[1:] = np.cumsum([len(a) for a in acts])
    active = np.concatenate(acts).astype(np.int64) if K else np.zeros(0, np.int64)
    mappings = np.concatenate(maps) if K else np.zeros((0, 3, 3))
    return active, mappings, starts, {"weights": weights, "inverted_mappings": inverted,
                                      "inverted_examples": _n_inverted(f), "local": A,
                                      "example_of": example_of}


def solve_blended(solver, rough_offsets, blended, *, local=None, examples=None, example_of=None,
                  on_progress=None, rest_inverse=None):
    """The final solve (eq. 3.21-3.23): ``min ||A X - [F_i J_i]||`` per blendshape.

    Parameters
    ----------
    solver : GradientSolver
        Factorised on the target's rest mesh (the one Deformation Transfer used).
    rough_offsets : np.ndarray [shape=(K, V, 3)]
        Every rough blendshape as offsets; ``J_i`` is the gradient rest -> rough.
    blended : iterable of K ``(active [shape=(n_k,)], F [shape=(n_k, 3, 3)])``
        Blended mappings of the triangles that take individuality (the others keep ``J_i``).
    local : np.ndarray [shape=(F, 3, 3)] or None
        The local individuality map: ``J_i`` becomes ``I + A_i (J_i - I)`` first.
    examples : np.ndarray [shape=(M, V, 3)] or None, example_of : np.ndarray [shape=(K,)] or None
        The artist's examples and the one each blendshape is (-1: none): those blendshapes are
        the sculpts, exactly (the solve gives them back but for the pinned vertices, held at rest).
    on_progress : callable or None
    rest_inverse : np.ndarray [shape=(F, 3, 3)] or None
        ``inv(triangle_frames(rest))`` when the caller has it.

    Returns
    -------
    offsets : np.ndarray [shape=(K, V, 3)], refined blendshapes as offsets from the rest mesh
    """
    blended = ((act, to_soa(Fa)) for act, Fa in blended)
    return _solve_all(solver, rough_offsets, blended, local=local, examples=examples, example_of=example_of,
                      on_progress=on_progress,
                      W=None if rest_inverse is None else to_soa(rest_inverse))


def _solve_all(solver, rough_offsets, blended, *, local, examples, example_of, on_progress, W=None):
    """:func:`solve_blended` of SoA mappings ``(active, F [shape=(3, 3, n_k)])``, `W` the rest
    frames' inverse as SoA or None."""
    if not isinstance(solver, GradientSolver):
        raise TypeError("solver must be a GradientSolver factorised on the target")
    rest, tri = solver.rest, solver.triangles
    rough_offsets = np.asarray(rough_offsets, dtype=np.float64)
    if W is None:
        W = _rest_inverse_soa(rest, tri)
    change = None if local is None else to_soa(local["change"])
    out = np.empty_like(rough_offsets)
    n = 0
    for k, (act, Fa) in enumerate(blended):
        n = k + 1
        if k >= len(rough_offsets):
            raise InputError(f"more sets of blended mappings than the {len(rough_offsets)} rough blendshapes")
        J = _apply_local_soa(local, change, _gradients_soa(rest + rough_offsets[k], tri, W), rough_offsets[k])
        if len(act) == len(tri):
            J = mul3(Fa, J)
        elif len(act):
            J[:, :, act] = mul3(Fa, J[:, :, act])
        # one solve per shape: SuperLU's solve with 3K right-hand sides is no faster than K
        # solves with 3 (measured), and K right-hand sides of a 100K-vertex face are 125 MB
        out[k] = solver.solve_soa(J) - rest
        if example_of is not None and example_of[k] >= 0:
            out[k] = examples[example_of[k]]
        if on_progress is not None:
            on_progress(k + 1)
    if n != len(rough_offsets):
        raise InputError(f"{n} sets of blended mappings for {len(rough_offsets)} rough blendshapes")
    return out


def character_transfer(solver, rough_offsets, rough_examples, artist_offsets, labels, *,
                       blend="polar", ridge=1e-4, confidence="explained", weights=None, local=True,
                       guard=False, vertex="agree", on_progress=None, threads=None):
    """Refine rough blendshapes with the individuality of a few artist examples.

    :func:`blended_mappings` then :func:`solve_blended`, one blendshape at a time (the mappings
    of a 100K-vertex face's 52 shapes would take 750 MB at once), on `threads` at once.

    Parameters
    ----------
    solver : GradientSolver
        Factorised on the target's rest mesh (the one Deformation Transfer used).
    rough_offsets, rough_examples, artist_offsets, labels, blend, ridge, confidence, weights, local :
        As in :func:`blended_mappings`, shapes (K, V, 3), (M, V, 3), (M, V, 3), (F,) and
        (K, R, M) or None; the rest mesh and triangles are the solver's.
    vertex : {"none", "only", "mean", "agree"}
        The per-vertex maps of :func:`vertex_maps` applied to the rough offsets (beyond the
        seed): ``"only"`` instead of the blending and the solve (`blend`, `ridge`, `confidence`,
        `weights`, `local` and `guard` are then unused), ``"mean"`` the mean of that and the
        gradient-domain result (two estimates whose errors differ: the gradient domain misses
        the gain's spatial variation, the vertex map carries DT's low-frequency drift),
        ``"agree"`` (default) that mean with its change over DT scaled by how far the two agree
        (:func:`_agreed`; the best on the real face, docs/character_transfer.md), ``"none"`` the
        gradient domain alone (what the split stages blend_map / solve_transfer compute).
    on_progress : callable or None
        Called with the number of shapes done, in order.
    threads : int or None
        Shapes computed at once (:func:`kagura.nodes.mesh.solver.shape_threads`; None: by the
        mesh's size), the same numbers to the bit.

    Returns
    -------
    offsets : np.ndarray [shape=(K, V, 3)]
        Refined blendshapes as offsets from the rest mesh.
    info : dict
        ``weights`` [shape=(K, R, M)], ``inverted_mappings`` [shape=(K,)] (blended mappings
        with det <= 0 per blendshape), ``inverted_examples`` (training mappings with det <= 0);
        with `vertex`, ``vertex_maps`` (the info of :func:`vertex_maps`; with ``"only"`` alone).
    """
    if not isinstance(solver, GradientSolver):
        raise TypeError("solver must be a GradientSolver factorised on the target")
    if vertex not in ("none", "only", "mean", "agree"):
        raise InputError(f"vertex must be 'none', 'only', 'mean' or 'agree', got {vertex!r}")
    if vertex == "only":
        return _vertex_transfer(solver, rough_offsets, rough_examples, artist_offsets, labels, on_progress)
    f, parts, weights, labels, A, example_of, W, grads, disp = _learn(
        solver.rest, solver.triangles, rough_offsets, rough_examples, artist_offsets, labels, blend=blend,
        ridge=ridge, confidence=confidence, weights=weights, local=local, guard=guard)
    rough_offsets = np.asarray(rough_offsets, dtype=np.float64)
    artist_offsets = np.asarray(artist_offsets, dtype=np.float64)
    change = None
    if A is not None:
        C = to_soa(A["change"])
        IC = C.copy()
        IC[[0, 1, 2], [0, 1, 2]] += 1.0
        change = (IC, C)
    maps = pool = None
    info = {"weights": weights, "inverted_examples": _n_inverted(f)}
    if vertex in ("mean", "agree"):                       # learnt before the shapes, combined shape by shape
        maps, vinfo = vertex_maps(solver.rest, solver.triangles, np.asarray(rough_examples, dtype=np.float64),
                                  artist_offsets, labels, gradients=grads, displacements=disp)
        info["vertex_maps"] = vinfo
        if vertex == "agree" and vinfo["radius"] > 0:
            pool = pool_operator(solver.rest, vinfo["radius"])
    inverted = np.zeros(len(weights), dtype=np.int64)
    out = np.empty_like(rough_offsets)

    def shape(k):                                         # writes out[k] and inverted[k] only
        if example_of[k] >= 0:
            # the sculpt itself, in every mode; polar blending inverts nothing, so only a linear
            # blend's mapping (the example's own) is still counted
            out[k] = artist_offsets[example_of[k]]
            if parts is None:
                inverted[k] = _shape_gradients(solver.rest, solver.triangles, W, A, change, f, parts,
                                               weights[k][labels], rough_offsets[k], blend)[1]
            return
        G, inverted[k] = _shape_gradients(solver.rest, solver.triangles, W, A, change, f, parts,
                                          weights[k][labels], rough_offsets[k], blend)
        # one solve per shape: SuperLU's solve with 3K right-hand sides is no faster than K
        # solves with 3 (measured), and K right-hand sides of a 100K-vertex face are 125 MB
        out[k] = solver.solve_soa(G) - solver.rest
        if maps is not None:
            by_vertex = _apply_vertex_maps(maps, rough_offsets[k][None])[0]
            if vertex == "agree":
                out[k] = _agreed(rough_offsets[k], out[k], by_vertex, pool)
            else:
                out[k] = 0.5 * (out[k] + by_vertex)

    for_each_shape(len(weights), shape, threads=shape_threads(solver, threads), on_progress=on_progress)
    info["inverted_mappings"] = inverted
    return out, info


def _agreed(rough, a, b, pool=None):
    """The mean of two refinements `a`, `b` [shape=(V, 3)] of one rough shape `rough`, its
    change over DT scaled per vertex by how far the two changes agree, ``(1 + cos) / 2`` with
    the cosine of the changes over a neighbourhood (`pool`, a :func:`pool_operator` of the
    vertex map's radius; None: per vertex): where the gradient domain and the vertex maps move
    a part of the face different ways, neither is evidence enough and the result stays nearer DT."""
    da, db = a - rough, b - rough
    stats = np.empty((len(rough), 3))                     # as columns: what the pooling reads without a copy
    for j, (x, y) in enumerate(((da, db), (da, da), (db, db))):
        np.einsum("vi,vi->v", x, y, out=stats[:, j])
    if pool is not None:
        stats = pool.columns(stats)
    cos = np.clip(stats[:, 0] / np.sqrt(np.maximum(stats[:, 1] * stats[:, 2], 1e-300)), -1.0, 1.0)
    da += db
    da *= (0.25 * (1.0 + cos))[:, None]
    da += rough
    return da


#: triangles per block of :func:`_shape_gradients`: its ~20 SoA rows of 8-byte numbers stay in
#: the cache (a 100K-vertex face's 190K triangles are 1.5 MB a row)
_BLOCK = 16384


def _shape_gradients(rest, tri, W, local, change, f, parts, triangle_weights, offsets, blend):
    """One shape's target gradients ``F_i (I + A_i (J_i - I))`` (eq. 3.21) [shape=(3, 3, F)], SoA,
    and how many of its blended mappings invert a triangle, computed block by block.

    Parameters
    ----------
    W : np.ndarray [shape=(3, 3, F)], the rest frames' inverse
    local, change : the local map (:func:`local_mappings`) and ``(I + C, C)`` of its ``change``
        ``C`` as SoA, or None
    f, parts : from :func:`_learn`
    triangle_weights : np.ndarray [shape=(F, M)]
    offsets : np.ndarray [shape=(V, 3)], the rough shape
    """
    F = len(tri)
    x = np.ascontiguousarray((rest + offsets).T)
    whole = None
    if local is not None and local.get("guard"):         # the per-input refit takes the whole shape
        whole = _apply_local_soa(local, change[1], _gradients_soa(rest + offsets, tri, W), offsets)
    G = np.empty((3, 3, F))
    n_inv = 0
    for lo in range(0, F, _BLOCK):
        sl = slice(lo, min(lo + _BLOCK, F))
        if whole is not None:
            J = whole[:, :, sl]
        else:
            J = mul3(triangle_frames_soa(x, tri[sl], points_soa=True), W[:, :, sl])
            if change is not None:                        # J + C (J - I) = (I + C) J - C
                J = mul3(change[0][:, :, sl], J)
                J -= change[1][:, :, sl]
        act, Fa = _blend_one(f[..., sl], None if parts is None else parts.take(sl), triangle_weights[sl], blend)
        if parts is None:                                 # polar: det(Rot Sym) = exp(tr L) > 0, never inverted
            n_inv += _n_inverted(Fa)
        if len(act) == J.shape[-1]:
            J = mul3(Fa, J)
        elif len(act):
            J[:, :, act] = mul3(Fa, np.take(J, act, axis=-1))
        G[:, :, sl] = J
    return G, n_inv


#: candidates of the vertex map's hyperparameters (several: the pair of least leave-one-out error
#: over the examples is taken): the ridge (times the examples' mean squared displacement gradient) and the radius
#: over which the isotropic gain is pooled (times the rest mesh's bounding-box diagonal; 0: none)
#: (one pair by default: with the examples one per part of the face, leave-one-out prefers the
#: smallest ridge, which does worse on the shapes held out; see docs/character_transfer.md)
VERTEX_RIDGES = (0.1,)
VERTEX_RADII = (1.0 / 32,)


def pool_smooth(points, values, radius):
    """Values averaged over a neighbourhood of about `radius`: splatted to a grid of that cell
    size with trilinear weights and gathered back the same way (a tent kernel of half-width
    about one cell), O(N) whatever the radius (:func:`pool_operator` once, applied to `values`).

    Parameters
    ----------
    points : np.ndarray [shape=(N, 3)]
    values : np.ndarray [shape=(K, N)]
    radius : float, > 0

    Returns
    -------
    np.ndarray [shape=(K, N)]
    """
    return pool_operator(points, radius)(values)


def pool_operator(points, radius):
    """:func:`pool_smooth` over fixed `points` [shape=(N, 3)], built once: the splat is a sparse
    matrix ``S`` (occupied cells x N, 8 trilinear weights a point), so pooling K rows of values
    is two sparse products, ``S^T (S v) / S^T (S 1)``, whatever K (a whole rig's per-shape
    statistics at once).

    Returns
    -------
    pool : callable, values [shape=(K, N)] -> pooled [shape=(K, N)]; ``pool.columns`` takes and
        gives them as columns [shape=(N, K)] (what the sparse products read without a copy)
    """
    points = np.asarray(points, dtype=np.float64)
    N = len(points)
    u = (points - points.min(axis=0)) / radius
    base = np.floor(u).astype(np.int64)
    frac = u - base
    dims = base.max(axis=0) + 2
    # a corner's cell is the base cell's flat index plus the corner's offset in the C-ordered grid
    first = np.ravel_multi_index(base.T, dims)
    tent = (1.0 - frac, frac)                             # each axis' weight toward its 0 / 1 side
    cells, weights = np.empty((N, 8), dtype=np.int64), np.empty((N, 8))
    for i, (a, b, c) in enumerate(itertools.product((0, 1), repeat=3)):
        np.add(first, (a * dims[1] + b) * dims[2] + c, out=cells[:, i])
        weights[:, i] = tent[a][:, 0] * tent[b][:, 1] * tent[c][:, 2]
    n = int(np.prod(dims))
    if n <= 64 * max(N, 1):                               # number the occupied cells without a sort
        used = np.zeros(n, dtype=bool)
        used[cells] = True
        index = (np.cumsum(used) - 1)[cells]
        n = int(used.sum())
    else:
        occupied, index = np.unique(cells.ravel(), return_inverse=True)
        n = len(occupied)
    splat = sp.csc_matrix((weights.ravel(), index.ravel(), np.arange(0, 8 * N + 1, 8)), shape=(n, N))
    gather = splat.T.tocsr()
    inv_norm = 1.0 / np.maximum(gather @ (splat @ np.ones(N)), 1e-300)

    def columns(v):
        out = gather @ (splat @ np.asarray(v, dtype=np.float64))
        out *= inv_norm[:, None]
        return out

    def pool(values):
        return columns(np.ascontiguousarray(np.asarray(values, dtype=np.float64).T)).T

    pool.columns = columns
    return pool


def vertex_maps(rest, triangles, rough_examples, artist_offsets, labels=None, *, ridges=VERTEX_RIDGES,
                radii=VERTEX_RADII, gradients=None, displacements=None):
    """A per-vertex 3x3 individuality map learnt in the gradient domain, to apply to offsets.

    Per triangle, ridge regression of the artist's displacement gradients on the rough ones
    (as :func:`local_mappings`), but toward an isotropic gain instead of the identity:

        A_i = argmin sum_m ||A D_mi - E_mi||^2 + lam ||A - g_i I||^2
            = (C_i + G_i + lam g_i I)(G_i + lam I)^-1,
        g_i = 1 + tr(C)_i / (tr(G)_i + lam),

    ``G = sum_m D D^T``, ``C = sum_m (E - D) D^T``, the traces pooled over a neighbourhood of
    the triangle (:func:`pool_smooth`): one example's motion says how much this part of the
    face exaggerates whatever the motion's direction, the full map only along the directions the
    examples move. The triangles' maps are averaged at the vertices and applied to the rough
    offsets, ``x_v -> A_v x_v``: a gain that varies over the face reshapes the offsets (the
    gradient of ``s(p) d(p)`` has the term ``d grad(s)``, which a map of gradients misses).
    Per region the map is trusted as far as it predicts an example left out of its fit
    (``A_v <- I + alpha_r (A_v - I)``, the least-squares scale of the leave-one-out change over
    DT in [0, 1]; a region no left-out change reaches keeps ``alpha = 1``), and the ridge and the
    pooling radius are the candidates' pair of least leave-one-out error.

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
    triangles : np.ndarray [shape=(F, 3), int]
    rough_examples, artist_offsets : np.ndarray [shape=(M, V, 3)], offsets from `rest`
    labels : np.ndarray [shape=(F,), int] or None, regions of the trust (None: one region)
    ridges, radii : sequences of float, the candidates (see :data:`VERTEX_RIDGES`, :data:`VERTEX_RADII`)
    gradients, displacements : as in :func:`local_mappings`

    Returns
    -------
    maps : np.ndarray [shape=(V, 3, 3)]
    info : dict, ``ridge``, ``radius`` (the chosen candidates, radius in mesh units), ``loo``
        [shape=(len(ridges), len(radii))] (the leave-one-out squared error of each pair, over
        DT's), ``alpha`` [shape=(R,)]
    """
    rest = np.asarray(rest, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    X = np.asarray(rough_examples, dtype=np.float64)
    T = np.asarray(artist_offsets, dtype=np.float64)
    M, V, F = len(X), len(rest), len(tri)
    if displacements is None:
        if gradients is None:
            gradients = _example_gradients(rest, tri, _rest_inverse_soa(rest, tri), X, T)
        displacements = _displacements(gradients)
    DD, RD = displacements[2:]
    trG, trC = DD[:, 0] + DD[:, 1] + DD[:, 2], np.einsum("miif->mf", RD)
    c = float(trG.sum(axis=0).mean())
    labels = np.zeros(F, dtype=np.int64) if labels is None else np.asarray(labels, dtype=np.int64)
    R = int(labels.max()) + 1
    # vertices: the mean of their triangles' maps; a vertex's region is its first triangle's
    to_vertex = sp.csr_matrix((np.ones(3 * F), (tri.ravel(), np.repeat(np.arange(F), 3))), shape=(V, F))
    to_vertex = sp.diags(1.0 / np.maximum(np.asarray(to_vertex.sum(axis=1)).ravel(), 1.0)) @ to_vertex
    vlabel = np.zeros(V, dtype=np.int64)
    vlabel[tri[::-1].ravel()] = np.repeat(labels[::-1], 3)
    centroids = (rest[tri[:, 0]] + rest[tri[:, 1]] + rest[tri[:, 2]]) / 3.0
    diag = float(np.linalg.norm(np.ptp(rest, axis=0))) if V else 0.0
    identity = {"ridge": 0.0, "radius": 0.0, "loo": np.zeros((len(ridges), len(radii))), "alpha": np.zeros(R)}
    if not c > 0 or M == 0:
        return np.broadcast_to(np.eye(3), (V, 3, 3)).copy(), identity

    # the examples each fit uses: every leave-one-out set, then all of them
    keeps = [[j for j in range(M) if j != m] for m in range(M)] + [list(range(M))]
    pooled, fitted = {}, {}

    n = len(keeps)

    def summed(X):                                        # every fit's X[keep].sum(axis=0), side by side
        out = np.zeros(X.shape[1:-1] + (n, F))
        for i, keep in enumerate(keeps):
            if keep:
                o = out[..., i, :]
                o[...] = X[keep[0]]
                for j in keep[1:]:
                    o += X[j]
        return out

    def changes(lam, radius):                             # A_v - I at the vertices of every fit [shape=(n, V, 3, 3)]
        if (lam, radius) in fitted:
            return fitted[lam, radius]
        if radius not in pooled:                          # every fit's traces in one pooling
            gh = np.stack([summed(trG[:, None])[0], summed(trC[:, None])[0]], axis=1)   # (n, 2, F)
            if radius > 0:
                gh = pool_operator(centroids, radius)(gh.reshape(-1, F)).reshape(n, 2, F)
            pooled[radius] = gh
        g, h = pooled[radius][:, 0], pooled[radius][:, 1]
        gain = (h / (g + lam)).reshape(-1)
        Gl, Cl = summed(DD).reshape(6, -1), summed(RD).reshape(3, 3, -1)
        Gl[:3] += lam
        for j in range(3):
            Cl[j, j] += lam * gain
        ch = mul3(Cl, inv_sym3(Gl))                       # (3, 3, n F), one product for every fit
        out = to_vertex @ ch.reshape(9 * n, F).T          # (V, 9 n)
        fitted[lam, radius] = np.moveaxis(out.reshape(V, 3, 3, n), -1, 0)
        return fitted[lam, radius]

    def trust(lam, radius):                               # alpha per region, LOO error over DT's
        num, den, err0 = np.zeros(R), np.zeros(R), np.zeros(R)
        if M < 2:
            return np.ones(R), 1.0
        deltas = []
        loo = changes(lam, radius)
        for m in range(M):
            delta = np.einsum("vij,vj->vi", loo[m], X[m])
            resid = X[m] - T[m]
            num += np.bincount(vlabel, np.einsum("vi,vi->v", resid, delta), minlength=R)
            den += np.bincount(vlabel, np.einsum("vi,vi->v", delta, delta), minlength=R)
            err0 += np.bincount(vlabel, np.einsum("vi,vi->v", resid, resid), minlength=R)
            deltas.append(delta)
        checked = den > 1e-6 * np.maximum(err0, 1e-300)
        alpha = np.where(checked, np.clip(-num / np.where(checked, den, 1.0), 0.0, 1.0), 1.0)
        loo = sum((((X[m] - T[m]) + alpha[vlabel][:, None] * deltas[m]) ** 2).sum() for m in range(M))
        return alpha, loo / max(err0.sum(), 1e-300)

    loo = np.full((len(ridges), len(radii)), np.inf)
    alphas = {}
    for a, r in itertools.product(range(len(ridges)), range(len(radii))):
        alphas[a, r], loo[a, r] = trust(ridges[a] * c, radii[r] * diag)
    a, r = np.unravel_index(np.argmin(loo), loo.shape)
    lam, radius = ridges[a] * c, radii[r] * diag
    alpha = alphas[a, r]
    maps = np.eye(3) + alpha[vlabel][:, None, None] * changes(lam, radius)[M]
    return maps, {"ridge": float(ridges[a]), "radius": float(radius), "loo": loo, "alpha": alpha}


def _vertex_transfer(solver, rough_offsets, rough_examples, artist_offsets, labels, on_progress=None, *,
                     gradients=None, example_of=None):
    """:func:`character_transfer` with ``vertex="only"``: ``A_v x_v`` for every rough shape, the
    artist's sculpt for a shape that is a training example (`example_of`, :func:`_example_of`,
    and the examples' `gradients` when the caller has them)."""
    rough_offsets = np.asarray(rough_offsets, dtype=np.float64)
    rest, tri = solver.rest, solver.triangles
    rough_ex, artist, labels = _checked_examples(rest, tri, rough_examples, artist_offsets, labels)
    maps, info = vertex_maps(rest, tri, rough_ex, artist, labels, gradients=gradients)
    out = _apply_vertex_maps(maps, rough_offsets)
    if example_of is None:
        example_of = _example_of(rough_offsets, rough_ex)
    for k, m in enumerate(example_of):
        if m >= 0:
            out[k] = artist[m]
        if on_progress is not None:
            on_progress(k + 1)
    return out, {"vertex_maps": info}


def _apply_vertex_maps(maps, offsets):
    """``A_v x_kv`` [shape=(K, V, 3)] of maps [shape=(V, 3, 3)] and offsets [shape=(K, V, 3)], as
    rows (an einsum over K V 3 3 terms runs its loops in Python-visible order, ~5x slower)."""
    out = np.empty_like(offsets)
    for i in range(3):
        o = out[:, :, i]
        np.multiply(maps[:, i, 0], offsets[:, :, 0], out=o)
        o += maps[:, i, 1] * offsets[:, :, 1]
        o += maps[:, i, 2] * offsets[:, :, 2]
    return out


def _example_of(rough_offsets, rough_examples):
    """The training example each rough shape is (its offsets equal the example's), or -1 [shape=(K,)]."""
    example_of = np.full(len(rough_offsets), -1, dtype=np.int64)
    for k in range(len(rough_offsets)):
        for m in range(len(rough_examples)):
            if np.array_equal(rough_offsets[k], rough_examples[m]):
                example_of[k] = m
                break
    return example_of
