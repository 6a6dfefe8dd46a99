"""Compiled pairwise Frank-Wolfe over cached planes (:class:`~.learners.MultiPlaneLearner`).

The working set of the multi-plane learner is solved through the Gram
matrix of its planes: a pairwise step in scene ``i`` costs one pass over
the scene's planes and one update of every plane's score, instead of
products with the ~1e3-1e5-wide planes themselves.  Compiled by numba where
it imports (the same lazy loading as :mod:`sklearn_scenecrf.inference._graphcut`);
without it the same function runs as Python.
"""

import numpy as np

__all__ = ["pairwise_fw"]

_kernel = None


def _inner(Q, L, beta, used, cap, pw, lb, lam, order, max_passes, target, idle):
    """Pairwise FW passes, in place; returns ``(passes, last pass's FW gap)``.

    Plane ``k`` of scene ``i`` is slot ``i * cap + k``; ``pw[s]`` is the
    plane's product with ``w`` and ``lb[i]`` the scene's weighted loss.
    """
    n = len(used)
    total = 0.0
    passes = 0
    for _ in range(max_passes):
        passes += 1
        total = 0.0
        for r in range(n):
            i = order[(r + passes * 7919) % n]
            m = used[i]
            s0 = i * cap
            wi = 0.0
            for k in range(m):
                wi += beta[i, k] * pw[s0 + k]
            best, away = -1, -1
            gb, ga = -np.inf, np.inf
            for k in range(m):
                gk = lam * (wi - pw[s0 + k]) - lb[i] + L[s0 + k]
                if gk > gb:
                    gb, best = gk, k
                if beta[i, k] > 0.0 and gk < ga:
                    ga, away = gk, k
            if gb > 0.0:
                total += gb
            if best < 0 or away < 0 or best == away or gb - ga <= 0.0:
                continue
            b, a = s0 + best, s0 + away
            dd = Q[b, b] + Q[a, a] - 2.0 * Q[a, b]
            step = beta[i, away]
            if dd > 0.0:
                step = min((gb - ga) / (lam * dd), step)
            if step <= 0.0:
                continue
            beta[i, best] += step
            beta[i, away] -= step
            if beta[i, away] < 1e-15:
                beta[i, away] = 0.0
            lb[i] += step * (L[b] - L[a])
            # Q is symmetric: its rows b and a are read contiguously, and
            # only the scenes' used slots
            for j in range(n):
                for s in range(j * cap, j * cap + used[j]):
                    pw[s] += step * (Q[b, s] - Q[a, s])
            for k in range(m):
                idle[i, k] += 1
            idle[i, best] = 0
        if total <= target:
            break
    return passes, total


def pairwise_fw(Q, L, beta, used, cap, pw, lb, lam, order, max_passes, target, idle):
    """:func:`_inner`, compiled on first use where numba imports."""
    global _kernel
    if _kernel is None:
        from ..utils._numba import import_numba

        numba = import_numba()
        _kernel = numba.njit(cache=True, nogil=True)(_inner) if numba is not None else _inner
    return _kernel(Q, L, beta, used, np.int64(cap), pw, lb, float(lam), order,
                   np.int64(max_passes), float(target), idle)
