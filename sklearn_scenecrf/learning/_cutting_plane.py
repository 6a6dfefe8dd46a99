"""1-slack cutting-plane training of structural SVMs (Joachims, Finley & Yu 2009).

Solves, with margin rescaling,

    min_w,xi  1/2 ||w||^2 + C xi
    s.t. for every tuple (ybar_1..ybar_n):
         1/n sum_i w . (Psi(x_i, y_i) - Psi(x_i, ybar_i)) >= 1/n sum_i Delta(y_i, ybar_i) - xi

by growing a working set of these joint constraints.  The dual on the working
set, ``max_a a.b - 1/2 a' G a`` s.t. ``a >= 0, sum a <= C``, is solved exactly
by HiGHS' QP solver.  Constraint caching: each scene keeps the labellings its
loss-augmented inference returned; while a constraint built from the caches
alone is violated by more than ``tol``, no inference is run.
"""

import logging
import time

import numpy as np
import scipy.sparse as sp

from ..utils._progress import advance, log, progress

__all__ = ["OneSlackResult", "solve_dual_qp", "one_slack_cutting_plane", "primal_bound"]

_logger = logging.getLogger(__name__)


def _project_capped_simplex(v, cap=1.0):
    """Euclidean projection onto ``{x >= 0, sum(x) <= cap}``."""
    x = np.maximum(v, 0.0)
    if x.sum() <= cap:
        return x
    u = np.sort(v)[::-1]
    css = np.cumsum(u) - cap
    k = np.arange(1, len(v) + 1)
    rho = np.nonzero(u - css / k > 0)[0][-1]
    return np.maximum(v - css[rho] / (rho + 1.0), 0.0)


def _dual_pg(Q, b, cap, x0, n_iter=20000, tol=1e-13):
    """Accelerated projected gradient: ``max x.b - 1/2 x'Qx``, ``x >= 0``, ``sum(x) <= cap``."""
    L = max(np.linalg.eigvalsh(Q)[-1], 1e-12)
    x = y = _project_capped_simplex(x0, cap)
    t = 1.0
    for _ in range(n_iter):
        x_new = _project_capped_simplex(y + (b - Q @ y) / L, cap)
        t_new = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        y = x_new + (t - 1.0) / t_new * (x_new - x)
        if np.abs(x_new - x).max() <= tol * max(1.0, np.abs(x_new).max()):
            x = x_new
            break
        x, t = x_new, t_new
    return x


def solve_dual_qp(G, b, C):
    """``argmax_a a.b - 1/2 a' G a`` subject to ``a >= 0`` and ``sum(a) <= C``.

    Solved exactly by HiGHS' active-set QP solver after rescaling: with
    ``s = max diag(G)`` and ``a = u / s`` the problem becomes
    ``max u.b - 1/2 u'(G/s)u`` with ``sum(u) <= C s``, where every number is
    of order one (the raw Gram matrix of joint-feature differences is of
    order 1e8, which stalls the solver or drowns in its tolerances).  If
    HiGHS does not finish, fails, or highspy cannot be imported,
    accelerated projected gradient takes over.
    """
    m = len(b)
    b = np.asarray(b, dtype=float)
    s = max(float(np.max(np.diag(G))), 1e-300)
    Q = np.asarray(G, dtype=float) / s
    cap = C * s
    try:
        u, ok = _highs_qp(Q, b, cap)
    except Exception:  # noqa: BLE001 - no working highspy: the gradient method alone
        u, ok = np.zeros(m), False
    if not ok:
        u = _dual_pg(Q, b, cap, u)
    return _project_capped_simplex(u, cap) / s


def _highs_qp(Q, b, cap):
    """The rescaled dual in HiGHS' QP solver: ``(u, optimal)``."""
    import highspy

    from ..utils._highs import new_highs

    m = len(b)
    h = new_highs()
    h.setOptionValue("qp_iteration_limit", 20 * m + 1000)
    h.setOptionValue("time_limit", 10.0)
    inf = highspy.kHighsInf
    idx = np.arange(m, dtype=np.int32)
    h.addVars(m, np.zeros(m), np.full(m, inf))
    h.changeColsCost(m, idx, -b)
    h.addRow(-inf, cap, m, idx, np.ones(m))
    L = sp.csc_matrix(np.tril(Q + 1e-12 * np.eye(m)))
    h.passHessian(m, L.nnz, highspy.HessianFormat.kTriangular,
                  L.indptr.astype(np.int32), L.indices.astype(np.int32), L.data)
    h.run()
    u = np.maximum(np.asarray(h.getSolution().col_value, dtype=float), 0.0)
    if len(u) != m or not np.all(np.isfinite(u)):
        u = np.zeros(m)
    return u, h.getModelStatus() == highspy.HighsModelStatus.kOptimal


def primal_bound(psi_true, w, upper, C):
    """An upper bound on the SVM's objective at ``w`` from bounds on every scene's maximum.

    The objective is ``1/2 |w|^2 + C mean_i H_i``, ``H_i >= 0`` the scene's
    loss-augmented maximum less its truth's score, so ``upper`` (one bound on
    that maximum per scene) bounds it; inf when a bound is missing (None or
    not finite).
    """
    if upper is None:
        return np.inf
    upper = np.asarray(upper, dtype=float)
    if not np.all(np.isfinite(upper)):
        return np.inf
    return 0.5 * w @ w + C * float(np.mean(np.maximum(upper - psi_true @ w, 0.0)))


class OneSlackResult:
    """Weights and training trace of :func:`one_slack_cutting_plane`."""

    def __init__(self, w, n_iter, converged, history, n_constraints):
        self.w = w
        self.n_iter = n_iter
        self.converged = converged
        self.history = history
        self.n_constraints = n_constraints


def one_slack_cutting_plane(psi_true, oracle, C, *, tol=1e-3, max_iter=500,
                            cache_size=5, inactive_window=50, max_cache_rounds=5,
                            cycle=True, stabilization=1.0, verbose=0):
    """Train by the 1-slack cutting-plane algorithm with constraint caching.

    Parameters
    ----------
    psi_true : ndarray of shape (n_samples, n_weights)
        Joint feature vectors of the true labellings.
    oracle : callable or sequence of callables
        ``oracle(w) -> (psi_hat, loss)`` with arrays of shape
        ``(n_samples, n_weights)`` and ``(n_samples,)``: the result of
        loss-augmented inference ``argmax_y Delta(y_i, y) + w . Psi(x_i, y)``
        for every sample.  With several, each is used until it finds no
        constraint violated by more than ``tol``, then the next takes over
        from the same working set: cheap approximate oracles first, the one
        that certifies convergence last.
    C : float
        Regularisation: weight of the (averaged) slack.
    tol : float
        Stop when the most violated constraint is violated by at most ``tol``
        (in units of the loss).
    max_iter : int
        Maximum number of oracle calls.
    cache_size : int
        Labellings kept per sample.
    inactive_window : int
        Constraints whose dual weight stayed zero this many iterations are
        dropped from the working set.
    max_cache_rounds : int
        Constraints taken from the caches in a row before inference runs again.
    cycle : bool
        With several oracles, go back to the first after every round in which
        a later one found a violated constraint (its cheap rounds then follow
        the new ``w``); convergence is still certified by the last oracle.
    stabilization : float in (0, 1]
        Where the last oracle is asked (in-out separation, as OCAS does for
        linear SVMs, Franc & Sonnenburg 2009): at ``(1 - mu) w_best + mu w``
        between the best weights found so far and the working set's
        optimum, instead of at the optimum itself, which jumps about while
        the working set is small.  Then the loop stops when the primal
        objective of ``w_best`` is within ``C * tol`` of the working set's
        dual, and ``w_best`` is returned.  ``1`` asks at the optimum and
        stops on the violation alone, as Joachims et al. do.
    verbose : int
        0: silent.  1: a progress bar on stderr over the rounds of inference,
        showing the violation, the certified gap and its target ``C * tol``.
        2: also a log line per round (logger ``sklearn_scenecrf``).  The
        result does not depend on it.

    Returns
    -------
    OneSlackResult
    """
    with progress(verbose, desc="learning (1-slack cutting plane)", unit="rounds") as bar:
        return _one_slack(psi_true, oracle, C, tol, max_iter, cache_size, inactive_window,
                          max_cache_rounds, cycle, stabilization, verbose, bar)


def _one_slack(psi_true, oracle, C, tol, max_iter, cache_size, inactive_window,
               max_cache_rounds, cycle, stabilization, verbose, bar):
    """The loop of :func:`one_slack_cutting_plane`, advancing ``bar`` every round."""
    oracles = list(oracle) if isinstance(oracle, (list, tuple)) else [oracle]
    stage = 0
    n, D = psi_true.shape
    w = np.zeros(D)
    # per-sample ring buffers of (Psi(y_i) - Psi(ybar), Delta) from past inference
    # slot-major: the filled slots are one block for a single matrix-vector product
    cache_dpsi = np.zeros((cache_size, n, D))
    cache_loss = np.zeros((cache_size, n))
    cache_fill = 0
    gbuf = np.zeros((16, D))  # working-set constraints, grown by doubling
    gs = gbuf[:0]
    bs = np.zeros(0)
    idle = np.zeros(0, dtype=int)
    G = np.zeros((0, 0))
    alpha = np.zeros(0)
    history = []
    converged = False
    t0 = time.perf_counter()
    n_iter = n_cached = streak = 0
    w_best, primal_best = None, np.inf
    while True:
        # gs @ w through the Gram matrix (w = alpha @ gs): no pass over the
        # ~1e5-wide working set
        xi = max(0.0, float(np.max(bs - G @ alpha))) if len(bs) else 0.0
        from_cache = False
        # a few cheap rounds between inference calls (more cost more in QP
        # solves than they save)
        if len(bs) and cache_fill and streak < max_cache_rounds:
            # the most violated constraint the caches can make; y_i itself
            # (violation 0) is always a candidate
            filled = min(cache_fill, cache_size)
            viol = cache_loss[:filled] - (
                cache_dpsi[:filled].reshape(filled * n, D) @ w).reshape(filled, n)
            k = np.argmax(viol, axis=0)
            use = np.flatnonzero(viol[k, np.arange(n)] > 0)
            g = np.zeros(D)
            for i in use:  # in place: a fancy-indexed sum copies every row first
                g += cache_dpsi[k[i], i]
            g /= n
            b = float(cache_loss[k[use], use].sum()) / n
            from_cache = b - g @ w > xi + tol
            n_cached += from_cache
            streak = streak + 1 if from_cache else 0
        else:
            streak = 0
        if not from_cache:
            if n_iter >= max_iter:
                break
            n_iter += 1
            last = stage == len(oracles) - 1
            # below 1 the last oracle's rounds stop on the certified gap
            gap_stop = last and stabilization < 1.0
            stable = gap_stop and w_best is not None
            w_query = (1.0 - stabilization) * w_best + stabilization * w if stable else w
            out = oracles[stage](w_query)
            psi_hat, loss = out[0], out[1]
            # bounds on every scene's loss-augmented maximum, where the oracle
            # gives them (a plain (psi, loss) oracle on the last stage is exact)
            upper = out[2] if len(out) > 2 else None
            dpsi = psi_true - psi_hat
            slot = cache_fill % cache_size
            cache_dpsi[slot] = dpsi
            cache_loss[slot] = loss
            cache_fill += 1
            g = dpsi.mean(axis=0)
            b = float(np.mean(loss))
            violation = b - g @ w - xi
            # the objective at the query point (exact: the oracle maximises
            # there), and the working set's dual objective at alpha: a lower
            # bound on the optimum even where the QP solve was not exact
            primal = 0.5 * w_query @ w_query + C * max(0.0 if stable else xi, b - g @ w_query)
            dual = float(alpha @ bs) - 0.5 * w @ w if len(bs) else 0.0
            if upper is not None:
                bound = primal_bound(psi_true, w_query, upper, C)
            elif len(out) == 2 and last:
                bound = primal
            else:
                bound = np.inf
            if bound < primal_best:
                w_best, primal_best = w_query, bound
            gap = primal_best - dual
            # what this round proves: the best certified primal less the dual
            certified = gap if gap_stop else bound - dual
            history.append({"iter": n_iter, "oracle": stage, "violation": violation, "xi": xi,
                            "loss": b, "primal": primal, "gap": gap,
                            "certified_gap": certified,
                            "seconds": time.perf_counter() - t0,
                            "n_constraints": len(bs), "n_cached": n_cached})
            advance(bar, violation=violation, gap=certified, target=C * tol)
            log(_logger, verbose, 2, "1-slack round %d: violation %.5f, xi %.5f, loss %.4f, "
                "primal %.5f, certified gap %.3g (target %.3g), %d constraints, %.1f s",
                n_iter, violation, xi, b, primal, certified, C * tol, len(bs),
                time.perf_counter() - t0)
            if certified <= C * tol:
                converged = True
                if not gap_stop:
                    w = w_query
                break
            if last and not np.isfinite(bound) and primal - dual <= C * tol:
                break  # an oracle without bounds finds nothing more: uncertified
            if not last and violation <= tol:
                log(_logger, verbose, 2, "1-slack: oracle %d found nothing to add, oracle %d "
                    "takes over", stage + 1, stage + 2)
                stage += 1
                continue
            if cycle and stage:
                # a costlier oracle is about to move w: cheap ones go first again
                stage = 0
        # add the constraint and re-solve the dual
        row = gs @ g
        m = len(bs)
        G2 = np.empty((m + 1, m + 1))
        G2[:m, :m] = G
        G2[m, :m] = row
        G2[:m, m] = row
        G2[m, m] = g @ g
        G = G2
        if m + 1 > len(gbuf):
            gbuf = np.vstack([gbuf[:m], np.zeros((max(16, m), D))])
        gbuf[m] = g
        gs = gbuf[:m + 1]
        bs = np.append(bs, b)
        idle = np.append(idle, 0)
        alpha = solve_dual_qp(G, bs, C)
        w = alpha @ gs
        idle = np.where(alpha > 1e-12, 0, idle + 1)
        keep = idle < inactive_window
        if not keep.all():
            # the last kept rows fill the holes: a few row copies instead of
            # shifting the whole buffer (rows of ~1e5 weights); the order of
            # the working set does not matter
            kept = np.flatnonzero(keep)
            m_new = len(kept)
            order = np.arange(m_new)
            holes = np.flatnonzero(~keep[:m_new])
            order[holes] = kept[kept >= m_new]
            gbuf[holes] = gbuf[order[holes]]
            gs = gbuf[:m_new]
            bs, idle, alpha = bs[order], idle[order], alpha[order]
            G = G[np.ix_(order, order)]
    if stabilization < 1.0 and w_best is not None:
        w = w_best
    return OneSlackResult(w, n_iter, converged, history, len(bs))
