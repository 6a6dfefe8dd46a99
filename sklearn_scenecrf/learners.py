"""Structural-SVM learners: the 1-slack cutting plane and block-coordinate Frank-Wolfe.

Every learner minimises the same objective,

    P(w) = 1/2 ||w||^2 + C/n sum_i H_i(w),
    H_i(w) = max_y Delta(y_i, y) + w . (Psi(x_i, y) - Psi(x_i, y_i)),

given the joint feature vectors of the true labellings and a list of
:mod:`~sklearn_scenecrf.oracles` (loss-augmented inference): cheap ones
first, the last one exact.  ``fit(psi_true, oracles, C)`` returns a
:class:`LearnerResult`; its ``converged`` is True only when the last, exact
oracle proved every one of its answers optimal at the returned weights and
the duality gap ``P(w) - D`` (``D`` the objective of a feasible dual point,
a lower bound on the optimum) is at most ``C * tol``.  ``tol`` is therefore
in units of the loss (a share of segments), as in the 1-slack stopping rule
of Joachims et al. (2009): their most violated constraint within ``tol`` is
the same certificate.
"""

import time
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_random_state

from .cutting_plane import one_slack_cutting_plane
from .oracles import OracleAnswer

__all__ = ["LearnerResult", "OneSlackLearner", "BCFWLearner", "LEARNERS"]


@dataclass
class LearnerResult:
    """Weights and trace of a structural-SVM learner.

    Attributes
    ----------
    w : ndarray of shape (n_weights,)
    n_iter : int
        Rounds of loss-augmented inference (1-slack: calls on all scenes;
        BCFW: passes over the scenes).
    converged : bool
        Certified: the exact oracle's answers at ``w`` were all optimal and
        the duality gap is at most ``C * tol``.
    duality_gap : float
        The last certified gap ``P(w) - D``; NaN when no exact round ran.
    history : list of dict
        Per round: ``iter``, ``objective`` (the primal at the query point,
        as far as the oracle that answered can tell), ``gap``, ``seconds``,
        ``oracle`` (its index) and learner-specific entries.
    """

    w: np.ndarray
    n_iter: int
    converged: bool
    duality_gap: float
    history: list = field(default_factory=list)


def _answer(out):
    """An oracle's output as an :class:`OracleAnswer` (plain callables: exact, optimal)."""
    if isinstance(out, OracleAnswer):
        return out
    psi, loss = out[:2]
    optimal = out[2] if len(out) > 2 else np.ones(len(loss), dtype=bool)
    return OracleAnswer(np.asarray(psi, dtype=float), np.asarray(loss, dtype=float),
                        np.asarray(optimal, dtype=bool))


def _is_exact(oracle):
    return bool(getattr(oracle, "exact", True))


def _check(name, value, kind, low, low_closed=True):
    if not isinstance(value, kind) or isinstance(value, bool) or not (
            value >= low if low_closed else value > low):
        raise ValueError(f"{name} must be a number {'>=' if low_closed else '>'} {low}, "
                         f"got {value!r}")


class OneSlackLearner:
    """The 1-slack cutting plane with constraint caching (Joachims, Finley & Yu 2009).

    A working set of joint constraints, its dual solved exactly (HiGHS' QP);
    see :func:`~sklearn_scenecrf.cutting_plane.one_slack_cutting_plane` for
    the caching, the hand-over from cheap oracles to the exact one and the
    stabilisation.

    Parameters
    ----------
    tol : float, default=1e-3
        Certified when the exact oracle's most violated constraint is
        violated by at most ``tol`` (gap ``C * tol``).
    max_iter : int, default=300
        Rounds of loss-augmented inference.
    stabilization : float in (0, 1], default=1.0
        Where the exact oracle is asked (in-out separation); see the
        cutting-plane function.
    cache_size : int, default=5
        Labellings kept per scene for rounds without inference.
    verbose : int, default=0
    """

    def __init__(self, *, tol=1e-3, max_iter=300, stabilization=1.0, cache_size=5, verbose=0):
        self.tol = tol
        self.max_iter = max_iter
        self.stabilization = stabilization
        self.cache_size = cache_size
        self.verbose = verbose

    def fit(self, psi_true, oracles, C):
        """Learn ``w``; see the module docstring."""
        _check("tol", self.tol, Real, 0)
        _check("max_iter", self.max_iter, Integral, 1)
        _check("cache_size", self.cache_size, Integral, 1)
        oracles = list(oracles) if isinstance(oracles, (list, tuple)) else [oracles]
        flags = []

        def wrap(oracle):
            def call(w):
                a = _answer(oracle(w))
                flags.append(bool(np.all(a.optimal)) and _is_exact(oracle))
                return a.psi, a.loss

            return call

        res = one_slack_cutting_plane(psi_true, [wrap(o) for o in oracles], C, tol=self.tol,
                                      max_iter=self.max_iter, cache_size=self.cache_size,
                                      stabilization=self.stabilization, verbose=self.verbose)
        # only rounds of the last (exact) oracle can certify
        certified = res.converged and bool(flags) and flags[-1]
        last_exact = [h for h, ok in zip(res.history, flags) if ok]
        # certified means the last round was exact, so this is its gap
        gap = float(last_exact[-1]["certified_gap"]) if last_exact else float("nan")
        for h, ok in zip(res.history, flags):
            h["objective"] = h["primal"]
            h["certified"] = ok
        return LearnerResult(res.w, res.n_iter, certified, gap, res.history)


class BCFWLearner:
    """Block-coordinate Frank-Wolfe on the structural-SVM dual (Lacoste-Julien et al. 2013).

    Each step asks the oracle about one scene and moves that scene's block
    of the dual by an exact line search; with ``n_planes > 0`` every scene
    keeps its last planes (labellings) and a step first tries the best of
    them, calling the oracle only when the cached plane's gap is below
    ``cache_factor`` times the scene's share of the last gap (the
    multi-plane variant of Shah, Kolmogorov & Lampert 2015).  After a pass
    whose gap estimate is within ``C * tol``, the exact oracle answers every
    scene at the same ``w``: that gap, if its answers are optimal, certifies.

    Parameters
    ----------
    tol : float, default=1e-3
    max_iter : int, default=300
        Passes over the scenes.
    n_planes : int, default=5
        Planes cached per scene (0: plain BCFW).
    cache_factor : float, default=0.25
    random_state : int, RandomState instance or None, default=None
        Order of the scenes in each pass.
    verbose : int, default=0
    """

    def __init__(self, *, tol=1e-3, max_iter=300, n_planes=5, cache_factor=0.25,
                 random_state=None, verbose=0):
        self.tol = tol
        self.max_iter = max_iter
        self.n_planes = n_planes
        self.cache_factor = cache_factor
        self.random_state = random_state
        self.verbose = verbose

    def fit(self, psi_true, oracles, C):
        """Learn ``w``; see the module docstring."""
        _check("tol", self.tol, Real, 0)
        _check("max_iter", self.max_iter, Integral, 1)
        _check("n_planes", self.n_planes, Integral, 0)
        oracles = list(oracles) if isinstance(oracles, (list, tuple)) else [oracles]
        rng = check_random_state(self.random_state)
        n, D = psi_true.shape
        lam = 1.0 / C
        # block i of the dual: w_i = sum_y alpha_iy (psi_i - psi(y)) / (lam n), l_i likewise
        Wi = np.zeros((n, D))
        Li = np.zeros(n)
        w = np.zeros(D)
        ell = 0.0
        planes = [[] for _ in range(n)]  # (ws, ls) per cached labelling
        share = np.full(n, np.inf)  # each scene's gap when it was last asked
        history = []
        t0 = time.perf_counter()
        cheap = oracles[:-1]
        exact = oracles[-1]
        stage = 0
        n_calls = 0
        certified, cert_gap = False, float("nan")
        k = 0
        for it in range(1, int(self.max_iter) + 1):
            oracle = (cheap + [exact])[min(stage, len(cheap))]
            gap_est = 0.0
            for i in rng.permutation(n):
                ws = ls = None
                if self.n_planes and planes[i]:
                    P = np.array([p[0] for p in planes[i]])
                    Lp = np.array([p[1] for p in planes[i]])
                    g = lam * (Wi[i] - P) @ w - Li[i] + Lp
                    j = int(np.argmax(g))
                    if g[j] >= self.cache_factor * share[i]:
                        ws, ls, gi = P[j], Lp[j], g[j]
                if ws is None:
                    a = _answer(oracle(w, [i]))
                    n_calls += 1
                    ws = (psi_true[i] - a.psi[0]) / (lam * n)
                    ls = a.loss[0] / n
                    gi = lam * (Wi[i] - ws) @ w - Li[i] + ls
                    share[i] = max(gi, 0.0)
                    if self.n_planes:
                        planes[i].append((ws, ls))
                        if len(planes[i]) > self.n_planes:
                            planes[i].pop(0)
                gap_est += max(gi, 0.0)
                d = Wi[i] - ws
                dd = d @ d
                gamma = 1.0 if dd <= 0 else min(max(gi / (lam * dd), 0.0), 1.0)
                if gamma <= 0:
                    continue
                new_wi = (1 - gamma) * Wi[i] + gamma * ws
                new_li = (1 - gamma) * Li[i] + gamma * ls
                w += new_wi - Wi[i]
                ell += new_li - Li[i]
                Wi[i], Li[i] = new_wi, new_li
                k += 1
            dual = C * (ell - 0.5 * lam * w @ w)
            history.append({"iter": it, "oracle": min(stage, len(cheap)),
                            "gap": C * gap_est, "dual": dual,
                            "objective": dual + C * gap_est,
                            "seconds": time.perf_counter() - t0, "n_calls": n_calls})
            if self.verbose:
                print(f"[bcfw] pass {it:4d}  gap~ {C * gap_est:.3g}  dual {dual:.6g}  "
                      f"{time.perf_counter() - t0:.1f}s")
            if gap_est > self.tol:
                continue
            if stage < len(cheap):
                stage += 1  # the next oracle takes over
                continue
            # every scene at one w, by the exact oracle: the certified gap
            a = _answer(exact(w))
            n_calls += n
            ws_all = (psi_true - a.psi) / (lam * n)
            ls_all = a.loss / n
            g_all = lam * (Wi - ws_all) @ w - Li + ls_all
            gap = float(C * np.sum(g_all))
            history[-1].update(certified_gap=gap, objective=dual + gap)
            if np.all(a.optimal) and _is_exact(exact) and gap <= C * self.tol:
                certified, cert_gap = True, gap
                break
            cert_gap = gap if np.all(a.optimal) and _is_exact(exact) else cert_gap
            share[:] = np.maximum(g_all, 0.0)
            if self.n_planes:
                for i in range(n):
                    planes[i].append((ws_all[i], ls_all[i]))
                    if len(planes[i]) > self.n_planes:
                        planes[i].pop(0)
            stage = 0 if cheap else stage
        return LearnerResult(w.copy(), len(history), certified, cert_gap, history)


#: The learners by name (``ParsimoniousMRFClassifier(learner=...)``).
LEARNERS = {"one_slack": OneSlackLearner, "bcfw": BCFWLearner}
