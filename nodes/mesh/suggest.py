"""Which expression should the artist sculpt next? (beyond the seed: its future work, sec. 3.6)

Character Transfer can only add individuality where the rough motion of an expression is
explained by the rough motion of training examples in the same region (eq. 3.16-3.17);
elsewhere it falls back to Deformation Transfer, and the individuality there is left out.
So the rough motion that the current training set does not explain is a proxy, computable
before anything is sculpted, for the individuality error that remains. A candidate's score is
how much of that unexplained motion, summed over every expression and region, becomes
explained once the candidate joins the training set (its own motion included). The ranking
is greedy: the best candidate is added, the scores recomputed, and so on.

:func:`evaluate_order` checks a ranking against artist ground truth: the error of Character
Transfer over all expressions after adding the first 1, 2, ... suggested examples, against
random orders.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from .character import character_transfer
from .evaluation import rmse

__all__ = ["unexplained_motion", "rank_next_examples", "evaluate_order"]


def _residual(B, v):
    vv = float((v ** 2).sum())
    if B.shape[1] == 0 or vv == 0:
        return vv
    # the same bounded fit on the M x M Cholesky factor of B^T B: M rows instead of 3n
    G = B.T @ B + 1e-12 * np.trace(B.T @ B) * np.eye(B.shape[1])
    L = np.linalg.cholesky(G)
    c = B.T @ v
    w = lsq_linear(L.T, np.linalg.solve(L, c), bounds=(0.0, 1.0), method="bvls").x
    return max(0.0, vv - 2 * float(c @ w) + float(w @ G @ w))


def unexplained_motion(rough_offsets, training, members):
    """Rough motion that the training examples' motion does not explain [shape=(K, R)].

    Parameters
    ----------
    rough_offsets : np.ndarray [shape=(K, V, 3)]
        Every rough (Deformation Transfer) blendshape.
    training : list of int
    members : list of np.ndarray, vertices of every region

    Returns
    -------
    residual : np.ndarray [shape=(K, R)], squared norm of ``v_r - B_r w_r`` (bounded fit)
    """
    d = np.asarray(rough_offsets, dtype=np.float64)
    out = np.zeros((len(d), len(members)))
    for r, idx in enumerate(members):
        B = d[list(training)][:, idx].reshape(len(training), -1).T
        for k in range(len(d)):
            out[k, r] = 0.0 if k in training else _residual(B, d[k, idx].reshape(-1))
    return out


def rank_next_examples(rough_offsets, training, members, *, candidates=None, n=None):
    """Greedy ranking of the expressions to sculpt next.

    Parameters
    ----------
    rough_offsets : np.ndarray [shape=(K, V, 3)]
    training : list of int, the examples already sculpted
    members : list of np.ndarray, vertices of every region
    candidates : list of int or None, default every expression not in `training`
    n : int or None, how many to rank (default all candidates)

    Returns
    -------
    order : list of int
    explained : list of float, share of the then-remaining unexplained motion each pick explains
    """
    train = list(training)
    cand = [k for k in (candidates if candidates is not None else range(len(rough_offsets))) if k not in train]
    n = len(cand) if n is None else min(n, len(cand))
    order, shares = [], []
    for _ in range(n):
        base = unexplained_motion(rough_offsets, train, members).sum()
        best, best_gain = None, -1.0
        for c in cand:
            gain = base - unexplained_motion(rough_offsets, train + [c], members).sum()
            if gain > best_gain + 1e-12:
                best, best_gain = c, gain
        order.append(best)
        shares.append(best_gain / base if base > 0 else 0.0)
        train.append(best)
        cand.remove(best)
    return order, shares


def evaluate_order(solver, rough_offsets, artist_offsets, training, order, labels, *, steps=None,
                   n_random=8, seed=0, on_progress=None):
    """Character Transfer error after adding examples in `order` vs. in random orders.

    Parameters
    ----------
    solver : GradientSolver on the target
    rough_offsets : np.ndarray [shape=(K, V, 3)]
    artist_offsets : np.ndarray [shape=(K, V, 3)], ground truth of every expression
    training : list of int, the initial training set
    order : list of int, the suggested order
    labels : np.ndarray [shape=(F,), int], regions, kept fixed so that the comparison
        isolates the choice of examples
    steps : int or None, how many additions to evaluate (default ``len(order)``)
    n_random : int, random orders to compare with
    on_progress : callable or None, called with the number of evaluations done

    Returns
    -------
    suggested : np.ndarray [shape=(steps + 1,)], mean RMSE over all expressions after j additions
    random : np.ndarray [shape=(n_random, steps + 1)]
    """
    steps = len(order) if steps is None else min(steps, len(order))
    K = len(rough_offsets)
    done = [0]

    def error(train):
        # the gradient domain alone, as the demo graph's split stages that the suggestion serves
        out, _ = character_transfer(solver, rough_offsets, rough_offsets[train], artist_offsets[train], labels,
                                    vertex="none")
        out[train] = artist_offsets[train]           # sculpted shapes are the artist's own
        done[0] += 1
        if on_progress is not None:
            on_progress(done[0])
        return float(np.mean([rmse(out[k], artist_offsets[k]) for k in range(K)]))

    base = list(training)
    first = error(base)
    suggested = [first] + [error(base + list(order[:j])) for j in range(1, steps + 1)]
    rng = np.random.default_rng(seed)
    pool = [k for k in range(K) if k not in base]
    rand = np.empty((n_random, steps + 1))
    for i in range(n_random):
        perm = list(rng.permutation(pool)[:steps])
        rand[i] = [first] + [error(base + perm[:j]) for j in range(1, steps + 1)]
    return np.asarray(suggested), rand
