"""Model selection when the samples are scenes: scorers over segments, per-scene predictions.

scikit-learn's searches split ``X`` into scenes, which is right (the segments of one scene
are not independent, and scans of one room must stay on one side of a split), but its
string scorers cannot score scenes: with ``y=None`` the true labels sit inside the scenes
and a scorer of ``scoring="f1_macro"`` is called without them (a ``TypeError``), and with
``y`` given per scene it receives a ragged list of label arrays, a target of ``"unknown"``
type (a ``ValueError``), or, when every scene has as many segments, a 2-D matrix that
the metric reads as one output per segment position (a wrong number, silently).
:func:`scene_scorer` turns a scorer name or a metric into a scorer that predicts the test
scenes, flattens their segments and scores those; :func:`cross_val_predict_scenes` is
:func:`~sklearn.model_selection.cross_val_predict` with one output per scene.
"""

import numbers
import warnings

import numpy as np
from sklearn.base import BaseEstimator, clone
from sklearn.metrics import get_scorer, get_scorer_names
from sklearn.model_selection import check_cv
from sklearn.pipeline import Pipeline
from sklearn.utils.parallel import Parallel, delayed

from ..graphs import SceneGraph
from ..metrics import is_unlabelled, labelling_scores
from ..pointcloud import Scene

__all__ = ["scene_scorer", "cross_val_predict_scenes"]

# the paper's figures, taken by name besides scikit-learn's: those of metrics.SCORERS, keys
# of labelling_scores (a segment the backend left unlabelled lowers recall, not precision)
_PAPER_SCORES = ("micro_precision", "micro_recall", "macro_precision", "macro_recall")


class _AskedForLabels(Exception):
    """Raised by :class:`_LabelProbe`: the scorer asked for ``predict``."""


class _LabelProbe(BaseEstimator):
    """An estimator with ``predict`` only, which stops the scorer as soon as it calls it.

    Handing it to a scikit-learn scorer tells, through the scorer's public calling
    convention alone, whether the scorer scores predicted labels (it calls ``predict``)
    or scores of another response method (it fails looking for ``predict_proba`` or
    ``decision_function``); no metric is computed.
    """

    def predict(self, X):
        raise _AskedForLabels


class _Predicted(BaseEstimator):
    """Predictions already made, for a scikit-learn scorer: ``predict`` looks them up.

    ``X`` holds row indices into ``y_pred`` (one column), so ``predict(X)`` returns the
    predicted labels of those segments; nothing is fitted or guessed.
    """

    def __init__(self, y_pred):
        self.y_pred = y_pred

    def predict(self, X):
        return self.y_pred[np.asarray(X)[:, 0]]


def _named_metric(name):
    """The scorer of a name: ``("paper", key)`` or ``("sklearn", scorer)``; ValueError
    for a name that is neither or a scikit-learn scorer of probabilities or scores."""
    if name in _PAPER_SCORES:
        return ("paper", name)
    if name not in get_scorer_names():
        raise ValueError(
            f"unknown scoring {name!r}: expected a name of sklearn.metrics.get_scorer_names() "
            f"that scores predicted labels (e.g. 'accuracy', 'balanced_accuracy', 'f1_macro', "
            f"'f1_weighted', 'precision_macro', 'recall_macro', 'jaccard_macro'), one of "
            f"{list(_PAPER_SCORES)}, or a metric callable(y_true, y_pred)")
    scorer = get_scorer(name)
    try:
        scorer(_LabelProbe(), np.zeros((2, 1)), np.array([0, 1]))
    except _AskedForLabels:
        return ("sklearn", scorer)
    except Exception as exc:  # AttributeError: no predict_proba / decision_function
        raise ValueError(
            f"scoring {name!r} does not score predicted labels (its scorer needs another "
            f"response method: {exc}); scene_scorer scores the labels of segments, so it "
            "takes only scorers of predictions, such as 'accuracy' or 'f1_macro'") from None
    raise ValueError(f"scoring {name!r} never asks for predictions; it cannot score scenes")


def _label_kind(v):
    if v.dtype.kind in "biuf":
        return "number"
    if v.dtype.kind in "US":
        return "string"
    kinds = {isinstance(x, (str, np.str_)) for x in v.ravel().tolist()}
    if kinds == {True}:
        return "string"
    if kinds == {False} and all(isinstance(x, numbers.Number) for x in v.ravel().tolist()):
        return "number"
    return "mixed"


def _flatten(y_true, y_pred, marker="auto"):
    """Per-scene targets and predictions as one array of segments (checked), with the
    segments without ground truth (true label ``marker``, see
    :func:`~sklearn_scenecrf.metrics.is_unlabelled`) left out."""
    y_true, y_pred = list(y_true), list(y_pred)
    if len(y_true) != len(y_pred):
        raise ValueError(f"y has {len(y_true)} scenes but the estimator predicted "
                         f"{len(y_pred)}")
    if not y_true:
        raise ValueError("no scenes to score")
    yt = [np.asarray(v) for v in y_true]
    yp = [np.asarray(v) for v in y_pred]
    for i, (a, b) in enumerate(zip(yt, yp)):
        if a.shape != b.shape:
            raise ValueError(f"scene {i}: the true labels have shape {a.shape}, the "
                             f"predictions {b.shape}; y must hold one label array per scene, "
                             "one label per segment")
        if a.ndim not in (1, 2):
            raise ValueError(f"scene {i}: labels must be (n_segments,) arrays or "
                             f"(n_segments, n_attributes) matrices, got shape {a.shape}")
    if len({a.ndim for a in yt}) > 1:
        raise ValueError("some scenes have label arrays, others attribute matrices")
    if yt[0].ndim == 2:  # attribute mode: the indicator matrices of all segments
        return np.vstack(yt), np.vstack(yp)
    yt, yp = np.concatenate(yt), np.concatenate(yp)
    kt, kp = _label_kind(yt), _label_kind(yp)
    if "mixed" in (kt, kp) or kt != kp:
        raise TypeError(f"the true labels hold {kt} labels and the predictions {kp} labels; "
                        "both must be strings or both numbers")
    if kt == "string":
        yt, yp = yt.astype(str), yp.astype(str)
    elif yt.dtype.kind == "f" and np.isnan(yt).any():
        raise ValueError("the true labels hold NaN")
    truth = ~is_unlabelled(yt, truth=True, marker=marker)
    if not truth.any():
        raise ValueError(f"none of the {len(yt)} segments of the test scenes has a true "
                         f"label (all are unlabelled={marker!r}: -1, '' or 'unlabelled' by "
                         "default): there is nothing to score")
    return yt[truth], yp[truth]


def _marker(estimator):
    """The estimator's marker of segments without ground truth (its ``unlabelled``)."""
    marker = getattr(estimator, "unlabelled", "auto")
    return marker if marker is None or isinstance(marker, (str, numbers.Integral)) else "auto"


def _final_input(estimator, X):
    """The last step of ``estimator`` (through nested pipelines) and its input, as
    :meth:`Pipeline.predict <sklearn.pipeline.Pipeline.predict>` computes it."""
    while isinstance(estimator, Pipeline):
        for _, step in estimator.steps[:-1]:
            if step is not None and not (isinstance(step, str) and step == "passthrough"):
                X = step.transform(X)
        estimator = estimator.steps[-1][1]
    if estimator is None or (isinstance(estimator, str) and estimator == "passthrough"):
        raise ValueError("the pipeline's last step is 'passthrough': it predicts nothing")
    return estimator, X


def _true_targets(Xt, attributes):
    """The labels (or attribute matrices) that the scene graphs carry."""
    attr = "attributes" if attributes else "labels"
    out = []
    for i, g in enumerate(Xt):
        if isinstance(g, Scene):
            raise ValueError(
                f"y is None and the last step receives a Scene (X[{i}]), whose labels are "
                "per point, not per segment; pass y (one label array per scene, one label "
                "per predicted segment) or score a Pipeline whose steps turn scenes into "
                "SceneGraphs, such as make_scene_pipeline()")
        if not isinstance(g, SceneGraph):
            raise TypeError(f"y is None, so the true labels are read from the scene graphs, "
                            f"but the last step receives {type(g).__name__} (X[{i}])")
        v = getattr(g, attr)
        if v is None:
            raise ValueError(f"y is None and scene graph {i} carries no {attr}; pass y or "
                             f"build the graphs with {attr}")
        out.append(v)
    return out


class _SceneScorer:
    """``scorer(estimator, X, y=None)``: predicts the scenes ``X`` once and scores their
    segments with one metric (a float) or several (a dict)."""

    def __init__(self, metrics, single, spec):
        self._metrics = metrics  # name -> (kind, what, sign, kwargs)
        self._single = single
        self._spec = spec

    def __repr__(self):
        return f"scene_scorer({self._spec})"

    def __call__(self, estimator, X, y=None):
        final, Xt = _final_input(estimator, X)
        y_pred = list(final.predict(Xt))
        attributes = bool(y_pred) and np.ndim(y_pred[0]) == 2
        y_true = _true_targets(Xt, attributes) if y is None else y
        marker = _marker(final)
        yt, yp = _flatten(y_true, y_pred, marker)
        scores = {}
        for name, (kind, what, sign, kwargs) in self._metrics.items():
            if kind == "paper":
                if yt.ndim != 1:
                    raise ValueError(f"{name!r} scores single labels; the estimator "
                                     "predicted attribute matrices")
                value = labelling_scores(yt, yp, unlabelled=marker)[what]
            elif kind == "sklearn":
                value = what(_Predicted(yp), np.arange(len(yp))[:, None], yt)
            else:
                value = sign * what(yt, yp, **kwargs)
            scores[name] = float(value)
        return next(iter(scores.values())) if self._single else scores


def _metric_entry(name, spec, greater_is_better, kwargs):
    if isinstance(spec, str):
        if kwargs:
            raise TypeError(f"keyword arguments {sorted(kwargs)} are for a metric callable; "
                            f"the scorer {spec!r} takes none")
        if greater_is_better is not True:
            raise ValueError(f"greater_is_better is for a metric callable; the sign of "
                             f"{spec!r} is fixed (scikit-learn's 'neg_*' names are already "
                             "negated)")
        kind, what = _named_metric(spec)
        return kind, what, 1, {}
    if callable(spec):
        if greater_is_better not in (True, False):
            raise TypeError(f"greater_is_better must be True or False, got "
                            f"{greater_is_better!r}")
        return "callable", spec, 1 if greater_is_better else -1, dict(kwargs)
    raise TypeError(f"scoring[{name!r}] must be a scorer name or a metric callable, got "
                    f"{type(spec).__name__}")


def _callable_name(f):
    return getattr(f, "__name__", None) or type(f).__name__


def scene_scorer(scoring, *, greater_is_better=True, **kwargs):
    """A ``scoring=`` object that scores the segments of the test scenes.

    The returned scorer is called by scikit-learn as ``scorer(estimator, X, y)`` with
    the test scenes of a split (``GridSearchCV``, ``cross_validate``,
    ``cross_val_score``, ``check_scoring``).  It predicts the scenes, takes their true
    labels from ``y`` (one label array per scene) or, when ``y`` is None, from the
    scene graphs the estimator's last step receives (for a
    :func:`~sklearn_scenecrf.make_scene_pipeline` pipeline, the majority point label
    of every segment, which the front end puts on the graphs), flattens the segments
    of all test scenes into one array and scores it.  Segments without ground truth
    (true label ``-1``, ``""`` or ``"unlabelled"``, or the estimator's own
    ``unlabelled`` marker; the rule of
    :func:`~sklearn_scenecrf.metrics.is_unlabelled`) are left out; segments the
    inference backend left unlabelled are predictions (``-1`` or ``"unlabelled"``),
    so they count as wrong.  A pipeline is run step by step as
    :meth:`~sklearn.pipeline.Pipeline.predict` runs it, so the front end runs once.

    Parameters
    ----------
    scoring : str, callable, list of str or dict
        - a name of :func:`sklearn.metrics.get_scorer_names` whose scorer scores
          predicted labels (``"accuracy"``, ``"balanced_accuracy"``, ``"f1_macro"``,
          ``"f1_weighted"``, ``"precision_macro"``, ``"recall_macro"``,
          ``"jaccard_macro"``, ``"matthews_corrcoef"``, ...); the scorer of that
          name computes the figure on the flattened segments, with its sign;
        - a key of :data:`~sklearn_scenecrf.SCORERS` (``"micro_precision"``,
          ``"micro_recall"``, ``"macro_precision"``, ``"macro_recall"``), the paper's
          figures of :func:`~sklearn_scenecrf.labelling_scores`;
        - a metric ``metric(y_true, y_pred, **kwargs) -> float`` on flat arrays of
          segment labels (as for :func:`~sklearn.metrics.make_scorer`);
        - a list, tuple or set of those names, or a dict of names to names or
          metrics, for multi-metric scoring: one scorer that predicts once and
          returns a dict of the figures (scikit-learn's "callable returning a
          dictionary"; with ``GridSearchCV`` set ``refit`` to one of the keys).
    greater_is_better : bool, default=True
        For metric callables only: False negates their value, so that greater is
        better for the search.  A name keeps its own sign.
    **kwargs
        Passed to the metric callables (not allowed with names only).

    Returns
    -------
    scorer : callable
        ``scorer(estimator, X, y=None)`` returning a float, or a dict of floats for
        multi-metric ``scoring``.  It raises ValueError when the test scenes have no
        segment with a true label, their predictions do not match ``y`` scene by
        scene, or ``y`` is None and the scenes carry no labels the estimator's last
        step can see; TypeError when true and predicted labels are of different kinds.

    Raises
    ------
    ValueError
        For a name that is not a scorer, or a scorer of probabilities or decision
        scores (``"roc_auc"``, ``"neg_log_loss"``, ...: a segment's label is all
        that is predicted), an empty ``scoring``, or ``greater_is_better`` given
        with names only.
    TypeError
        For a ``scoring`` of another type, or ``kwargs`` with names only.

    See Also
    --------
    cross_val_predict_scenes : Per-scene predictions, each by a model that did not see
        the scene.
    sklearn_scenecrf.metrics.SCORERS : The paper's figures as plain scorers of scene
        graphs.

    Notes
    -----
    A plain string (``scoring="f1_macro"``) cannot score scenes, and no scorer of
    scikit-learn's registry can be made to without monkey-patching it: see
    :ref:`model_selection`.  ``scoring=None`` uses the estimator's own ``score``,
    the micro accuracy over all segments.  The figure is computed on the segments
    of every test fold pooled; like every scorer it is averaged over the folds by
    the search.  Multi-metric scoring with a dict of single scorers,
    ``{"f1": scene_scorer("f1_macro"), "acc": scene_scorer("accuracy")}``, works
    too, but predicts the test scenes once per scorer.

    Examples
    --------
    >>> from sklearn.model_selection import GridSearchCV, GroupKFold
    >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
    >>> from sklearn_scenecrf.model import scene_scorer
    >>> graphs = make_scene_graphs(n_scenes=6, random_state=0)
    >>> search = GridSearchCV(ParsimoniousMRFClassifier(potentials="node_only"),
    ...                       {"C": [0.01, 1.0]}, scoring=scene_scorer("f1_macro"),
    ...                       cv=GroupKFold(2)).fit(graphs, groups=[0, 0, 0, 1, 1, 1])
    >>> sorted(search.best_params_)
    ['C']
    >>> scorer = scene_scorer(["accuracy", "macro_recall"])
    >>> sorted(scorer(search.best_estimator_, graphs))
    ['accuracy', 'macro_recall']
    """
    if isinstance(scoring, (str, bytes)) or callable(scoring):
        if isinstance(scoring, bytes):
            raise TypeError("scoring must be a str, not bytes")
        name = scoring if isinstance(scoring, str) else _callable_name(scoring)
        metrics = {name: _metric_entry(name, scoring, greater_is_better, kwargs)}
        args = [repr(scoring) if isinstance(scoring, str) else name]
        args += [f"greater_is_better={greater_is_better!r}"] if greater_is_better is not True \
            else []
        args += [f"{k}={v!r}" for k, v in kwargs.items()]
        return _SceneScorer(metrics, True, ", ".join(args))
    if isinstance(scoring, (list, tuple, set, frozenset)):
        names = list(scoring)
        bad = [n for n in names if not isinstance(n, str)]
        if bad:
            raise TypeError(f"a list of scorings holds names only (for metrics use a dict), "
                            f"got {type(bad[0]).__name__}")
        if len(set(names)) != len(names):
            raise ValueError(f"scoring names the same scorer twice: {names}")
        spec = {n: n for n in (sorted(names) if isinstance(scoring, (set, frozenset))
                               else names)}
    elif isinstance(scoring, dict):
        spec = dict(scoring)
        bad = [k for k in spec if not isinstance(k, str)]
        if bad:
            raise TypeError(f"the keys of a scoring dict are names (str), got {bad[0]!r}")
    else:
        raise TypeError(f"scoring must be a scorer name, a metric callable, a list of names "
                        f"or a dict, got {type(scoring).__name__}")
    if not spec:
        raise ValueError("scoring is empty: give at least one scorer")
    if not any(callable(v) for v in spec.values()):
        if kwargs:
            raise TypeError(f"keyword arguments {sorted(kwargs)} are for metric callables; "
                            "scoring holds names only")
        if greater_is_better is not True:
            raise ValueError("greater_is_better is for metric callables; scoring holds "
                             "names only, whose signs are fixed")
    metrics = {}
    for key, value in spec.items():
        if isinstance(value, str):
            metrics[key] = _metric_entry(key, value, True, {})
        else:
            metrics[key] = _metric_entry(key, value, greater_is_better, kwargs)
    shown = {k: (v if isinstance(v, str) else _callable_name(v)) for k, v in spec.items()}
    return _SceneScorer(metrics, False, repr(shown))


# -- cross-validated predictions ---------------------------------------------------------

_METHODS = ("predict", "decision_function")


def _take(values, idx):
    return [values[i] for i in idx]


def _fit_params(params, n, idx):
    """Fit parameters of the training scenes: a sequence of one entry per scene is
    indexed, anything else passed as it is (as scikit-learn does)."""
    out = {}
    for key, v in params.items():
        if not isinstance(v, (str, bytes, dict)) and hasattr(v, "__len__") \
                and hasattr(v, "__getitem__") and len(v) == n:
            out[key] = _take(v, idx)
        else:
            out[key] = v
    return out


def _fit_and_run(estimator, X, y, train, test, params, method):
    Xtr = _take(X, train)
    fit_params = _fit_params(params, len(X), train)
    if y is None:
        estimator.fit(Xtr, **fit_params)
    else:
        estimator.fit(Xtr, _take(y, train), **fit_params)
    out = list(getattr(estimator, method)(_take(X, test)))
    if len(out) != len(test):
        raise ValueError(f"{type(estimator).__name__}.{method} returned {len(out)} outputs "
                         f"for {len(test)} scenes; it must return one per scene")
    return out, getattr(estimator, "classes_", None)


def _align_columns(outputs, classes, method):
    """Per-scene score matrices of every fold put on the same class columns.

    A fold whose training scenes lack a class gives a matrix without its column; as
    :func:`~sklearn.model_selection.cross_val_predict` does, the column is added with
    the lowest float (the class cannot be chosen) and a RuntimeWarning says so.
    """
    if any(c is None for c in classes):
        return outputs
    keys = [np.asarray(c).tolist() for c in classes]
    if all(k == keys[0] for k in keys):
        return outputs
    union = np.unique(np.concatenate([np.asarray(c) for c in classes]))
    warnings.warn(f"the training scenes of some folds lack classes (a fold has "
                  f"{min(map(len, keys))} of the {len(union)}); their {method} columns are "
                  "filled with the lowest float. Use a cv that keeps every class in every "
                  "training fold", RuntimeWarning, stacklevel=3)
    aligned = []
    for out, c in zip(outputs, classes):
        cols = np.searchsorted(union, np.asarray(c))
        fold = []
        for s in out:
            s = np.asarray(s)
            if s.ndim != 2 or s.shape[1] != len(c):
                raise ValueError(
                    f"{method} returned an array of shape {s.shape} for a scene while the "
                    f"fold's estimator has {len(c)} classes; the folds' classes differ, so "
                    "its columns cannot be matched across folds")
            full = np.full((s.shape[0], len(union)), np.finfo(np.result_type(s, float)).min)
            full[:, cols] = s
            fold.append(full)
        aligned.append(fold)
    return aligned


def cross_val_predict_scenes(estimator, X, y=None, *, groups=None, cv=None, n_jobs=None,
                             verbose=0, params=None, pre_dispatch="2*n_jobs",
                             method="predict"):
    """Cross-validated predictions, one per scene, in the order of ``X``.

    The scenes are split by ``cv``; every test scene is predicted by a clone of
    ``estimator`` fitted on the training scenes of its split, so no scene is predicted
    by a model that saw it.  This is :func:`~sklearn.model_selection.cross_val_predict`
    for samples that are scenes: that function concatenates the predictions of the
    folds into one array, which fails for per-scene label arrays of different lengths
    (and stacks equal-length ones into a matrix).

    Parameters
    ----------
    estimator : estimator
        Fitted per fold on ``X[train]`` (and ``y[train]``), then ``method`` is called on
        ``X[test]``; it must return one output per scene, e.g.
        :class:`~sklearn_scenecrf.ParsimoniousMRFClassifier` or a
        :func:`~sklearn_scenecrf.make_scene_pipeline` pipeline.
    X : list of Scene or SceneGraph
    y : list of array-like, default=None
        One label array per scene; None: the labels the scenes carry.
    groups : array-like of shape (n_scenes,), default=None
        Group of every scene, for a group splitter (e.g. one group per room with
        :class:`~sklearn.model_selection.GroupKFold`).
    cv : int, cross-validation generator or iterable, default=None
        As for :func:`~sklearn.model_selection.cross_val_predict`; None is 5 folds and
        an int ``k`` is ``KFold(k)`` (not stratified: a scene has no single class).
        Its test sets must partition the scenes.
    n_jobs : int, default=None
        Folds fitted in parallel (joblib).
    verbose : int, default=0
        Verbosity of the parallel loop.
    params : dict, default=None
        Passed to ``estimator.fit``; a value with one entry per scene (of length
        ``n_scenes``) is indexed by the training scenes.
    pre_dispatch : int or str, default="2*n_jobs"
        As for :class:`joblib.Parallel`.
    method : {"predict", "decision_function"}, default="predict"
        What is returned for every scene.  With ``"decision_function"`` the per-scene
        score matrices of folds whose training scenes lack a class get its column,
        filled with the lowest float, with a RuntimeWarning (as scikit-learn does).

    Returns
    -------
    predictions : list
        ``predictions[i]`` is the output of ``method`` for ``X[i]`` (for
        ``"predict"``, one label per segment).

    Raises
    ------
    ValueError
        If ``method`` is not one of the above or the estimator lacks it, ``y`` or
        ``groups`` has another length than ``X``, or the test sets of ``cv`` do not
        partition the scenes (a scene in no test set or in several).
    TypeError
        If ``X`` is not a sequence of scenes.

    See Also
    --------
    scene_scorer : Scores over the segments of scenes for ``GridSearchCV`` and
        ``cross_validate``.

    Notes
    -----
    Scoring the pooled predictions is not the mean of the per-fold scores that
    :func:`~sklearn.model_selection.cross_validate` reports; the paper reports the
    mean over folds (:func:`~sklearn_scenecrf.fold_average`).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.model_selection import GroupKFold
    >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
    >>> from sklearn_scenecrf.model import cross_val_predict_scenes
    >>> graphs = make_scene_graphs(n_scenes=6, random_state=0)
    >>> pred = cross_val_predict_scenes(ParsimoniousMRFClassifier(potentials="node_only"),
    ...                                 graphs, cv=GroupKFold(3), groups=[0, 0, 1, 1, 2, 2])
    >>> [len(p) for p in pred] == [g.n_nodes for g in graphs]
    True
    """
    if method not in _METHODS:
        raise ValueError(f"method must be one of {list(_METHODS)}, got {method!r}")
    if not hasattr(estimator, method):
        raise ValueError(f"{type(estimator).__name__} has no {method} method")
    if isinstance(X, (str, bytes)) or not hasattr(X, "__len__") \
            or not hasattr(X, "__getitem__"):
        raise TypeError(f"X must be a sequence of scenes (a list), got {type(X).__name__}")
    n = len(X)
    if y is not None:
        if isinstance(y, np.ndarray) and y.ndim == 1 and y.dtype != object and len(y) != n:
            raise ValueError("y must hold one label array per scene, got a flat array of "
                             f"{len(y)} labels for {n} scenes")
        if len(y) != n:
            raise ValueError(f"X has {n} scenes but y has {len(y)} label arrays")
    if groups is not None and len(groups) != n:
        raise ValueError(f"X has {n} scenes but groups has {len(groups)} entries")
    if params is not None and not isinstance(params, dict):
        raise TypeError(f"params must be a dict of fit parameters, got {type(params).__name__}")
    params = {} if params is None else params
    cv = check_cv(cv, classifier=False)
    splits = [(np.asarray(tr, dtype=int), np.asarray(te, dtype=int))
              for tr, te in cv.split(X, y, groups)]
    tests = np.concatenate([te for _, te in splits]) if splits else np.array([], int)
    counts = np.bincount(tests, minlength=n) if tests.size else np.zeros(n, int)
    if len(tests) != n or np.any(counts != 1):
        none, many = np.flatnonzero(counts == 0), np.flatnonzero(counts > 1)
        raise ValueError(
            f"cross_val_predict_scenes needs a cv whose test sets partition the scenes "
            f"(every scene in exactly one test set), as cross_val_predict does; with {cv!r}, "
            f"{len(none)} scene(s) are in no test set {none[:5].tolist()} and {len(many)} in "
            f"several {many[:5].tolist()}")
    runs = Parallel(n_jobs=n_jobs, verbose=verbose, pre_dispatch=pre_dispatch)(
        delayed(_fit_and_run)(clone(estimator), X, y, tr, te, params, method)
        for tr, te in splits)
    outputs = [r[0] for r in runs]
    if method != "predict":
        outputs = _align_columns(outputs, [r[1] for r in runs], method)
    result = [None] * n
    for (_, te), out in zip(splits, outputs):
        for i, o in zip(te, out):
            result[i] = o
    return result
