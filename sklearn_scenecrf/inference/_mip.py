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

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp

from ..crf import Energy, InferenceResult, canonical_edges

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


def _canonical(energy, multilabel):
    """The canonical energy; in multi-label mode, self loops that couple classes are refused.

    :meth:`Energy.canonical` folds a loop's diagonal into the unary terms and
    drops its off-diagonal scores, exact only under sum-to-one: without it
    ``Y[i, l] * Y[i, k]`` can be 1 and the program would answer another
    problem than ``score`` evaluates (the same rule as QPBO's).
    """
    if multilabel:
        from ._qpbo import _check_no_coupling_loops

        _check_no_coupling_loops(energy)
    return energy.canonical()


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


def _highspy():
    """highspy, imported where it is needed.

    Without it (a broken or missing wheel) the package still loads: the
    backends that need it fail with an ImportError, which
    :func:`~sklearn_scenecrf.inference.get_inference` answers by falling back
    to SciPy's own build of HiGHS (:func:`scipy.optimize.milp`).
    """
    import highspy

    return highspy


def _highs_model(c, A, lo, hi, integrality=None):
    highspy = _highspy()
    from ..utils._highs import new_highs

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


# Sweeps of MPLP before pruning.  Where the local polytope is tight the
# bound meets the seed within 5-45 sweeps on the Cornell home scenes; where
# it is loose, more sweeps gain little that the triangle clusters would not.
_MPLP_ITER = 50
# The triangle rounds: edge sweeps and cluster updates per round, at most so
# many rounds, stopping after one that gains under this share of the gap.
# Chosen on the four hard fold-1 home scenes (0.2-0.8 s each against
# 1.5-2.5 s for 20 and 5 a round, 15 rounds, after 300 sweeps) and checked on
# the fold models of two other settings (C = 0.1; paper+occupancy).
_TRIPLET_MPLP_ITER = 10
_TRIPLET_SWEEPS = 3
_TRIPLET_ROUNDS = 50
_TRIPLET_PROGRESS = 0.02
# ... and once pruning would leave HiGHS at most this many variables.
_TRIPLET_KEEP = 1000


def _seed_labelling(energy):
    """The single-label start of the searches: the ``"expansion"`` backend's labelling.

    ICM from the unary argmax, expansion moves (small ones enumerated), ICM.
    After the MPLP decoding of :func:`_seeded_mip` it starts HiGHS as well as
    ``"qpbo_complete"`` did (every Cornell home scene proved optimal either
    way) at about a tenth of the cost: 1-5 ms against 20-90 ms on a home
    scene.
    """
    from ._qpbo import solve_expansion

    return solve_expansion(energy).labels


def _seeded_mip(energy, time_limit, mip_rel_gap, prune):
    """Single-label MIP in HiGHS, started from the best labelling at hand.

    The seed is the better of :func:`_seed_labelling` (expansion moves) and
    the MPLP argmax polished by ICM and expansion moves.  With ``prune``,
    MPLP's dual bound first removes every class (and class pair) that cannot
    beat the seed, so HiGHS works on what is left; when the bound meets the
    seed's score, no MIP is solved at all.
    The incumbent prunes the search from the start, and a search stopped by
    the time limit can only return something at least as good.

    Returns ``(labels, optimal, message, gap, info)``.
    """
    from ._message_passing import mplp, mplp_triplets, prune_labels
    from ._qpbo import expansion, icm

    def n_kept(masks):
        return int(sum(m.sum() for m in masks))

    t0 = time.perf_counter()
    highspy = _highspy()  # fail before the seed's work when it is missing
    n, K = energy.unary.shape
    seed = _seed_labelling(energy)
    value = energy.score(seed)
    info = {"n_variables": n * K + len(energy.edges) * K * K}
    node_mask = pair_mask = None
    if prune and len(energy.edges):
        # under a time limit the bound may take half of it; HiGHS gets the rest
        deadline = None if time_limit is None else t0 + 0.5 * float(time_limit)
        dual = mplp(energy, target=value, max_iter=_MPLP_ITER, deadline=deadline)
        for tighten in (True, False):
            guess = expansion(energy, icm(energy, dual.labels))
            guess_value = energy.score(guess)
            if guess_value > value:
                seed, value = guess, guess_value
            if not tighten or dual.bound <= value + 1e-7 * max(1.0, abs(value)):
                break
            # a loose local polytope (frustrated cycles): triangle clusters
            # tighten the bound, so that pruning leaves HiGHS little to do,
            # and their beliefs often decode to a better labelling
            dual = mplp_triplets(energy, result=dual, target=value, deadline=deadline,
                                 mplp_iter=_TRIPLET_MPLP_ITER, sweeps=_TRIPLET_SWEEPS,
                                 max_rounds=_TRIPLET_ROUNDS, min_progress=_TRIPLET_PROGRESS,
                                 decode=lambda y: icm(energy, y),
                                 stop=lambda r, v=value: n_kept(prune_labels(r, v))
                                 <= _TRIPLET_KEEP)
        node_mask, pair_mask = prune_labels(dual, value)
        info.update(bound=dual.bound, mplp_iter=dual.n_iter, n_triplets=dual.n_triplets,
                    n_kept=n_kept((node_mask, pair_mask)),
                    bound_seconds=time.perf_counter() - t0)
        if node_mask.sum(axis=1).max() <= 1:
            # only the seed's classes survive: it is optimal
            return seed, True, "optimal (dual bound)", 0.0, info
    if time_limit is not None and time.perf_counter() - t0 >= float(time_limit):
        # the seed and the bound used the time up: no search at all
        info["returned"] = "seed"
        return seed, False, ("time limit reached before the MIP search started; the "
                             "starting labelling (expansion moves) is returned"), \
            float("inf"), info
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
    # an incumbent only if HiGHS says it has a feasible one of the right size
    feasible = (len(x) == len(c) and np.all(np.isfinite(x))
                and int(h.getInfo().primal_solution_status) == 2)
    found = _round(_unpack(energy, x, ny, index)[0], False)[0] if feasible else None
    if status == highspy.HighsModelStatus.kOptimal and found is not None:
        info["returned"] = "incumbent"
        return found, True, "optimal", 0.0, info
    if status in (highspy.HighsModelStatus.kTimeLimit, highspy.HighsModelStatus.kInterrupt,
                  highspy.HighsModelStatus.kIterationLimit):
        hinfo = h.getInfo()
        gap = float(hinfo.mip_gap)
        if found is not None:
            # HiGHS' dual bound, as a score: every labelling that beats the
            # seed is in the (pruned) program, so the optimum is at most this
            absgap = abs(float(getattr(hinfo, "mip_dual_bound", np.nan))
                         - float(getattr(hinfo, "objective_function_value", np.nan)))
            if np.isfinite(absgap):
                info["upper"] = max(energy.score(found) + absgap, value)
        if found is not None and energy.score(found) > value:
            info["returned"] = "incumbent"
            return found, False, "time limit reached; returning HiGHS' best incumbent", gap, info
        info["returned"] = "seed"
        what = ("HiGHS found nothing better than" if found is not None
                else "HiGHS had no incumbent:")
        return seed, False, (f"time limit reached; {what} the starting labelling "
                             "(expansion moves) is returned"), gap, info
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
        :class:`InferenceTimeLimitWarning` and ``optimal=False``.  In
        single-label mode that is HiGHS' incumbent or, if HiGHS had none
        better (or the seed and bound used the time up), the starting
        labelling; in multi-label mode (:func:`scipy.optimize.milp`) the
        rounded LP relaxation if there was no incumbent.  The limit bounds the
        search; the starting labelling and the MPLP bound are computed first.
    relax : bool, default=False
        Solve the LP relaxation instead (see :func:`solve_lp`).
    mip_rel_gap : float, default=1e-6
        Relative optimality gap at which HiGHS stops.
    prune : bool, default=True
        Single-label mode: first bound the score by MPLP message passing
        (:mod:`sklearn_scenecrf.inference`) and leave out of the
        program every class and class pair that cannot beat the starting
        labelling.  The answer is the same; the program is often a few per
        cent of the full one.

    Returns
    -------
    InferenceResult

    Raises
    ------
    ValueError
        Multi-label mode with self loops whose off-diagonal scores couple two
        classes of one node (the program cannot hold them).
    ImportError
        Single-label mode without a working highspy.
    RuntimeError
        If HiGHS fails (neither an optimum nor a stop at the time limit).
        :func:`~sklearn_scenecrf.inference.get_inference` turns both into a
        fallback to :func:`scipy.optimize.milp`.

    Notes
    -----
    Single-label problems go to HiGHS through highspy, which accepts a
    starting solution; multi-label ones through :func:`scipy.optimize.milp`.
    In single-label mode HiGHS starts from the labelling of
    ``"expansion"`` (graph-cut moves), so the search prunes
    from its first node and a search stopped by the time limit returns a
    labelling at least as good as that one.  ``info`` reports the dual
    ``bound``, ``n_variables`` of the full program and ``n_kept`` after
    pruning, ``n_triplets`` (triangle clusters), ``bound_seconds`` (the time
    before HiGHS), ``returned``: ``"incumbent"`` or ``"seed"``, and after a
    search stopped by the time limit ``upper``, HiGHS' bound on the optimal
    score.

    Examples
    --------
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.inference import solve_mip
    >>> energy = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])
    >>> res = solve_mip(energy)
    >>> res.labels.tolist(), res.objective, res.optimal
    ([0, 1], 3.5, True)
    """
    t0 = time.perf_counter()
    energy = _canonical(energy, multilabel)
    if not multilabel and not relax and energy.n_classes:
        labels, optimal, message, gap, info = _seeded_mip(
            energy, time_limit, mip_rel_gap, prune)
        info.update(status=0 if optimal else 1, message=message, edges=energy.edges,
                    mip_gap=gap)
        if not optimal:
            warnings.warn(
                f"MIP inference hit its time limit of {time_limit} s: {message} "
                f"(gap {gap:.3g})", InferenceTimeLimitWarning, stacklevel=2)
        R = energy.as_indicator(labels)
        info["seconds"] = time.perf_counter() - t0
        return InferenceResult(R, labels, energy.score(R), optimal=optimal, info=info)
    return _solve_milp(energy, multilabel=multilabel, time_limit=time_limit, relax=relax,
                       mip_rel_gap=mip_rel_gap, t0=t0)


def _nan_if_none(v):
    return float("nan") if v is None else float(v)


def _solve_milp(energy, *, multilabel=False, time_limit=None, relax=False,
                mip_rel_gap=1e-6, t0=None):
    """The program in :func:`scipy.optimize.milp`: SciPy's own build of HiGHS.

    No starting labelling and no pruning; it needs no highspy, which makes
    it the fallback of ``"mip"`` (see :mod:`~sklearn_scenecrf.inference`).
    """
    t0 = time.perf_counter() if t0 is None else t0
    energy = _canonical(energy, multilabel)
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
            raise RuntimeError(f"HiGHS (scipy.optimize.milp) failed on the labelling "
                               f"program: {res.message}")
        if relax:
            raise RuntimeError(f"the LP relaxation hit its time limit of {time_limit} s "
                               "with no solution")
        # no incumbent before the time limit: fall back to the rounded LP
        warnings.warn(
            f"MIP inference hit its time limit of {time_limit} s with no "
            "integer solution; returning the rounded LP relaxation",
            InferenceTimeLimitWarning, stacklevel=3)
        out = _solve_milp(energy, multilabel=multilabel, relax=True)
        labels, R = _round(out.Y, multilabel)
        info.update(fallback="lp", returned="rounded LP", seconds=time.perf_counter() - t0)
        return InferenceResult(R, labels, energy.score(R), optimal=False, info=info)
    if hit_limit:
        warnings.warn(
            f"{'LP' if relax else 'MIP'} inference hit its time limit of {time_limit} s; "
            "returning the best solution found (gap "
            f"{_nan_if_none(getattr(res, 'mip_gap', None)):.3g})",
            InferenceTimeLimitWarning, stacklevel=3)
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


#: How to install the optional PuLP backends, named in the error without PuLP.
PULP_INSTALL = 'pip install "sklearn-scenecrf[pulp]"'


class PulpMissingError(ImportError, ValueError):
    """PuLP is not installed, so the ``"pulp[:SOLVER]"`` backends cannot run.

    An ImportError that is also a ValueError: asking for an optional backend
    that is not installed is the caller's error, so
    :func:`~sklearn_scenecrf.inference.get_inference` raises it at once and no
    fallback hides it (a ValueError of the backend asked for is not retried).
    """


def import_pulp():
    """The ``pulp`` module, or a :class:`PulpMissingError` saying how to install it."""
    try:
        import pulp
    except ImportError as exc:
        raise PulpMissingError(
            "the 'pulp' inference backends need PuLP, an optional dependency: "
            f"{PULP_INSTALL} (or use inference='mip', the same program in HiGHS)",
            name="pulp") from exc
    return pulp


def _pulp_solver(pulp, solver, time_limit):
    """A PuLP solver object, checked to be usable here."""
    if solver is None:
        # PuLP 3 prefers an installed CBC (COIN_CMD) over its bundled one
        coin = pulp.COIN_CMD(msg=False, timeLimit=time_limit)
        if coin.available():
            return coin
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            solver = pulp.PULP_CBC_CMD(msg=False, timeLimit=time_limit)
    elif isinstance(solver, str):
        if solver not in pulp.listSolvers():
            raise ValueError(f"unknown PuLP solver {solver!r}; PuLP knows "
                             f"{', '.join(dict.fromkeys(pulp.listSolvers()))}")
        kwargs = {"msg": False}
        if time_limit is not None:
            kwargs["timeLimit"] = time_limit
        solver = pulp.getSolver(solver, **kwargs)
    if not solver.available():
        raise RuntimeError(f"PuLP solver {getattr(solver, 'name', solver)} is not available "
                           "here (not installed, not on the PATH, or not licensed)")
    return solver


def _start_labelling(energy, multilabel):
    """What a stopped PuLP search returns when it has nothing better.

    The labelling ``"expansion"`` gives (single-label; the seed of
    :func:`solve_mip`), or the roof-dual labelling of QPBO with undecided
    indicators off (multi-label).  Neither needs HiGHS.
    """
    from ._qpbo import solve_qpbo

    if multilabel:
        return (solve_qpbo(energy, multilabel=True).Y > 0.75).astype(float)
    return _seed_labelling(energy)


def solve_pulp(energy, *, multilabel=False, time_limit=None, solver=None, relax=False):
    """:func:`solve_mip` through PuLP, so that CBC, GLPK, Gurobi or CPLEX can solve it.

    Parameters
    ----------
    energy : Energy
    multilabel : bool, default=False
        Drop the sum-to-one constraint (attribute mode).
    time_limit : float, default=None
        Seconds for the solver.  A search it stops returns, with an
        :class:`InferenceTimeLimitWarning` and ``optimal=False``, the better
        of the solver's incumbent and the starting labelling (that of
        ``"expansion"``; in multi-label mode QPBO's roof-dual
        labelling), which is what it gets when the solver found nothing.
    solver : pulp solver or str, default=None
        A PuLP solver object (``pulp.GUROBI_CMD()``, ...) or its name for
        ``pulp.getSolver``; default PuLP's CBC.
    relax : bool, default=False
        Solve the LP relaxation instead.

    Returns
    -------
    InferenceResult

    Raises
    ------
    ValueError
        For a solver name PuLP does not know.
    RuntimeError
        If the solver is not available here (not installed or licensed), or
        ends with no solution for another reason than its time limit.
        :func:`~sklearn_scenecrf.inference.get_inference` falls back to
        ``"mip"`` then.
    PulpMissingError
        Without PuLP (an ImportError and a ValueError whose message names
        ``pip install "sklearn-scenecrf[pulp]"``).

    Notes
    -----
    PuLP reports CBC stopped by its time limit with a solution as
    ``"Optimal"``; the solution status (``sol_status``) tells the two apart,
    and only a proven optimum has ``optimal=True``.

    Examples
    --------
    >>> from sklearn_scenecrf import Energy
    >>> from sklearn_scenecrf.inference import solve_pulp
    >>> energy = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])
    >>> res = solve_pulp(energy)  # doctest: +SKIP
    >>> res.labels.tolist(), round(res.objective, 6), res.optimal  # doctest: +SKIP
    ([0, 1], 3.5, True)
    """
    pulp = import_pulp()

    t0 = time.perf_counter()
    energy = _canonical(energy, multilabel)
    solver = _pulp_solver(pulp, solver, time_limit)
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
    # solvers' optimality tolerances are absolute: on scores of size 1e-6 CBC
    # called a poor labelling optimal, so it sees the costs scaled to max |c| = 1
    scale = 1.0 / np.abs(c).max() if len(nzc) else 1.0
    prob += pulp.LpAffineExpression([(x[i], c[i] * scale) for i in nzc])
    A = A.tocsr()
    for r in range(A.shape[0]):
        s, e = A.indptr[r], A.indptr[r + 1]
        expr = pulp.LpAffineExpression(
            [(x[j], v) for j, v in zip(A.indices[s:e], A.data[s:e])])
        if lo[r] == hi[r]:
            prob += expr == hi[r]
        else:
            prob += expr <= hi[r]
    prob.solve(solver)
    status = pulp.LpStatus[prob.status]
    # solution status: 1 optimal, 2 feasible (stopped early), 0 none, < 0 infeasible
    sol_status = getattr(prob, "sol_status", None)
    if sol_status is None:  # PuLP < 2.2 has no solution status
        sol_status = 1 if status == "Optimal" else 0
    optimal = status == "Optimal" and sol_status == 1
    info = {"status": status, "sol_status": pulp.LpSolution.get(sol_status, sol_status),
            "edges": energy.edges, "solver": getattr(solver, "name", str(solver))}
    values = [v.value() for v in x]
    have = sol_status in (1, 2) and not any(v is None for v in values)
    stopped = time_limit is not None and status in ("Not Solved", "Optimal")
    if not optimal and not have and (relax or not stopped):
        raise RuntimeError(f"PuLP solver {info['solver']} ended with status {status!r} "
                           f"({info['sol_status']}) and no solution")
    xv = np.array([v or 0.0 for v in values]) if have else None
    if relax:
        if not optimal:
            warnings.warn(f"PuLP solver {info['solver']} stopped with status {status!r} "
                          f"({info['sol_status']}) before the LP optimum",
                          InferenceTimeLimitWarning, stacklevel=2)
        Y, Z = _unpack(energy, xv, ny, index)
        info["seconds"] = time.perf_counter() - t0
        return InferenceResult(Y, _round(Y, multilabel)[0], float(-(c @ xv)), Z=Z,
                               optimal=optimal, info=info)
    R = _round(_unpack(energy, xv, ny, index)[0], multilabel)[1] if have else None
    if not optimal:
        start = _start_labelling(energy, multilabel)
        if R is None or energy.score(start) > energy.score(R):
            R = energy.as_indicator(start) if not multilabel else start
            info["returned"] = "seed"
            what = ("it had no solution: the starting labelling (expansion moves) is "
                    "returned" if not have else
                    "its incumbent was no better than the starting labelling, returned instead")
        else:
            info["returned"] = "incumbent"
            what = "returning its best incumbent"
        warnings.warn(f"PuLP solver {info['solver']} stopped (status {status!r}, "
                      f"{info['sol_status']}; time limit {time_limit} s): {what}",
                      InferenceTimeLimitWarning, stacklevel=2)
    else:
        info["returned"] = "incumbent"
    labels = np.argmax(R, axis=1) if not multilabel else np.full(len(R), -1)
    info["seconds"] = time.perf_counter() - t0
    return InferenceResult(R, labels, energy.score(R), optimal=optimal, info=info)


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

    _min_warm_iterations = 1000

    def __init__(self, edges, n_nodes, n_classes):
        uniq = canonical_edges(edges)[0]
        K = n_classes
        template = Energy(np.zeros((n_nodes, K)), uniq, np.zeros((len(uniq), K, K)))
        c, A, lo, hi, ny, self._index = build_program(template)
        self._h = _highs_model(c, A, lo, hi)
        self._n = len(c)
        self._idx = np.arange(self._n, dtype=np.int32)
        self._ny = ny
        self._cold_iterations = None
        self.n_restarts = 0
        self.edges = uniq

    def solve(self, energy, *, multilabel=False, time_limit=None):
        """Solve the relaxation for an energy on the same graph."""
        if multilabel:
            return solve_lp(energy, multilabel=True, time_limit=time_limit)
        highspy = _highspy()
        t0 = time.perf_counter()
        energy = energy.canonical()
        if energy.edges.shape != self.edges.shape or np.any(energy.edges != self.edges):
            raise ValueError("WarmStartLP: the energy is on another graph")
        c = -np.concatenate([energy.unary.ravel(), energy.pairwise.ravel()])
        h = self._h
        h.changeColsCost(self._n, self._idx, c)
        limit = float(time_limit) if time_limit else highspy.kHighsInf
        h.setOptionValue("time_limit", limit)
        warm = self._cold_iterations is not None
        # a warm dual simplex now and then stalls for minutes on these
        # degenerate programs; past a few times the iterations of a cold solve
        # it starts afresh (counted in iterations, not seconds, so that the
        # answer does not depend on the machine's load)
        h.setOptionValue("simplex_iteration_limit",
                         max(self._min_warm_iterations, 5 * self._cold_iterations)
                         if warm else highspy.kHighsIInf)
        h.run()
        status = h.getModelStatus()
        if warm and status == highspy.HighsModelStatus.kIterationLimit:
            h.clearSolver()
            h.setOptionValue("simplex_iteration_limit", highspy.kHighsIInf)
            if time_limit:
                h.setOptionValue("time_limit", max(limit - (time.perf_counter() - t0), 1e-3))
            h.run()
            status = h.getModelStatus()
            self.n_restarts += 1
            warm = False
        if not warm:
            self._cold_iterations = int(h.getInfo().simplex_iteration_count)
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
