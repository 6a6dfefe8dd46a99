"""Structural-SVM learners: multi-plane BCFW, the 1-slack cutting plane and BCFW.

Every learner minimises the same objective,

    P(w) = 1/2 ||w||^2 + C/n sum_i H_i(w),
    H_i(w) = max_y Delta(y_i, y) + w . (Psi(x_i, y) - Psi(x_i, y_i)),

given the joint feature vectors of the true labellings and a list of
:mod:`~sklearn_scenecrf.learning` (loss-augmented inference), cheap ones
first.  ``fit(psi_true, oracles, C)`` returns a :class:`LearnerResult`; its
``converged`` is True only when, at the returned weights, ``P(w)`` computed
from upper bounds on every scene's loss-augmented maximum (an exact
oracle's optimal answers, or the dual bounds an oracle such as
:class:`~sklearn_scenecrf.learning.MPLPOracle` returns) is within
``C * tol`` of ``D``, the objective of a feasible dual point and so a lower
bound on the optimum.  ``tol`` is therefore in units of the loss (a share
of segments), as in the 1-slack stopping rule of Joachims et al. (2009):
their most violated constraint within ``tol``, found by an exact oracle, is
the same certificate.
"""

import logging
import time
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_random_state

from ..utils._progress import advance, log, progress
from ._cutting_plane import one_slack_cutting_plane, primal_bound
from ._oracles import OracleAnswer

__all__ = ["LearnerResult", "MultiPlaneLearner", "OneSlackLearner", "BCFWLearner", "LEARNERS"]

_logger = logging.getLogger(__name__)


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
        Certified: the duality gap at ``w``, from the oracles' bounds (or
        optimal answers), is at most ``C * tol``.
    duality_gap : float
        The certified gap ``P(w) - D`` at ``w`` if converged, else the
        smallest one seen; NaN when no round gave bounds on every scene.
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


def _upper(a, oracle, w):
    """Upper bounds on every asked scene's loss-augmented maximum (inf: unknown), or None.

    The oracle's own bounds where it gives them; else an exact oracle's
    optimal answers are their own bound.
    """
    value = a.loss + a.psi @ w
    if a.upper is not None:
        up = np.maximum(np.asarray(a.upper, dtype=float), value)
        if _is_exact(oracle):
            up = np.where(a.optimal, value, up)
        return up
    if not _is_exact(oracle) or not np.any(a.optimal):
        return None
    return np.where(a.optimal, value, np.inf)


def _check(name, value, kind, low, low_closed=True):
    if not isinstance(value, kind) or isinstance(value, bool) or not (
            value >= low if low_closed else value > low):
        raise ValueError(f"{name} must be a number {'>=' if low_closed else '>'} {low}, "
                         f"got {value!r}")


class OneSlackLearner:
    """The 1-slack cutting plane with constraint caching (Joachims, Finley & Yu 2009).

    A working set of joint constraints, its dual solved exactly (HiGHS' QP);
    see :func:`~sklearn_scenecrf.learning.one_slack_cutting_plane` for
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
        0: silent.  1: a progress bar on stderr over the rounds, showing the
        violation, the certified gap and its target ``C * tol``.  2: also a
        log line per round (logger ``sklearn_scenecrf``).  The result does
        not depend on it.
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

        def wrap(oracle):
            def call(w):
                a = _answer(oracle(w))
                return a.psi, a.loss, _upper(a, oracle, w)

            return call

        res = one_slack_cutting_plane(psi_true, [wrap(o) for o in oracles], C, tol=self.tol,
                                      max_iter=self.max_iter, cache_size=self.cache_size,
                                      stabilization=self.stabilization, verbose=self.verbose)
        gaps = [h["certified_gap"] for h in res.history if np.isfinite(h["certified_gap"])]
        gap = float(res.history[-1]["certified_gap"]) if res.converged else \
            (float(min(gaps)) if gaps else float("nan"))
        for h in res.history:
            h["objective"] = h["primal"]
            h["certified"] = bool(np.isfinite(h["certified_gap"]))
        return LearnerResult(res.w, res.n_iter, bool(res.converged), gap, res.history)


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
        0: silent.  1: a progress bar on stderr over the passes, showing the
        gap estimate and its target ``C * tol``.  2: also a log line per pass
        (logger ``sklearn_scenecrf``).  The result does not depend on it.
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
        with progress(self.verbose, desc="learning (BCFW)", unit="passes") as bar:
            return self._fit(psi_true, oracles, C, bar)

    def _fit(self, psi_true, oracles, C, bar):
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
        certified, cert_gap = False, np.inf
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
            advance(bar, gap=C * gap_est, target=C * self.tol)
            log(_logger, self.verbose, 2, "BCFW pass %d: gap estimate %.3g (target %.3g), "
                "dual %.6g, %.1f s", it, C * gap_est, C * self.tol, dual,
                time.perf_counter() - t0)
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
            gap = primal_bound(psi_true, w, _upper(a, exact, w), C) - dual
            history[-1].update(certified_gap=gap, objective=dual + gap)
            if gap <= C * self.tol:
                certified, cert_gap = True, gap
                break
            cert_gap = min(gap, cert_gap) if np.isfinite(cert_gap) else gap
            share[:] = np.maximum(g_all, 0.0)
            if self.n_planes:
                for i in range(n):
                    planes[i].append((ws_all[i], ls_all[i]))
                    if len(planes[i]) > self.n_planes:
                        planes[i].pop(0)
            stage = 0 if cheap else stage
        return LearnerResult(w.copy(), len(history), certified,
                             cert_gap if np.isfinite(cert_gap) else float("nan"), history)


class MultiPlaneLearner:
    """Batched multi-plane block-coordinate Frank-Wolfe (an n-slack working set).

    Each round asks the oracle about every scene at one ``w``: its answers,
    with the oracle's bounds, give the certified duality gap there; each
    answer that improves on its scene's working set joins it (at most
    ``n_planes`` labellings per scene, the true one always among them).  Then
    block-coordinate pairwise Frank-Wolfe steps over the cached planes only
    (the multi-plane idea of Shah, Kolmogorov & Lampert 2015, with the
    pairwise steps of Lacoste-Julien & Jaggi 2015), scene after scene, through
    the Gram matrix of the planes, until the working set's own gap is a small
    share of the last round's: the working set is solved far more exactly
    than by one step per oracle call, so far fewer rounds of inference are
    needed than by plain BCFW or by the 1-slack cutting plane, whose one
    joint constraint a round learns little near the optimum.

    With several oracles (cheap ones first), a cheap one answers until it
    finds (almost) nothing to add; the next one then answers once, and the
    cheap ones take over again when it did find something.

    Parameters
    ----------
    tol : float, default=1e-3
        Certified when the duality gap is at most ``C * tol``.
    max_iter : int, default=300
        Rounds of inference over all scenes.
    n_planes : int, default=100
        Labellings cached per scene (also capped so that the planes and
        their Gram matrix take at most ``cache_bytes``).
    max_inner : int, default=2000
        Passes over the cached planes between two rounds.
    inner_ratio : float, default=0.02
        The passes stop once the working set's gap is this share of what
        the last round found.
    cache_bytes : float, default=4e8
    random_state : int, RandomState instance or None, default=None
        Order of the scenes in the passes.
    verbose : int, default=0
        0: silent.  1: a progress bar on stderr over the rounds, showing the
        certified gap and its target ``C * tol``.  2: also a log line per
        round (logger ``sklearn_scenecrf``).  The result does not depend on it.
    """

    def __init__(self, *, tol=1e-3, max_iter=300, n_planes=100, max_inner=2000,
                 inner_ratio=0.02, cache_bytes=4e8, random_state=None, verbose=0):
        self.tol = tol
        self.max_iter = max_iter
        self.n_planes = n_planes
        self.max_inner = max_inner
        self.inner_ratio = inner_ratio
        self.cache_bytes = cache_bytes
        self.random_state = random_state
        self.verbose = verbose

    def fit(self, psi_true, oracles, C):
        """Learn ``w``; see the module docstring."""
        from ._fw import pairwise_fw

        _check("tol", self.tol, Real, 0)
        _check("max_iter", self.max_iter, Integral, 1)
        _check("n_planes", self.n_planes, Integral, 3)
        _check("max_inner", self.max_inner, Integral, 0)
        oracles = list(oracles) if isinstance(oracles, (list, tuple)) else [oracles]
        with progress(self.verbose, desc="learning (multi-plane BCFW)", unit="rounds") as bar:
            return self._fit(psi_true, oracles, C, bar, pairwise_fw)

    def _fit(self, psi_true, oracles, C, bar, pairwise_fw):
        rng = check_random_state(self.random_state)
        n, D = psi_true.shape
        lam = 1.0 / C
        # planes (n cap D) and their Gram matrix (n cap)^2, in 8-byte floats
        fit = (np.sqrt(D * D + 4.0 * self.cache_bytes / 8) - D) / (2.0 * n)
        cap = int(max(3, min(self.n_planes, fit)))
        N = n * cap
        # plane k of scene i (slot i * cap + k): (psi_i - psi(y)) / (lam n) and
        # loss / n; slot k = 0 is the true labelling (0, 0)
        P = np.zeros((N, D))
        L = np.zeros(N)
        Q = np.zeros((N, N))  # Gram matrix of the planes
        beta = np.zeros((n, cap))
        beta[:, 0] = 1.0
        used = np.ones(n, dtype=np.int64)
        idle = np.zeros((n, cap), dtype=np.int64)
        w = np.zeros(D)
        history = []
        t0 = time.perf_counter()
        stage = 0
        certified, cert_gap = False, np.inf
        rows = np.arange(n)
        for it in range(1, int(self.max_iter) + 1):
            oracle = oracles[stage]
            a = _answer(oracle(w))
            up = _upper(a, oracle, w)
            ws = (psi_true - a.psi) / (lam * n)
            ls = a.loss / n
            pw = P @ w
            lb = np.einsum("ik,ik->i", beta, L.reshape(n, cap))
            base = lam * np.einsum("ik,ik->i", beta, pw.reshape(n, cap)) - lb
            g = base + ls - lam * ws @ w
            found = float(C * np.sum(np.maximum(g, 0.0)))
            dual = C * (float(lb.sum()) - 0.5 * lam * w @ w)
            cert = primal_bound(psi_true, w, up, C) - dual
            history.append({"iter": it, "oracle": stage, "gap": found, "certified_gap": cert,
                            "dual": dual, "objective": dual + min(found, cert),
                            "seconds": time.perf_counter() - t0,
                            "n_planes": int(used.sum())})
            advance(bar, gap=cert, found=found, target=C * self.tol)
            log(_logger, self.verbose, 2, "multi-plane round %d: oracle %d, gap found %.3g, "
                "certified gap %.3g (target %.3g), dual %.6g, %d planes, %.1f s", it, stage,
                found, cert, C * self.tol, dual, int(used.sum()), time.perf_counter() - t0)
            cert_gap = min(cert_gap, cert)
            if cert <= C * self.tol:
                certified = True
                break
            if found <= 0.5 * C * self.tol:
                # nothing left for this oracle to find: the next one answers;
                # after the last, nothing can be learned (nor certified)
                if stage == len(oracles) - 1:
                    break
                stage += 1
                continue
            stage = 0
            # the answers that improve on their scenes join the planes (a full
            # scene drops its longest-unused plane of weight 0; with none, its
            # two lightest planes merge into their weighted mean, a point of
            # the same block, so that w and the dual stay as they are)
            new = []
            for i in np.flatnonzero(g > 1e-12 * max(1.0, abs(dual))):
                if used[i] < cap:
                    k = int(used[i])
                    used[i] += 1
                else:
                    free = np.flatnonzero(beta[i, 1:] <= 0.0) + 1
                    if len(free):
                        k = int(free[np.argmax(idle[i, free])])
                    else:
                        j, k = 1 + np.argsort(beta[i, 1:])[:2]
                        bj, bk = beta[i, j], beta[i, k]
                        sj, sk = i * cap + j, i * cap + k
                        P[sj] = (bj * P[sj] + bk * P[sk]) / (bj + bk)
                        L[sj] = (bj * L[sj] + bk * L[sk]) / (bj + bk)
                        beta[i, j], beta[i, k] = bj + bk, 0.0
                        new.append(sj)
                s = i * cap + k
                P[s] = ws[i]
                L[s] = ls[i]
                idle[i, k] = 0
                new.append(s)
            if new:
                new = np.asarray(new)
                live = (np.arange(cap)[None, :] < used[:, None]).ravel()
                Qn = P[new] @ P[live].T
                Q[np.ix_(new, np.flatnonzero(live))] = Qn
                Q[np.ix_(np.flatnonzero(live), new)] = Qn.T
            pw = P @ w
            lb = np.einsum("ik,ik->i", beta, L.reshape(n, cap))
            passes, inner_gap = pairwise_fw(Q, L, beta, used, cap, pw, lb, lam,
                                            rng.permutation(rows), int(self.max_inner),
                                            self.inner_ratio * found / C, idle)
            w = beta.ravel() @ P
            history[-1].update(inner_passes=int(passes), inner_gap=float(C * inner_gap))
            if self.verbose >= 2:
                _logger.debug("multi-plane round %d: %d passes over the planes, their gap %.3g",
                              it, passes, C * inner_gap)
        return LearnerResult(w.copy(), len(history), certified,
                             cert_gap if np.isfinite(cert_gap) else float("nan"), history)


#: The learners by name (``ParsimoniousMRFClassifier(learner=...)``).
LEARNERS = {"multi_plane": MultiPlaneLearner, "one_slack": OneSlackLearner,
            "bcfw": BCFWLearner}
