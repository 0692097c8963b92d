"""The factorised normal equations shared by Deformation Transfer and Character Transfer.

Both systems end in the same least-squares problem (seed eq. 3.22-3.23 and Sumner & Popovic
2004, eq. 5): find vertex positions ``X`` whose per-triangle gradients ``A X`` best match
given gradients ``B``. ``A`` depends only on the target's rest mesh, so ``A^T A`` is
factorised once per target (:class:`GradientSolver`) and every blendshape, every training
example and every Character Transfer output is two triangular solves
(NOTES.md section 1, step 2).
"""
from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from kagura.runner.errors import InputError

from .gradient import degenerate_triangles, gradient_operator, tangent_projectors

__all__ = ["GradientSolver", "THREADED_TRIANGLES", "connected_components", "default_pins", "factorize", "for_each_shape",
           "shape_threads", "thin_blas"]


def thin_blas():
    """Context that runs BLAS single-threaded.

    The products of the segmentation and the region fits are thin (n x 45 by 45 x 1, M x M):
    threading them gains nothing, and on a loaded 2-core machine OpenBLAS's threads thrash
    (two_means on a 100K-vertex face: 10.5 s threaded, 0.8 s single-threaded, measured).
    The controller is made once per process: making one scans the loaded libraries (~1.3 ms a
    call, measured), its ``limit`` costs ~0.03 ms.
    """
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


_CONTROLLER = None


#: shapes are solved on several threads from this many triangles on (a shape then takes 50 ms
#: or more; below, the threads' overhead eats the gain)
THREADED_TRIANGLES = 50_000


def shape_threads(solver, threads=None) -> int:
    """How many shapes to solve at once on `solver`: `threads`, or for None one thread under
    :data:`THREADED_TRIANGLES` triangles or with a CHOLMOD factor (it solves through one shared
    workspace), else up to 4 (the machine's cores).

    Shapes are independent, and SuperLU's solve and numpy's large array operations release the
    GIL: two threads take a 100K-vertex face's Character Transfer 1.31x faster on two cores,
    with the same numbers to the bit (docs/character_transfer.md)."""
    if threads is None:
        small = solver.n_triangles < THREADED_TRIANGLES or solver.backend != "splu"
        return 1 if small else min(4, os.cpu_count() or 1)
    if int(threads) < 1:
        raise InputError(f"threads must be at least 1, got {threads}")
    return int(threads)


def for_each_shape(n: int, shape, *, threads: int = 1, on_progress=None) -> None:
    """``shape(k)`` for ``k`` in ``range(n)`` on `threads` threads (each call writes its own
    shape's results), ``on_progress(k + 1)`` in order as they finish."""
    if threads == 1 or n < 2:
        for k in range(n):
            shape(k)
            if on_progress is not None:
                on_progress(k + 1)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads, thread_name_prefix="kagura-shapes") as ex:
        for k, _ in enumerate(ex.map(shape, range(n))):
            if on_progress is not None:
                on_progress(k + 1)


def connected_components(n_vertices, triangles):
    """Label every vertex with its connected component (vertices joined by a triangle edge).

    Vertices that no triangle uses get a component of their own.

    Returns
    -------
    labels : np.ndarray [shape=(V,), int]
    n_components : int
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    i = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    j = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    adj = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices))
    n, labels = csgraph.connected_components(adj, directed=False)
    return labels, int(n)


def default_pins(n_vertices, triangles, *, scores=None):
    """One pinned vertex per connected component: the one with the lowest score.

    Gradients fix a mesh up to one translation per connected component (eyes, teeth and
    the face each float freely), so every component needs one vertex held in place.

    Parameters
    ----------
    n_vertices : int
    triangles : np.ndarray [shape=(F, 3), int]
    scores : np.ndarray [shape=(V,)] or None
        Lower is a better pin (e.g. how much a vertex moves over the source expressions,
        so the pin sits where the face does not move). None: the lowest index per component.

    Returns
    -------
    pins : np.ndarray [shape=(C,), int], sorted
    """
    labels, n = connected_components(n_vertices, triangles)
    s = np.arange(n_vertices, dtype=np.float64) if scores is None else np.asarray(scores, dtype=np.float64)
    order = np.lexsort((np.arange(n_vertices), s, labels))     # by component, then score, then index
    first = np.r_[True, labels[order][1:] != labels[order][:-1]]
    return np.sort(order[first])


def factorize(matrix):
    """Factorise a sparse symmetric positive definite matrix once; return ``solve(b)``.

    Uses CHOLMOD (scikit-sparse) when it is installed, else SuperLU with a symmetric
    ordering (scipy). Both accept a right-hand side of shape (n,) or (n, k).

    Returns
    -------
    solve : callable
    backend : str, ``"cholmod"`` or ``"splu"``
    """
    m = sp.csc_matrix(matrix)
    try:                                   # optional: pip install scikit-sparse (needs libsuitesparse-dev)
        from sksparse.cholmod import cholesky
    except ImportError:
        cholesky = None
    if cholesky is not None:
        return cholesky(m), "cholmod"
    lu = spla.splu(m, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    return lu.solve, "splu"


class GradientSolver:
    """``min_X ||A X - B||`` on one rest mesh, factorised once (eq. 3.22-3.23).

    Parameters
    ----------
    rest : np.ndarray [shape=(V, 3)]
        Rest (neutral) vertex positions of the mesh being solved for.
    triangles : np.ndarray [shape=(F, 3), int]
    pins : array-like of int or None
        Vertices held at given positions. Every connected component needs one; components
        without a pin get :func:`default_pins` (using `pin_scores`).
    pin_scores : np.ndarray [shape=(V,)] or None
        See :func:`default_pins`.

    Attributes
    ----------
    pins : np.ndarray [shape=(P,), int]
    backend : str
        The factorisation used (``cholmod`` or ``splu``).
    """

    def __init__(self, rest, triangles, *, pins=None, pin_scores=None):
        self.rest = np.asarray(rest, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int64)
        V = len(self.rest)
        bad = degenerate_triangles(self.rest, self.triangles)
        if len(bad):
            raise InputError(
                f"{len(bad)} triangle(s) of the rest mesh have zero area (first: triangle "
                f"{int(bad[0])}, vertices {self.triangles[bad[0]].tolist()}); remove them or "
                "use repair='drop_degenerate' on the reader")
        labels, _ = connected_components(V, self.triangles)
        auto = default_pins(V, self.triangles, scores=pin_scores)
        if pins is None:
            chosen = auto
        else:
            chosen = np.unique(np.asarray(pins, dtype=np.int64))
            if len(chosen) and (chosen.min() < 0 or chosen.max() >= V):
                raise InputError(f"pin vertex {int(chosen[(chosen < 0) | (chosen >= V)][0])} is out of "
                                 f"range: the mesh has {V} vertices")
            missing = ~np.isin(labels[auto], labels[chosen])
            chosen = np.union1d(chosen, auto[missing])
        self.pins = chosen
        free = np.ones(V, dtype=bool)
        free[self.pins] = False
        self.free = np.flatnonzero(free)
        self.A = gradient_operator(self.rest, self.triangles)
        self._A_free = self.A[:, self.free].tocsc()
        self._A_pin = self.A[:, self.pins].tocsc()
        self._At_free = self._A_free.T.tocsr()
        self._solve, self.backend = factorize(self._At_free @ self._A_free)
        self.projectors = tangent_projectors(self.rest, self.triangles)
        # A^T with its columns in component-major order (column i F + j is A's row 3 j + i):
        # then the right-hand side of SoA gradients [shape=(3, 3, F)] is a reshape, no copy
        F = len(self.triangles)
        order = (3 * np.arange(F)[None, :] + np.arange(3)[:, None]).ravel()
        self._At_free_cm = self._At_free[:, order].tocsr()
        self._AtA_pin = (self._At_free @ self._A_pin).tocsr()
        self._pin_rhs = self._AtA_pin @ self.rest[self.pins] if len(self.pins) else None

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    def rhs(self, gradients):
        """Stack target gradients as the right-hand side ``B`` [shape=(3F, 3)].

        Parameters
        ----------
        gradients : np.ndarray [shape=(F, 3, 3)]
            Wanted deformation gradient of every triangle.
        """
        g = np.asarray(gradients, dtype=np.float64)
        if g.shape != (self.n_triangles, 3, 3):
            raise InputError(f"expected gradients of shape ({self.n_triangles}, 3, 3), got {g.shape}")
        # the block of triangle j is (G_j P_j)^T = P_j G_j^T
        return np.matmul(self.projectors, g.transpose(0, 2, 1)).reshape(-1, 3)

    def solve(self, gradients, *, pin_positions=None):
        """Vertex positions whose gradients best match `gradients`.

        Parameters
        ----------
        gradients : np.ndarray [shape=(F, 3, 3)]
            Wanted deformation gradient of every triangle.
        pin_positions : np.ndarray [shape=(P, 3)] or None
            Positions of :attr:`pins`; None keeps them at rest.

        Returns
        -------
        points : np.ndarray [shape=(V, 3)]
        """
        g = np.asarray(gradients, dtype=np.float64)
        if g.shape != (self.n_triangles, 3, 3):
            raise InputError(f"expected gradients of shape ({self.n_triangles}, 3, 3), got {g.shape}")
        return self.solve_soa(np.ascontiguousarray(g.transpose(1, 2, 0)), pin_positions=pin_positions)

    def solve_soa(self, gradients, *, pin_positions=None):
        """:meth:`solve` of gradients as SoA [shape=(3, 3, F)] (``gradients[:, :, j]`` is triangle j's).

        The normal equations' right-hand side is ``A_free^T (B - A_pin x_pin)`` with
        ``B_j = P_j G_j^T`` (:meth:`rhs`); the projector drops out of it exactly
        (``A_j^T = D_j^T pinv(E_j)`` and ``pinv(E_j) P_j = pinv(E_j)``: the rows of ``pinv(E_j)``
        lie in the triangle's plane), so ``G_j^T`` is used as it is, and the pins' term at rest
        is computed once.
        """
        g = np.asarray(gradients, dtype=np.float64)
        if g.shape != (3, 3, self.n_triangles):
            raise InputError(f"expected SoA gradients of shape (3, 3, {self.n_triangles}), got {g.shape}")
        b = self._At_free_cm @ g.reshape(3, -1).T
        if pin_positions is None:
            x_pin = self.rest[self.pins]
            if self._pin_rhs is not None:
                b -= self._pin_rhs
        else:
            x_pin = np.asarray(pin_positions, dtype=np.float64)
            if len(self.pins):
                b -= self._AtA_pin @ x_pin
        out = np.empty_like(self.rest)
        out[self.pins] = x_pin
        out[self.free] = self._solve(b)
        return out
