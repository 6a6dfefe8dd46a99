"""Inference backends behind one interface, selected by name.

A backend is ``f(energy, *, multilabel=False, time_limit=None) ->
InferenceResult``.  Names:

``"mip"``
    Exact: the integer program on the local polytope, in HiGHS, started from
    the graph-cut labelling and cut down first by the MPLP dual bound
    (:mod:`~sklearn_scenecrf.inference`).
``"lp"``
    Its LP relaxation; fractional ``Y``/``Z`` (for learning), rounded labels.
``"qpbo"``
    The paper's graph cut: sum-to-one dropped, roof duality by max-flow.
    Half-integral ``Y``; segments with no or several classes are unlabelled.
    In single-label mode the energy is first re-parametrised (same scores on
    every single-label labelling, see
    :func:`~sklearn_scenecrf.inference.sum_to_one_reparametrization`), which lets
    QPBO label far more segments than on the raw energy.  Its ``objective``
    is the roof-dual bound on that re-parametrised energy plus the constant
    of the re-parametrisation: an upper bound of the single-label optimum of
    the energy asked about.
``"qpbo_complete"``
    QPBO's unique labels kept, small remainders enumerated exactly, then
    alpha-expansion with QPBO moves and ICM; a second run of expansion moves
    starts from 30 sweeps of MPLP message passing, and the better labelling
    wins.  Every segment labelled, in a few hundredths of a second on a home
    scene.
``"mplp"``
    A complete labelling from three sweeps of MPLP message passing
    (:func:`~sklearn_scenecrf.inference.mplp`), the argmax of its
    beliefs polished by ICM.  Every segment labelled in a few milliseconds
    on a home scene, ``optimal`` when the dual bound meets the score.
    Single-label mode only.
``"expansion"``
    Graph cut that labels every segment: ICM from the unary argmax, then
    alpha-expansion, each move a binary problem solved by roof duality, or
    by enumeration when small (:func:`~sklearn_scenecrf.inference.expansion`),
    then ICM again.  A few milliseconds on a home scene, no optimality proof
    (``optimal`` only for a scene without edges).  Single-label mode only.
``"pulp"`` or ``"pulp:<SOLVER>"``
    The MIP through PuLP (CBC by default, or GLPK, Gurobi, CPLEX, ...).

Any callable with the signature above is accepted as well.

*Time limits.*  A search stopped by ``time_limit`` returns its best labelling
with an :class:`~sklearn_scenecrf.inference.InferenceTimeLimitWarning` and
``optimal=False``: for ``"mip"`` HiGHS' incumbent, or the starting labelling
(that of ``"qpbo_complete"``) when HiGHS had nothing better; for ``"pulp"``
likewise the solver's incumbent or that starting labelling.

*Fallbacks.*  A named backend that fails, by a solver error, a missing or
unlicensed solver (``"pulp:GUROBI_CMD"`` without Gurobi) or a failing
``import highspy``, does not end the run: the next backend of its chain
solves the scene, with an :class:`InferenceFallbackWarning` that names the
backend that failed, the error and the backend used instead.  The chains
(single-label mode; :func:`fallback_chain`):

- ``"mip"``: ``"scipy-milp"`` (the same program in
  :func:`scipy.optimize.milp`, SciPy's own build of HiGHS: no starting
  labelling, no pruning), then ``"qpbo_complete"`` (every segment labelled,
  no optimality proof);
- ``"lp"``: ``"qpbo"`` (roof duality, also a relaxation), then the chain of
  ``"mip"``;
- ``"qpbo"``, ``"qpbo_complete"``, ``"mplp"``, ``"expansion"`` and
  ``"pulp[:SOLVER]"``: ``"mip"`` and its chain.

In multi-label mode ``"mip"`` already is :func:`scipy.optimize.milp` and
falls back to ``"qpbo"``; ``"lp"`` to ``"qpbo"``, ``"qpbo"`` and ``"pulp"``
to ``"mip"``.  A backend already tried is not tried again; when every one
fails, a RuntimeError lists them all.  A ``ValueError`` or ``TypeError``
from the backend asked for (a bad argument, e.g. ``"qpbo_complete"`` in
multi-label mode, or an unknown PuLP solver name) is raised as it is.  A
callable backend has no chain.  The result's ``info`` records
``"backend"`` (the one that solved the scene) and ``"fallbacks"``, a list
of ``(backend, error)`` for those that failed.

:class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` adds one more step per
scene (see its ``inference_failures_``): a scene on which the whole chain
fails is labelled by ``"qpbo_complete"`` and, failing that, by its ground
truth while learning (no violated constraint from it) or by the unary
scores alone while predicting.
"""

import functools
import time
import warnings

from . import _mip
from ._qpbo import solve_expansion

__all__ = ["get_inference", "fallback_chain", "INFERENCE_METHODS", "InferenceFallbackWarning",
           "run_chain", "backend_function", "SINGLE_LABEL_ONLY"]

#: Names of the inference backends (``inference=``, ``train_inference=``; also ``"pulp:<SOLVER>"``).
INFERENCE_METHODS = ("mip", "lp", "qpbo", "qpbo_complete", "mplp", "expansion", "pulp")
# the backends that need the sum-to-one constraint (no multi-label mode)
SINGLE_LABEL_ONLY = ("qpbo_complete", "mplp", "expansion")


class InferenceFallbackWarning(UserWarning):
    """A backend failed and a documented fallback solved the scene instead.

    Issued by the named backends of :func:`get_inference` (the message names
    the backend, the error and the fallback; see :func:`fallback_chain`) and
    by :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` for a scene
    whose inference failed (the message names the scene too).

    Examples
    --------
    >>> import warnings
    >>> from sklearn_scenecrf import Energy, InferenceFallbackWarning, get_inference
    >>> energy = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]], [[[0.0, 2.0], [0.0, 0.0]]])
    >>> with warnings.catch_warnings():
    ...     # make any fallback an error, e.g. to insist on an exact solver
    ...     warnings.simplefilter("error", InferenceFallbackWarning)
    ...     res = get_inference("mip")(energy)
    >>> res.info["backend"], res.info["fallbacks"]
    ('mip', [])
    """


def _qpbo(energy, *, multilabel=False, time_limit=None):
    from ._qpbo import solve_qpbo, sum_to_one_reparametrization

    if multilabel:
        return solve_qpbo(energy, multilabel=True)
    shifted, constant = sum_to_one_reparametrization(energy, return_constant=True)
    res = solve_qpbo(shifted)
    # the shifts' constant back: a bound of the energy asked about, not of the shifted one
    res.objective = float(res.objective) + constant
    return res


def _roof_dual(energy, *, multilabel=False, time_limit=None):
    """The roof dual of the energy as it is, without the re-parametrisation.

    The exact optimum of the paper's LP relaxation (sum-to-one dropped): what
    the learner maximises with ``train_inference="qpbo"``, as the authors did.
    The re-parametrised energy of ``"qpbo"`` has the same scores on
    single-label labellings only, so its relaxed optimum is not that of the
    energy asked about.
    """
    from ._qpbo import solve_roof_dual

    return solve_roof_dual(energy, multilabel=multilabel)


# a second start for the expansion moves, from MPLP's beliefs (see solve_qpbo_complete)
_MPLP_ITER = 30


def _qpbo_complete(energy, *, multilabel=False, time_limit=None, exact=False, mplp_iter=None):
    """With ``exact=True`` remainders too large to enumerate go to the MIP.

    ``mplp_iter=0`` leaves out the MPLP start (half the time, weaker on
    loss-augmented energies): the learner's first, cheapest oracle.
    """
    from ._qpbo import solve_qpbo_complete, sum_to_one_reparametrization

    if multilabel:
        raise ValueError("qpbo_complete is for single-label mode; use 'qpbo' or 'mip'")
    solver = functools.partial(_mip.solve_mip, time_limit=time_limit) if exact else None
    res = solve_qpbo_complete(sum_to_one_reparametrization(energy), exact_solver=solver,
                              mplp_iter=_MPLP_ITER if mplp_iter is None else mplp_iter)
    # the score of the labels on the energy asked about, as the other backends report it
    res.objective = energy.score(res.Y)
    return res


# MPLP sweeps of the "mplp" backend: about 1 ms each on a home scene; more
# sweeps labelled the Cornell home scenes hardly better (see _mplp_icm)
_FAST_SWEEPS = 3


def _mplp_icm(energy, *, multilabel=False, time_limit=None, sweeps=None):
    """Message passing decoded by ICM: a complete labelling in milliseconds.

    On the 28 Cornell home scenes (the Table 1 models of the four folds at
    C = 1) ICM from MPLP's argmax labels 563, 561, 566 and 568 of the 800
    segments correctly after 2, 3, 5 and 30 sweeps, exact MIP 561 and ICM
    from the unary argmax 547.
    """
    from ..crf import InferenceResult
    from ._message_passing import mplp
    from ._qpbo import icm

    if multilabel:
        raise ValueError("mplp is for single-label mode; use 'qpbo' or 'mip'")
    t0 = time.perf_counter()
    canon = energy.canonical()
    sweeps = _FAST_SWEEPS if sweeps is None else sweeps
    # milliseconds: no time limit to check
    dual = mplp(canon, max_iter=sweeps, tol=0.0, check_every=max(1, sweeps))
    labels = icm(canon, dual.labels) if canon.n_classes else dual.labels
    Y = canon.as_indicator(labels)
    value = energy.score(Y)
    optimal = bool(canon.n_classes) and dual.bound <= value + 1e-9 * max(1.0, abs(value))
    return InferenceResult(Y=Y, labels=labels, objective=value, optimal=optimal,
                           info={"bound": float(dual.bound), "n_iter": dual.n_iter,
                                 "seconds": time.perf_counter() - t0})


def _pulp(energy, *, multilabel=False, time_limit=None, solver=None):
    return _mip.solve_pulp(energy, multilabel=multilabel, time_limit=time_limit,
                           solver=solver)


def _scipy_milp(energy, *, multilabel=False, time_limit=None):
    return _mip._solve_milp(energy, multilabel=multilabel, time_limit=time_limit)


_BACKENDS = {
    "mip": _mip.solve_mip,
    "lp": _mip.solve_lp,
    "qpbo": _qpbo,
    "qpbo_complete": _qpbo_complete,
    "mplp": _mplp_icm,
    "expansion": solve_expansion,
    "pulp": _pulp,
}
# not names users pick: the program in SciPy's own HiGHS (a fallback), the
# learner's first, cheapest oracle, and its relaxed oracle for train_inference="qpbo"
_FALLBACK_BACKENDS = {"scipy-milp": _scipy_milp,
                      "qpbo (roof dual)": _roof_dual,
                      "qpbo_complete (no MPLP start)": functools.partial(_qpbo_complete,
                                                                         mplp_iter=0)}

# the next backends to try when one fails, expanded transitively (see the module docstring)
_FALLBACK_CHAIN = {
    False: {"mip": ("scipy-milp", "qpbo_complete"), "lp": ("qpbo", "mip"),
            "qpbo": ("mip",), "qpbo_complete": ("mip",), "mplp": ("mip",), "expansion": ("mip",),
            "pulp": ("mip",),
            "scipy-milp": ("qpbo_complete",),
            "qpbo_complete (no MPLP start)": ("qpbo_complete",),
            "qpbo (roof dual)": ("lp",)},
    True: {"mip": ("qpbo",), "lp": ("qpbo",), "qpbo": ("mip",), "pulp": ("mip",),
           "scipy-milp": ("qpbo",), "qpbo_complete": (), "mplp": (),
           "expansion": ()},
}


def fallback_chain(method, multilabel=False):
    """The backends tried, in turn, when a named backend fails.

    Parameters
    ----------
    method : str
        A backend name (``"pulp:<SOLVER>"`` included).
    multilabel : bool, default=False

    Returns
    -------
    chain : list of str
        Backend names, the first fallback first; ``"scipy-milp"`` is the
        program of ``"mip"`` in :func:`scipy.optimize.milp`.  Empty for a
        callable.

    Examples
    --------
    >>> from sklearn_scenecrf.inference import fallback_chain
    >>> fallback_chain("mip")
    ['scipy-milp', 'qpbo_complete']
    >>> fallback_chain("pulp:GUROBI_CMD")
    ['mip', 'scipy-milp', 'qpbo_complete']
    >>> fallback_chain("mip", multilabel=True)
    ['qpbo']
    """
    if callable(method):
        return []
    base = str(method).partition(":")[0]
    table = _FALLBACK_CHAIN[bool(multilabel)]
    seen, out, todo = {base}, [], list(table.get(base, ()))
    while todo:
        name = todo.pop(0)
        if name in seen:
            continue
        seen.add(name)
        out.append(name)
        todo[:0] = table.get(name, ())  # depth first: a fallback's own chain comes next
    return out


def _backend_name(method):
    """A readable name for a backend (named, partial or callable)."""
    if isinstance(method, str):
        return method
    func = getattr(method, "func", method)  # functools.partial
    return getattr(func, "__name__", None) or type(func).__name__


def backend_function(name):
    """The raw backend function of a name (no fallbacks)."""
    if name in _FALLBACK_BACKENDS:
        return _FALLBACK_BACKENDS[name]
    base, _, solver = name.partition(":")
    if solver:
        return functools.partial(_pulp, solver=solver)
    return _BACKENDS[base]


def run_chain(method, energy, *, multilabel=False, time_limit=None, warn=True,
               strict=True):
    """Solve by ``method`` or, if it fails, by the backends of its chain.

    Returns ``(result or None, failed)``: ``failed`` lists ``(backend,
    "Error: message")`` for every backend that failed, in order; ``result``
    carries ``info["backend"]`` and ``info["fallbacks"]``.  With ``strict``
    a ValueError or TypeError of ``method`` itself (a bad argument) is
    raised.
    """
    fn = method if callable(method) else backend_function(method)
    name = _backend_name(method)
    failed = []
    res = None
    try:
        res = fn(energy, multilabel=multilabel, time_limit=time_limit)
    except (ValueError, TypeError) as exc:
        if strict:
            raise  # a bad argument: no other backend would do better
        failed.append((name, f"{type(exc).__name__}: {exc}"))
    except Exception as exc:  # solver crash, missing binary or module, licence error
        failed.append((name, f"{type(exc).__name__}: {exc}"))
    if res is None:
        for fb in fallback_chain(method, multilabel):
            if warn:
                warnings.warn(
                    f"inference backend {failed[-1][0]!r} failed ({failed[-1][1]}); "
                    f"falling back to {fb!r}", InferenceFallbackWarning, stacklevel=4)
            try:
                res = backend_function(fb)(energy, multilabel=multilabel, time_limit=time_limit)
            except Exception as exc:  # noqa: BLE001 - the next one may work
                failed.append((fb, f"{type(exc).__name__}: {exc}"))
                continue
            name = fb
            break
    if res is not None:
        res.info = dict(res.info or {}, backend=name, fallbacks=list(failed))
    return res, failed


def _solve_with_fallback(method, energy, *, multilabel=False, time_limit=None, warn=True):
    """:func:`run_chain`, raising a RuntimeError that lists every failure if all fail."""
    res, failed = run_chain(method, energy, multilabel=multilabel, time_limit=time_limit,
                             warn=warn)
    if res is None:
        tried = "; ".join(f"{b!r} ({e})" for b, e in failed)
        raise RuntimeError(f"inference failed with every backend of the chain: {tried}")
    return res


class _NamedBackend:
    """The public backend callable of a name: its chain of fallbacks, warning on each.

    A class rather than a closure, so that it pickles (process pools).
    """

    def __init__(self, method):
        self.method = method
        self.__name__ = method

    def __call__(self, energy, *, multilabel=False, time_limit=None):
        return _solve_with_fallback(self.method, energy, multilabel=multilabel,
                                    time_limit=time_limit)

    def __repr__(self):
        return f"get_inference({self.method!r})"


def get_inference(method):
    """The backend callable for a name (or the callable itself).

    Parameters
    ----------
    method : str or callable
        One of :data:`INFERENCE_METHODS`, ``"pulp:<SOLVER>"``, or a callable
        ``f(energy, *, multilabel=False, time_limit=None) -> InferenceResult``,
        returned as it is.

    Returns
    -------
    backend : callable
        ``backend(energy, *, multilabel=False, time_limit=None)`` returning an
        :class:`~sklearn_scenecrf.crf.InferenceResult`.  A named backend
        that fails (by a solver error, a solver that is not installed or
        licensed, a failing ``import highspy``; not by a bad argument) warns
        with :class:`InferenceFallbackWarning`, naming the backend and the
        error, and the next backend of its chain solves the scene
        (:func:`fallback_chain`): ``"mip"`` -> ``"scipy-milp"`` ->
        ``"qpbo_complete"``; ``"lp"`` -> ``"qpbo"`` -> the chain of
        ``"mip"``; ``"qpbo"``, ``"qpbo_complete"`` and ``"pulp[:S]"`` -> the
        chain of ``"mip"``.  ``info["backend"]`` names the backend that
        solved it and ``info["fallbacks"]`` lists those that failed.  A
        callable is returned as it is, with no fallbacks.

    Raises
    ------
    ValueError
        For an unknown name, or an unknown PuLP solver in ``"pulp:<SOLVER>"``.
    PulpMissingError
        For ``"pulp[:SOLVER]"`` without PuLP (an ImportError and a
        ValueError naming ``pip install "sklearn-scenecrf[pulp]"``).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Energy, get_inference
    >>> energy = Energy([[1.0, 0.0], [0.0, 0.5]], [[0, 1]],
    ...                 [[[0.0, 2.0], [0.0, 0.0]]])
    >>> get_inference("qpbo_complete")(energy).labels.tolist()
    [0, 1]
    >>> get_inference("mip")(energy).objective
    3.5
    >>> get_inference("qpbo_complete")(energy).objective
    3.5
    """
    if callable(method):
        return method
    if not isinstance(method, str):
        raise TypeError(f"inference must be a name or a callable, got {type(method).__name__}")
    base, _, solver = method.partition(":")
    if base not in _BACKENDS or (solver and base != "pulp") or method.endswith(":"):
        raise ValueError(
            f"unknown inference method {method!r}; expected one of "
            f"{INFERENCE_METHODS} (or 'pulp:<SOLVER>') or a callable")
    if base == "pulp":
        pulp = _mip.import_pulp()  # an optional extra: say how to install it, now
        if solver and solver not in pulp.listSolvers():
            raise ValueError(f"unknown PuLP solver {solver!r} in {method!r}; PuLP knows "
                             f"{', '.join(dict.fromkeys(pulp.listSolvers()))}")
    return _NamedBackend(method)
