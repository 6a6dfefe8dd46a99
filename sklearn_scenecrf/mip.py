"""Exact MIP inference and its LP relaxation, with HiGHS or PuLP.

The paper's integer program linearises ``y_i^l y_j^k`` with three
inequalities per pair.  We use the local-polytope (marginalisation)
formulation instead: for every edge ``sum_k z_ij^lk = y_i^l`` and
``sum_l z_ij^lk = y_j^k``.  With integral ``y`` and sum-to-one it has the same
integer solutions, but its LP relaxation is far tighter, so branch and bound
has far less to do.

Multi-label mode has no sum-to-one; each product of two binaries is then
linearised by the inequalities it actually needs: ``z <= y_i, z <= y_j`` for a
positive score, ``z >= y_i + y_j - 1`` for a negative one.
"""

import time
import warnings

import highspy
import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp

from ._highs import new_highs
from .energy import Energy, InferenceResult, canonical_edges

__all__ = [
    "solve_mip", "solve_lp", "solve_pulp", "build_program", "WarmStartLP",
    "InferenceTimeLimitWarning",
]


class InferenceTimeLimitWarning(UserWarning):
    """Inference stopped at its time limit and returned its best solution.

    Issued by :meth:`ParsimoniousMRFClassifier.predict` (and MIP
    loss-augmented inference) when ``time_limit`` cut a search short.

    Examples
    --------
    >>> import warnings
    >>> from sklearn_scenecrf import Energy, InferenceTimeLimitWarning, get_inference
    >>> energy = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])
    >>> with warnings.catch_warnings():
    ...     # a search stopped by time_limit becomes an error here
    ...     warnings.simplefilter("error", InferenceTimeLimitWarning)
    ...     labels = get_inference("mip")(energy, time_limit=60.0).labels
    >>> labels.tolist()
    [0, 1]
    """


def build_program(energy, multilabel=False, node_mask=None, pair_mask=None):
    """Sparse linear program of a canonical energy (maximisation as min of -c).

    Parameters
    ----------
    energy : Energy
        Canonical energy.
    multilabel : bool, default=False
    node_mask, pair_mask : ndarray of bool, optional
        Single-label mode only: the (node, class) indicators and (edge, l, k)
        pairs that get a variable (default all); the others are fixed at 0.
        ``pair_mask`` must be a subset of ``node_mask`` on both ends.

    Returns
    -------
    c, A, lo, hi, ny, index
        Cost vector over ``[y, z]``, constraint matrix with row bounds, the
        number of ``y`` variables, and ``index`` = ``(y_index, z_index)``: the
        ``(node, class)`` and ``(edge, l, k)`` of every variable.
    """
    n, K = energy.unary.shape
    E = len(energy.edges)
    if not multilabel:
        node = np.ones((n, K), bool) if node_mask is None else np.asarray(node_mask, bool)
        pair = np.ones((E, K, K), bool) if pair_mask is None else np.asarray(pair_mask, bool)
        i, j = energy.edges[:, 0], energy.edges[:, 1]
        yi, yk = np.nonzero(node)
        ny = len(yi)
        yid = np.full((n, K), -1)
        yid[yi, yk] = np.arange(ny)
        ze, zl, zk = np.nonzero(pair)
        nz = len(ze)
        zid = ny + np.arange(nz)
        # rows: sum-to-one per node, then sum_k z[e,l,k] = y[i,l] for every
        # kept (e, l), then sum_l z[e,l,k] = y[j,k] for every kept (e, k)
        el = np.nonzero(node[i])
        ek = np.nonzero(node[j])
        r_el = np.full((E, K), -1)
        r_el[el] = n + np.arange(len(el[0]))
        r_ek = np.full((E, K), -1)
        r_ek[ek] = n + len(el[0]) + np.arange(len(ek[0]))
        n_rows = n + len(el[0]) + len(ek[0])
        rows = [yi, r_el[ze, zl], r_el[el], r_ek[ze, zk], r_ek[ek]]
        cols = [yid[yi, yk], zid, yid[i[el[0]], el[1]], zid, yid[j[ek[0]], ek[1]]]
        vals = [np.ones(ny), np.ones(nz), -np.ones(len(el[0])), np.ones(nz),
                -np.ones(len(ek[0]))]
        A = sp.csr_array(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(n_rows, ny + nz),
        )
        lo = np.zeros(n_rows)
        lo[:n] = 1.0
        hi = lo.copy()
        c = -np.concatenate([energy.unary[yi, yk], energy.pairwise[ze, zl, zk]])
        return c, A, lo, hi, ny, ((yi, yk), (ze, zl, zk))
    yid = np.arange(n * K).reshape(n, K)
    ny = n * K
    # multi-label: only the non-zero products get a variable
    e, l, k = np.nonzero(energy.pairwise)
    p = energy.pairwise[e, l, k]
    nz = len(p)
    a = yid[energy.edges[e, 0], l]
    b = yid[energy.edges[e, 1], k]
    z = ny + np.arange(nz)
    pos = np.flatnonzero(p > 0)
    neg = np.flatnonzero(p < 0)
    rows, cols, vals = [], [], []
    # z - y_a <= 0 and z - y_b <= 0 for positive scores
    rp = np.arange(len(pos))
    for other, off in ((a, 0), (b, len(pos))):
        rows += [rp + off, rp + off]
        cols += [z[pos], other[pos]]
        vals += [np.ones(len(pos)), -np.ones(len(pos))]
    # y_a + y_b - z <= 1 for negative scores
    rn = 2 * len(pos) + np.arange(len(neg))
    rows += [rn, rn, rn]
    cols += [a[neg], b[neg], z[neg]]
    vals += [np.ones(len(neg)), np.ones(len(neg)), -np.ones(len(neg))]
    n_rows = 2 * len(pos) + len(neg)
    A = sp.csr_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(n_rows, ny + nz),
    )
    hi = np.concatenate([np.zeros(2 * len(pos)), np.ones(len(neg))])
    lo = np.full(n_rows, -np.inf)
    c = -np.concatenate([energy.unary.ravel(), p])
    return c, A, lo, hi, ny, (np.nonzero(np.ones((n, K), bool)), (e, l, k))


def _unpack(energy, x, ny, index):
    """``Y`` and ``Z`` from a solution vector; variables left out are 0."""
    n, K = energy.unary.shape
    Y = np.zeros((n, K))
    Y[index[0]] = np.clip(x[:ny], 0.0, 1.0)
    Z = np.zeros((len(energy.edges), K, K))
    Z[index[1]] = np.clip(x[ny:], 0.0, 1.0)
    return Y, Z


def _round(Y, multilabel):
    if multilabel:
        return np.full(len(Y), -1), (Y > 0.5).astype(float)
    labels = np.argmax(Y, axis=1)
    R = np.zeros_like(Y)
    R[np.arange(len(Y)), labels] = 1.0
    return labels, R


def _highs_model(c, A, lo, hi, integrality=None):
    A = sp.csc_matrix(A)
    lp = highspy.HighsLp()
    lp.num_col_ = len(c)
    lp.num_row_ = A.shape[0]
    lp.col_cost_ = c
    lp.col_lower_ = np.zeros(len(c))
    lp.col_upper_ = np.ones(len(c))
    lp.row_lower_ = lo
    lp.row_upper_ = hi
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = A.indptr
    lp.a_matrix_.index_ = A.indices
    lp.a_matrix_.value_ = A.data
    if integrality is not None:
        lp.integrality_ = [highspy.HighsVarType.kInteger if v else
                           highspy.HighsVarType.kContinuous for v in integrality]
    h = new_highs()
    h.passModel(lp)
    return h


# Sweeps of MPLP before pruning; on hard home scenes the bound is still
# falling at 100 and pruning too little, while 300 sweeps cost ~0.4 s there.
_MPLP_ITER = 300


def _seeded_mip(energy, time_limit, mip_rel_gap, prune):
    """Single-label MIP in HiGHS, started from the best labelling at hand.

    The seed is the better of the graph-cut labelling and the MPLP argmax
    polished by ICM and expansion moves.  With ``prune``, MPLP's dual bound first removes every
    class (and class pair) that cannot beat the seed, so HiGHS works on what
    is left; when the bound meets the seed's score, no MIP is solved at all.
    The incumbent prunes the search from the start, and a search stopped by
    the time limit can only return something at least as good.

    Returns ``(labels, optimal, message, gap, info)``.
    """
    from .message_passing import mplp, prune_labels
    from .qpbo import expansion, icm, solve_qpbo_complete, sum_to_one_reparametrization

    t0 = time.perf_counter()
    n, K = energy.unary.shape
    seed = solve_qpbo_complete(sum_to_one_reparametrization(energy)).labels
    value = energy.score(seed)
    info = {"n_variables": n * K + len(energy.edges) * K * K}
    node_mask = pair_mask = None
    if prune and len(energy.edges):
        dual = mplp(energy, target=value, max_iter=_MPLP_ITER)
        guess = expansion(energy, icm(energy, dual.labels))
        guess_value = energy.score(guess)
        if guess_value > value:
            seed, value = guess, guess_value
        node_mask, pair_mask = prune_labels(dual, value)
        info.update(bound=dual.bound, mplp_iter=dual.n_iter,
                    n_kept=int(node_mask.sum() + pair_mask.sum()))
        if node_mask.sum(axis=1).max() <= 1:
            # only the seed's classes survive: it is optimal
            return seed, True, "optimal (dual bound)", 0.0, info
    c, A, lo, hi, ny, index = build_program(energy, False, node_mask, pair_mask)
    yi, yk = index[0]
    ze, zl, zk = index[1]
    x0 = np.concatenate([(seed[yi] == yk), (seed[energy.edges[ze, 0]] == zl)
                         & (seed[energy.edges[ze, 1]] == zk)]).astype(float)
    integrality = np.zeros(len(c), dtype=bool)
    integrality[:ny] = True
    h = _highs_model(c, A, lo, hi, integrality)
    if node_mask is not None:
        # HiGHS' probing on a pruned program can take a minute on its own
        # (measured on a Cornell home scene); MPLP has done that job already
        h.setOptionValue("presolve", "off")
    h.setOptionValue("mip_rel_gap", float(mip_rel_gap))
    if time_limit is not None:
        h.setOptionValue("time_limit", max(float(time_limit) - (time.perf_counter() - t0),
                                           1e-3))
    sol = highspy.HighsSolution()
    sol.col_value = x0.tolist()
    h.setSolution(sol)
    h.run()
    status = h.getModelStatus()
    x = np.asarray(h.getSolution().col_value, dtype=float)
    Y, _ = _unpack(energy, x, ny, index) if len(x) == len(c) else (None, None)
    if status == highspy.HighsModelStatus.kOptimal:
        return _round(Y, False)[0], True, "optimal", 0.0, info
    gap = float(h.getInfo().mip_gap)
    if status == highspy.HighsModelStatus.kTimeLimit:
        labels = seed
        if Y is not None and np.all(np.isfinite(Y)):
            found = _round(Y, False)[0]
            labels = found if energy.score(found) > value else seed
        return labels, False, "time limit reached", gap, info
    raise RuntimeError(f"HiGHS failed on the labelling program: {status}")


def solve_mip(energy, *, multilabel=False, time_limit=None, relax=False,
              mip_rel_gap=1e-6, prune=True):
    """Exact MAP labelling by mixed-integer programming (HiGHS).

    Parameters
    ----------
    energy : Energy
    multilabel : bool, default=False
        Drop the sum-to-one constraint (attribute mode).
    time_limit : float, default=None
        Seconds; when hit, the best solution found is returned with an
        :class:`InferenceTimeLimitWarning` (the LP solution rounded if HiGHS
        had no incumbent yet).
    relax : bool, default=False
        Solve the LP relaxation instead (see :func:`solve_lp`).
    mip_rel_gap : float, default=1e-6
        Relative optimality gap at which HiGHS stops.
    prune : bool, default=True
        Single-label mode: first bound the score by MPLP message passing
        (:mod:`sklearn_scenecrf.message_passing`) and leave out of the
        program every class and class pair that cannot beat the starting
        labelling.  The answer is the same; the program is often a few per
        cent of the full one.

    Returns
    -------
    InferenceResult

    Notes
    -----
    Single-label problems go to HiGHS through highspy, which accepts a
    starting solution; multi-label ones through :func:`scipy.optimize.milp`.
    In single-label mode HiGHS starts from the labelling of
    ``"qpbo_complete"`` (graph cut, expansion moves), so the search prunes
    from its first node and a search stopped by the time limit returns a
    labelling at least as good as that one.  ``info`` reports the dual
    ``bound``, ``n_variables`` of the full program and ``n_kept`` after
    pruning.
    """
    t0 = time.perf_counter()
    energy = energy.canonical()
    if not multilabel and not relax and energy.n_classes:
        labels, optimal, message, gap, info = _seeded_mip(
            energy, time_limit, mip_rel_gap, prune)
        info.update(status=0 if optimal else 1, message=message, edges=energy.edges,
                    mip_gap=gap)
        if not optimal:
            warnings.warn(
                f"MIP inference hit its time limit of {time_limit} s; returning the "
                f"best solution found (gap {gap:.3g})",
                InferenceTimeLimitWarning, stacklevel=2)
        R = energy.as_indicator(labels)
        info["seconds"] = time.perf_counter() - t0
        return InferenceResult(R, labels, energy.score(R), optimal=optimal, info=info)
    c, A, lo, hi, ny, index = build_program(energy, multilabel)
    integrality = np.zeros(len(c), dtype=np.uint8)
    if not relax:
        integrality[:ny] = 1
    options = {"disp": False, "presolve": True}
    if time_limit is not None:
        options["time_limit"] = float(time_limit)
    if not relax:
        options["mip_rel_gap"] = mip_rel_gap
    res = milp(c, constraints=LinearConstraint(A, lo, hi), integrality=integrality,
               bounds=Bounds(0.0, 1.0), options=options)
    info = {"status": res.status, "message": res.message,
            "edges": energy.edges, "seconds": None}
    hit_limit = res.status == 1
    if res.x is None:
        if not hit_limit:
            raise RuntimeError(f"HiGHS failed on the labelling program: {res.message}")
        # no incumbent before the time limit: fall back to the rounded LP
        warnings.warn(
            f"MIP inference hit its time limit of {time_limit} s with no "
            "integer solution; returning the rounded LP relaxation",
            InferenceTimeLimitWarning, stacklevel=2)
        out = solve_mip(energy, multilabel=multilabel, relax=True)
        labels, R = _round(out.Y, multilabel)
        info.update(fallback="lp", seconds=time.perf_counter() - t0)
        return InferenceResult(R, labels, energy.score(R), optimal=False, info=info)
    if hit_limit:
        warnings.warn(
            f"MIP inference hit its time limit of {time_limit} s; returning the "
            f"best solution found (gap {getattr(res, 'mip_gap', float('nan')):.3g})",
            InferenceTimeLimitWarning, stacklevel=2)
    Y, Z = _unpack(energy, res.x, ny, index)
    info["seconds"] = time.perf_counter() - t0
    if relax:
        labels, R = _round(Y, multilabel)
        info["rounded_objective"] = energy.score(R)
        return InferenceResult(Y, labels, -res.fun, Z=Z,
                               optimal=res.status == 0, info=info)
    labels, R = _round(Y, multilabel)
    return InferenceResult(R, labels, energy.score(R), optimal=res.status == 0,
                           info=info)


def solve_lp(energy, *, multilabel=False, time_limit=None):
    """LP relaxation of :func:`solve_mip`, with its fractional solution.

    ``Y`` and ``Z`` are the (possibly fractional) LP optimum, which is what
    relaxed loss-augmented inference needs while learning; ``labels`` is the
    rounding (argmax per node, or ``Y > 0.5`` in multi-label mode).
    """
    return solve_mip(energy, multilabel=multilabel, time_limit=time_limit, relax=True)


def solve_pulp(energy, *, multilabel=False, time_limit=None, solver=None, relax=False):
    """:func:`solve_mip` through PuLP, so that CBC, GLPK, Gurobi or CPLEX can solve it.

    Parameters
    ----------
    solver : pulp solver or str, default=None
        A PuLP solver object (``pulp.GUROBI_CMD()``, ...) or its name for
        ``pulp.getSolver``; default PuLP's CBC.
    """
    import pulp

    t0 = time.perf_counter()
    energy = energy.canonical()
    c, A, lo, hi, ny, index = build_program(energy, multilabel)
    prob = pulp.LpProblem("scene_labelling", pulp.LpMinimize)
    cat = pulp.LpContinuous if relax else pulp.LpBinary
    if hasattr(prob, "add_variable"):  # PuLP >= 3.3
        new = lambda name, cat: prob.add_variable(name, 0, 1, cat=cat)  # noqa: E731
    else:
        new = lambda name, cat: pulp.LpVariable(name, 0, 1, cat)  # noqa: E731
    x = [new(f"y{i}", cat) for i in range(ny)]
    x += [new(f"z{i}", pulp.LpContinuous) for i in range(len(c) - ny)]
    nzc = np.flatnonzero(c)
    prob += pulp.LpAffineExpression([(x[i], c[i]) for i in nzc])
    A = A.tocsr()
    for r in range(A.shape[0]):
        s, e = A.indptr[r], A.indptr[r + 1]
        expr = pulp.LpAffineExpression(
            [(x[j], v) for j, v in zip(A.indices[s:e], A.data[s:e])])
        if lo[r] == hi[r]:
            prob += expr == hi[r]
        else:
            prob += expr <= hi[r]
    if solver is None:
        # PuLP 3 prefers an installed CBC (COIN_CMD) over its bundled one
        coin = pulp.COIN_CMD(msg=False, timeLimit=time_limit)
        if coin.available():
            solver = coin
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                solver = pulp.PULP_CBC_CMD(msg=False, timeLimit=time_limit)
    elif isinstance(solver, str):
        kwargs = {"msg": False}
        if time_limit is not None:
            kwargs["timeLimit"] = time_limit
        solver = pulp.getSolver(solver, **kwargs)
    prob.solve(solver)
    status = pulp.LpStatus[prob.status]
    if status != "Optimal":
        values = [v.value() for v in x]
        if any(v is None for v in values):
            raise RuntimeError(f"PuLP solver returned status {status!r} with no solution")
        warnings.warn(f"PuLP solver stopped with status {status!r}",
                      InferenceTimeLimitWarning, stacklevel=2)
    xv = np.array([v.value() or 0.0 for v in x])
    Y, Z = _unpack(energy, xv, ny, index)
    labels, R = _round(Y, multilabel)
    info = {"status": status, "edges": energy.edges, "seconds": time.perf_counter() - t0}
    if relax:
        return InferenceResult(Y, labels, float(-(c @ xv)), Z=Z,
                               optimal=status == "Optimal", info=info)
    return InferenceResult(R, labels, energy.score(R), optimal=status == "Optimal",
                           info=info)


class WarmStartLP:
    """The LP relaxation of one scene, kept in HiGHS between solves.

    While learning, the same scene is solved again and again with new
    weights: the constraint matrix depends only on the graph, so the model is
    built once and every later solve changes the costs and restarts the dual
    simplex from the previous basis (tens of milliseconds instead of about
    half a second cold on a home scene).  Single-label mode only.

    Parameters
    ----------
    edges : ndarray of shape (n_edges, 2)
        The scene's (directed) edges.
    n_nodes, n_classes : int
    """

    def __init__(self, edges, n_nodes, n_classes):
        uniq = canonical_edges(edges)[0]
        K = n_classes
        template = Energy(np.zeros((n_nodes, K)), uniq, np.zeros((len(uniq), K, K)))
        c, A, lo, hi, ny, self._index = build_program(template)
        self._h = _highs_model(c, A, lo, hi)
        self._n = len(c)
        self._idx = np.arange(self._n, dtype=np.int32)
        self._ny = ny
        self._cold_seconds = None
        self.n_restarts = 0
        self.edges = uniq

    def solve(self, energy, *, multilabel=False, time_limit=None):
        """Solve the relaxation for an energy on the same graph."""
        if multilabel:
            return solve_lp(energy, multilabel=True, time_limit=time_limit)
        t0 = time.perf_counter()
        energy = energy.canonical()
        if energy.edges.shape != self.edges.shape or np.any(energy.edges != self.edges):
            raise ValueError("WarmStartLP: the energy is on another graph")
        c = -np.concatenate([energy.unary.ravel(), energy.pairwise.ravel()])
        h = self._h
        h.changeColsCost(self._n, self._idx, c)
        limit = float(time_limit) if time_limit else highspy.kHighsInf
        warm = self._cold_seconds is not None
        if warm:
            # a warm dual simplex now and then stalls for minutes on these
            # degenerate programs; past a few cold-solve times, start afresh
            h.setOptionValue("time_limit", min(limit, max(2.0, 5 * self._cold_seconds)))
        else:
            h.setOptionValue("time_limit", limit)
        t_run = time.perf_counter()
        h.run()
        status = h.getModelStatus()
        if warm and status == highspy.HighsModelStatus.kTimeLimit \
                and time.perf_counter() - t0 < limit:
            h.clearSolver()
            h.setOptionValue("time_limit", max(limit - (time.perf_counter() - t0), 1e-3)
                             if time_limit else highspy.kHighsInf)
            t_run = time.perf_counter()
            h.run()
            status = h.getModelStatus()
            self.n_restarts += 1
            warm = False
        if not warm:
            self._cold_seconds = time.perf_counter() - t_run
        ok = status == highspy.HighsModelStatus.kOptimal
        if not ok and status != highspy.HighsModelStatus.kTimeLimit:
            raise RuntimeError(f"HiGHS failed on the LP relaxation: {status}")
        if not ok:
            warnings.warn(f"LP inference hit its time limit of {time_limit} s",
                          InferenceTimeLimitWarning, stacklevel=2)
        x = np.asarray(h.getSolution().col_value)
        Y, Z = _unpack(energy, x, self._ny, self._index)
        labels, R = _round(Y, False)
        info = {"status": str(status), "edges": energy.edges,
                "seconds": time.perf_counter() - t0, "rounded_objective": energy.score(R)}
        return InferenceResult(Y, labels, float(-(c @ x)), Z=Z, optimal=ok, info=info)
