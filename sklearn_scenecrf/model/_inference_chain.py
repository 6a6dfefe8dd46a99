"""Inference on one scene that survives failing backends, shared by learning and prediction.

:func:`_infer_scene` runs a backend's chain of fallbacks and records every
failure; :func:`_report` turns those records into warnings.  Chunks of
scenes may run in worker processes, whose warnings never reach the user:
:func:`_captured` records them there and :func:`_reissue` issues them
again in the caller.
"""

import threading
import warnings

import numpy as np

from ..inference import InferenceFallbackWarning, backend_function, run_chain

#: What the learner uses for a scene on which every backend failed: its true
#: labelling, which adds no violated constraint (Delta = 0, the same Psi).
GROUND_TRUTH = "ground truth"
#: What prediction uses for such a scene: the class of best unary score per segment.
UNARY_ARGMAX = "unary scores alone"


def _chunks(n, n_chunks):
    """``arange(n)`` in at most ``n_chunks`` non-empty parts (one per worker)."""
    return [c for c in np.array_split(np.arange(n), max(1, min(n, n_chunks))) if len(c)]


def _infer_scene(method, energy, multilabel, time_limit, scene, last_resort):
    """One scene's inference that survives failing backends.

    The named backend and its chain of fallbacks (see
    :mod:`~sklearn_scenecrf.inference`), then ``"qpbo_complete"`` (``"qpbo"``
    in multi-label mode) if not tried yet.  Returns ``(result or None,
    failures)``: a dict per failed backend with the scene, the backend, the
    error and the backend used next (``last_resort`` when none was left).
    """
    res, failed = run_chain(method, energy, multilabel=multilabel, time_limit=time_limit,
                             warn=False, strict=False)
    if res is None:
        fb = "qpbo" if multilabel else "qpbo_complete"
        if fb not in {b for b, _ in failed}:
            try:
                res = backend_function(fb)(energy, multilabel=multilabel, time_limit=time_limit)
                res.info = dict(res.info or {}, backend=fb, fallbacks=list(failed))
            except Exception as exc:  # noqa: BLE001 - the last resort follows
                failed.append((fb, f"{type(exc).__name__}: {exc}"))
    used = [b for b, _ in failed[1:]] + [res.info["backend"] if res is not None
                                         else last_resort]
    return res, [{"scene": scene, "backend": b, "error": err, "fallback": nxt}
                 for (b, err), nxt in zip(failed, used)]


def _captured(fn, *args):
    """``fn(*args)`` and the warnings it issued, to be issued again by the caller.

    A process worker's warnings never reach the user, so they travel back
    with the results.  Only in a main thread: ``catch_warnings`` is not
    thread-safe, and a thread's warnings reach the user anyway.
    """
    if threading.current_thread() is not threading.main_thread():
        return fn(*args), []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args)
    return out, [(w.category, str(w.message)) for w in caught]


def _reissue(caught):
    """Issue again the warnings a chunk recorded (once per message)."""
    for category, message in dict.fromkeys(caught):
        warnings.warn(message, category, stacklevel=4)


def _failure_key(f):
    return f["scene"], f["backend"], f["error"], f["fallback"]


def _report(failures, stage, stacklevel=4):
    """One warning per backend, error and fallback, naming the scenes.

    ``stage`` is ``"learning"`` (loss-augmented inference; the records carry
    the round) or ``"predicting"``.  ``stacklevel`` counts from this function.
    """
    groups = {}
    for f in failures:
        groups.setdefault((f.get("iteration"), f["backend"], f["error"], f["fallback"]),
                          []).append(f["scene"])
    for (it, backend, error, fallback), scenes in groups.items():
        when = f"while learning (round {it})" if stage == "learning" else "while predicting"
        used = {GROUND_TRUTH: "the ground-truth labelling (the scene adds no violated "
                              "constraint this round)",
                UNARY_ARGMAX: "the unary scores alone (each segment's best class, no "
                              "context)"}.get(fallback, repr(fallback))
        noun = "scene" if len(scenes) == 1 else "scenes"
        warnings.warn(
            f"inference {when} failed on {noun} {', '.join(map(str, scenes))} with "
            f"backend {backend!r} ({error}); used {used} instead",
            InferenceFallbackWarning, stacklevel=stacklevel)
