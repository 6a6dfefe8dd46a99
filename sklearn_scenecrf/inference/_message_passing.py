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
home scenes that is often a few per cent of the variables.  Where cycles are
frustrated the local polytope is loose and so is the bound; :func:`mplp_triplets`
then adds triangle clusters (Sontag et al. 2008), which on the hardest home
scenes take it to the optimum or nearly.
"""

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..crf import Energy

__all__ = ["MPLPResult", "edge_matchings", "mplp", "mplp_triplets", "prune_labels"]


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
    n_triplets : int
        Triangle clusters added by :func:`mplp_triplets` (0 for :func:`mplp`).
    """

    bound: float
    node_beliefs: np.ndarray
    edge_tables: np.ndarray
    edges: np.ndarray
    labels: np.ndarray
    n_iter: int
    n_triplets: int = 0


def _first_fit(rows):
    """Colour the rows of an int array so that rows of one colour share no entry.

    Greedy first fit in row order: each row takes the lowest colour that none
    of its entries has yet (a Python int per entry serves as the set of its
    colours).  A row of width w meets at most w * (deg - 1) coloured rows, so
    at most that many colours plus one are needed; on the Cornell home graphs
    edges need the maximum degree or one or two more.

    Returns
    -------
    list of ndarray
        Row indices, one array per colour, covering every row once.
    """
    rows = np.asarray(rows, dtype=np.intp)
    if not len(rows):
        return []
    taken = {}
    colour = np.empty(len(rows), dtype=np.intp)
    for q, row in enumerate(rows.tolist()):
        used = 0
        for v in row:
            used |= taken.get(v, 0)
        c = (~used & (used + 1)).bit_length() - 1  # lowest clear bit
        for v in row:
            taken[v] = taken.get(v, 0) | (1 << c)
        colour[q] = c
    order = np.argsort(colour, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(colour[order])) + 1)


def _as_blocks(groups):
    """An order that makes every group a contiguous run, and the runs as slices of it."""
    order = np.concatenate(groups) if groups else np.zeros(0, dtype=np.intp)
    ends = np.cumsum([0] + [len(g) for g in groups])
    return order, [slice(a, b) for a, b in zip(ends[:-1], ends[1:])]


def edge_matchings(edges, n_nodes):
    """Split edges into groups that share no node (a colouring of the edges).

    Edges of one group can be updated at once exactly as if one after the
    other, so a sweep costs one vectorised update per group.  Greedy first
    fit in a fixed scrambled edge order: deterministic, and on the Cornell
    home graphs it needs the maximum degree of colours (the lower bound) or a
    few more.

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
    if len(edges) and (edges.min() < 0 or edges.max() >= n_nodes):
        raise ValueError(f"edges must index nodes 0..{n_nodes - 1}")
    # a fixed scrambled order (Knuth's multiplicative hash, a bijection on
    # uint32): MPLP converged more slowly with the groups of edge order
    pri = (np.arange(len(edges), dtype=np.uint64) * np.uint64(2654435761)) % np.uint64(2**32)
    order = np.argsort(pri, kind="stable")
    return [order[g] for g in _first_fit(edges[order])]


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
    >>> from sklearn_scenecrf.inference import mplp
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
    # edges reordered so that every matching is a contiguous block: the
    # sweeps then work on views, not on gathered copies
    groups = edge_matchings(E, n)
    order, spans = _as_blocks(groups)
    Po = P[order]
    # numpy reduces a short last axis far more slowly (per row) than a middle
    # one: the transposed copy lets both messages reduce over axis 1
    PoT = np.ascontiguousarray(Po.transpose(0, 2, 1))
    li = np.zeros((len(E), K))  # message of edge e to its first node
    lj = np.zeros((len(E), K))
    blocks = [(q, E[order[q], 0], E[order[q], 1]) for q in spans]

    def bound():
        tables = np.empty_like(P)
        tables[order] = Po - li[:, :, None] - lj[:, None, :]
        return (float(belief.max(axis=1, initial=-np.inf).sum()
                      + tables.reshape(len(E), K * K).max(axis=1, initial=-np.inf).sum())
                if K else 0.0), tables

    last, tables = bound()
    it = 0
    while it < max_iter and len(E) and K:
        it += 1
        for s, i, j in blocks:
            bi = belief[i] - li[s]  # node scores without this edge's message
            bj = belief[j] - lj[s]
            ni = 0.5 * ((PoT[s] + bj[:, :, None]).max(axis=1) - bi)
            nj = 0.5 * ((Po[s] + bi[:, :, None]).max(axis=1) - bj)
            belief[i] = bi + ni
            belief[j] = bj + nj
            li[s], lj[s] = ni, nj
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


def _triangles(edges, n_nodes):
    """Every triangle of a canonical graph as three edge indices (ab, bc, ac), a < b < c."""
    if not len(edges):
        return np.zeros((0, 3), dtype=np.intp)
    a, b = edges[:, 0], edges[:, 1]
    A = sp.csr_array((np.ones(len(edges)), (a, b)), shape=(n_nodes,) * 2)
    # c > b adjacent to both ends of edge ab
    common = A[a].multiply(A[b]).tocoo()
    ab, c = common.row.astype(np.intp), common.col.astype(np.intp)
    key = a.astype(np.int64) * n_nodes + b  # sorted: canonical edges are in (i, j) order
    bc = np.searchsorted(key, b[ab].astype(np.int64) * n_nodes + c)
    ac = np.searchsorted(key, a[ab].astype(np.int64) * n_nodes + c)
    return np.stack([ab, bc, ac], axis=1)


def _best_triangles(P, tri, candidate, n_add, min_gain=1e-12):
    """The ``n_add`` candidate triangles whose cluster guarantees the largest bound decrease.

    A triangle's guaranteed decrease is the sum of its three edge tables'
    maxima minus the maximum of their sum (a K**3 table).  The joint at one
    labelling bounds that maximum from below, so that labelling's value
    bounds the decrease from above at O(K) cost: the exact K**3 maxima are
    taken in chunks, best bound first, only until no bound left can beat the
    ``n_add``-th best decrease found.
    """
    K = P.shape[1]
    flat = P.reshape(len(P), -1)
    am = flat.argmax(axis=1)
    mx = flat[np.arange(len(P)), am]
    r, c = am // K, am % K  # each edge's best class pair
    ab, bc, ac = tri.T
    # labellings that complete each edge's best pair with the best third class
    lo = np.maximum.reduce([
        mx[ab] + (P[bc, c[ab], :] + P[ac, r[ab], :]).max(axis=1),
        mx[bc] + (P[ab, :, r[bc]] + P[ac, :, c[bc]]).max(axis=1),
        mx[ac] + (P[ab, r[ac], :] + P[bc, :, c[ac]]).max(axis=1)])
    upper = mx[ab] + mx[bc] + mx[ac] - lo
    cand = np.flatnonzero(candidate & (upper > min_gain))
    cand = cand[np.argsort(-upper[cand], kind="stable")]
    found = np.zeros(0, dtype=np.intp)
    gain = np.zeros(0)
    for s0 in range(0, len(cand), 128):  # chunks bound the K**3 tables in memory
        q = cand[s0:s0 + 128]
        if len(gain) >= n_add and upper[q[0]] <= gain[n_add - 1]:
            break
        joint = P[ab[q]][:, :, :, None] + P[bc[q]][:, None, :, :]
        joint += P[ac[q]][:, :, None, :]
        g = mx[ab[q]] + mx[bc[q]] + mx[ac[q]] - joint.reshape(len(q), -1).max(axis=1)
        found = np.concatenate([found, q])
        gain = np.concatenate([gain, g])
        keep = np.argsort(-gain, kind="stable")[:n_add]
        found, gain = found[keep], gain[keep]
    return found[gain > min_gain]


def mplp_triplets(energy, *, result=None, n_add=40, max_rounds=15, sweeps=5, mplp_iter=100,
                  target=None, tol=1e-7, deadline=None, decode=None, min_progress=0.0,
                  stop=None):
    """Tighten the MPLP bound with triangle clusters (Sontag et al. 2008).

    The local polytope is loose where cycles are frustrated; on such Cornell
    home scenes the MIP then branches for seconds.  Each round adds the
    ``n_add`` triangles not yet added whose cluster guarantees the largest
    decrease of the bound (exact K**3 maxima only for the triangles whose
    cheap upper estimate can still compete), runs ``sweeps`` MPLP updates of
    every cluster added so far (the three edge tables are merged into the
    cluster's table and a third of its max-marginals handed back to each
    edge), then ``mplp_iter`` sweeps of
    :func:`mplp` on the nodes and edges.  Every step is a reparametrisation
    that never raises the bound, so the bound stays valid whenever it stops.

    Parameters
    ----------
    energy : Energy
        Single-label problem to maximise; made canonical first.
    result : MPLPResult, optional
        A :func:`mplp` result on the same (canonical) energy to start from.
    n_add : int, default=40
        Triangles added per round.
    max_rounds : int, default=15
    sweeps : int, default=5
        Cluster updates per round.
    mplp_iter : int, default=100
        Edge sweeps per round.
    target, tol, deadline
        As in :func:`mplp`: stop once the bound is within ``tol`` of
        ``target`` (a known score), or at the first round after ``deadline``.
    decode : callable, optional
        ``decode(labels) -> labels``, called after every round on the argmax
        of the node beliefs (for example a local search such as
        :func:`~sklearn_scenecrf.inference.icm`).  A labelling scoring above
        ``target`` becomes the new target, so the rounds stop as soon as the
        bound proves it optimal; the best one is returned as ``labels``.
    min_progress : float, default=0.0
        With a ``target``: stop after a round that lowered the bound by less
        than this share of its distance to the target (the clusters have
        stalled; triangles cannot close every gap).
    stop : callable, optional
        ``stop(result) -> bool``, called after every round with the result so
        far (an :class:`MPLPResult` as returned); True ends the rounds, for
        example once :func:`prune_labels` leaves an exact solver little to do.

    Returns
    -------
    MPLPResult
        ``bound`` includes the clusters' tables (their maxima, zero after
        their last update), so :func:`prune_labels` applies unchanged;
        ``n_iter`` counts the edge sweeps and ``n_triplets`` the clusters.

    Examples
    --------
    A frustrated triangle: every edge wants its two ends to differ, which
    two classes cannot give all three at once.  The local polytope's bound is
    3 (all halves); the triangle cluster brings it down to the optimum, 2:

    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.inference import mplp, mplp_triplets
    >>> differ = np.array([[0.0, 1.0], [1.0, 0.0]])
    >>> e = Energy(np.zeros((3, 2)), [[0, 1], [1, 2], [0, 2]], np.stack([differ] * 3))
    >>> round(mplp(e).bound, 6), round(mplp_triplets(e).bound, 6)
    (3.0, 2.0)
    """
    for name, v in (("n_add", n_add), ("max_rounds", max_rounds), ("sweeps", sweeps),
                    ("mplp_iter", mplp_iter)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    if not (np.isfinite(min_progress) and 0 <= min_progress < 1):
        raise ValueError(f"min_progress must be in [0, 1), got {min_progress!r}")
    e = energy.canonical()
    n, K = e.unary.shape
    r = mplp(e, max_iter=mplp_iter, tol=tol, target=target) if result is None else result
    tri = _triangles(e.edges, n)
    if not len(tri) or not K:
        return r
    U, P = r.node_beliefs.copy(), r.edge_tables.copy()
    eps = tol * max(1.0, abs(target)) if target is not None else 0.0
    decoded = None  # the best labelling decode returned, and its score
    chosen = np.zeros(len(tri), dtype=bool)
    ids = np.zeros(0, dtype=np.intp)  # the clusters, as rows of tri
    T = np.zeros((0, K, K, K))
    blocks = []
    n_iter = r.n_iter
    bound = r.bound

    def _result():
        return MPLPResult(bound=bound, node_beliefs=U, edge_tables=P, edges=e.edges,
                          labels=np.argmax(U, axis=1) if decoded is None else decoded[0],
                          n_iter=n_iter, n_triplets=len(ids))

    for _ in range(max_rounds):
        if target is not None and bound <= target + eps:
            break
        if deadline is not None and time.perf_counter() >= deadline:
            break
        fresh = _best_triangles(P, tri, ~chosen, n_add)
        if len(fresh):
            chosen[fresh] = True
            ids = np.concatenate([ids, fresh])
            T = np.concatenate([T, np.zeros((len(fresh), K, K, K))])
            # clusters that share no edge, stored as contiguous blocks so that
            # their tables are updated in place (faster than building the
            # K**3 sums afresh from pairwise tables, measured)
            order, spans = _as_blocks(_first_fit(tri[ids]))
            ids, T = ids[order], T[order]
            blocks = [(q, *tri[ids[q]].T) for q in spans]
        if not len(ids):
            break
        for _ in range(sweeps):
            for q, i, j, k in blocks:
                M = T[q]
                M += P[i][:, :, :, None]
                M += P[j][:, None, :, :]
                M += P[k][:, :, None, :]
                # axis 1 reduces fastest (see mplp): transposed copies for the others
                pi = np.ascontiguousarray(M.transpose(0, 3, 1, 2)).max(axis=1)
                pj = M.max(axis=1)
                pk = np.ascontiguousarray(M.transpose(0, 2, 1, 3)).max(axis=1)
                pi /= 3
                pj /= 3
                pk /= 3
                M -= pi[:, :, :, None]
                M -= pj[:, None, :, :]
                M -= pk[:, :, None, :]
                P[i], P[j], P[k] = pi, pj, pk
        r = mplp(Energy(U, e.edges, P), max_iter=mplp_iter, tol=tol)
        U, P = r.node_beliefs, r.edge_tables.copy()
        n_iter += r.n_iter
        before, bound = bound, r.bound + float(T.reshape(len(T), -1).max(axis=1).sum())
        if decode is not None:
            guess = np.asarray(decode(np.argmax(U, axis=1)), dtype=np.intp)
            value = e.score(guess)
            if decoded is None or value > decoded[1]:
                decoded = guess, value
            if target is None or value > target:
                target, eps = value, tol * max(1.0, abs(value))
        if target is not None and before - bound < min_progress * (bound - target):
            break
        if stop is not None and stop(_result()):
            break
    return _result()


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
