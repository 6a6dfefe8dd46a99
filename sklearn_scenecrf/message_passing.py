"""Upper bounds on the single-label MAP score by MPLP message passing, and label pruning.

The exact MIP spends most of its time on the root LP relaxation (tens of
thousands of variables on a home scene).  The dual of that LP can instead be
approached by max-product LP message passing (MPLP, Globerson & Jaakkola
2007): block-coordinate ascent on the dual of the local polytope, one edge
at a time, with every message a closed form.  Any set of messages gives a
valid upper bound, and the reparametrised scores bound every labelling that
uses a given class at a node (or a given class pair on an edge).  Classes
whose bound is below the score of a known labelling cannot be part of a
better one, so the MIP only has to search what survives: on the Cornell
home scenes that is often a few per cent of the variables.
"""

from dataclasses import dataclass

import time

import numpy as np

__all__ = ["MPLPResult", "edge_matchings", "mplp", "prune_labels"]


@dataclass
class MPLPResult:
    """Result of :func:`mplp`.

    Attributes
    ----------
    bound : float
        Upper bound on the score of every single-label labelling.
    node_beliefs : ndarray of shape (n_nodes, n_classes)
        Reparametrised node scores.
    edge_tables : ndarray of shape (n_edges, n_classes, n_classes)
        Reparametrised edge scores (canonical edges).  ``bound`` is the sum
        of the row maxima of both.
    edges : ndarray of shape (n_edges, 2)
        The canonical edges the tables belong to.
    labels : ndarray of shape (n_nodes,)
        Argmax of the node beliefs, a primal guess.
    n_iter : int
        Sweeps over all edges.
    """

    bound: float
    node_beliefs: np.ndarray
    edge_tables: np.ndarray
    edges: np.ndarray
    labels: np.ndarray
    n_iter: int


def edge_matchings(edges, n_nodes):
    """Split edges into groups that share no node (a colouring of the edges).

    Edges of one group can be updated at once exactly as if one after the
    other.  Each round takes every edge whose priority is the largest among
    the remaining edges at both of its nodes; priorities are a fixed
    bijective hash of the edge index, so the split is deterministic.

    Parameters
    ----------
    edges : ndarray of shape (n_edges, 2)
    n_nodes : int

    Returns
    -------
    list of ndarray
        Edge indices, one array per group, covering every edge once.
    """
    edges = np.asarray(edges, dtype=np.intp).reshape(-1, 2)
    # Knuth's multiplicative hash is a bijection on uint32: distinct priorities
    pri = (np.arange(len(edges), dtype=np.uint64) * np.uint64(2654435761)) % np.uint64(2**32)
    pri = pri.astype(np.int64)
    rest = np.arange(len(edges))
    groups = []
    while len(rest):
        i, j, p = edges[rest, 0], edges[rest, 1], pri[rest]
        best = np.full(n_nodes, -1, dtype=np.int64)
        np.maximum.at(best, i, p)
        np.maximum.at(best, j, p)
        sel = (best[i] == p) & (best[j] == p)
        groups.append(rest[sel])
        rest = rest[~sel]
    return groups


def mplp(energy, *, max_iter=100, tol=1e-7, target=None, check_every=5, deadline=None):
    """MPLP block-coordinate ascent on the dual of the local-polytope LP.

    Parameters
    ----------
    energy : Energy
        Single-label problem to maximise; made canonical first.
    max_iter : int, default=100
        Sweeps over all edges.
    tol : float, default=1e-7
        Stop when the bound fell by less than ``tol * max(1, |bound|)`` over
        ``check_every`` sweeps.
    target : float, optional
        Stop as soon as the bound is within ``tol * max(1, |target|)`` of
        this score (the score of a known labelling, which is then optimal).
    check_every : int, default=5
    deadline : float, optional
        A :func:`time.perf_counter` value: stop at the first check after it
        (the bound is valid whenever the sweeps stop; it is only looser).

    Returns
    -------
    MPLPResult

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.message_passing import mplp
    >>> e = Energy(np.array([[1.0, 0.0], [0.0, 0.5]]), [[0, 1]],
    ...            np.array([[[0.0, 2.0], [0.0, 0.0]]]))
    >>> round(mplp(e).bound, 6)  # labels (0, 1): 1 + 0.5 + 2
    3.5
    """
    for name, v, low in (("max_iter", max_iter, 0), ("check_every", check_every, 1)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < low:
            raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
    e = energy.canonical()
    U, P, E = e.unary, e.pairwise, e.edges
    n, K = U.shape
    belief = U.copy()
    li = np.zeros((len(E), K))  # message of edge e to its first node
    lj = np.zeros((len(E), K))
    groups = edge_matchings(E, n)

    def bound():
        tables = P - li[:, :, None] - lj[:, None, :]
        return (float(belief.max(axis=1, initial=-np.inf).sum()
                      + tables.reshape(len(E), K * K).max(axis=1, initial=-np.inf).sum())
                if K else 0.0), tables

    last, tables = bound()
    it = 0
    while it < max_iter and len(E) and K:
        it += 1
        for g in groups:
            i, j = E[g, 0], E[g, 1]
            bi = belief[i] - li[g]  # node scores without this edge's message
            bj = belief[j] - lj[g]
            th = P[g]
            ni = 0.5 * ((th + bj[:, None, :]).max(axis=2) - bi)
            nj = 0.5 * ((th + bi[:, :, None]).max(axis=1) - bj)
            belief[i] += ni - li[g]
            belief[j] += nj - lj[g]
            li[g], lj[g] = ni, nj
        if it % check_every == 0 or it == max_iter:
            b, tables = bound()
            reached = target is not None and b <= target + tol * max(1.0, abs(target))
            stalled = last - b < tol * max(1.0, abs(b))
            last = b
            late = deadline is not None and time.perf_counter() >= deadline
            if reached or stalled or late:
                break
    return MPLPResult(bound=last, node_beliefs=belief, edge_tables=tables, edges=E,
                      labels=np.argmax(belief, axis=1) if K else np.zeros(n, dtype=np.intp),
                      n_iter=it)


def prune_labels(result, value, *, atol=1e-9):
    """Classes and class pairs that may still be part of a labelling scoring above ``value``.

    With ``s_i(k) = max_l b_i(l) - b_i(k)`` (node beliefs) and
    ``s_e(l, k) = max t_e - t_e(l, k)`` (edge tables), every labelling with
    ``y_i = k`` scores at most ``bound - s_i(k)``, and every one with
    ``(y_i, y_j) = (l, k)`` at most ``bound - s_e(l, k) - s_i(l) - s_j(k)``.

    Parameters
    ----------
    result : MPLPResult
        From :func:`mplp` on the canonical energy.
    value : float
        Score of a known labelling.
    atol : float, default=1e-9
        Relative slack (times ``max(1, |value|)``) against rounding.

    Returns
    -------
    node_mask : ndarray of shape (n_nodes, n_classes), bool
    pair_mask : ndarray of shape (n_edges, n_classes, n_classes), bool
        Subsets of the node mask on both ends.
    """
    b, t, E = result.node_beliefs, result.edge_tables, result.edges
    floor = value - atol * max(1.0, abs(value))
    si = b.max(axis=1, keepdims=True) - b
    node = result.bound - si >= floor
    if len(E) == 0:
        return node, np.zeros((0,) + (b.shape[1],) * 2, dtype=bool)
    se = t.reshape(len(t), -1).max(axis=1)[:, None, None] - t
    ub = result.bound - se - si[E[:, 0]][:, :, None] - si[E[:, 1]][:, None, :]
    pair = (ub >= floor) & node[E[:, 0]][:, :, None] & node[E[:, 1]][:, None, :]
    return node, pair
