"""Compiled graph-cut kernels: max flow, roof duality, ICM and alpha-expansion.

The loss-augmented inference of learning solves thousands of small problems,
on which building SciPy sparse matrices and calling
:func:`scipy.sparse.csgraph.maximum_flow` costs far more than the flow
itself.  The kernels here do the same computations as the reference
implementations of :mod:`sklearn_scenecrf.inference` in numba-compiled loops over
plain arrays:

* :func:`_maxflow`: Dinic's algorithm on ``int64`` capacities over arc arrays
  sorted by (tail, head), each arc paired with its reverse;
* :func:`_roof_dual_core`: the doubled graph of Kolmogorov & Rother (2007)
  built directly in arrays, its max flow, the nodes reachable from the
  source in the residual graph (strong persistencies) and an iterative
  Tarjan search for its strongly connected components, numbered in
  reverse topological order (weak persistencies); ``solve_qpbo`` and the
  expansion moves, whose weak persistencies are those of the reference;
* :func:`_solve_roof_dual_kernel`: all of ``qpbo.solve_roof_dual`` (the
  learner's oracle) in one call: ``fix_dominated``, the posiform of what is
  left (its sums in numpy's order, so the same integer graph), a maximum
  preflow by highest-label push-relabel (:func:`_push_relabel`, several
  times faster than Dinic on these graphs), the strong persistencies from
  the nodes that reach the sink, the components of the residual graph left
  between the others, and the LP value;
* :func:`_icm_kernel` and :func:`_expansion_kernel`: the same visiting
  order, strict-improvement tests and tie breaking as
  :func:`~sklearn_scenecrf.inference.icm` and
  :func:`~sklearn_scenecrf.inference.expansion`, each expansion move solved by
  :func:`_roof_dual_core` (or by enumeration when small);
* :func:`expansion_inference`: ICM from the unary argmax, expansion moves,
  ICM again, in one call (the ``"expansion"`` backend).

numba is optional and imported on first use only (:func:`_load`), so that
importing :mod:`sklearn_scenecrf.inference` costs no numba import: without it
:data:`NUMBA_AVAILABLE` is False and :mod:`~sklearn_scenecrf.inference` runs its
pure-Python reference instead, with one :class:`CompiledKernelWarning` per
process.  Kernels are compiled on first use and cached on disk
(``cache=True``), so later processes load them.

Every array handed to a kernel is ``float64`` (scores) or ``int64``
(indices), and the arc work space of :func:`_solve_roof_dual_kernel`
``int32``, which keeps one specialisation per kernel.
"""

import threading
import warnings

import numpy as np

from ..utils._numba import import_numba

# numba is imported, and the kernels below made numba functions, on first
# use (:func:`_load`): importing this module (and sklearn_scenecrf.qpbo)
# costs no numba import and no cache load
__all__ = ["NUMBA_AVAILABLE", "CompiledKernelWarning", "expansion_inference", "mplp_decode",  # noqa: F822
           "mplp_triangles", "TriangleMessages", "compiled_icm", "compiled_expansion"]

# the capacity limit of the reference (scipy's int32 max flow): the same
# integer scaling keeps both on the same rounded energy
_INT_CAPACITY_MAX = float(np.iinfo(np.int32).max)
_REL_TOL = 1e-12  # strict improvement, as in qpbo.icm / qpbo.expansion


class CompiledKernelWarning(UserWarning):
    """numba is missing: the slower pure-Python graph-cut reference is used.

    Issued once per process, on the first inference that would have run a
    compiled kernel of :mod:`sklearn_scenecrf.inference._graphcut`.
    """


_warned = False


def warn_missing_numba():
    """Issue the :class:`CompiledKernelWarning` once per process."""
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(
            "numba is not installed: sklearn_scenecrf runs its pure-Python reference "
            "graph-cut inference (QPBO, ICM, alpha-expansion), which is several times "
            "slower; install numba for the compiled kernels",
            CompiledKernelWarning, stacklevel=3)


_lock = threading.Lock()
_KERNELS = {}  # name -> (Python function, extra numba options), in definition order
_loaded = False


def __getattr__(name):
    # NUMBA_AVAILABLE: whether numba imports, i.e. whether the compiled kernels
    # can run; looked up (and numba imported) on first access only
    if name == "NUMBA_AVAILABLE":
        available = import_numba() is not None
        globals()["NUMBA_AVAILABLE"] = available  # later lookups skip this function
        return available
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def njit(f=None, **options):
    """Mark ``f`` as a kernel: a numba function (``cache=True, nogil=True``) from first use.

    Until :func:`_load` runs, the module holds the Python function itself.
    """
    def mark(f):
        _KERNELS[f.__name__] = (f, options)
        return f
    return mark if f is None else mark(f)


def _load():
    """Import numba and replace every kernel of the module by its numba function.

    All at once, before any compiles, so that kernels calling kernels see
    numba functions.  Without numba the Python functions stay (the entry
    points then run as plain, slow Python).  Returns whether numba is there.
    """
    global _loaded
    if _loaded:
        return import_numba() is not None
    with _lock:
        if not _loaded:
            numba = import_numba()
            if numba is not None:
                g = globals()
                for name, (f, options) in _KERNELS.items():
                    g[name] = numba.njit(cache=True, nogil=True, **options)(f)
            _loaded = True
    return import_numba() is not None


# --------------------------------------------------------------------------
# max flow
# --------------------------------------------------------------------------


@njit
def _arc_arrays(M, tails, heads, caps):
    """Arcs plus their (zero) reverses, sorted by (tail, head), as CSR arrays.

    Returns ``ptr`` (M + 1), ``head``, ``res`` (residual capacities) and
    ``rev`` (index of the reverse arc).  Two stable counting sorts (by head,
    then by tail) give the order of scipy's sorted CSR, which is the order
    the searches below visit arcs in.  Requires no parallel arcs and no node
    pair with arcs both ways (true of the doubled graph).
    """
    A = len(tails)
    A2 = 2 * A
    t_all = np.empty(A2, np.int64)
    h_all = np.empty(A2, np.int64)
    t_all[:A] = tails
    t_all[A:] = heads
    h_all[:A] = heads
    h_all[A:] = tails
    # counting sort by head
    cnt = np.zeros(M + 1, np.int64)
    for k in range(A2):
        cnt[h_all[k] + 1] += 1
    for v in range(M):
        cnt[v + 1] += cnt[v]
    by_head = np.empty(A2, np.int64)
    for k in range(A2):
        h = h_all[k]
        by_head[cnt[h]] = k
        cnt[h] += 1
    # stable counting sort by tail
    ptr = np.zeros(M + 1, np.int64)
    for k in range(A2):
        ptr[t_all[k] + 1] += 1
    for v in range(M):
        ptr[v + 1] += ptr[v]
    fill = ptr[:-1].copy()
    pos = np.empty(A2, np.int64)  # sorted position of every original arc
    for q in range(A2):
        k = by_head[q]
        tl = t_all[k]
        pos[k] = fill[tl]
        fill[tl] += 1
    head = np.empty(A2, np.int64)
    res = np.zeros(A2, np.int64)
    rev = np.empty(A2, np.int64)
    for k in range(A):
        p, r = pos[k], pos[A + k]
        head[p] = heads[k]
        head[r] = tails[k]
        res[p] = caps[k]
        rev[p] = r
        rev[r] = p
    return ptr, head, res, rev


@njit
def _maxflow(M, s, t, ptr, head, res, rev):
    """Dinic's max flow from ``s`` to ``t``; ``res`` becomes the residual capacities.

    Blocking flows on BFS level graphs, each found by an iterative
    depth-first search with current-arc pointers.  Returns the flow value.
    """
    level = np.empty(M, np.int64)
    queue = np.empty(M, np.int64)
    it = np.empty(M, np.int64)
    path = np.empty(M, np.int64)  # arcs of the current path
    flow = 0
    while True:
        level[:] = -1
        level[s] = 0
        queue[0] = s
        qh, qt = 0, 1
        while qh < qt:
            u = queue[qh]
            qh += 1
            if level[t] >= 0 and level[u] >= level[t]:
                break  # nodes past t's level are not on shortest paths
            for a in range(ptr[u], ptr[u + 1]):
                v = head[a]
                if res[a] > 0 and level[v] < 0:
                    level[v] = level[u] + 1
                    queue[qt] = v
                    qt += 1
        if level[t] < 0:
            return flow
        lt = level[t]
        for v in range(M):
            it[v] = ptr[v]
        depth = 0
        u = s
        while True:
            if u == t:
                b = res[path[0]]
                for d in range(1, depth):
                    if res[path[d]] < b:
                        b = res[path[d]]
                first = -1
                for d in range(depth):
                    a = path[d]
                    res[a] -= b
                    res[rev[a]] += b
                    if first < 0 and res[a] == 0:
                        first = d
                flow += b
                # retreat to the tail of the first saturated arc
                depth = first
                u = s if first == 0 else head[path[first - 1]]
                continue
            advanced = False
            while it[u] < ptr[u + 1]:
                a = it[u]
                v = head[a]
                if res[a] > 0 and level[v] == level[u] + 1 and (level[v] < lt or v == t):
                    path[depth] = a
                    depth += 1
                    u = v
                    advanced = True
                    break
                it[u] += 1
            if not advanced:
                if u == s:
                    break
                level[u] = -1  # dead end for this phase
                depth -= 1
                u = s if depth == 0 else head[path[depth - 1]]
                it[u] += 1


@njit
def _reachable(M, s, ptr, head, res):
    """Nodes reachable from ``s`` over arcs with residual capacity."""
    seen = np.zeros(M, np.bool_)
    queue = np.empty(M, np.int64)
    seen[s] = True
    queue[0] = s
    qh, qt = 0, 1
    while qh < qt:
        u = queue[qh]
        qh += 1
        for a in range(ptr[u], ptr[u + 1]):
            v = head[a]
            if res[a] > 0 and not seen[v]:
                seen[v] = True
                queue[qt] = v
                qt += 1
    return seen


@njit
def _scc(M, ptr, head, res):
    """Tarjan's strongly connected components over the arcs with residual capacity.

    Iterative; roots in node order, the arcs of a node from the last to the
    first (the order in which scipy's stack-based ``connected_components``
    explores them, so that both number the components alike on the same
    residual graph).  Components are numbered in the order they complete, so
    every arc goes from a component to one of equal or lower number (reverse
    topological order).
    """
    index = np.full(M, -1, np.int64)
    low = np.empty(M, np.int64)
    comp = np.full(M, -1, np.int64)
    onstack = np.zeros(M, np.bool_)
    stack = np.empty(M, np.int64)
    cs_node = np.empty(M, np.int64)
    cs_arc = np.empty(M, np.int64)
    counter = 0
    n_comp = 0
    sp = 0
    for r in range(M):
        if index[r] >= 0:
            continue
        index[r] = counter
        low[r] = counter
        counter += 1
        stack[sp] = r
        sp += 1
        onstack[r] = True
        cs_node[0] = r
        cs_arc[0] = ptr[r + 1] - 1
        depth = 1
        while depth > 0:
            v = cs_node[depth - 1]
            a = cs_arc[depth - 1]
            if a >= ptr[v]:
                cs_arc[depth - 1] = a - 1
                if res[a] > 0:
                    w = head[a]
                    if index[w] < 0:
                        index[w] = counter
                        low[w] = counter
                        counter += 1
                        stack[sp] = w
                        sp += 1
                        onstack[w] = True
                        cs_node[depth] = w
                        cs_arc[depth] = ptr[w + 1] - 1
                        depth += 1
                    elif onstack[w] and index[w] < low[v]:
                        low[v] = index[w]
            else:
                if low[v] == index[v]:
                    while True:
                        sp -= 1
                        w = stack[sp]
                        onstack[w] = False
                        comp[w] = n_comp
                        if w == v:
                            break
                    n_comp += 1
                depth -= 1
                if depth > 0:
                    u = cs_node[depth - 1]
                    if low[v] < low[u]:
                        low[u] = low[v]
    return comp


# --------------------------------------------------------------------------
# roof duality
# --------------------------------------------------------------------------


@njit
def _default_scale(max_coef):
    """As ``qpbo._default_scale``: largest power of two keeping capacities in int32."""
    if max_coef <= 0:
        return 1.0
    return 2.0 ** np.floor(np.log2(_INT_CAPACITY_MAX / max_coef))


@njit
def _roof_dual_core(K, ei, ej, w, c, scale, resolve_weak):
    """Roof duality of a posiform: the persistencies of ``qpbo._roof_duality``.

    Parameters
    ----------
    K : int
        Classes per node; variable ``a = i*K + l``.
    ei, ej : int64 arrays (E,)
        Canonical edges.
    w : float64 array (E*K*K,)
        Pairwise coefficients of ``x_a x_b`` (``qpbo._posiform``), raveled.
    c : float64 array (N,)
        Unary coefficients after the posiform's moves.
    scale : float
        Integer scaling (checked for overflow by the caller).
    resolve_weak : bool

    Returns
    -------
    y : float64 array (N,)
        0, 1 or 0.5 (unlabelled).
    n_strong : int
    flow_value : int
    const_int : float
        The posiform's constant in the integer units of the graph.
    """
    N_all = len(c)
    KK = K * K
    n_terms = 0
    for q in range(len(w)):
        if w[q] != 0.0 and np.rint(abs(w[q]) * scale) > 0:
            n_terms += 1
    ta = np.empty(n_terms, np.int64)
    tb = np.empty(n_terms, np.int64)
    tcap = np.empty(n_terms, np.int64)
    tpos = np.empty(n_terms, np.bool_)
    inside = np.zeros(N_all, np.bool_)
    cap_c = np.empty(N_all, np.int64)
    const_int = 0.0
    for v in range(N_all):
        cc = np.rint(abs(c[v]) * scale)
        cap_c[v] = np.int64(cc)
        if cc == 0:
            inside[v] = True  # no arc at all: left to the components
        if c[v] < 0:
            const_int -= cc
    p = 0
    for q in range(len(w)):
        if w[q] == 0.0:
            continue
        cap = np.rint(abs(w[q]) * scale)
        if cap > 0:
            e = q // KK
            lk = q - e * KK
            l = lk // K
            k = lk - l * K
            ta[p] = ei[e] * K + l
            tb[p] = ej[e] * K + k
            tcap[p] = np.int64(cap)
            tpos[p] = w[q] > 0
            inside[ta[p]] = True
            inside[tb[p]] = True
            p += 1
    # variables in no term with a nonzero unary are decided by their sign
    new = np.full(N_all, -1, np.int64)
    N = 0
    for v in range(N_all):
        if inside[v]:
            new[v] = N
            N += 1
    y_all = np.empty(N_all, np.float64)
    for v in range(N_all):
        y_all[v] = 1.0 if c[v] < 0 else 0.0
    if N == 0:
        return y_all, N_all, 0, const_int
    M = 2 * N + 2
    s, t = 2 * N, 2 * N + 1
    n_unary = 0
    for v in range(N_all):
        if inside[v] and cap_c[v] > 0:
            n_unary += 1
    A = 2 * n_terms + 2 * n_unary
    tails = np.empty(A, np.int64)
    heads = np.empty(A, np.int64)
    caps = np.empty(A, np.int64)
    # the arcs of qpbo._build_graph (its docstring explains them)
    for p in range(n_terms):
        a, b = new[ta[p]], new[tb[p]]
        tails[p] = N + a
        heads[p] = b if tpos[p] else N + b
        tails[n_terms + p] = N + b if tpos[p] else b
        heads[n_terms + p] = a
        caps[p] = tcap[p]
        caps[n_terms + p] = tcap[p]
    q = 2 * n_terms
    for v in range(N_all):
        if inside[v] and cap_c[v] > 0:
            nv = new[v]
            neg = c[v] < 0
            tails[q] = s
            heads[q] = N + nv if neg else nv
            tails[q + 1] = nv if neg else N + nv
            heads[q + 1] = t
            caps[q] = cap_c[v]
            caps[q + 1] = cap_c[v]
            q += 2
    ptr, head, res, rev = _arc_arrays(M, tails, heads, caps)
    flow = _maxflow(M, s, t, ptr, head, res, rev)
    reach = _reachable(M, s, ptr, head, res)
    comp = _scc(M, ptr, head, res) if resolve_weak else np.zeros(M, np.int64)
    n_strong = N_all - N
    for v in range(N_all):
        nv = new[v]
        if nv < 0:
            continue
        if reach[nv]:
            y_all[v] = 0.0
            n_strong += 1
        elif reach[N + nv]:
            y_all[v] = 1.0
            n_strong += 1
        elif resolve_weak and comp[nv] < comp[N + nv]:
            y_all[v] = 0.0
        elif resolve_weak and comp[nv] > comp[N + nv]:
            y_all[v] = 1.0
        else:
            y_all[v] = 0.5
    return y_all, n_strong, flow, const_int


# --------------------------------------------------------------------------
# the learner's roof dual: fix_dominated, posiform, push-relabel, LP value
# --------------------------------------------------------------------------

_EPS = np.finfo(np.float64).eps


@njit
def _pairwise_block(x, start, n):
    """numpy's pairwise summation of ``x[start:start + n]`` for ``n <= 128``."""
    if n < 8:
        r = 0.0
        for i in range(n):
            r += x[start + i]
        return r
    r0, r1, r2, r3 = x[start], x[start + 1], x[start + 2], x[start + 3]
    r4, r5, r6, r7 = x[start + 4], x[start + 5], x[start + 6], x[start + 7]
    i = 8
    while i < n - n % 8:
        q = start + i
        r0 += x[q]
        r1 += x[q + 1]
        r2 += x[q + 2]
        r3 += x[q + 3]
        r4 += x[q + 4]
        r5 += x[q + 5]
        r6 += x[q + 6]
        r7 += x[q + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += x[start + i]
        i += 1
    return res


@njit
def _pairwise_sum(x, n):
    """``x[:n].sum()`` added in numpy's pairwise order, bit for bit.

    numpy splits a sum of more than 128 terms in two halves (the first a
    multiple of 8 long) and adds their sums; the recursion is unrolled on
    an explicit stack here.
    """
    if n <= 128:
        return _pairwise_block(x, 0, n)
    starts = np.empty(64, np.int64)
    sizes = np.empty(64, np.int64)
    stage = np.zeros(64, np.int64)
    left = np.empty(64)
    starts[0], sizes[0] = 0, n
    depth = 1
    result = 0.0
    while depth > 0:
        f = depth - 1
        m = sizes[f]
        if m <= 128 or stage[f] == 2:
            if m <= 128:
                value = _pairwise_block(x, starts[f], m)
            else:
                value = left[f] + result
            depth -= 1
            result = value
            if depth > 0:
                g = depth - 1
                if stage[g] == 1:
                    left[g] = result
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if stage[f] == 0:
            stage[f] = 1
            starts[depth], sizes[depth], stage[depth] = starts[f], n2, 0
        else:
            stage[f] = 2
            starts[depth], sizes[depth], stage[depth] = starts[f] + n2, m - n2, 0
        depth += 1
    return result


@njit(fastmath={"reassoc", "contract"})
def _fix_dominated_kernel(U, ei, ej, P, alive):
    """``qpbo.fix_dominated`` on flat arrays: ``alive`` (n*K) is cleared where fixed at 0.

    Each indicator's bound on its gain (unary plus the positive pairwise
    scores to partners alive) is updated as partners die, round by round as
    the reference (at most 10 rounds, all of a round's tests on the gains
    at its start).  Returns whether some test was too close to 0 to be sure
    of the reference's sign (its sums run in another order): the caller then
    takes the reference's mask.
    """
    n, K = U.shape
    N = n * K
    E = len(ei)
    u1 = U.reshape(N)
    pos = np.zeros(N)  # the positive pairwise scores to partners alive
    for e in range(E):
        a0 = ei[e] * K
        b0 = ej[e] * K
        for l in range(K):
            r = 0.0
            for k in range(K):
                pp = max(P[e, l, k], 0.0)
                r += pp
                pos[b0 + k] += pp
            pos[a0 + l] += r
    deg = np.zeros(n, np.int64)
    for e in range(E):
        deg[ei[e]] += 1
        deg[ej[e]] += 1
    # every gain (and the reference's) is within 2 * nterm ulps of its
    # terms' absolute sum mag of the exact value
    mag = np.empty(N)
    nterm = np.empty(N)
    for v in range(N):
        mag[v] = abs(u1[v]) + pos[v]
        nterm[v] = 2.0 + K * deg[v // K]
    ptr, edge, side = _incidence(n, ei, ej)
    new = np.empty(N, np.int64)
    ambiguous = False
    for _ in range(10):
        m = 0
        for v in range(N):
            if alive[v]:
                g = u1[v] + pos[v]
                if abs(g) <= 4.0 * _EPS * nterm[v] * mag[v] and mag[v] > 0:
                    ambiguous = True
                if g <= 0:
                    new[m] = v
                    m += 1
        if m == 0:
            break
        work = 0
        for r in range(m):
            alive[new[r]] = False
            work += deg[new[r] // K]
        if work > E * K // 2:
            # many fixed: sum the bounds afresh, over the partners alive
            for v in range(N):
                pos[v] = 0.0
                nterm[v] = 2.0 + K * deg[v // K]
            for e in range(E):
                a0 = ei[e] * K
                b0 = ej[e] * K
                for l in range(K):
                    fa = 1.0 if alive[a0 + l] else 0.0
                    r = 0.0
                    for k in range(K):
                        pp = max(P[e, l, k], 0.0)
                        r += pp * (1.0 if alive[b0 + k] else 0.0)
                        pos[b0 + k] += pp * fa
                    pos[a0 + l] += r
            continue
        # the terms of the newly fixed indicators leave their partners' bounds
        for r in range(m):
            v = new[r]
            x = v // K
            l = v - x * K
            for q in range(ptr[x], ptr[x + 1]):
                e = edge[q]
                if side[q] == 0:  # v is (i, l): its partners are (j, k)
                    b0 = ej[e] * K
                    for k in range(K):
                        pos[b0 + k] -= max(P[e, l, k], 0.0)
                        nterm[b0 + k] += 1.0
                else:
                    a0 = ei[e] * K
                    for k in range(K):
                        pos[a0 + k] -= max(P[e, k, l], 0.0)
                        nterm[a0 + k] += 1.0
    return ambiguous


@njit
def _pr_global_relabel(n, ptr, head, res, rev, rt, d, ex, bnext, bfirst, cnt, q):
    """Exact distances to the sink (``n + 1``: cannot reach it); rebuilds the active buckets.

    A shortest path to the sink has at most ``n`` arcs (through every node),
    so ``n`` is a distance and ``n + 1`` the mark of nodes cut off.

    Returns the highest active label, -1 if none.
    """
    D = n + 1
    for u in range(n):
        d[u] = D
    for k in range(D + 1):
        bfirst[k] = -1
        cnt[k] = 0
    qt = 0
    for u in range(n):
        if rt[u] > 0:
            d[u] = 1
            q[qt] = u
            qt += 1
    qh = 0
    while qh < qt:
        v = q[qh]
        qh += 1
        dv = d[v] + 1
        for a in range(ptr[v], ptr[v + 1]):
            w = head[a]
            if d[w] == D and res[rev[a]] > 0:
                d[w] = dv
                q[qt] = w
                qt += 1
    top = -1
    for u in range(n):
        du = d[u]
        if du < D:
            cnt[du] += 1
            if ex[u] > 0:
                bnext[u] = bfirst[du]
                bfirst[du] = u
                if du > top:
                    top = du
    return top


@njit
def _push_relabel(n, ptr, head, res, rev, src, rt):
    """A maximum preflow by highest-label push-relabel (gap and global relabelling).

    The source and the sink are not nodes: ``src[u]`` is the capacity of
    ``s -> u`` (all of it pushed at the start), ``rt[u]`` that of ``u -> t``
    (left as its residual); ``res`` becomes the residual capacities.  Only
    the first phase runs: the excess left on nodes that cannot reach the
    sink is not returned to the source, which changes no residual arc at a
    node outside the minimal source set, so neither the flow value, nor the
    nodes that reach the sink, nor the residual graph left to the weak
    persistencies.  Returns ``(flow, d)`` with ``d[u] <= n`` exactly where
    ``u`` reaches the sink in the residual graph (``n + 1`` elsewhere).
    """
    d = np.empty(n, np.int64)
    ex = src.copy()
    cur = ptr[:-1].copy()
    bnext = np.empty(n, np.int64)
    D = n + 1  # the label of nodes cut off from the sink
    bfirst = np.empty(D + 1, np.int64)
    cnt = np.zeros(D + 1, np.int64)
    q = np.empty(n, np.int64)
    flow = 0
    for u in range(n):  # s -> u -> t at once
        if ex[u] > 0 and rt[u] > 0:
            b = min(ex[u], rt[u])
            ex[u] -= b
            rt[u] -= b
            flow += b
    for u in range(n):  # s -> u -> v -> t greedily, the most common paths here
        if ex[u] == 0:
            continue
        for a in range(ptr[u], ptr[u + 1]):
            v = head[a]
            if rt[v] > 0 and res[a] > 0:
                b = min(ex[u], res[a], rt[v])
                res[a] -= b
                res[rev[a]] += b
                rt[v] -= b
                ex[u] -= b
                flow += b
                if ex[u] == 0:
                    break
    top = _pr_global_relabel(n, ptr, head, res, rev, rt, d, ex, bnext, bfirst, cnt, q)
    work = 0
    freq = 8 * (6 * n + ptr[n] // 2)  # work between global relabellings
    while top >= 0:
        u = bfirst[top]
        if u < 0:
            top -= 1
            continue
        bfirst[top] = bnext[u]
        if d[u] != top:  # cut off by a gap since it was queued
            continue
        du = top
        if du == 1 and rt[u] > 0:
            b = min(ex[u], rt[u])
            ex[u] -= b
            rt[u] -= b
            flow += b
        while ex[u] > 0:
            a = cur[u]
            end = ptr[u + 1]
            done = False
            while a < end:
                if res[a] > 0:
                    v = head[a]
                    if d[v] == du - 1:
                        b = min(ex[u], res[a])
                        res[a] -= b
                        res[rev[a]] += b
                        ex[u] -= b
                        if ex[v] == 0:
                            bnext[v] = bfirst[du - 1]
                            bfirst[du - 1] = v
                        ex[v] += b
                        if ex[u] == 0:
                            done = True
                            break
                a += 1
            cur[u] = a
            if done:
                break
            # relabel
            work += 12 + end - ptr[u]
            dmin = D
            amin = ptr[u]
            for a in range(ptr[u], end):
                if res[a] > 0 and d[head[a]] + 1 < dmin:
                    dmin = d[head[a]] + 1
                    amin = a
            cnt[du] -= 1
            if cnt[du] == 0:  # gap: no node above du reaches the sink any more
                for x in range(n):
                    if du < d[x] < D:
                        cnt[d[x]] -= 1
                        d[x] = D
                d[u] = D
                break
            if dmin >= D:
                d[u] = D
                break
            du = dmin
            d[u] = du
            cnt[du] += 1
            cur[u] = amin
        if du - 1 > top:
            top = du - 1
        if work > freq:
            work = 0
            top = _pr_global_relabel(n, ptr, head, res, rev, rt, d, ex, bnext, bfirst, cnt, q)
            for x in range(n):
                cur[x] = ptr[x]
    _pr_global_relabel(n, ptr, head, res, rev, rt, d, ex, bnext, bfirst, cnt, q)
    return flow, d


@njit
def _scc_masked(n, ptr, head, res, keep):
    """Tarjan's components of the residual graph induced on the nodes ``keep``.

    Numbered in the order they complete (reverse topological order); -1
    outside ``keep``.
    """
    index = np.full(n, -1, np.int64)
    low = np.empty(n, np.int64)
    comp = np.full(n, -1, np.int64)
    onstack = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    cs_node = np.empty(n, np.int64)
    cs_arc = np.empty(n, np.int64)
    counter = 0
    n_comp = 0
    sp = 0
    for r in range(n):
        if not keep[r] or index[r] >= 0:
            continue
        index[r] = counter
        low[r] = counter
        counter += 1
        stack[sp] = r
        sp += 1
        onstack[r] = True
        cs_node[0] = r
        cs_arc[0] = ptr[r]
        depth = 1
        while depth > 0:
            v = cs_node[depth - 1]
            a = cs_arc[depth - 1]
            if a < ptr[v + 1]:
                cs_arc[depth - 1] = a + 1
                w = head[a]
                if res[a] > 0 and keep[w]:
                    if index[w] < 0:
                        index[w] = counter
                        low[w] = counter
                        counter += 1
                        stack[sp] = w
                        sp += 1
                        onstack[w] = True
                        cs_node[depth] = w
                        cs_arc[depth] = ptr[w]
                        depth += 1
                    elif onstack[w] and index[w] < low[v]:
                        low[v] = index[w]
            else:
                if low[v] == index[v]:
                    while True:
                        sp -= 1
                        w = stack[sp]
                        onstack[w] = False
                        comp[w] = n_comp
                        if w == v:
                            break
                    n_comp += 1
                depth -= 1
                if depth > 0:
                    u = cs_node[depth - 1]
                    if low[v] < low[u]:
                        low[u] = low[v]
    return comp


@njit
def _solve_roof_dual_kernel(U, ei, ej, P, alive, given, head, res, rev):
    """``qpbo.solve_roof_dual`` on a canonical energy in one compiled call.

    ``head``, ``res``, ``rev`` (int32, at least ``4 * E * K * K`` long) are
    work space for the arcs, reused from call to call (arrays this large
    allocated afresh cost the kernel's page faults, about as much as the
    max flow on the largest Cornell scenes).  ``alive`` (n*K, bool): with
    ``given`` the indicators left by ``fix_dominated`` (the others are
    fixed at 0), else all True and overwritten by
    :func:`_fix_dominated_kernel`.  Then the posiform of
    the reduced energy with its sums in numpy's order, its default integer
    scale and the doubled graph of ``qpbo._build_graph`` (the same rounded
    capacities), a maximum preflow (:func:`_push_relabel`), the strong
    persistencies from the nodes that reach the sink (by the mirror
    symmetry, ``l`` reaches the sink exactly where ``not(l)`` is reachable
    from the source, the reference's test), the weak ones from the strongly
    connected components of the residual graph left between the other
    nodes, and the LP value of the result on the energy as given.

    Returns ``(status, Y, Z, value, labels, n_unlabelled, n_unlabelled_nodes,
    n_strong, flow, const_int, scale, n_fixed)`` (``labels`` those of
    ``qpbo._labels_from_Y``); ``status`` 1 when a test of ``fix_dominated`` was too close to call
    (nothing else computed), else 0.
    """
    n, K = U.shape
    E = len(ei)
    N_all = n * K
    KK = K * K
    u1 = U.reshape(N_all)
    p1 = P.reshape(E * KK)
    for v in range(N_all):
        if not np.isfinite(u1[v]):
            raise ValueError("energy contains non-finite values")
    for q in range(E * KK):
        if not np.isfinite(p1[q]):
            raise ValueError("energy contains non-finite values")
    y = np.zeros(N_all)
    Y = y.reshape((n, K))
    Z = np.zeros((E, K, K))
    if not given:
        if _fix_dominated_kernel(U, ei, ej, P, alive):
            return (1, Y, Z, 0.0, np.empty(0, np.int64), 0, 0, 0, 0, 0.0, 0.0, 0)
    n_fixed = 0
    for v in range(N_all):
        if not alive[v]:
            n_fixed += 1
    # posiform of the reduced energy (qpbo._posiform): w = -P where both ends
    # are alive; c = -U + the negative parts of w, summed as numpy does
    row = np.empty(K)
    acc = np.zeros(N_all)
    max_coef = 0.0
    for e in range(E):
        a0 = ei[e] * K
        b0 = ej[e] * K
        for l in range(K):
            al = alive[a0 + l]
            for k in range(K):
                wv = -P[e, l, k] if al and alive[b0 + k] else 0.0
                row[k] = min(wv, 0.0)
                if abs(wv) > max_coef:
                    max_coef = abs(wv)
            acc[a0 + l] += _pairwise_sum(row, K)
    c = np.empty(N_all)
    for v in range(N_all):
        c[v] = -u1[v] + acc[v] if E else -u1[v]
        if abs(c[v]) > max_coef:
            max_coef = abs(c[v])
    scale = _default_scale(max_coef)
    # the doubled graph over the variables in a term or with a zero unary
    inside = np.zeros(N_all, np.bool_)
    cap_c = np.empty(N_all, np.int64)
    const_int = 0.0
    for v in range(N_all):
        cc = np.rint(abs(c[v]) * scale)
        cap_c[v] = np.int64(cc)
        if cc == 0:
            inside[v] = True
        if c[v] < 0:
            const_int -= cc
    n_terms = 0
    for e in range(E):
        a0 = ei[e] * K
        b0 = ej[e] * K
        for l in range(K):
            if not alive[a0 + l]:
                continue
            for k in range(K):
                if alive[b0 + k] and P[e, l, k] != 0.0 and np.rint(abs(P[e, l, k]) * scale) > 0:
                    n_terms += 1
                    inside[a0 + l] = True
                    inside[b0 + k] = True
    new = np.full(N_all, -1, np.int64)
    N = 0
    for v in range(N_all):
        if inside[v]:
            new[v] = N
            N += 1
        elif alive[v]:
            y[v] = 1.0 if c[v] < 0 else 0.0
    n_strong = N_all - N
    flow = 0
    if N:
        n2 = 2 * N
        src = np.zeros(n2, np.int64)
        rt = np.zeros(n2, np.int64)
        for v in range(N_all):
            nv = new[v]
            if nv >= 0 and cap_c[v] > 0:
                if c[v] < 0:  # s -> not(x), x -> t
                    src[N + nv] = cap_c[v]
                    rt[nv] = cap_c[v]
                else:
                    src[nv] = cap_c[v]
                    rt[N + nv] = cap_c[v]
        # the arcs of the terms (qpbo._build_graph), grouped by tail, each
        # paired with its (zero) reverse: one pass to count, one to fill
        ptr = np.zeros(n2 + 1, np.int64)
        for fill_pass in range(2):
            if fill_pass == 1:
                for u in range(n2):
                    ptr[u + 1] += ptr[u]
                fill = ptr[:-1].copy()
            for e in range(E):
                a0 = ei[e] * K
                b0 = ej[e] * K
                for l in range(K):
                    if not alive[a0 + l]:
                        continue
                    na = new[a0 + l]
                    for k in range(K):
                        pv = P[e, l, k]
                        if not alive[b0 + k] or pv == 0.0:
                            continue
                        cap = np.rint(abs(pv) * scale)
                        if cap > 0:
                            nb = new[b0 + k]
                            # w = -P > 0 (x_a x_b): N+a -> b, N+b -> a;
                            # else (|w| x_a (1 - x_b)): N+a -> N+b, b -> a
                            t1 = N + na
                            h1 = nb if pv < 0 else N + nb
                            t2 = N + nb if pv < 0 else nb
                            if fill_pass == 0:
                                ptr[t1 + 1] += 1
                                ptr[h1 + 1] += 1
                                ptr[t2 + 1] += 1
                                ptr[na + 1] += 1
                                continue
                            ic = np.int32(cap)
                            fa = fill[t1]
                            fb = fill[h1]
                            fill[t1] = fa + 1
                            fill[h1] = fb + 1
                            head[fa] = h1
                            head[fb] = t1
                            res[fa] = ic
                            res[fb] = 0
                            rev[fa] = fb
                            rev[fb] = fa
                            fa = fill[t2]
                            fb = fill[na]
                            fill[t2] = fa + 1
                            fill[na] = fb + 1
                            head[fa] = na
                            head[fb] = t2
                            res[fa] = ic
                            res[fb] = 0
                            rev[fa] = fb
                            rev[fb] = fa
        flow, d = _push_relabel(n2, ptr, head, res, rev, src, rt)
        # strong: x reaches t -> x = 1; not(x) reaches t -> x = 0 (x reachable from s)
        keep = np.zeros(n2, np.bool_)
        n_open = 0
        for v in range(N_all):
            nv = new[v]
            if nv < 0:
                continue
            if d[N + nv] <= n2:
                y[v] = 0.0
                n_strong += 1
            elif d[nv] <= n2:
                y[v] = 1.0
                n_strong += 1
            else:
                keep[nv] = True
                keep[N + nv] = True
                n_open += 1
        if n_open:
            comp = _scc_masked(n2, ptr, head, res, keep)
            for v in range(N_all):
                nv = new[v]
                if nv >= 0 and keep[nv]:
                    if comp[nv] < comp[N + nv]:
                        y[v] = 0.0
                    elif comp[nv] > comp[N + nv]:
                        y[v] = 1.0
                    else:
                        y[v] = 0.5
        for v in range(N_all):  # fixed by fix_dominated: 0 (an isolated zero unary)
            if not alive[v]:
                y[v] = 0.0
    # the LP value of (Y, Z) on the energy as given (qpbo._lp_value); Z is 0
    # wherever one of its indicators is
    value = 0.0
    for v in range(N_all):
        if y[v] != 0.0:
            value += u1[v] * y[v]
    for e in range(E):
        i, j = ei[e], ej[e]
        for l in range(K):
            yi = Y[i, l]
            if yi == 0.0:
                continue
            for k in range(K):
                yj = Y[j, k]
                if yj == 0.0:
                    continue
                pv = P[e, l, k]
                z = min(yi, yj) if pv > 0 else max(0.0, yi + yj - 1.0)
                Z[e, l, k] = z
                value += pv * z
    # qpbo._labels_from_Y and the unlabelled counts
    labels = np.full(n, -1, np.int64)
    n_unl = 0
    n_unl_nodes = 0
    for x in range(n):
        nz = 0
        best = 0
        half = False
        for l in range(K):
            yv = Y[x, l]
            if yv != 0.0:
                nz += 1
                if yv > Y[x, best] or Y[x, best] == 0.0:
                    best = l
            if yv == 0.5:
                n_unl += 1
                half = True
        n_unl_nodes += half
        if nz == 1 and Y[x, best] == 1.0:
            labels[x] = best
    return (0, Y, Z, value, labels, n_unl, n_unl_nodes, n_strong, flow, const_int, scale,
            n_fixed)


_workspace = threading.local()
#: Arc work space above this many entries is not kept between calls.
_WORKSPACE_KEEP = 1 << 24


def _arc_workspace(size):
    """Three int32 arrays of at least ``size`` entries, kept per thread for reuse."""
    ws = getattr(_workspace, "arcs", None)
    if ws is not None and len(ws[0]) >= size:
        return ws
    size = max(size, 1024, 0 if ws is None else min(2 * len(ws[0]), _WORKSPACE_KEEP))
    ws = (np.empty(size, np.int32), np.empty(size, np.int32), np.empty(size, np.int32))
    if size <= _WORKSPACE_KEEP:
        _workspace.arcs = ws
    return ws


def solve_roof_dual(unary, edges, pairwise, fixed=None):
    """:func:`sklearn_scenecrf.inference.solve_roof_dual` on canonical energy arrays, compiled.

    Returns ``None`` when a test of ``fix_dominated`` is too close to 0 to
    be sure of the reference's decision: the caller then passes the
    reference's mask ``fixed`` (n_nodes, n_classes, bool).  Else
    ``(Y, Z, value, labels, n_unlabelled, n_unlabelled_nodes, n_strong, flow,
    const_int, scale, n_fixed)``.
    """
    _load()
    U, ei, ej, P = _arrays(unary, edges, pairwise)
    if fixed is None:
        alive = np.ones(U.size, np.bool_)
    else:
        alive = ~np.asarray(fixed, dtype=np.bool_).ravel()
    head, res, rev = _arc_workspace(4 * P.size)
    out = _solve_roof_dual_kernel(U, ei, ej, P, alive, fixed is not None, head, res, rev)
    if out[0]:
        return None
    return out[1:]


def roof_dual(edges, w, c, K, scale, resolve_weak=True):
    """Python entry point of :func:`_roof_dual_core` (arrays made int64 / float64)."""
    _load()
    e = np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2)
    return _roof_dual_core(
        np.int64(K), np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1]),
        np.ascontiguousarray(w, dtype=np.float64).ravel(),
        np.ascontiguousarray(c, dtype=np.float64).ravel(), float(scale), bool(resolve_weak))


# --------------------------------------------------------------------------
# ICM and alpha-expansion
# --------------------------------------------------------------------------


@njit
def _incidence(n, ei, ej):
    """CSR of the edges at every node: ``(ptr, edge, side)``, side 0 when the node is ``i``."""
    E = len(ei)
    ptr = np.zeros(n + 1, np.int64)
    for e in range(E):
        ptr[ei[e] + 1] += 1
        ptr[ej[e] + 1] += 1
    for v in range(n):
        ptr[v + 1] += ptr[v]
    fill = ptr[:-1].copy()
    edge = np.empty(2 * E, np.int64)
    side = np.empty(2 * E, np.int64)
    for e in range(E):
        edge[fill[ei[e]]] = e
        side[fill[ei[e]]] = 0
        fill[ei[e]] += 1
        edge[fill[ej[e]]] = e
        side[fill[ej[e]]] = 1
        fill[ej[e]] += 1
    return ptr, edge, side


@njit
def _argmax_row(x, i):
    K = x.shape[1]
    b = 0
    for k in range(1, K):
        if x[i, k] > x[i, b]:
            b = k
    return b


@njit
def _icm_kernel(U, ei, ej, P, lab, max_sweeps):
    """ICM as ``qpbo.icm`` (labels in 0..K-1, updated in place and returned).

    Nodes in index order, a move to the first class of highest local score
    only on a strict improvement; the local scores are summed and updated in
    the reference's order, so the decisions are the same to the last bit.
    """
    n, K = U.shape
    E = len(ei)
    local = U.copy()
    for e in range(E):  # np.add.at over the rows (i as source, then j)
        i, lj = ei[e], lab[ej[e]]
        for l in range(K):
            local[i, l] += P[e, l, lj]
    for e in range(E):
        j, li = ej[e], lab[ei[e]]
        for k in range(K):
            local[j, k] += P[e, li, k]
    ptr, edge, side = _incidence(n, ei, ej)
    for _ in range(max_sweeps):
        changed = False
        for x in range(n):
            cur = local[x, lab[x]]
            b = _argmax_row(local, x)
            if not local[x, b] > cur + _REL_TOL * max(1.0, abs(cur)):
                continue
            old = lab[x]
            for r in range(ptr[x], ptr[x + 1]):
                e = edge[r]
                if side[r] == 1:  # x is j: node i sees column b instead of old
                    i = ei[e]
                    for l in range(K):
                        local[i, l] += P[e, l, b] - P[e, l, old]
                else:
                    j = ej[e]
                    for k in range(K):
                        local[j, k] += P[e, b, k] - P[e, old, k]
            lab[x] = b
            changed = True
        if not changed:
            break
    return lab


@njit
def _score(U, ei, ej, P, lab):
    s = 0.0
    for i in range(U.shape[0]):
        s += U[i, lab[i]]
    for e in range(len(ei)):
        s += P[e, lab[ei[e]], lab[ej[e]]]
    return s


@njit
def _moves(U, ei, ej, P, lab):
    """The binary problems of all expansion moves at once, as ``qpbo.expansion``.

    ``u[x, a]`` gains of node ``x`` switching to ``a``, ``q[e, a]`` the
    coefficient of both ends switching, ``alive`` the switches left after
    the test of ``qpbo._move_alive``.
    """
    n, K = U.shape
    E = len(ei)
    si = np.zeros((n, K))
    sj = np.zeros((n, K))
    q = np.empty((E, K))
    for e in range(E):
        i, j = ei[e], ej[e]
        li, lj = lab[i], lab[j]
        A = P[e, li, lj]
        for a in range(K):
            B = P[e, li, a]
            C = P[e, a, lj]
            si[i, a] += C - A
            sj[j, a] += B - A
            q[e, a] = A - B - C + P[e, a, a]
    u = np.empty((n, K))
    alive = np.empty((n, K), np.bool_)
    for x in range(n):
        ul = U[x, lab[x]]
        for a in range(K):
            u[x, a] = (U[x, a] - ul + si[x, a]) + sj[x, a]
            alive[x, a] = lab[x] != a
    for _ in range(10):  # qpbo._move_alive
        si[:, :] = 0.0
        sj[:, :] = 0.0
        for e in range(E):
            i, j = ei[e], ej[e]
            for a in range(K):
                qp = max(q[e, a], 0.0)
                si[i, a] += qp * (1.0 if alive[j, a] else 0.0)
                sj[j, a] += qp * (1.0 if alive[i, a] else 0.0)
        dead = False
        for x in range(n):
            for a in range(K):
                if alive[x, a] and (u[x, a] + si[x, a]) + sj[x, a] <= 0:
                    alive[x, a] = False
                    dead = True
        if not dead:
            break
    return u, q, alive


@njit
def _enumerate_move(un, mi, mj, mq):
    """Best switch set of a small move by enumeration (``qpbo._enumerate`` order).

    Assignments in the order of ``np.unravel_index`` (node 0 the most
    significant), the first of equal value kept.
    """
    m = len(un)
    best_val = -np.inf
    best = 0
    for code in range(1 << m):
        vu = 0.0  # the unary and pairwise parts summed apart, as the reference does
        for p in range(m):
            if (code >> (m - 1 - p)) & 1:
                vu += un[p]
        vp = 0.0
        for r in range(len(mi)):
            if (code >> (m - 1 - mi[r])) & 1 and (code >> (m - 1 - mj[r])) & 1:
                vp += mq[r]
        v = vu + vp
        if v > best_val:
            best_val, best = v, code
    x = np.empty(m, np.bool_)
    for p in range(m):
        x[p] = (best >> (m - 1 - p)) & 1 == 1
    return x


@njit
def _solve_move(un, mi, mj, mq):
    """Switches fixed on by the roof dual of a move (``_roof_duality`` with K = 1)."""
    m = len(un)
    w = -mq
    c = -un.copy()
    lin = np.zeros(m)
    for r in range(len(mi)):
        if w[r] < 0:
            lin[mi[r]] += w[r]
    max_coef = 0.0
    for r in range(len(w)):
        max_coef = max(max_coef, abs(w[r]))
    for p in range(m):
        c[p] += lin[p]
        max_coef = max(max_coef, abs(c[p]))
    if not np.isfinite(max_coef):
        raise ValueError("energy contains non-finite values")
    y, _, _, _ = _roof_dual_core(1, mi, mj, w, c, _default_scale(max_coef), True)
    return y == 1.0


@njit
def _expansion_kernel(U, ei, ej, P, lab, max_sweeps, max_enumeration):
    """Alpha-expansion as ``qpbo.expansion`` (labels in 0..K-1, a new array returned)."""
    n, K = U.shape
    E = len(ei)
    lab = lab.copy()
    if n == 0 or E == 0:
        for x in range(n):
            lab[x] = _argmax_row(U, x)
        return lab
    best = _score(U, ei, ej, P, lab)
    new_id = np.empty(n, np.int64)
    new = np.empty(n, np.int64)
    for _ in range(max_sweeps):
        improved = False
        u, q, alive = _moves(U, ei, ej, P, lab)
        for a in range(K):
            m = 0
            for x in range(n):
                if alive[x, a]:
                    new_id[x] = m
                    m += 1
            if m == 0:
                continue
            n_inner = 0
            for e in range(E):
                if alive[ei[e], a] and alive[ej[e], a]:
                    n_inner += 1
            un = np.empty(m)
            for x in range(n):
                if alive[x, a]:
                    un[new_id[x]] = u[x, a]
            if n_inner:
                mi = np.empty(n_inner, np.int64)
                mj = np.empty(n_inner, np.int64)
                mq = np.empty(n_inner)
                r = 0
                for e in range(E):
                    if alive[ei[e], a] and alive[ej[e], a]:
                        mi[r] = new_id[ei[e]]
                        mj[r] = new_id[ej[e]]
                        mq[r] = q[e, a]
                        r += 1
                if m < 62 and (np.int64(1) << m) <= max_enumeration:
                    x_on = _enumerate_move(un, mi, mj, mq)
                else:
                    x_on = _solve_move(un, mi, mj, mq)
            else:
                x_on = np.ones(m, np.bool_)  # on their own: each gains u > 0
            any_on = False
            for x in range(n):
                if alive[x, a] and x_on[new_id[x]]:
                    new[x] = a
                    any_on = True
                else:
                    new[x] = lab[x]
            if not any_on:
                continue
            val = _score(U, ei, ej, P, new)
            if val > best + _REL_TOL * max(1.0, abs(best)):
                lab[:] = new
                best = val
                improved = True
                if a + 1 < K:
                    u, q, alive = _moves(U, ei, ej, P, lab)
        if not improved:
            break
    return lab


@njit
def _expansion_inference_kernel(U, ei, ej, P, max_enumeration):
    n, K = U.shape
    lab = np.empty(n, np.int64)
    for x in range(n):
        lab[x] = _argmax_row(U, x)
    start = _icm_kernel(U, ei, ej, P, lab, 20)
    out = _expansion_kernel(U, ei, ej, P, start, 5, max_enumeration)
    for x in range(n):
        if out[x] != start[x]:  # else already ICM's fixed point
            return _icm_kernel(U, ei, ej, P, out, 20)
    return out


def _arrays(unary, edges, pairwise):
    U = np.ascontiguousarray(unary, dtype=np.float64)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    P = np.ascontiguousarray(pairwise, dtype=np.float64).reshape(len(e), U.shape[1],
                                                                 U.shape[1])
    return U, np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1]), P


def icm(unary, edges, pairwise, labels, max_sweeps=20):
    """:func:`sklearn_scenecrf.inference.icm` on canonical energy arrays, compiled.

    Parameters
    ----------
    unary : ndarray of shape (n_nodes, n_classes)
    edges : ndarray of shape (n_edges, 2)
        Canonical: ``i < j``, each pair once.
    pairwise : ndarray of shape (n_edges, n_classes, n_classes)
    labels : ndarray of shape (n_nodes,)
        Starting classes, all in ``0..n_classes-1``.
    max_sweeps : int, default 20

    Returns
    -------
    ndarray of int64, shape (n_nodes,)
    """
    _load()
    U, ei, ej, P = _arrays(unary, edges, pairwise)
    lab = np.array(labels, dtype=np.int64).ravel()
    return _icm_kernel(U, ei, ej, P, lab, np.int64(max_sweeps))


def expansion(unary, edges, pairwise, labels, max_sweeps=5, max_enumeration=0):
    """:func:`sklearn_scenecrf.inference.expansion` on canonical energy arrays, compiled.

    Parameters
    ----------
    unary, edges, pairwise
        A canonical energy, as in :func:`icm`.
    labels : ndarray of shape (n_nodes,)
        Starting classes, all in ``0..n_classes-1``.
    max_sweeps : int, default 5
    max_enumeration : int, default 0

    Returns
    -------
    ndarray of int64, shape (n_nodes,)
    """
    _load()
    U, ei, ej, P = _arrays(unary, edges, pairwise)
    lab = np.array(labels, dtype=np.int64).ravel()
    return _expansion_kernel(U, ei, ej, P, lab, np.int64(max_sweeps),
                             np.int64(min(max_enumeration, np.iinfo(np.int64).max)))


def expansion_inference(unary, edges, pairwise, max_enumeration=2**10):
    """The ``"expansion"`` backend in one compiled call: ICM, expansion moves, ICM.

    ICM from the unary argmax (20 sweeps), alpha-expansion with QPBO moves
    (moves of ``m`` open switches with ``2**m <= max_enumeration`` solved by
    enumeration; 5 sweeps), then ICM again when the moves changed anything.
    The same labels as ``qpbo.icm`` / ``qpbo.expansion`` chained the same
    way, up to the order in which float scores are summed.

    Parameters
    ----------
    unary : ndarray of shape (n_nodes, n_classes)
        Scores to maximise, float64.
    edges : ndarray of shape (n_edges, 2)
        Canonical edges (``i < j``, each pair once, sorted), as
        :meth:`Energy.canonical <sklearn_scenecrf.Energy.canonical>` gives.
    pairwise : ndarray of shape (n_edges, n_classes, n_classes)
    max_enumeration : int, default 1024

    Returns
    -------
    labels : ndarray of int64, shape (n_nodes,)

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.inference._graphcut import NUMBA_AVAILABLE, expansion_inference
    >>> U = np.array([[1.0, 0.0], [0.0, 0.5]])
    >>> P = np.array([[[0.0, 2.0], [0.0, 0.0]]])
    >>> expansion_inference(U, np.array([[0, 1]]), P).tolist() if NUMBA_AVAILABLE else [0, 1]
    [0, 1]
    """
    _load()
    U, ei, ej, P = _arrays(unary, edges, pairwise)
    if U.shape[1] == 0:
        return np.full(U.shape[0], -1, dtype=np.int64)
    return _expansion_inference_kernel(U, ei, ej, P, np.int64(max_enumeration))


# --------------------------------------------------------------------------
# MPLP: a dual bound, warm-started, decoded by ICM and expansion moves
# --------------------------------------------------------------------------


@njit
def _mplp_beliefs(U, ei, ej, li, lj):
    """Node beliefs ``U`` plus every edge's messages, summed afresh (no drift)."""
    belief = U.copy()
    K = U.shape[1]
    for s in range(len(ei)):
        for a in range(K):
            belief[ei[s], a] += li[s, a]
            belief[ej[s], a] += lj[s, a]
    return belief


@njit
def _mplp_bound(belief, P, li, lj):
    """The dual objective: an upper bound on the score of every labelling."""
    n, K = belief.shape
    total = 0.0
    for i in range(n):
        best = -np.inf
        for a in range(K):
            if belief[i, a] > best:
                best = belief[i, a]
        total += best
    for s in range(P.shape[0]):
        best = -np.inf
        for a in range(K):
            for b in range(K):
                v = P[s, a, b] - li[s, a] - lj[s, b]
                if v > best:
                    best = v
        total += best
    return total


@njit
def _mplp_sweeps(ei, ej, P, li, lj, belief, n_sweeps):
    """``n_sweeps`` passes of MPLP's edge updates (Globerson & Jaakkola 2008), in place.

    The update of :func:`sklearn_scenecrf.inference.mplp`, edge after
    edge (Gauss-Seidel) instead of matching after matching.
    """
    K = belief.shape[1]
    bi = np.empty(K)
    bj = np.empty(K)
    ni = np.empty(K)
    nj = np.empty(K)
    for _ in range(n_sweeps):
        for s in range(len(ei)):
            i, j = ei[s], ej[s]
            for a in range(K):
                bi[a] = belief[i, a] - li[s, a]
                bj[a] = belief[j, a] - lj[s, a]
            for a in range(K):
                best = -np.inf
                for b in range(K):
                    v = P[s, a, b] + bj[b]
                    if v > best:
                        best = v
                ni[a] = 0.5 * (best - bi[a])
            for b in range(K):
                best = -np.inf
                for a in range(K):
                    v = P[s, a, b] + bi[a]
                    if v > best:
                        best = v
                nj[b] = 0.5 * (best - bj[b])
            for a in range(K):
                belief[i, a] = bi[a] + ni[a]
                belief[j, a] = bj[a] + nj[a]
                li[s, a] = ni[a]
                lj[s, a] = nj[a]


@njit
def _better(U, ei, ej, P, cand, best_lab, best):
    """``cand`` polished by ICM (in place) if it then beats ``best``, else the best so far."""
    cand = _icm_kernel(U, ei, ej, P, cand, 20)
    v = _score(U, ei, ej, P, cand)
    if v > best:
        return cand, v
    return best_lab, best


@njit
def _decoded(U, ei, ej, P, belief, lab):
    """The beliefs' argmax (in the work array ``lab``) polished by ICM, and its score."""
    for x in range(U.shape[0]):
        lab[x] = _argmax_row(belief, x)
    cand = _icm_kernel(U, ei, ej, P, lab.copy(), 20)  # ICM works in place
    return cand, _score(U, ei, ej, P, cand)


def _start_labels(start, n):
    """``start`` as the kernels take it: int64, or all -1 (none) when None."""
    return np.full(max(n, 1), -1, dtype=np.int64) if start is None else \
        np.ascontiguousarray(start, dtype=np.int64)


@njit
def _mplp_kernel(U, ei, ej, P, li, lj, start, max_sweeps, check_every, atol, max_enumeration):
    """MPLP from the messages ``li, lj`` (updated in place), decoded as it goes.

    Every ``check_every`` sweeps the bound is evaluated and the beliefs'
    argmax polished by ICM; the best labelling so far (``start`` too, when
    its first entry is >= 0) is kept.  Stops when the bound is within
    ``atol`` of it, when the bound stalls, or after ``max_sweeps``; a
    labelling still short of its bound is then polished by expansion moves.
    Returns ``(labels, score, bound, sweeps)``.
    """
    n, K = U.shape
    belief = _mplp_beliefs(U, ei, ej, li, lj)
    lab = np.empty(n, np.int64)
    best_lab, best = _decoded(U, ei, ej, P, belief, lab)
    if n and start[0] >= 0:
        best_lab, best = _better(U, ei, ej, P, start.copy(), best_lab, best)
    bound = _mplp_bound(belief, P, li, lj)
    sweeps = 0
    while bound - best > atol and sweeps < max_sweeps:
        k = min(check_every, max_sweeps - sweeps)
        _mplp_sweeps(ei, ej, P, li, lj, belief, k)
        sweeps += k
        belief = _mplp_beliefs(U, ei, ej, li, lj)
        new_bound = _mplp_bound(belief, P, li, lj)
        cand, v = _decoded(U, ei, ej, P, belief, lab)
        if v > best:
            best, best_lab = v, cand
        stalled = bound - new_bound <= 1e-9 * max(1.0, abs(new_bound))
        bound = min(bound, new_bound)
        if stalled:
            break
    if bound - best > atol and n:
        cand = _expansion_kernel(U, ei, ej, P, best_lab, 5, max_enumeration)
        best_lab, best = _better(U, ei, ej, P, cand, best_lab, best)
    return best_lab, best, bound, sweeps


def mplp_decode(unary, edges, pairwise, messages=None, start=None, *, max_sweeps=200,
                check_every=5, atol=1e-9, max_enumeration=2**10):
    """Compiled MPLP on a canonical energy: a labelling, its score and a dual bound.

    Parameters
    ----------
    unary, edges, pairwise
        A canonical energy, as in :func:`expansion_inference`.
    messages : tuple of two ndarrays of shape (n_edges, n_classes), optional
        MPLP's messages to the edges' first and second nodes, to start from
        (a warm start: any messages give a valid bound); updated in place.
        Zeros when None.
    start : ndarray of shape (n_nodes,), optional
        A labelling to start the search from (polished by ICM).
    max_sweeps, check_every : int
    atol : float
        Stop once the bound is within ``atol`` of the best score.
    max_enumeration : int
        Expansion moves' enumeration limit for the final polish.

    Returns
    -------
    labels : ndarray of int64
    score : float
        The labelling's score.
    bound : float
        An upper bound on every labelling's score: ``score`` is optimal when
        they meet.
    sweeps : int
    """
    _load()
    U, ei, ej, P = _arrays(unary, edges, pairwise)
    n, K = U.shape
    if messages is None:
        messages = (np.zeros((len(ei), K)), np.zeros((len(ei), K)))
    li, lj = messages
    if n == 0 or K == 0:
        return np.zeros(n, dtype=np.int64), 0.0, 0.0, 0
    st = _start_labels(start, n)
    lab, score, bound, sweeps = _mplp_kernel(U, ei, ej, P, li, lj, st, np.int64(max_sweeps),
                                             np.int64(check_every), float(atol),
                                             np.int64(max_enumeration))
    return lab, float(score), float(bound), int(sweeps)


# --------------------------------------------------------------------------
# MPLP tightened by triangles (Sontag et al. 2008): the local polytope plus
# the consistency of the triangles that most lower the bound, added as needed
# --------------------------------------------------------------------------


@njit
def _triangles(n, ei, ej):
    """The graph's triangles: nodes ``a < b < c`` and their edges ``(ab, ac, bc)``."""
    ptr, edge, side = _incidence(n, ei, ej)
    mark = np.full(n, -1, np.int64)
    count = 0
    for rep in range(2):  # count, then fill
        if rep == 1:
            nodes = np.empty((count, 3), np.int64)
            edges = np.empty((count, 3), np.int64)
            count = 0
        for a in range(n):
            for r in range(ptr[a], ptr[a + 1]):
                e = edge[r]
                mark[ej[e] if side[r] == 0 else ei[e]] = e
            for r in range(ptr[a], ptr[a + 1]):
                e_ab = edge[r]
                b = ej[e_ab] if side[r] == 0 else ei[e_ab]
                if b <= a:
                    continue
                for q in range(ptr[b], ptr[b + 1]):
                    e_bc = edge[q]
                    c = ej[e_bc] if side[q] == 0 else ei[e_bc]
                    if c > b and mark[c] >= 0:
                        if rep == 1:
                            nodes[count, 0], nodes[count, 1], nodes[count, 2] = a, b, c
                            edges[count, 0], edges[count, 1], edges[count, 2] = e_ab, mark[c], e_bc
                        count += 1
            for r in range(ptr[a], ptr[a + 1]):
                e = edge[r]
                mark[ej[e] if side[r] == 0 else ei[e]] = -1
    return nodes, edges


@njit
def _tri_rest(t, k, tri_n, tri_e, ei, Pe, li, lj, mu, R):
    """Triangle ``t``'s three edge terms (``ab, ac, bc``, in its orientation) in ``R``.

    With ``k >= 0`` the triangle's own share ``mu[k]`` is added back: the
    edge terms as they would be without it.
    """
    K = R.shape[1]
    for e in range(3):
        s = tri_e[t, e]
        first = tri_n[t, 0] if e < 2 else tri_n[t, 1]
        fwd = ei[s] == first
        for x in range(K):
            for y in range(K):
                if fwd:
                    v = Pe[s, x, y] - li[s, x] - lj[s, y]
                else:
                    v = Pe[s, y, x] - li[s, y] - lj[s, x]
                if k >= 0:
                    v += mu[k, e, x, y]
                R[e, x, y] = v


@njit
def _tri_max(R):
    """``max over (x, y, z) of R[0, x, y] + R[1, x, z] + R[2, y, z]``."""
    K = R.shape[1]
    g = -np.inf
    for x in range(K):
        for y in range(K):
            r = R[0, x, y]
            for z in range(K):
                v = r + R[1, x, z] + R[2, y, z]
                if v > g:
                    g = v
    return g


@njit
def _tri_update(t, k, tri_n, tri_e, ei, Pe, li, lj, mu, R, mm):
    """The block update of triangle ``t`` (slot ``k``): its edges share its max-marginals.

    Exact minimisation of the bound over the triangle's messages: each edge
    term becomes a third of the max-marginal of the three together, the
    triangle keeps the rest (``mu[k]``, whose maximum is then 0).
    ``Pe + mu`` summed over triangles stays the edges' own potentials.
    """
    K = R.shape[1]
    _tri_rest(t, k, tri_n, tri_e, ei, Pe, li, lj, mu, R)
    for e in range(3):
        for x in range(K):
            for y in range(K):
                mm[e, x, y] = -np.inf
    for x in range(K):
        for y in range(K):
            r = R[0, x, y]
            for z in range(K):
                v = r + R[1, x, z] + R[2, y, z]
                if v > mm[0, x, y]:
                    mm[0, x, y] = v
                if v > mm[1, x, z]:
                    mm[1, x, z] = v
                if v > mm[2, y, z]:
                    mm[2, y, z] = v
    third = 1.0 / 3.0
    for e in range(3):
        s = tri_e[t, e]
        first = tri_n[t, 0] if e < 2 else tri_n[t, 1]
        fwd = ei[s] == first
        for x in range(K):
            for y in range(K):
                edge_term = third * mm[e, x, y]
                mu[k, e, x, y] = R[e, x, y] - edge_term
                if fwd:
                    Pe[s, x, y] = edge_term + li[s, x] + lj[s, y]
                else:
                    Pe[s, y, x] = edge_term + li[s, y] + lj[s, x]


@njit
def _tri_edges_less_mu(P, tri_n, tri_e, ei, slots, n_active, mu):
    """The edges' potentials less every active triangle's share."""
    Pe = P.copy()
    K = P.shape[1]
    for k in range(n_active):
        t = slots[k]
        for e in range(3):
            s = tri_e[t, e]
            first = tri_n[t, 0] if e < 2 else tri_n[t, 1]
            fwd = ei[s] == first
            for x in range(K):
                for y in range(K):
                    if fwd:
                        Pe[s, x, y] -= mu[k, e, x, y]
                    else:
                        Pe[s, y, x] -= mu[k, e, x, y]
    return Pe


@njit
def _tri_bound(U, ei, ej, P, li, lj, tri_n, tri_e, slots, n_active, mu, R):
    """The tightened dual objective, from ``P`` afresh: a bound on every labelling's score."""
    Pe = _tri_edges_less_mu(P, tri_n, tri_e, ei, slots, n_active, mu)
    belief = _mplp_beliefs(U, ei, ej, li, lj)
    total = _mplp_bound(belief, Pe, li, lj)
    K = U.shape[1]
    for k in range(n_active):
        for e in range(3):
            for x in range(K):
                for y in range(K):
                    R[e, x, y] = mu[k, e, x, y]
        total += _tri_max(R)
    return total


@njit
def _tmplp_kernel(U, ei, ej, P, li, lj, tri_n, tri_e, slots, mu, n_active, start,
                  max_rounds, sweeps_per_round, add_per_round, atol, max_enumeration):
    """MPLP with triangles from the given messages (updated in place), decoded as it goes.

    A round is ``sweeps_per_round`` passes of the edge updates then of the
    active triangles' updates, the bound and an ICM-polished decoding of the
    beliefs; then up to ``add_per_round`` more triangles join (those whose
    block update would lower the bound most, while ``slots`` has room).
    Stops when the bound is within ``atol`` of the best labelling, when the
    bound stalls with no triangle to add, when a triangle would help but
    ``slots`` is full (``starved``), or after ``max_rounds``.  Returns
    ``(labels, score, bound, n_active, rounds, starved)``.
    """
    n, K = U.shape
    T = tri_n.shape[0]
    cap = slots.shape[0]
    R = np.empty((3, K, K))
    mm = np.empty((3, K, K))
    active = np.zeros(T, np.bool_)
    for k in range(n_active):
        active[slots[k]] = True
    Pe = _tri_edges_less_mu(P, tri_n, tri_e, ei, slots, n_active, mu)
    belief = _mplp_beliefs(U, ei, ej, li, lj)
    lab = np.empty(n, np.int64)
    best_lab, best = _decoded(U, ei, ej, P, belief, lab)
    if n and start[0] >= 0:
        best_lab, best = _better(U, ei, ej, P, start.copy(), best_lab, best)
    bound = _tri_bound(U, ei, ej, P, li, lj, tri_n, tri_e, slots, n_active, mu, R)
    rounds = 0
    starved = False
    decrease = np.empty(T)
    for _ in range(max_rounds):
        if bound - best <= atol:
            break
        for _s in range(sweeps_per_round):
            _mplp_sweeps(ei, ej, Pe, li, lj, belief, 1)
            for k in range(n_active):
                _tri_update(slots[k], k, tri_n, tri_e, ei, Pe, li, lj, mu, R, mm)
        rounds += 1
        belief = _mplp_beliefs(U, ei, ej, li, lj)
        new_bound = _tri_bound(U, ei, ej, P, li, lj, tri_n, tri_e, slots, n_active, mu, R)
        cand, v = _decoded(U, ei, ej, P, belief, lab)
        if v > best:
            best, best_lab = v, cand
        stalled = bound - new_bound <= 1e-9 * max(1.0, abs(new_bound))
        bound = min(bound, new_bound)
        if bound - best <= atol:
            break
        added = 0
        if add_per_round > 0:
            for t in range(T):
                if active[t]:
                    decrease[t] = -np.inf
                    continue
                _tri_rest(t, -1, tri_n, tri_e, ei, Pe, li, lj, mu, R)
                m = 0.0
                for e in range(3):
                    b = -np.inf
                    for x in range(K):
                        for y in range(K):
                            if R[e, x, y] > b:
                                b = R[e, x, y]
                    m += b
                decrease[t] = m - _tri_max(R)
            order = np.argsort(-decrease)
            for t in order:
                if added >= add_per_round or not decrease[t] > 1e-12 * max(1.0, abs(bound)):
                    break
                if n_active >= cap:
                    starved = True
                    break
                active[t] = True
                slots[n_active] = t
                mu[n_active] = 0.0
                n_active += 1
                added += 1
        if starved or (stalled and added == 0):
            break
    if bound - best > atol and n and not starved:
        cand = _expansion_kernel(U, ei, ej, P, best_lab, 5, max_enumeration)
        best_lab, best = _better(U, ei, ej, P, cand, best_lab, best)
    return best_lab, best, bound, n_active, rounds, starved


class TriangleMessages:
    """The state of :func:`mplp_triangles` on one energy's graph, to warm-start it.

    MPLP's edge messages ``li, lj`` (as for :func:`mplp_decode`), the graph's
    triangles, which of them are active (``slots[:n_active]``) and their
    shares ``mu`` of the edge potentials.  Any state gives a valid bound for
    any potentials on the same graph.
    """

    def __init__(self, n_nodes, edges, n_classes, capacity=64):
        ei = np.ascontiguousarray(edges[:, 0], dtype=np.int64)
        ej = np.ascontiguousarray(edges[:, 1], dtype=np.int64)
        E, K = len(ei), int(n_classes)
        self.li, self.lj = np.zeros((E, K)), np.zeros((E, K))
        if n_nodes and E:
            self.tri_nodes, self.tri_edges = _triangles(int(n_nodes), ei, ej)
        else:
            self.tri_nodes = self.tri_edges = np.zeros((0, 3), np.int64)
        cap = int(min(max(capacity, 0), len(self.tri_nodes)))
        self.slots = np.zeros(cap, np.int64)
        self.mu = np.zeros((cap, 3, K, K))
        self.n_active = 0
        self.shape = (int(n_nodes), E, K)

    @property
    def n_triangles(self):
        return len(self.tri_nodes)

    def grow(self, capacity):
        """Room for ``capacity`` active triangles (at most all of them)."""
        cap = int(min(capacity, self.n_triangles))
        if cap > len(self.slots):
            slots = np.zeros(cap, np.int64)
            mu = np.zeros((cap,) + self.mu.shape[1:])
            slots[:self.n_active] = self.slots[:self.n_active]
            mu[:self.n_active] = self.mu[:self.n_active]
            self.slots, self.mu = slots, mu


def mplp_triangles(unary, edges, pairwise, state=None, start=None, *, max_rounds=30,
                   sweeps_per_round=10, add_per_round=20, max_triangles=None,
                   atol=1e-9, max_enumeration=2**10):
    """Compiled MPLP tightened by triangles: a labelling, its score and a dual bound.

    The local-polytope relaxation of :func:`mplp_decode` plus, as they are
    needed, the marginal consistency of the graph's triangles (Sontag,
    Meltzer, Globerson, Jaakkola and Weiss 2008: the clusters whose first
    update lowers the bound most are added, ``add_per_round`` at a time).
    Where the local polytope is loose on frustrated triangles, as on
    non-associative models, the tightened bound often meets the decoded
    labelling, which proves it optimal.

    Parameters
    ----------
    unary, edges, pairwise
        A canonical energy, as in :func:`expansion_inference`.
    state : TriangleMessages, optional
        Messages and active triangles from an earlier call on the same graph
        (a warm start; any state gives a valid bound); updated in place.
        When None a fresh one is made.
    start : ndarray of shape (n_nodes,), optional
        A labelling to start the search from (polished by ICM).
    max_rounds, sweeps_per_round, add_per_round : int
    max_triangles : int, optional
        At most this many active triangles (memory: ``72 * n_classes ** 2``
        bytes each); all of the graph's when None.
    atol : float
        Stop once the bound is within ``atol`` of the best score.
    max_enumeration : int
        Expansion moves' enumeration limit for the final polish.

    Returns
    -------
    labels : ndarray of int64
    score : float
    bound : float
        An upper bound on every labelling's score.
    state : TriangleMessages
    """
    _load()
    U, ei, ej, P = _arrays(unary, edges, pairwise)
    n, K = U.shape
    E = np.column_stack([ei, ej]) if len(ei) else np.zeros((0, 2), np.int64)
    if state is None:
        state = TriangleMessages(n, E, K)
    elif state.shape != (n, len(ei), K):
        raise ValueError(f"the state is for {state.shape} (nodes, edges, classes), "
                         f"the energy has {(n, len(ei), K)}")
    if n == 0 or K == 0:
        return np.zeros(n, dtype=np.int64), 0.0, 0.0, state
    limit = state.n_triangles if max_triangles is None else int(max_triangles)
    st = _start_labels(start, n)
    rounds = int(max_rounds)
    while True:
        lab, score, bound, n_active, done, starved = _tmplp_kernel(
            U, ei, ej, P, state.li, state.lj, state.tri_nodes, state.tri_edges, state.slots,
            state.mu, np.int64(state.n_active), st, np.int64(rounds),
            np.int64(sweeps_per_round), np.int64(add_per_round), float(atol),
            np.int64(max_enumeration))
        state.n_active = int(n_active)
        rounds -= max(1, int(done))
        room = len(state.slots) < min(limit, state.n_triangles)
        if not (starved and room and rounds > 0):
            return lab, float(score), float(bound), state
        state.grow(min(limit, 2 * max(len(state.slots), 16)))
        st = lab


# the array-level kernels under names that do not clash with the Energy-level
# icm and expansion of _qpbo in the subpackage's namespace
compiled_icm = icm
compiled_expansion = expansion
