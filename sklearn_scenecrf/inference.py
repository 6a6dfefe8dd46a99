"""Inference backends behind one interface, selected by name.

A backend is ``f(energy, *, multilabel=False, time_limit=None) ->
InferenceResult``.  Names:

``"mip"``
    Exact: the integer program on the local polytope, in HiGHS, started from
    the graph-cut labelling and cut down first by the MPLP dual bound
    (:mod:`~sklearn_scenecrf.message_passing`).
``"lp"``
    Its LP relaxation; fractional ``Y``/``Z`` (for learning), rounded labels.
``"qpbo"``
    The paper's graph cut: sum-to-one dropped, roof duality by max-flow.
    Half-integral ``Y``; segments with no or several classes are unlabelled.
    In single-label mode the energy is first re-parametrised (same scores on
    every single-label labelling, see
    :func:`~sklearn_scenecrf.qpbo.sum_to_one_reparametrization`), which lets
    QPBO label far more segments than on the raw energy.  Its ``objective``
    is the roof-dual bound on that re-parametrised energy (an upper bound of
    the single-label optimum, which both energies share).
``"qpbo_complete"``
    QPBO's unique labels kept, small remainders enumerated exactly, then
    alpha-expansion with QPBO moves and ICM; a second run of expansion moves
    starts from 30 sweeps of MPLP message passing, and the better labelling
    wins.  Every segment labelled, in about a tenth of a second on a home
    scene.
``"pulp"`` or ``"pulp:<SOLVER>"``
    The MIP through PuLP (CBC by default, or GLPK, Gurobi, CPLEX, ...).

Any callable with the signature above is accepted as well.
"""

import functools
import warnings

from . import mip as _mip

__all__ = ["get_inference", "INFERENCE_METHODS", "InferenceFallbackWarning"]

#: Names of the inference backends (``inference=``, ``train_inference=``; also ``"pulp:<SOLVER>"``).
INFERENCE_METHODS = ("mip", "lp", "qpbo", "qpbo_complete", "pulp")


class InferenceFallbackWarning(UserWarning):
    """A backend failed and a documented fallback solved the scene instead."""


def _qpbo(energy, *, multilabel=False, time_limit=None):
    from .qpbo import solve_qpbo, sum_to_one_reparametrization

    if not multilabel:
        energy = sum_to_one_reparametrization(energy)
    return solve_qpbo(energy, multilabel=multilabel)


# a second start for the expansion moves, from MPLP's beliefs (see solve_qpbo_complete)
_MPLP_ITER = 30


def _qpbo_complete(energy, *, multilabel=False, time_limit=None, exact=False, mplp_iter=None):
    """With ``exact=True`` remainders too large to enumerate go to the MIP.

    ``mplp_iter=0`` leaves out the MPLP start (half the time, weaker on
    loss-augmented energies): the learner's first, cheapest oracle.
    """
    from .qpbo import solve_qpbo_complete, sum_to_one_reparametrization

    if multilabel:
        raise ValueError("qpbo_complete is for single-label mode; use 'qpbo' or 'mip'")
    solver = functools.partial(_mip.solve_mip, time_limit=time_limit) if exact else None
    res = solve_qpbo_complete(sum_to_one_reparametrization(energy), exact_solver=solver,
                              mplp_iter=_MPLP_ITER if mplp_iter is None else mplp_iter)
    # the score of the labels on the energy asked about, as the other backends report it
    res.objective = energy.score(res.Y)
    return res


def _pulp(energy, *, multilabel=False, time_limit=None, solver=None):
    return _mip.solve_pulp(energy, multilabel=multilabel, time_limit=time_limit,
                           solver=solver)


_BACKENDS = {
    "mip": _mip.solve_mip,
    "lp": _mip.solve_lp,
    "qpbo": _qpbo,
    "qpbo_complete": _qpbo_complete,
    "pulp": _pulp,
}


def _with_fallback(name, fn):
    """Run ``fn``; if it fails (not by a bad argument), warn and solve by MIP."""

    @functools.wraps(fn)
    def run(energy, *, multilabel=False, time_limit=None):
        try:
            return fn(energy, multilabel=multilabel, time_limit=time_limit)
        except (ValueError, TypeError):
            raise
        except Exception as exc:  # solver crash, missing binary, licence error
            if name == "mip":
                raise
            warnings.warn(
                f"inference backend {name!r} failed ({type(exc).__name__}: {exc}); "
                "falling back to 'mip'", InferenceFallbackWarning, stacklevel=3)
            return _mip.solve_mip(energy, multilabel=multilabel, time_limit=time_limit)

    return run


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
        :class:`~sklearn_scenecrf.energy.InferenceResult`.  A named backend
        other than ``"mip"`` that fails (not by a bad argument) warns with
        :class:`InferenceFallbackWarning` and solves the scene by ``"mip"``.

    Raises
    ------
    ValueError
        For an unknown name.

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
    if base not in _BACKENDS or (solver and base != "pulp"):
        raise ValueError(
            f"unknown inference method {method!r}; expected one of "
            f"{INFERENCE_METHODS} (or 'pulp:<SOLVER>') or a callable")
    fn = _BACKENDS[base]
    if solver:
        fn = functools.partial(_pulp, solver=solver)
    return _with_fallback(base, fn)
