"""Graph-cut inference by roof duality (QPBO).

Koppula et al. (2011) solve the labelling problem by dropping the
sum-to-one constraint, so that every (node, class) indicator becomes an
independent binary variable and the problem is a quadratic pseudo-boolean
optimisation over ``n_nodes * n_classes`` binaries.  Its roof dual (the LP
relaxation of the paper, without sum-to-one) is computed with one max flow
on the doubled graph of Kolmogorov & Rother (2007), "Minimizing nonsubmodular
functions with graph cuts: a review": every variable ``a`` has a node for the
literal ``x_a`` and one for ``1 - x_a``; a node on the sink side means that its
literal is true.  The residual graph of the max flow gives the strong
persistencies (nodes reachable from the source) and, through its strongly
connected components, the weak ones.

:func:`solve_qpbo` returns the half-integral LP optimum (0/1 for persistent
variables, 0.5 for the others).  :func:`solve_qpbo_complete` turns it into a
full single-label assignment: nodes with one persistent class keep it, the
rest is solved with the sum-to-one constraint conditioned on them
(:func:`condition`), exactly when small enough, and polished by :func:`icm`.

Integer capacities
------------------
:func:`scipy.sparse.csgraph.maximum_flow` runs on ``int32`` capacities (larger
integers are silently wrapped by its ``astype``), and Dinic's algorithm keeps
residual capacities in place, so an arc may hold up to ``cap(u, v) +
cap(v, u)``.  The graph built here never has arcs in both directions between
two nodes, nor parallel arcs, so it suffices that every capacity is at most
``2**31 - 1``.  The default scale is the largest power of two with
``scale * max|coefficient| <= 2**31 - 1``; capacities are
``rint(scale * |coefficient|)``.  A power of two keeps integer (or dyadic)
energies exact; otherwise each posiform coefficient moves by at most
``0.5 / scale`` (relative error about ``2**-31`` of the largest one).  The
labelling is exactly the roof-dual solution of that rounded energy, so its
persistencies can differ from those of the float energy only where optima
tie to within the rounding error; ``objective`` is always evaluated on the
original float energy, ``info["flow_bound"]`` is the bound of the rounded
one.  Pass ``scale`` to choose another factor (checked for overflow).

Timing (n=30, K=17, 150 dense edges, this implementation): about 10 ms per
scene, half of it in ``maximum_flow`` itself; see ``info["timings"]``.
"""

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import (
    breadth_first_order,
    connected_components,
    maximum_flow,
)

from ..crf import Energy, InferenceResult
from . import _graphcut

__all__ = ["solve_qpbo", "solve_expansion", "use_compiled", "solve_qpbo_complete", "condition",
           "icm", "expansion", "sum_to_one_reparametrization", "fix_dominated", "solve_roof_dual"]

#: Largest capacity :func:`scipy.sparse.csgraph.maximum_flow` can hold (int32).
INT_CAPACITY_MAX = int(np.iinfo(np.int32).max)

_ICM_POLISH_SWEEPS = 50

#: Run the compiled kernels of :mod:`sklearn_scenecrf.inference._graphcut` (roof duality, ICM,
#: expansion) when numba is installed.  False selects the pure-Python reference
#: implementations below (``_roof_duality_py``, ``_icm_py``, ``_expansion_py``),
#: which the tests compare the kernels with.
USE_COMPILED = True


def use_compiled():
    """Whether to run the compiled kernels; warns once per process when numba is missing."""
    if not USE_COMPILED:
        return False
    if _graphcut.NUMBA_AVAILABLE:
        return True
    _graphcut.warn_missing_numba()
    return False

# Graphs up to this many nodes are sorted as packed int64 keys
# (tail, head: 16 bits each, capacity: 31 bits).
_PACKED_SORT_MAX_NODES = 1 << 16


# --------------------------------------------------------------------------
# roof duality
# --------------------------------------------------------------------------


def _check_no_coupling_loops(energy):
    """Refuse self loops whose off-diagonal scores couple two classes of one node.

    :meth:`Energy.canonical` folds a loop's diagonal into the unary terms and
    drops the rest, which is exact only under sum-to-one; without it (QPBO's
    problem, multi-label mode) ``Y[i, l] * Y[i, k]`` can be 1, and dropping
    the term would solve another problem than the one ``score`` evaluates.
    """
    e = energy.edges
    loops = e[:, 0] == e[:, 1]
    if loops.any():
        K = energy.n_classes
        if np.any(energy.pairwise[loops] * ~np.eye(K, dtype=bool) != 0):
            raise ValueError(
                "self loops with off-diagonal scores couple two classes of one node, which "
                "the problem without sum-to-one (QPBO, multi-label mode) cannot hold; "
                "canonicalise for single-label inference or leave the loops out")


def _posiform(energy):
    """Minimisation posiform of ``-score`` over the n*K binaries.

    Returns the pairwise coefficients ``w`` (E, K, K) of ``x_a x_b`` with
    ``a = i*K + l``, ``b = j*K + k`` for the edge ``(i, j)``, and the unary
    coefficients ``c`` (n*K,) after every submodular term ``w < 0`` has moved
    its linear part into the unary of ``a``:
    ``w x_a x_b = w x_a + |w| x_a (1 - x_b)``.
    """
    n, K = energy.unary.shape
    e = energy.edges
    w = -energy.pairwise
    c = -energy.unary.ravel().copy()
    if len(e):
        lin = np.minimum(w, 0.0).sum(axis=2)  # (E, K), belongs to node i
        idx = (e[:, 0, None] * K + np.arange(K)).ravel()
        c += np.bincount(idx, weights=lin.ravel(), minlength=n * K)
    return w, c


def _default_scale(max_coef):
    """Largest power of two with ``scale * max_coef <= INT_CAPACITY_MAX``."""
    if max_coef <= 0:
        return 1.0
    return float(2.0 ** np.floor(np.log2(INT_CAPACITY_MAX / max_coef)))


def _overflow(scale, cap):
    # the compiled max flow holds int64, but keeps the int32 limit of scipy's so
    # that both solve the same rounded energy
    raise ValueError(
        f"scale={scale:g} gives capacity {cap:.0f} above the int32 limit "
        f"{INT_CAPACITY_MAX} of the max-flow capacities"
    )


def _capacities(x, scale):
    """``rint(scale * |x|)`` as int32, refusing to overflow."""
    cap = np.abs(x)
    cap *= scale
    np.rint(cap, out=cap)
    if cap.size and cap.max() > INT_CAPACITY_MAX:
        _overflow(scale, cap.max())
    return cap.astype(np.int32)


def _build_graph(energy, w, c, scale):
    """Integer doubled graph of Kolmogorov & Rother as a CSR matrix.

    Variable ``a = i*K + l`` has the node ``a`` for the literal ``x_a`` and
    ``N + a`` for ``1 - x_a``; ``2N`` is the source, ``2N + 1`` the sink.  A
    node on the sink side means its literal is true.  A term
    ``coef * l1 * l2`` over two literals becomes the arcs ``not(l1) -> l2``
    and ``not(l2) -> l1``, a unary ``coef * l`` the arcs ``s -> l`` and
    ``not(l) -> t``; every arc carries the full coefficient, so a consistent
    cut costs twice the energy.  For a term ``(a, b)`` with ``a`` on the
    lower node that gives

    * ``w > 0`` (``x_a x_b``): ``N+a -> b`` and ``N+b -> a``;
    * ``w < 0`` (``|w| x_a (1 - x_b)``): ``N+a -> N+b`` and ``b -> a``.

    The graph is mirror symmetric (``u -> v`` and ``not(v) -> not(u)`` have
    the same integer capacity), which the persistency read-out relies on.
    Since every pair of variables has at most one term (canonical edges),
    there are no parallel arcs and no arcs both ways between two nodes.
    Arcs whose capacity rounds to 0 are left out.  (This node order makes
    scipy's Dinic ~1.5x faster than interleaving ``x_a`` and ``1 - x_a``.)

    A variable in no pairwise term with a nonzero unary is left out: its
    optimum is the sign of its unary, a strong persistency (its only arcs
    would join a terminal to a dead end).  Dropping them shrinks the graph
    the max flow and the searches walk; after :func:`fix_dominated` most
    variables are such.

    Returns
    -------
    graph : csr_array of int32, shape (2N' + 2, 2N' + 2), sorted indices
        Over the ``N'`` variables ``var``, renumbered in their order.
    var : ndarray of int
        The variables in the graph; every other one is 1 where ``c < 0``
        and 0 where ``c > 0``.
    """
    n, K = energy.unary.shape
    e = energy.edges
    # only the nonzero terms (after fix_dominated most are 0), in the order
    # of w.ravel(): edge, then l, then k
    w = w.ravel()
    nz = np.flatnonzero(w)
    cap = _capacities(w[nz], scale)
    keep = cap > 0
    nz, cap = nz[keep], cap[keep]
    w = w[nz]
    ei, lk = np.divmod(nz, K * K)
    a = e[ei, 0] * K + lk // K
    b = e[ei, 1] * K + lk % K
    pos = w > 0
    cap_c = _capacities(c, scale)
    inside = cap_c == 0  # no arc at all: left to the strongly connected components
    inside[a] = True
    inside[b] = True
    var = np.flatnonzero(inside)
    N = len(var)
    M = 2 * N + 2
    if N < n * K:
        new = np.cumsum(inside) - 1  # order-preserving renumbering
        a, b = new[a], new[b]
        c, cap_c = c[var], cap_c[var]
    v = np.flatnonzero(cap_c)
    cneg = c[v] < 0
    cap_c = cap_c[v]
    tails = np.concatenate([N + a, b + N * pos, np.full(len(v), M - 2), v + N * ~cneg])
    heads = np.concatenate([b + N * ~pos, a, v + N * cneg, np.full(len(v), M - 1)])
    caps = np.concatenate([cap, cap, cap_c, cap_c])
    bits = max(1, int(M - 1).bit_length())
    if M <= _PACKED_SORT_MAX_NODES:
        # One value sort of (tail, head, capacity) packed into an int64 is
        # several times cheaper than argsort or scipy's COO -> CSR.
        packed = (((tails << bits) | heads) << 31) | caps
        packed.sort()
        caps = (packed & INT_CAPACITY_MAX).astype(np.int32)
        packed >>= 31
        indices = (packed & ((1 << bits) - 1)).astype(np.int32)
        packed >>= bits
        indptr = np.zeros(M + 1, dtype=np.int32)
        np.cumsum(np.bincount(packed, minlength=M), out=indptr[1:])
        graph = sp.csr_array((caps, indices, indptr), shape=(M, M))
        graph.has_sorted_indices = True
        return graph, var
    graph = sp.coo_array(
        (caps, (tails.astype(np.int32), heads.astype(np.int32))), shape=(M, M)
    ).tocsr()
    graph.sort_indices()
    return graph, var


def _residual(graph, flow):
    """Residual arcs (capacity > 0) of a max flow, as a CSR matrix.

    ``flow.flow`` is antisymmetric on the pattern of ``graph`` plus the
    reversed arcs, so ``graph - flow`` is the residual capacity everywhere
    (int32 is safe: no node pair has arcs both ways).
    """
    R = graph - flow.flow
    np.maximum(R.data, 0, out=R.data)
    R.eliminate_zeros()  # scipy's traversals treat stored zeros as arcs
    return R


def _reverse_topological_rank(labels, n_comp, tails, heads):
    """Rank of the SCCs such that every arc goes from a higher to a lower rank.

    Fallback for when the labels of ``connected_components`` are not already
    in reverse topological order (they are with the Tarjan-type algorithm of
    current scipy; this is only a guard against implementation changes).
    """
    lt, lh = labels[tails], labels[heads]
    d = lt != lh
    arcs = np.unique(np.stack([lt[d], lh[d]], axis=1), axis=0)
    outdeg = np.bincount(arcs[:, 0], minlength=n_comp)
    order = np.argsort(arcs[:, 1], kind="stable")
    preds = arcs[order, 0]
    ptr = np.concatenate([[0], np.cumsum(np.bincount(arcs[:, 1], minlength=n_comp))])
    stack = list(np.flatnonzero(outdeg == 0))
    rank = np.empty(n_comp, dtype=np.int64)
    r = 0
    while stack:
        x = stack.pop()
        rank[x] = r
        r += 1
        for p in preds[ptr[x] : ptr[x + 1]]:
            outdeg[p] -= 1
            if outdeg[p] == 0:
                stack.append(p)
    return rank


def _lp_value(energy, Y):
    """Optimal z for a fixed y and the resulting LP value (maximisation)."""
    P = energy.pairwise
    e = energy.edges
    yi = Y[e[:, 0]][:, :, None]
    yj = Y[e[:, 1]][:, None, :]
    # For P > 0 the LP pushes z up to min(y, y'); for P < 0 down to the
    # linearisation bound max(0, y + y' - 1), which is also used for P == 0
    # so that Z stays feasible (and equals y y' where both are integral).
    Z = np.where(P > 0, np.minimum(yi, yj), np.maximum(0.0, yi + yj - 1.0))
    value = float(np.sum(energy.unary * Y) + np.sum(P * Z))
    return Z, value


def _labels_from_Y(Y):
    """Class k where row i is exactly the indicator of k, else -1."""
    nz = (Y != 0).sum(axis=1)
    unique = (nz == 1) & (Y.max(axis=1, initial=0.0) == 1.0)
    if Y.shape[1] == 0:
        return np.full(Y.shape[0], -1)
    return np.where(unique, np.argmax(Y, axis=1), -1)


def sum_to_one_reparametrization(energy, *, return_constant=False):
    """An energy with the same scores, up to a constant, on every single-label labelling.

    Tuned for QPBO.  Under sum-to-one, adding ``a_l + b_k`` to an edge's
    table ``P[l, k]`` is the same as adding ``a`` to node ``i``'s scores and
    ``b`` to node ``j``'s, and adding a constant to all scores of a node
    changes every labelling's score by that constant.  Dropping sum-to-one
    (as QPBO does) breaks this equivalence, so the choice of representative
    matters: we double-centre every pairwise table (row and column means move
    into the unary terms) and shift each node's scores so that only its best
    class is positive.  QPBO then rarely switches on several classes of one
    node, and labels many more segments than on the raw energy.

    Parameters
    ----------
    energy : Energy
    return_constant : bool, default=False
        Also return the constant ``c`` with ``energy.score(y) ==
        reparametrized.score(y) + c`` for every single-label ``y`` (the sum of
        the per-node shifts).  A bound on the re-parametrised energy (QPBO's
        roof dual) bounds the original one after adding ``c``.

    Returns
    -------
    reparametrized : Energy
        Canonical edges.
    constant : float
        Only with ``return_constant=True``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.inference import sum_to_one_reparametrization
    >>> e = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])
    >>> r, c = sum_to_one_reparametrization(e, return_constant=True)
    >>> [round(r.score(y) + c, 6) == e.score(y) for y in ([0, 1], [1, 0], [1, 1])]
    [True, True, True]
    """
    e = energy.canonical()
    U = e.unary.copy()
    P = e.pairwise
    if len(e.edges):
        row = P.mean(axis=2, keepdims=True)
        P = P - row
        col = P.mean(axis=1, keepdims=True)
        P = P - col
        np.add.at(U, e.edges[:, 0], row[:, :, 0])
        np.add.at(U, e.edges[:, 1], col[:, 0, :])
    shift = np.zeros((len(U), 1))
    if U.shape[1] > 1:
        top2 = -np.partition(-U, 1, axis=1)[:, :2]
        shift = top2.mean(axis=1, keepdims=True)
        U = U - shift
    out = Energy(U, e.edges, P)
    return (out, float(shift.sum())) if return_constant else out


def fix_dominated(energy, max_rounds=10):
    """Indicators the relaxation without sum-to-one can switch off for free.

    ``Y[i, l]`` adds at most ``U[i, l]`` plus the positive pairwise scores it
    touches to the objective of the LP relaxation (a pairwise variable lies
    below both of its indicators when it is scored positively, and may be 0
    when negatively).  When that sum is <= 0, setting ``Y[i, l] = 0`` loses
    nothing, so some optimum of the relaxation (the roof dual) has it at 0;
    its pairwise terms then vanish, which may switch off more indicators.
    On loss-augmented Cornell energies this fixes more than half of the
    indicators before any max-flow.

    Parameters
    ----------
    energy : Energy
    max_rounds : int, default=10
        Passes of the test; each pass uses the pairwise terms left.

    Returns
    -------
    reduced : Energy
        The canonical energy with every pairwise score of a fixed indicator
        set to 0 (the same relaxed optimum, with the fixed indicators at 0).
    fixed : ndarray of shape (n_nodes, n_classes), bool

    Examples
    --------
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.inference import fix_dominated
    >>> e = Energy([[1.0, -2.0], [0.5, -4.0]], [[0, 1]], [[[0.0, 0.5], [0.0, 3.0]]])
    >>> # Y[1, 1] gains at most -4 + 0.5 + 3 < 0; then Y[0, 1] at most -2
    >>> fix_dominated(e)[1].tolist()
    [[False, True], [False, True]]
    """
    e = energy.canonical()  # at once when it already is canonical
    U, E, P = e.unary, e.edges, e.pairwise
    n, K = U.shape
    alive = np.ones(n * K, dtype=bool)
    kk = np.arange(K)
    first = (E[:, 0, None] * K + kk).ravel()
    second = (E[:, 1, None] * K + kk).ravel()
    # one pass over the (n_edges, K, K) scores for the positive parts; each
    # test then weighs them by the partners still alive (a fixed partner's
    # term is gone) instead of zeroing and re-summing the scores every pass
    Pp = np.maximum(P, 0.0)

    def partners_alive():
        return (alive[first].reshape(-1, K).astype(float),
                alive[second].reshape(-1, K).astype(float))

    for _ in range(max_rounds):
        a0, a1 = partners_alive()
        gain = (U.ravel()
                + np.bincount(first, np.matmul(Pp, a1[:, :, None]).ravel(), n * K)
                + np.bincount(second, np.matmul(a0[:, None, :], Pp).ravel(), n * K))
        new = (gain <= 0) & alive
        if not new.any():
            break
        alive &= ~new
    fixed = ~alive
    if fixed.any():
        a0, a1 = partners_alive()
        P = P * (a0[:, :, None] * a1[:, None, :])
    return Energy(U, E, P), fixed.reshape(n, K)


def solve_roof_dual(energy, *, multilabel=True):
    """The exact optimum of the LP relaxation without sum-to-one, reduced first.

    :func:`fix_dominated` switches off the indicators that cannot gain, then
    :func:`solve_qpbo` solves what is left on a far smaller graph.  ``Y`` is
    an optimum of the same relaxation as ``solve_qpbo(energy)`` (where the
    optimum is not unique, possibly another one); ``Z`` and ``objective``
    are computed on the energy as given (canonical).  This is the learner's
    oracle for ``train_inference="qpbo"``.

    Parameters
    ----------
    energy : Energy
    multilabel : bool, default=True
        As in :func:`solve_qpbo`: only whether ``labels`` is all -1.

    With numba all of it runs in one compiled call
    (:func:`~sklearn_scenecrf.inference._graphcut._solve_roof_dual_kernel`, a
    push-relabel max flow): the same fixed indicators, flow bound, strong
    persistencies and unlabelled variables as the numpy/scipy reference
    (``USE_COMPILED = False``); where several roof-dual optima exist its
    weak persistencies may pick another one (none did on the Cornell
    learner's energies).  About 7x faster than the reference there (median
    0.34 against 2.6 ms a scene).

    Returns
    -------
    InferenceResult
        As :func:`solve_qpbo`; ``info["n_fixed_dominated"]`` counts the
        indicators fixed before the max-flow.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.inference import solve_qpbo, solve_roof_dual
    >>> e = Energy([[1.0, -2.0], [0.5, -1.0]], [[0, 1]], [[[0.0, 0.5], [0.0, 3.0]]])
    >>> bool(np.isclose(solve_roof_dual(e).objective, solve_qpbo(e).objective))
    True
    """
    t0 = time.perf_counter()
    _check_no_coupling_loops(energy)
    canon = energy.canonical()
    if canon.unary.size and use_compiled():
        return _solve_roof_dual_compiled(canon, t0, multilabel)
    reduced, fixed = fix_dominated(canon)
    # the pairwise variables once, on the energy as given, not also on the reduced one
    Y, info, timings = _roof_duality(reduced)
    Y[fixed] = 0.0  # isolated with a score <= 0: 0 is optimal (ties included)
    info["n_fixed_dominated"] = int(fixed.sum())
    return _roof_result(canon, Y, info, timings, t0, multilabel)


def _solve_roof_dual_compiled(canon, t0, multilabel):
    """:func:`solve_roof_dual` in one compiled call (:func:`_graphcut.solve_roof_dual`).

    The same fixed indicators, integer graph, flow bound, strong
    persistencies and unlabelled variables as the reference; the max flow
    is another (push-relabel), so where several roof-dual optima exist the
    weak persistencies may pick another one.  When a test of
    :func:`fix_dominated` is within the rounding of its sums of 0, its
    numpy reference decides.
    """
    t1 = time.perf_counter()
    out = _graphcut.solve_roof_dual(canon.unary, canon.edges, canon.pairwise)
    if out is None:
        out = _graphcut.solve_roof_dual(canon.unary, canon.edges, canon.pairwise,
                                        fixed=fix_dominated(canon)[1])
    Y, Z, value, labels, n_unl, n_unl_nodes, n_strong, flow, const_int, scale, n_fixed = out
    t2 = time.perf_counter()
    info = {
        "n_strong": int(n_strong),
        "n_weak": Y.size - int(n_unl) - int(n_strong),
        "scale": float(scale),
        "flow_bound": -float(const_int + int(flow) / 2.0) / scale,
        "n_fixed_dominated": int(n_fixed),
        "n_unlabelled_variables": int(n_unl),
        "n_unlabelled_nodes": int(n_unl_nodes),
        "edges": canon.edges,
        "multilabel": bool(multilabel),
    }
    if multilabel:
        labels = np.full(len(Y), -1)
    info["timings"] = {"build": t1 - t0, "kernel": t2 - t1,
                       "finish": time.perf_counter() - t2}
    info["seconds"] = time.perf_counter() - t0
    return InferenceResult(Y=Y, labels=labels, objective=float(value), Z=Z,
                           optimal=not n_unl, info=info)


def solve_qpbo(energy, *, multilabel=False, resolve_weak=True, scale=None):
    """Roof-dual (QPBO) inference without the sum-to-one constraint.

    Every indicator ``Y[i, k]`` is a free binary variable and ``-score`` is
    minimised by roof duality: one max flow on the doubled graph, strong
    persistencies from the residual graph, and optionally weak ones from its
    strongly connected components (Kolmogorov & Rother 2007).

    Parameters
    ----------
    energy : Energy
        Problem to maximise; it is made canonical first.  Self loops may
        score only their diagonal (a ValueError otherwise: their
        off-diagonal ``Y[i, l] * Y[i, k]`` terms have no place in the
        canonical energy, yet count without sum-to-one).
    multilabel : bool, default False
        Only changes the reported ``labels``: all -1, since several classes
        per node are allowed and ``Y`` is the answer.  The solve is the same
        (there is no sum-to-one constraint either way).
    resolve_weak : bool, default True
        Also label the weakly persistent variables, i.e. every variable whose
        two literal nodes are in different strongly connected components of
        the residual graph.  This is the largest set any roof-dual labelling
        can fix.  With False only the strong persistencies (shared by all
        optima) are labelled.
    scale : float, optional
        Factor turning the float coefficients into int32 capacities
        (``rint(scale * |coef|)``).  Default: the largest power of two that
        keeps every capacity <= ``2**31 - 1``.  A ValueError is raised if a
        given scale overflows.

    Returns
    -------
    InferenceResult
        ``Y`` (n_nodes, n_classes) half-integral optimum of the LP relaxation
        (0/1 persistent, 0.5 unlabelled); ``Z`` (n_edges_canonical, K, K)
        the optimal pairwise variables for that ``Y`` on the edges
        ``info["edges"]`` of the canonical energy; ``labels`` the class of
        each node whose row of ``Y`` is one indicator, else -1;
        ``objective`` the LP value of ``(Y, Z)``, i.e. the roof-dual upper
        bound on the score; ``optimal`` True when every variable is labelled
        (``Y`` is then a global optimum).  ``info`` holds the counts
        ``n_unlabelled_variables``, ``n_unlabelled_nodes`` (nodes with a 0.5
        entry), ``n_strong``, ``n_weak``, the ``scale``, the flow-based bound
        ``flow_bound`` (of the rounded energy), ``seconds`` and a
        ``timings`` breakdown.
    """
    t0 = time.perf_counter()
    _check_no_coupling_loops(energy)
    canon = energy.canonical()
    Y, info, timings = _roof_duality(canon, resolve_weak, scale)
    return _roof_result(canon, Y, info, timings, t0, multilabel)


def _roof_result(canon, Y, info, timings, t0, multilabel):
    """The result for a roof-dual ``Y``: its optimal ``Z`` and LP value on ``canon``."""
    t4 = time.perf_counter()
    Z, value = _lp_value(canon, Y)
    unl = Y == 0.5
    labels = np.full(len(Y), -1) if multilabel else _labels_from_Y(Y)
    info.update(n_unlabelled_variables=int(unl.sum()),
                n_unlabelled_nodes=int(unl.any(axis=1).sum()), edges=canon.edges,
                multilabel=bool(multilabel), timings=timings)
    timings["finish"] = time.perf_counter() - t4
    info["seconds"] = time.perf_counter() - t0
    return InferenceResult(Y=Y, labels=labels, objective=value, Z=Z, optimal=not unl.any(),
                           info=info)


def _scaled_posiform(canon, scale):
    """``(w, c, scale, max_coef)``: the posiform and its integer scale, checked."""
    w, c = _posiform(canon)
    max_w = float(np.abs(w).max(initial=0.0))  # NaN propagates through max
    max_c = float(np.abs(c).max(initial=0.0))
    if not (np.isfinite(max_w) and np.isfinite(max_c)):
        raise ValueError("energy contains non-finite values")
    max_coef = max(max_w, max_c)
    if scale is None:
        scale = _default_scale(max_coef)
    elif not scale > 0:
        raise ValueError("scale must be positive")
    return w, c, float(scale), max_coef


def _roof_duality(canon, resolve_weak=True, scale=None):
    """The persistencies of :func:`solve_qpbo` on a canonical energy: ``(Y, info, timings)``.

    ``Y`` is half-integral; ``info`` holds the strong and weak counts,
    ``scale`` and ``flow_bound``.  No pairwise variables: :func:`_roof_result` adds them,
    for :func:`solve_roof_dual` on the energy before its reduction.  Runs the
    compiled kernel (:func:`_roof_duality_compiled`) or, without numba or
    with ``USE_COMPILED = False``, the reference :func:`_roof_duality_py`.
    """
    if use_compiled():
        return _roof_duality_compiled(canon, resolve_weak, scale)
    return _roof_duality_py(canon, resolve_weak, scale)


def _roof_duality_compiled(canon, resolve_weak=True, scale=None):
    """:func:`_roof_duality_py` in one compiled call on the same integer graph.

    The strong persistencies, the unlabelled variables and the flow bound are
    those of the reference (unique for the rounded energy).  Where several
    roof-dual optima exist, the weak persistencies may pick another one: the
    two max flows can leave different residual graphs, whose components the
    sweep orders differently.
    """
    t0 = time.perf_counter()
    n, K = canon.unary.shape
    w, c, scale, max_coef = _scaled_posiform(canon, scale)
    top = float(np.rint(max_coef * scale))
    if top > INT_CAPACITY_MAX:
        _overflow(scale, top)
    t1 = time.perf_counter()
    y, strong, flow_value, const_int = _graphcut.roof_dual(canon.edges, w, c, K, scale,
                                                           resolve_weak)
    Y = y.reshape(n, K)
    timings = {"build": t1 - t0, "kernel": time.perf_counter() - t1}
    info = {
        "n_strong": int(strong),
        "n_weak": n * K - int(np.count_nonzero(Y == 0.5)) - int(strong),
        "scale": scale,
        "flow_bound": -float(const_int + int(flow_value) / 2.0) / scale,
    }
    return Y, info, timings


def _roof_duality_py(canon, resolve_weak=True, scale=None):
    """The pure numpy/scipy reference of :func:`_roof_duality` (scipy's max flow)."""
    t0 = time.perf_counter()
    n, K = canon.unary.shape
    N = n * K
    timings = {}

    w, c, scale, _ = _scaled_posiform(canon, scale)
    graph, var = _build_graph(canon, w, c, scale)
    N_all, N = N, len(var)
    s, t = 2 * N, 2 * N + 1
    # Constant of the posiform (c x = c + |c| (1 - x) for c < 0), in the
    # rounded integer units of the graph.
    const_int = -float(np.sum(np.rint(np.abs(c[c < 0]) * scale)))
    t1 = time.perf_counter()
    timings["build"] = t1 - t0

    if N:
        flow = maximum_flow(graph, s, t, method="dinic")
        flow_value = int(flow.flow_value)
        t15 = time.perf_counter()
        timings["maxflow"] = t15 - t1
        resid = _residual(graph, flow)
    else:
        flow_value = 0
        t15 = time.perf_counter()
        timings["maxflow"] = t15 - t1
        resid = sp.csr_array((2 * N + 2, 2 * N + 2), dtype=np.int8)
    t2 = time.perf_counter()
    timings["residual"] = t2 - t15

    # Strong persistency: nodes reachable from s are on the source side of
    # every min cut (literal false).  By the mirror symmetry, "not(l)
    # reachable from s" is the same as "l reaches t", so one search suffices.
    reach = np.zeros(2 * N + 2, dtype=bool)
    reach[breadth_first_order(resid, s, directed=True, return_predecessors=False)] = (
        True
    )
    strong0 = reach[:N]
    strong1 = reach[N : 2 * N]
    t3 = time.perf_counter()
    timings["reach"] = t3 - t2

    y = np.full(N, 0.5)
    if resolve_weak and N:
        n_comp, comp = connected_components(resid, directed=True, connection="strong")
        # scipy labels the SCCs in reverse topological order (every arc
        # goes to an equal or lower label); check it rather than rely on it.
        if np.all(np.repeat(comp, np.diff(resid.indptr)) >= comp[resid.indices]):
            rank = comp
        else:
            tails = np.repeat(np.arange(2 * N + 2), np.diff(resid.indptr))
            rank = _reverse_topological_rank(comp, n_comp, tails, resid.indices)
        # Kolmogorov & Rother, weak persistency: sweep the SCCs in reverse
        # topological order and put the first of each mirror pair (C, not C)
        # on the source side.  Everything C reaches comes earlier and is
        # already on the source side, so this is a closed set, i.e. a min
        # cut; SCCs holding both literals of a variable stay unlabelled.
        r_pos, r_neg = rank[:N], rank[N : 2 * N]
        y[r_pos < r_neg] = 0.0
        y[r_pos > r_neg] = 1.0
    y[strong0] = 0.0
    y[strong1] = 1.0
    # the variables left out of the graph are strong persistencies too
    strong = int(np.count_nonzero(strong0 | strong1)) + N_all - N
    if N < N_all:
        y_all = (c < 0).astype(float)  # the variables left out of the graph
        y_all[var] = y
        y = y_all
    N = N_all
    timings["scc"] = time.perf_counter() - t3

    Y = y.reshape(n, K)
    # the unlabelled counts go into info in _roof_result, after any fixing
    info = {
        "n_strong": strong,
        "n_weak": N - int(np.count_nonzero(Y == 0.5)) - strong,
        "scale": scale,
        # Roof-dual bound from the flow, of the rounded energy (maximisation).
        "flow_bound": -float(const_int + flow_value / 2.0) / scale,
    }
    return Y, info, timings


# --------------------------------------------------------------------------
# sum-to-one completion
# --------------------------------------------------------------------------


def condition(energy, fixed_labels):
    """Single-label energy of the free nodes given labels of the others.

    Parameters
    ----------
    energy : Energy
        Problem (any edge list; parallel and reversed edges are fine).
    fixed_labels : array-like of shape (n_nodes,)
        Class of every fixed node, -1 for a free node.

    Returns
    -------
    reduced : Energy
        Energy over the free nodes, numbered in the order of ``free``.  Its
        unary absorbs the pairwise terms to fixed neighbours.
    free : ndarray of int
        Indices (into ``energy``) of the free nodes.
    constant : float
        Score of the fixed nodes among themselves, so that for a
        single-label ``Y`` agreeing with ``fixed_labels``
        ``energy.score(Y) == constant + reduced.score(Y[free])``.
    """
    fl = np.asarray(fixed_labels, dtype=np.intp).ravel()
    n, K = energy.unary.shape
    if fl.shape != (n,):
        raise ValueError(f"fixed_labels must have shape ({n},)")
    if np.any(fl >= K):
        raise ValueError("fixed_labels contains a class >= n_classes")
    U, e, P = energy.unary, energy.edges, energy.pairwise
    fixed = fl >= 0
    free = np.flatnonzero(~fixed)
    new = np.full(n, -1, dtype=np.intp)
    new[free] = np.arange(len(free))
    const = float(U[fixed, fl[fixed]].sum())
    unary = U[free].copy()
    i, j = e[:, 0], e[:, 1]
    fi, fj = fixed[i], fixed[j]
    both = fi & fj
    const += float(P[both, fl[i[both]], fl[j[both]]].sum())
    m = ~fi & fj  # free i, fixed j: row of P at j's class
    np.add.at(unary, new[i[m]], P[m, :, fl[j[m]]])
    m = fi & ~fj  # fixed i, free j
    np.add.at(unary, new[j[m]], P[m, fl[i[m]], :])
    m = ~fi & ~fj
    reduced = Energy(unary, new[e[m]], P[m])
    return reduced, free, const


def icm(energy, labels, max_sweeps=20):
    """Iterated conditional modes on the single-label (sum-to-one) problem.

    Nodes are visited in index order; a node moves to the class maximising
    its local score only on a strict improvement, so the score never
    decreases and the loop cannot cycle.  The local scores of all nodes are
    kept up to date as labels change, so a pass goes straight from one node
    that improves to the next.

    Parameters
    ----------
    energy : Energy
        Problem to maximise (made canonical internally).
    labels : array-like of shape (n_nodes,)
        Starting classes; -1 entries start at the unary argmax.
    max_sweeps : int, default 20
        Maximum number of passes over all nodes; stops earlier at a local
        optimum (a pass without change).

    Returns
    -------
    ndarray of shape (n_nodes,)
        The improved labels.
    """
    canon = energy.canonical()
    U = canon.unary
    n, K = U.shape
    lab = np.array(labels, dtype=np.intp).ravel()
    if lab.shape != (n,):
        raise ValueError(f"labels must have shape ({n},)")
    if n == 0 or K == 0:
        return lab
    if lab.max() >= K or lab.min() < -1:
        raise ValueError(f"labels must lie in -1..{K - 1} (-1: start at the unary argmax)")
    missing = lab < 0
    lab[missing] = np.argmax(U[missing], axis=1)
    if max_sweeps < 1:
        return lab
    if use_compiled():
        return _graphcut.icm(U, canon.edges, canon.pairwise, lab,
                             int(max_sweeps)).astype(np.intp, copy=False)
    return _icm_py(canon, lab, max_sweeps)


def _icm_py(canon, lab, max_sweeps):
    """The numpy reference of :func:`icm` from full starting labels (changed in place)."""
    U = canon.unary
    n = len(U)
    e, P = canon.edges, canon.pairwise
    # D[r]: the scores of node src[r] against its neighbour dst[r], both directions
    D = np.concatenate([P, P.transpose(0, 2, 1)])
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    # the rows in which each node is the neighbour, to update the others' local scores
    by_dst = np.argsort(dst, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(dst, minlength=n))])
    local = U.copy()
    np.add.at(local, src, D[np.arange(len(D)), :, lab[dst]])
    ar = np.arange(n)
    best = np.argmax(local, axis=1)

    def improves(nodes):
        cur = local[nodes, lab[nodes]]
        return local[nodes, best[nodes]] > cur + 1e-12 * np.maximum(1.0, np.abs(cur))

    better = improves(ar)
    # the sweeps in index order, jumping from one node that improves to the next:
    # the same visits as looping over every node, with the local scores kept up to date
    sweeps, pos, changed = 0, 0, False
    while True:
        nxt = np.flatnonzero(better[pos:])
        if not len(nxt):
            sweeps += 1
            if not changed or sweeps >= max_sweeps:
                break
            pos, changed = 0, False
            continue
        i = pos + int(nxt[0])
        rows = by_dst[ptr[i] : ptr[i + 1]]
        nbrs = src[rows]  # each once: a canonical energy has one edge per pair, no loops
        local[nbrs] += D[rows, :, best[i]] - D[rows, :, lab[i]]
        lab[i] = best[i]
        touched = np.append(nbrs, i)
        best[touched] = np.argmax(local[touched], axis=1)
        better[touched] = improves(touched)
        pos, changed = i + 1, True
    return lab


def _move_alive(u, q, i, j, sum_i, sum_j, alive, max_rounds=10):
    """Switches an expansion move can leave off, for every class at once.

    Switching node ``x`` on gains at most ``u[x]`` plus the positive pairwise
    terms ``q`` to partners still in play; where that is <= 0, off is as good
    (``fix_dominated`` for binary problems), which can take more partners
    out.  ``u`` is (n, K), ``q`` (E, K), ``alive`` (n, K) the switches
    considered; returns the ones left.
    """
    qp = np.maximum(q, 0.0)
    for _ in range(max_rounds):
        gain = u + sum_i @ (qp * alive[j]) + sum_j @ (qp * alive[i])
        dead = alive & (gain <= 0)
        if not dead.any():
            break
        alive = alive & ~dead
    return alive


def expansion(energy, labels, max_sweeps=5, max_enumeration=0):
    """Alpha-expansion with QPBO moves (fusion moves) on the single-label problem.

    For every class ``a`` in turn, every node may switch from its current
    class to ``a``: a binary problem over the nodes, solved by roof duality.
    Its persistent switches are applied and the others left (a fusion move,
    Lempitsky et al. 2010), and a move is kept only if it raises the score,
    so the score never decreases.  Unlike ICM, a move changes many nodes at
    once, which lets labels of an object change together.

    Switches that cannot gain, whatever their neighbours do, are left off
    before any max flow (on the Cornell home scenes about three moves in
    four then have nothing left to decide), and the moves of all classes
    are set up at once, again only after a move that changed the labels.

    Parameters
    ----------
    energy : Energy
        Problem to maximise (made canonical internally).
    labels : array-like of shape (n_nodes,)
        Starting classes (all in ``0..K-1``).
    max_sweeps : int, default 5
        Passes over all classes; stops after a pass without improvement.
    max_enumeration : int, default 0
        A move whose ``m`` open switches have ``2**m <= max_enumeration``
        joint assignments is solved exactly by enumeration instead of roof
        duality (cheaper at up to about ten switches).  The default keeps
        roof duality for every move: exact moves lead elsewhere, and
        ``qpbo_complete`` (the learner's first oracle) keeps its labellings.

    Returns
    -------
    ndarray of shape (n_nodes,)
    """
    canon = energy.canonical()
    U, e, P = canon.unary, canon.edges, canon.pairwise
    n, K = U.shape
    lab = np.array(labels, dtype=np.intp).ravel()
    if lab.shape != (n,) or np.any(lab < 0) or np.any(lab >= K):
        raise ValueError(f"labels must be {n} classes in 0..{K - 1}")
    if n == 0 or len(e) == 0:
        return np.argmax(U, axis=1) if n else lab
    if use_compiled():
        return _graphcut.expansion(U, e, P, lab, int(max_sweeps),
                                   int(max_enumeration)).astype(np.intp, copy=False)
    return _expansion_py(canon, lab, max_sweeps, max_enumeration)


def _expansion_py(canon, lab, max_sweeps=5, max_enumeration=0):
    """The numpy reference of :func:`expansion` (canonical energy, at least one edge)."""
    U, e, P = canon.unary, canon.edges, canon.pairwise
    n, K = U.shape
    i, j = e[:, 0], e[:, 1]
    E = len(e)
    ar, arn, ones = np.arange(E), np.arange(n), np.ones(E)
    sum_i = sp.csr_array((ones, (i, ar)), shape=(n, E))  # edge terms onto their nodes
    sum_j = sp.csr_array((ones, (j, ar)), shape=(n, E))
    D = np.einsum("ekk->ek", P)  # both nodes at a
    best = canon.score(lab)

    def moves():
        # x_i = 1: node i switches to a.  Pairwise score as a function of
        # (x_i, x_j): A + (C - A) x_i + (B - A) x_j + (A - B - C + D) x_i x_j
        A = P[ar, lab[i], lab[j]][:, None]
        B = P[ar, lab[i], :]
        C = P[ar, :, lab[j]]
        u = U - U[arn, lab][:, None] + sum_i @ (C - A) + sum_j @ (B - A)
        q = A - B - C + D
        # a node already at a has nothing to switch (its u and q are 0)
        alive = _move_alive(u, q, i, j, sum_i, sum_j, lab[:, None] != np.arange(K))
        return u, q, alive

    for _ in range(int(max_sweeps)):
        improved = False
        u, q, alive = moves()
        for a in range(K):
            live = alive[:, a]
            if not live.any():
                continue
            inner = live[i] & live[j]
            x = np.zeros(n, dtype=bool)
            if inner.any():
                new_id = np.cumsum(live) - 1
                m = int(live.sum())
                if 2**m <= max_enumeration:
                    # off = class 0, on = class 1 of a two-class energy
                    un = np.zeros((m, 2))
                    un[:, 1] = u[live, a]
                    pw = np.zeros((int(inner.sum()), 2, 2))
                    pw[:, 1, 1] = q[inner, a]
                    x[live] = _enumerate(Energy(un, new_id[e[inner]], pw)) == 1
                else:
                    move = Energy(u[live, a, None], new_id[e[inner]], q[inner, a, None, None])
                    x[live] = _roof_duality_py(move)[0][:, 0] == 1.0
            else:
                x[live] = True  # on their own: each gains u > 0
            if not x.any():  # roof duality switched nobody: nothing to score
                continue
            new = np.where(x, a, lab)
            val = canon.score(new)
            if val > best + 1e-12 * max(1.0, abs(best)):
                lab, best, improved = new, val, True
                if a + 1 < K:
                    u, q, alive = moves()
        if not improved:
            break
    return lab


def _enumerate(energy):
    """Exact single-label optimum of a small energy by vectorised enumeration."""
    n, K = energy.unary.shape
    e, P, U = energy.edges, energy.pairwise, energy.unary
    total = K**n
    best_val, best = -np.inf, None
    # Chunks keep the (assignments x edges) index arrays around 1M entries.
    chunk = max(1, (1 << 20) // max(1, len(e), n))
    for start in range(0, total, chunk):
        codes = np.arange(start, min(total, start + chunk))
        combos = np.stack(np.unravel_index(codes, (K,) * n), axis=1)
        vals = U[np.arange(n), combos].sum(axis=1)
        if len(e):
            vals = vals + P[
                np.arange(len(e)), combos[:, e[:, 0]], combos[:, e[:, 1]]
            ].sum(axis=1)
        k = int(np.argmax(vals))
        if vals[k] > best_val:
            best_val, best = vals[k], combos[k]
    return best


def solve_qpbo_complete(energy, *, exact_solver=None, max_enumeration=100000, mplp_iter=0):
    """Single-label assignment of every node from QPBO plus exact completion.

    Nodes whose QPBO row is a single persistent 1 keep that class.  The
    remaining nodes are solved with the sum-to-one constraint, conditioned on
    the kept ones (:func:`condition`), per connected component of the
    reduced problem: by exhaustive enumeration when ``K**size <=
    max_enumeration``, else by ``exact_solver`` if given, else by ICM from
    the unary argmax and then :func:`expansion`.  Without an exact solver,
    expansion moves over all nodes follow; ICM polishes the result (strict
    improvements only).

    Parameters
    ----------
    energy : Energy
        Problem to maximise.
    exact_solver : callable, optional
        ``exact_solver(reduced_energy) -> InferenceResult`` for components
        too large to enumerate; its ``labels`` are used (they must label
        every node).
    max_enumeration : int, default 100000
        Largest number of joint assignments enumerated for one component.
    mplp_iter : int, default 0
        If positive, also run that many sweeps of MPLP message passing
        (compiled, :func:`~sklearn_scenecrf.inference._graphcut.mplp_decode`, where numba
        is there, else :func:`~sklearn_scenecrf.inference.mplp`), polish the argmax of
        its beliefs by ICM and expansion moves, and keep the better of the two
        labellings.  Graph cut and expansion often stop at a local optimum on
        loss-augmented energies; on the Cornell home scenes 30 sweeps found
        the exact optimum on 16 of 28 scenes instead of 6.

    Returns
    -------
    InferenceResult
        Integral one-hot ``Y``, ``labels`` (no -1), ``objective`` its score,
        ``Z`` None, ``optimal`` True only when provably optimal for the
        sum-to-one problem (QPBO alone gave a complete one-hot labelling, or
        no node was kept from QPBO and every component was solved exactly).
        ``info``: ``n_fixed_by_qpbo``, ``n_enumerated``, ``n_exact_solver``,
        ``n_icm`` (nodes completed each way), ``n_components``,
        ``n_changed_by_polish``, ``qpbo`` (the info of :func:`solve_qpbo`),
        ``seconds``.
    """
    if not isinstance(max_enumeration, (int, np.integer)) or max_enumeration < 1:
        raise ValueError(f"max_enumeration must be an int >= 1, got {max_enumeration!r}")
    if not isinstance(mplp_iter, (int, np.integer)) or mplp_iter < 0:
        raise ValueError(f"mplp_iter must be an int >= 0, got {mplp_iter!r}")
    t0 = time.perf_counter()
    canon = energy.canonical()
    n, K = canon.unary.shape
    res = solve_qpbo(canon)
    labels = res.labels.copy()
    fixed = labels >= 0
    info = {
        "n_fixed_by_qpbo": int(fixed.sum()),
        "n_enumerated": 0,
        "n_exact_solver": 0,
        "n_icm": 0,
        "n_components": 0,
    }
    all_exact = True
    if K and not fixed.all():
        reduced, free, _ = condition(canon, labels)
        red = reduced.canonical()
        # Edges with only zero scores do not couple their nodes.
        coupled = np.any(red.pairwise != 0, axis=(1, 2))
        ce, cp = red.edges[coupled], red.pairwise[coupled]
        m = len(free)
        adj = sp.csr_array((np.ones(len(ce)), (ce[:, 0], ce[:, 1])), shape=(m, m))
        n_comp, comp = connected_components(adj, directed=False)
        info["n_components"] = int(n_comp)
        node_order = np.argsort(comp, kind="stable")
        node_ptr = np.concatenate([[0], np.cumsum(np.bincount(comp, minlength=n_comp))])
        ecomp = comp[ce[:, 0]] if len(ce) else np.zeros(0, dtype=np.intp)
        edge_order = np.argsort(ecomp, kind="stable")
        edge_ptr = np.concatenate(
            [[0], np.cumsum(np.bincount(ecomp, minlength=n_comp))]
        )
        local = np.empty(m, dtype=np.intp)
        local[node_order] = np.arange(m) - np.repeat(node_ptr[:-1], np.diff(node_ptr))
        sub_labels = np.empty(m, dtype=np.intp)
        for q in range(n_comp):
            nodes = node_order[node_ptr[q] : node_ptr[q + 1]]
            es = edge_order[edge_ptr[q] : edge_ptr[q + 1]]
            sub = Energy(red.unary[nodes], local[ce[es]], cp[es])
            size = len(nodes)
            if K**size <= max_enumeration:
                sub_labels[nodes] = _enumerate(sub)
                info["n_enumerated"] += size
            elif exact_solver is not None:
                out = exact_solver(sub)
                lab = np.asarray(out.labels, dtype=np.intp).ravel()
                if lab.shape != (size,) or np.any(lab < 0) or np.any(lab >= K):
                    raise ValueError("exact_solver must label every node")
                sub_labels[nodes] = lab
                info["n_exact_solver"] += size
                all_exact &= bool(getattr(out, "optimal", False))
            else:
                start = icm(sub, np.argmax(sub.unary, axis=1))
                sub_labels[nodes] = expansion(sub, start)
                info["n_icm"] += size
                all_exact = False
        labels[free] = sub_labels
    before = labels.copy()
    if K:
        if not all_exact:
            labels = expansion(canon, labels)
        labels = icm(canon, labels, max_sweeps=_ICM_POLISH_SWEEPS)
    info["n_changed_by_polish"] = int(np.count_nonzero(labels != before))
    info["mplp_won"] = False
    if K and mplp_iter > 0 and len(canon.edges) and not (res.optimal and fixed.all()):
        if use_compiled():  # the same dual, compiled (edge after edge), decoded by ICM
            from ._graphcut import mplp_decode

            start = mplp_decode(canon.unary, canon.edges, canon.pairwise,
                                max_sweeps=mplp_iter)[0]
        else:
            from ._message_passing import mplp

            start = mplp(canon, max_iter=mplp_iter, tol=0).labels
        other = expansion(canon, icm(canon, start))
        if canon.score(other) > canon.score(labels):
            labels, info["mplp_won"] = other, True
    Y = canon.as_indicator(labels)
    qpbo_exact = res.optimal and bool(fixed.all())
    optimal = bool(K) and (qpbo_exact or (not fixed.any() and all_exact))
    info["qpbo"] = res.info
    info["seconds"] = time.perf_counter() - t0
    return InferenceResult(
        Y=Y,
        labels=labels,
        objective=canon.score(labels),
        Z=None,
        optimal=bool(optimal),
        info=info,
    )


# moves of up to ten open switches enumerated: a third faster on the Cornell
# home scenes than roof duality for every move, the same scores there
_EXPANSION_ENUMERATION = 2**10


def solve_expansion(energy, *, multilabel=False, time_limit=None):
    """Alpha-expansion from ICM's labelling, polished by ICM: graph cut for every segment.

    Moves change many segments at once, so they can leave local optima of
    ICM; a final ICM pass makes the result one of its fixed points too.  With
    numba the three steps run in one compiled call
    (:func:`~sklearn_scenecrf.inference._graphcut.expansion_inference`), the same
    labels as the chain of :func:`~sklearn_scenecrf.inference.icm` and
    :func:`~sklearn_scenecrf.inference.expansion` below.
    """
    from ._graphcut import expansion_inference

    if multilabel:
        raise ValueError("expansion is for single-label mode; use 'qpbo' or 'mip'")
    t0 = time.perf_counter()
    canon = energy.canonical()
    n, K = canon.unary.shape
    labels = np.full(n, -1)  # ICM starts such nodes at the unary argmax
    if K and use_compiled():
        labels = expansion_inference(canon.unary, canon.edges, canon.pairwise,
                                     _EXPANSION_ENUMERATION).astype(np.intp, copy=False)
    elif K:
        start = icm(canon, labels)
        labels = expansion(canon, start, max_enumeration=_EXPANSION_ENUMERATION)
        if not np.array_equal(labels, start):  # else already ICM's fixed point
            labels = icm(canon, labels)
    Y = canon.as_indicator(labels)
    return InferenceResult(Y=Y, labels=labels, objective=energy.score(Y),
                           optimal=bool(K) and not len(canon.edges),
                           info={"seconds": time.perf_counter() - t0})
