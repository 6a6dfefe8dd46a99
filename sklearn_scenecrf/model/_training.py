"""What :meth:`ParsimoniousMRFClassifier.fit` learns with: the learner and its oracles.

The learner is picked from :data:`_LEARNERS` and the loss-augmented oracles
are built by :data:`_ORACLE_BUILDERS`, keyed by the ``train_inference``
backend (any other backend, or a callable, by :func:`_default_oracles`).
Every builder has the signature ``build(clf, method, data, log) -> list of
oracles``, cheap first and the certifying one last.  A scene on which every
backend fails is answered by its ground truth; the failures of one fit are
kept in a :class:`_FailureLog`.  Scenes with unlabelled segments are learned
by :func:`_fit_latent`, the concave-convex procedure of the latent
structural SVM, after :func:`_drop_context_free` has dropped the unlabelled
segments that cannot matter.
"""

import logging
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from joblib import effective_n_jobs
from scipy.sparse.csgraph import connected_components
from sklearn.utils.parallel import Parallel, delayed

from ..inference import InferenceTimeLimitWarning, WarmStartLP
from ..learning import (
    BCFWLearner,
    CallbackOracle,
    CertifyingOracle,
    ExpansionOracle,
    LearnerResult,
    MPLPOracle,
    MultiPlaneLearner,
    OneSlackLearner,
)
from ..utils._progress import log as _log
from ._inference_chain import (
    GROUND_TRUTH,
    UNARY_ARGMAX,
    _captured,
    _chunks,
    _failure_key,
    _infer_scene,
    _reissue,
    _report,
)

_logger = logging.getLogger(__name__)

#: Seconds of MIP per scene when certifying after MPLP, unless ``time_limit`` is set.
_CERTIFY_TIME_LIMIT = 2.0


@dataclass
class _TrainingSet:
    """The training scenes as the learner and its oracles see them.

    Attributes
    ----------
    jfm : JointFeatureMap
        The fitted joint feature map.
    preps : list of dict
        Every scene prepared by ``jfm``.
    Ys : list of ndarray
        The true indicator matrices.
    psi_true : ndarray of shape (n_scenes, n_weights)
        The joint features of the true labellings.
    loss_unary, loss_const : list
        The loss of a labelling ``Y`` of scene ``i``: ``loss_const[i] +
        sum(loss_unary[i] * Y)``.
    """

    jfm: object
    preps: list
    Ys: list
    psi_true: np.ndarray
    loss_unary: list
    loss_const: list


class _FailureLog:
    """The failures of loss-augmented inference during one fit.

    Attributes
    ----------
    round : int
        Rounds answered so far by the oracles that log here; a failure's
        ``iteration``.
    failures : list of dict
        Every failure, in order, with its round (``inference_failures_``).
    reported : set of tuple
        The ways a scene failed that were warned of already.
    """

    def __init__(self):
        self.round = 0
        self.failures = []
        self.reported = set()

    def record(self, failed):
        """Count a round and keep its failures, warning of those not seen before.

        Parameters
        ----------
        failed : list of dict
            The round's failure records (see :func:`_infer_scene`); each gets
            its ``iteration``.
        """
        self.round += 1
        for f in failed:
            f["iteration"] = self.round
        self.failures.extend(failed)
        # a warning the first time a scene fails in a given way; every
        # failure goes to inference_failures_ and the summary at the end
        new = [f for f in failed if _failure_key(f) not in self.reported]
        self.reported.update(_failure_key(f) for f in new)
        # from the oracle's caller, as when the oracle warned itself
        _report(new, "learning", stacklevel=5)


# -- learners -----------------------------------------------------------------------
def _seed(clf):
    """The learners' seed: ``random_state``, or 0, so that a fit is deterministic."""
    return 0 if clf.random_state is None else clf.random_state


#: ``learner`` name -> ``factory(clf)``; ``"crammer_singer"`` stays a name,
#: for :func:`_fit_crammer_singer`, which needs no oracle.
_LEARNERS = {
    "one_slack": lambda clf: OneSlackLearner(tol=clf.tol, max_iter=clf.max_iter,
                                             stabilization=clf.stabilization,
                                             verbose=clf.verbose),
    "bcfw": lambda clf: BCFWLearner(tol=clf.tol, max_iter=clf.max_iter,
                                    random_state=_seed(clf), verbose=clf.verbose),
    "multi_plane": lambda clf: MultiPlaneLearner(tol=clf.tol, max_iter=clf.max_iter,
                                                 random_state=_seed(clf), verbose=clf.verbose),
    "crammer_singer": lambda clf: "crammer_singer",
}


def _auto_learner(clf, node_only):
    """The name ``learner="auto"`` stands for."""
    if node_only and clf.train_inference == "auto":
        return "crammer_singer"
    # the multi-plane learner for the default's bounded MPLP oracle; the
    # cutting plane for the others (measured on the Cornell home scenes
    # with the roof-dual oracle: 24-51 s a fold, the multi-plane 56-80 s)
    if not clf.multilabel and clf.train_inference in ("auto", "mip"):
        return "multi_plane"
    return "one_slack"


def _make_learner(clf, jfm):
    """The learner object, or ``"crammer_singer"`` for the exact multiclass SVM.

    Parameters
    ----------
    clf : ParsimoniousMRFClassifier
    jfm : JointFeatureMap

    Returns
    -------
    learner : object or str
        A learner from :data:`_LEARNERS`, or ``clf.learner`` itself when it
        is an object with ``fit(psi_true, oracles, C)``.
    """
    name = clf.learner
    node_only = not jfm.blocks and not clf.multilabel
    if name == "crammer_singer" and not node_only:
        raise ValueError("learner='crammer_singer' is the node-only multiclass SVM; it "
                         "needs potentials='node_only' (or graphs without edges) and "
                         "single-label targets")
    if name == "auto":
        name = _auto_learner(clf, node_only)
    if not isinstance(name, str):
        return name  # an object with fit(psi_true, oracles, C), used as it is
    return _LEARNERS[name](clf)


def _fit_crammer_singer(clf, data):
    """Node-only: the multiclass SVM solved exactly by dual coordinate descent.

    Parameters
    ----------
    clf : ParsimoniousMRFClassifier
    data : _TrainingSet

    Returns
    -------
    result : LearnerResult
    """
    from ..learning import crammer_singer  # imported here: importing it imports numba

    X = np.vstack([p["X"] for p in data.preps])
    y = np.concatenate([np.argmax(Y, axis=1) for Y in data.Ys])
    # a wrong segment's loss: twice the loss-unary entry at its true class, negated
    margin = np.concatenate([-2.0 * lu[np.arange(len(Y)), np.argmax(Y, axis=1)]
                             for lu, Y in zip(data.loss_unary, data.Ys)])
    weight = np.full(len(y), clf.C / len(data.preps))
    res = crammer_singer(X, y, margin, weight, C=clf.C, n_classes=len(clf.classes_),
                         tol=clf.tol, max_iter=max(10000, 30 * clf.max_iter),
                         random_state=_seed(clf), verbose=clf.verbose)
    return LearnerResult(np.asarray(res.W, dtype=float).ravel(), int(res.n_iter),
                         bool(res.converged), float(res.gap), list(res.history))


# -- loss-augmented inference -----------------------------------------------------------
def _relaxed_optimal(res):
    """A relaxation's answer solves the relaxed problem unless a limit stopped it."""
    return not (res.info or {}).get("time_limit_reached", False)


def _loss_augmented_chunk(jfm, preps, loss_unary, loss_const, w, method, multilabel,
                          time_limit, scenes, relaxed=False):
    """Loss-augmented inference on a few scenes: joint features, losses, optimality, failures.

    A scene on which every backend failed gets ``None`` for its joint
    features (its ground truth is used, see :data:`GROUND_TRUTH`), a loss
    of 0 and no optimality.  ``relaxed``: the backend solves a relaxation
    exactly, and its answers are optimal for it (a fallback's are not).
    """
    def run():
        psis, losses, optimal, failures, labels, uppers = [], [], [], [], [], []
        # the roof dual canonicalises first: merged here at less cost
        canonical = method == "qpbo (roof dual)"
        for prep, lu, lc, i in zip(preps, loss_unary, loss_const, scenes):
            energy = jfm.energy(prep, w, unary_extra=lu, canonical=canonical)
            res, failed = _infer_scene(method, energy, multilabel, time_limit, i,
                                       GROUND_TRUTH)
            failures += failed
            if res is None:
                psis.append(None)
                losses.append(0.0)
                optimal.append(False)
                labels.append(None)
                uppers.append(np.inf)
                continue
            labels.append(res.labels)
            psis.append(jfm.psi(prep, res.Y, res.Z))
            losses.append(lc + float(np.sum(lu * res.Y)))
            ok = (relaxed and not failed and _relaxed_optimal(res)) or bool(res.optimal)
            optimal.append(ok)
            # a bound on the scene's maximum: its own value if optimal, else the
            # backend's bound where it gives one (the MIP's at its time limit)
            up = (res.info or {}).get("upper") if not failed else None
            uppers.append(lc + (res.objective if ok else up) if ok or up is not None
                          else np.inf)
        return psis, losses, optimal, failures, labels, uppers

    (psis, losses, optimal, failures, labels, uppers), caught = _captured(run)
    return psis, losses, optimal, failures, caught, labels, uppers


def _logged(solve, psi_true, log):
    """An oracle's function from ``solve``: failures logged, failed scenes answered by truth.

    ``solve(w, samples) -> (psis, losses, optimal, failures[, upper])`` with
    ``None`` for a scene on which every backend failed; it gets its true
    labelling, which adds no violated constraint.  A round in which every
    scene failed leaves nothing to learn from: a RuntimeError.
    """
    n = len(psi_true)

    def oracle(w, samples=None):
        psis, losses, optimal, failed, *upper = solve(w, samples)
        log.record(failed)
        truth = [k for k, p in enumerate(psis) if p is None]
        if len(truth) == len(psis):
            raise RuntimeError(
                f"loss-augmented inference failed on every scene in round "
                f"{log.round}, with every backend: nothing to learn from (first "
                f"error: {failed[0]['backend']!r}: {failed[0]['error']})")
        idx = np.arange(n) if samples is None else np.asarray(samples)
        for k in truth:  # its true labelling: no violated constraint
            psis[k] = psi_true[idx[k]]
        return (np.asarray(psis), np.asarray(losses), np.asarray(optimal, dtype=bool),
                *(np.asarray(u, dtype=float) for u in upper))

    return oracle


def _callback_oracle(solve, data, log, name):
    """The exact oracle of a ``solve`` function, logging its failures in ``log``."""
    return CallbackOracle(_logged(solve, data.psi_true, log), name=name, exact=True)


def _backend_name(method):
    return method if isinstance(method, str) else getattr(method, "__name__", repr(method))


def _chunked_solve(clf, method, data, *, time_limit, serial=False, relaxed=False,
                   remember=None, quiet_limits=False):
    """``solve(w, samples)`` by backend ``method``, the scenes in chunks run in parallel.

    ``serial``: one chunk, in this process.  ``remember(samples, labels)``
    receives every round's labellings.  ``quiet_limits``: time-limit
    warnings are not issued again (they are expected while certifying, and
    ``converged_`` tells).
    """
    n = len(data.preps)
    chunks = _chunks(n, effective_n_jobs(clf.n_jobs))
    parallel = Parallel(n_jobs=clf.n_jobs)

    def solve(w, samples=None):
        idx = np.arange(n) if samples is None else np.asarray(samples)
        parts = [idx] if serial or len(idx) < 2 else \
            [c for c in np.array_split(idx, len(chunks)) if len(c)]
        args = [(data.jfm, [data.preps[i] for i in c], [data.loss_unary[i] for i in c],
                 [data.loss_const[i] for i in c], w, method, clf.multilabel, time_limit,
                 c.tolist(), relaxed) for c in parts]
        f = _loss_augmented_chunk
        # one chunk: no worker pool to start
        res = parallel(delayed(f)(*a) for a in args) if len(args) > 1 \
            else [f(*a) for a in args]
        caught = [m for r in res for m in r[4]]
        if quiet_limits:
            caught = [m for m in caught if m[0] is not InferenceTimeLimitWarning]
        _reissue(caught)
        if remember is not None:
            remember(idx, [lab for r in res for lab in r[5]])
        return ([p for r in res for p in r[0]], [v for r in res for v in r[1]],
                [o for r in res for o in r[2]], [f for r in res for f in r[3]],
                [u for r in res for u in r[6]])

    return solve


def _warm_lp_solve(clf, data):
    """``solve(w, samples)`` by one persistent LP per scene, built on its first energy.

    Only the costs change between rounds.  A warm LP that fails is built
    afresh the next round, and the scene goes to a cold LP and its chain.
    """
    n = len(data.preps)
    warm = [None] * n
    # sharedmem, not prefer: a configured backend (dask) ignores a
    # preference and would lose the persistent LPs in worker processes
    threads = Parallel(n_jobs=clf.n_jobs, require="sharedmem")

    def warm_one(i, w):
        energy = data.jfm.energy(data.preps[i], w, unary_extra=data.loss_unary[i])
        failed = []
        try:
            if warm[i] is None:
                warm[i] = WarmStartLP(energy.edges, *energy.unary.shape)
            # no time limit while learning: a stopped LP is no valid cutting plane
            res = warm[i].solve(energy)
        except Exception as exc:  # noqa: BLE001 - a cold LP and the chain follow
            warm[i] = None
            failed = [{"scene": i, "backend": "lp (warm-started HiGHS)",
                       "error": f"{type(exc).__name__}: {exc}", "fallback": "lp"}]
            res, more = _infer_scene("lp", energy, False, None, i, GROUND_TRUTH)
            failed += more
        if res is None:
            return None, 0.0, False, failed
        return (data.jfm.psi(data.preps[i], res.Y, res.Z),
                data.loss_const[i] + float(np.sum(data.loss_unary[i] * res.Y)),
                _relaxed_optimal(res), failed)

    def solve(w, samples=None):
        idx = range(n) if samples is None else samples
        out = threads(delayed(warm_one)(i, w) for i in idx)
        return ([o[0] for o in out], [o[1] for o in out], [o[2] for o in out],
                [f for o in out for f in o[3]])

    return solve


# -- the oracle builders: build(clf, method, data, log) -> oracles, cheap first ---------------
def _default_oracles(clf, method, data, log):
    """Any backend (or callable) and its fallbacks, on chunks of scenes in parallel."""
    solve = _chunked_solve(clf, method, data, time_limit=clf.time_limit)
    return [_callback_oracle(solve, data, log, _backend_name(method))]


def _mip_oracles(clf, method, data, log):
    """Compiled MPLP on every scene, certified by the MIP where its bound is loose."""
    if clf.multilabel or not data.jfm.blocks:
        return _default_oracles(clf, method, data, log)
    # cheap rounds first: compiled MPLP over all scenes batched, warm-started
    # from its last messages and answers (the exact oracle's too, so that what
    # it found is not lost between its rounds); its bounds certify wherever
    # the relaxation is tight, and only the scenes where it is not go to the MIP
    cheap = MPLPOracle(data.jfm, data.preps, data.loss_unary, data.loss_const,
                       atol=0.25 * clf.tol, max_sweeps=20)
    # the MIP only sees scenes whose relaxation is loose, which can take HiGHS
    # minutes: a budget per scene (an answer stopped by it keeps MPLP's bound,
    # and certifies less)
    limit = _CERTIFY_TIME_LIMIT if clf.time_limit is None else clf.time_limit
    solve = _chunked_solve(clf, method, data, time_limit=limit, remember=cheap.remember,
                           quiet_limits=clf.time_limit is None)
    final = _callback_oracle(solve, data, log, _backend_name(method))
    return [cheap, CertifyingOracle(cheap, final, atol=0.5 * clf.tol)]


def _lp_oracles(clf, method, data, log):
    """Single-label: compiled expansion moves first, then a warm-started LP per scene."""
    if clf.multilabel:  # no sum-to-one: the LP is a relaxation solved exactly
        solve = _chunked_solve(clf, method, data, time_limit=clf.time_limit, relaxed=True)
        return [_callback_oracle(solve, data, log, _backend_name(method))]
    # HiGHS releases the GIL, so threads share the persistent models
    oracles = [_callback_oracle(_warm_lp_solve(clf, data), data, log, "lp")]
    if data.jfm.blocks:
        oracles.insert(0, ExpansionOracle(data.jfm, data.preps, data.loss_unary,
                                          data.loss_const))
    return oracles


def _qpbo_oracles(clf, method, data, log):
    """The roof dual, a relaxation solved exactly, in this process."""
    # the authors' oracle: the roof dual of the loss-augmented energy itself
    # (prediction's "qpbo" re-parametrises, which changes the relaxed optimum)
    backend = "qpbo" if clf.multilabel else "qpbo (roof dual)"
    # a max-flow takes milliseconds: shipping the scenes to worker processes
    # every round costs more (measured on the Cornell home scenes: 1.1 s a
    # round with n_jobs=2, 0.43 s in one process)
    solve = _chunked_solve(clf, backend, data, time_limit=clf.time_limit, serial=True,
                           relaxed=True)
    return [_callback_oracle(solve, data, log, _backend_name(method))]


#: ``train_inference`` backend -> oracle builder; others go to :func:`_default_oracles`.
_ORACLE_BUILDERS = {"mip": _mip_oracles, "lp": _lp_oracles, "qpbo": _qpbo_oracles}


def _make_oracles(clf, data, log):
    """Loss-augmented inference as :mod:`~sklearn_scenecrf.learning` oracles, cheap first.

    Parameters
    ----------
    clf : ParsimoniousMRFClassifier
    data : _TrainingSet
    log : _FailureLog
        Where the oracles record the failures of their backends.

    Returns
    -------
    oracles : list of Oracle
        The certifying oracle last.
    """
    method = clf.train_inference
    if method == "auto":
        method = "qpbo" if clf.multilabel else "mip"
    build = _ORACLE_BUILDERS.get(method, _default_oracles) if isinstance(method, str) \
        else _default_oracles
    return build(clf, method, data, log)


# -- partial labels: the latent structural SVM ------------------------------------------
def _drop_context_free(graphs, Ys, known, pairwise):
    """Leave out the unlabelled segments that cannot change the learning objective.

    Without pairwise terms (``pairwise`` False) every unlabelled segment's
    best class is chosen alone, the same in the loss-augmented maximum
    (where it adds no loss) and in the best completion of the truth, so its
    terms cancel: all of them go.  With pairwise terms the same holds for a
    connected part of a scene without a labelled segment.  Scenes without
    unlabelled segments are returned as they are (the same objects).

    Returns
    -------
    graphs, Ys, known : list
        As given, with those segments (and their edges) removed.
    """
    out_g, out_Y, out_k = [], [], []
    for g, Y, k in zip(graphs, Ys, known):
        if not k.all():
            keep = k
            if pairwise and g.n_edges:
                n = g.n_nodes
                adj = sp.csr_array((np.ones(g.n_edges), (g.edges[:, 0], g.edges[:, 1])),
                                   shape=(n, n))
                n_parts, part = connected_components(adj, directed=False)
                labelled = np.bincount(part, weights=k, minlength=n_parts) > 0
                keep = labelled[part]
            if not keep.all():
                g, Y, k = g.subgraph(keep), Y[keep], k[keep]
        out_g.append(g)
        out_Y.append(Y)
        out_k.append(k)
    return out_g, out_Y, out_k


def _imputation_method(clf):
    """The backend that imputes latent classes: ``inference``, complete (not ``"qpbo"``)."""
    method = clf.inference
    return "qpbo_complete" if isinstance(method, str) and method == "qpbo" else method


def _impute(clf, data, fixed, w, log):
    """Constrained MAP: every scene's best labelling under ``w`` with the labelled segments
    clamped.

    Parameters
    ----------
    clf : ParsimoniousMRFClassifier
    data : _TrainingSet
    fixed : list of ndarray of int
        Per scene, the class index of every labelled segment, -1 for a latent one.
    w : ndarray
        The weights (``pairwise_scale`` is not applied: this is learning).
    log : _FailureLog
        Failures of the backend are kept there (with the current round) and warned of.

    Returns
    -------
    labels : list of ndarray of int
        Per scene, ``fixed`` completed: the latent segments' best classes given
        the labelled ones (by the ``inference`` backend on the energy of the
        latent segments, :meth:`~sklearn_scenecrf.crf.Energy.condition`; a
        segment the backend leaves without a class, or a scene on which every
        backend failed, gets its best class on that energy's unary scores).
    """
    method = _imputation_method(clf)
    out = []
    for i, (prep, fx) in enumerate(zip(data.preps, fixed)):
        energy = data.jfm.energy(prep, w, canonical=True)
        free, _ = energy.condition(fx)
        lab = fx.copy()
        if free is not None:
            res, failed = _infer_scene(method, free, False, clf.time_limit, i, UNARY_ARGMAX)
            for f in failed:
                f["iteration"] = log.round
            new = [f for f in failed if _failure_key(f) not in log.reported]
            log.reported.update(_failure_key(f) for f in new)
            log.failures.extend(failed)
            _report(new, "learning")
            best = np.argmax(free.unary, axis=1)
            got = best if res is None else np.asarray(res.labels, dtype=np.intp)
            lab[fx < 0] = np.where(got >= 0, got, best)
        out.append(lab)
    return out


def _complete(data, labels, known):
    """Put the imputed classes into the truth: the rows of ``data.Ys`` of the latent
    segments, and ``data.psi_true`` (in place: the oracles answer failed scenes with it)."""
    jfm = data.jfm
    for i, (lab, k) in enumerate(zip(labels, known)):
        Y = data.Ys[i]
        Y[~k] = 0.0
        Y[np.flatnonzero(~k), lab[~k]] = 1.0
        data.psi_true[i] = jfm.psi(data.preps[i], Y)


def _fit_latent(clf, learner, graphs, known, data, log):
    """The latent structural SVM (Yu & Joachims 2009) by its concave-convex procedure.

    The objective is ``1/2 ||w||^2 + C/n sum_i [max_y (Delta_i(y) + w . Psi(x_i, y))
    - max_h w . Psi(x_i, (y_i, h))]``, where ``Delta_i`` counts the labelled
    segments only and ``h`` are the classes of the latent (unlabelled)
    segments.  Start: the weights learned on the labelled sub-graphs (latent
    segments and their edges dropped).  Each round imputes ``h`` by
    constrained MAP under the current weights (:func:`_impute`), which makes
    the concave part linear, and solves the convex structural SVM with the
    completed truth; it stops when the imputation no longer changes, or after
    ``clf.max_latent_iter`` rounds.

    Parameters
    ----------
    clf : ParsimoniousMRFClassifier
    learner : object
        With ``fit(psi_true, oracles, C)``; used for every problem.
    graphs : list of SceneGraph
        The training scenes (after :func:`_drop_context_free`).
    known : list of ndarray of bool
        Per scene, the segments with a true label.
    data : _TrainingSet
        The scenes with the loss of the labelled segments only; ``Ys`` and
        ``psi_true`` are completed here, round by round.
    log : _FailureLog

    Returns
    -------
    oracles : list of Oracle
        Those of the last problem (kept from round to round: warm starts).
    result : LearnerResult
        The last problem's, whose weights are the model's.
    rounds : list of dict
        Per problem solved: ``round`` (0: the labelled sub-graphs), ``n_latent``,
        ``changed`` (latent classes its weights changed; all in round 0),
        ``n_iter``, ``converged``, ``seconds``.
    """
    fixed = [np.where(k, np.argmax(Y, axis=1), -1) for Y, k in zip(data.Ys, known)]
    n_latent = int(sum((~k).sum() for k in known))
    t = time.perf_counter()
    start = clf._training_set([g.subgraph(k) for g, k in zip(graphs, known)],
                              [Y[k] for Y, k in zip(data.Ys, known)])
    result = learner.fit(start.psi_true, _make_oracles(clf, start, log), clf.C)
    labels = _impute(clf, data, fixed, result.w, log)
    rounds = [{"round": 0, "n_latent": n_latent, "changed": n_latent,
               "n_iter": int(result.n_iter), "converged": bool(result.converged),
               "seconds": time.perf_counter() - t}]
    oracles = _make_oracles(clf, data, log)
    for r in range(1, clf.max_latent_iter + 1):
        t = time.perf_counter()
        _complete(data, labels, known)
        result = learner.fit(data.psi_true, oracles, clf.C)
        new = _impute(clf, data, fixed, result.w, log)
        changed = int(sum(np.sum(a != b) for a, b in zip(new, labels)))
        rounds.append({"round": r, "n_latent": n_latent, "changed": changed,
                       "n_iter": int(result.n_iter), "converged": bool(result.converged),
                       "seconds": time.perf_counter() - t})
        _log(_logger, clf.verbose, 1, "latent round %d: %d rounds of the learner, %d of the "
             "%d imputed classes changed", r, result.n_iter, changed, n_latent)
        labels = new
        if not changed:
            break
    return oracles, result, rounds
