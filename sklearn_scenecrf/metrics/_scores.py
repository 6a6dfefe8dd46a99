"""Segment-labelling metrics as the paper defines them, and scorers for model selection.

Micro precision is the share of *labelled* segments that are right, micro
recall the share of *all* segments that are right: they are equal when every
segment gets one label, and a segment left unlabelled (as QPBO may leave it)
lowers recall but not precision.  Macro precision and recall average the
per-class values over the classes present in the ground truth (a class that
is never predicted has precision 0).  Segments without ground truth (true
label ``-1``, ``""`` or ``"unlabelled"``: :func:`is_unlabelled` with
``truth=True``) are left out of every figure; the classifier's ``score``, the
scorers here and :func:`~sklearn_scenecrf.model.scene_scorer` all skip them
by that one rule.  The paper averages every figure over
the cross-validation folds: :func:`fold_average` does that, and
:func:`bootstrap_intervals` says how far the test scenes' choice moves it.
"""

from numbers import Integral, Real

import numpy as np
from sklearn.utils import check_random_state

from ..utils._checks import check_int

__all__ = [
    "UNLABELLED", "is_unlabelled", "labelling_scores", "micro_precision",
    "micro_recall", "macro_precision", "macro_recall", "attribute_scores",
    "fold_average", "bootstrap_intervals", "SCORERS", "get_scorer",
]

#: Marker of a segment left without a label, for integer and for string classes.
UNLABELLED = {"int": -1, "str": "unlabelled"}

#: True labels that mean "no ground truth" with ``marker="auto"``: what
#: ``segment_labels`` gives a segment without a labelled point (``-1`` or ``""``),
#: and the prediction marker, which is never a class.
_NO_TRUTH = {"number": (-1,), "string": ("", UNLABELLED["str"])}


def is_unlabelled(y, *, truth=False, marker="auto"):
    """Boolean mask of the segments without a label.

    Predictions (``truth=False``) are unlabelled where a backend left a
    segment without a single class: ``-1`` or ``"unlabelled"``
    (:data:`UNLABELLED`); such a segment counts as wrong.  True labels
    (``truth=True``) are unlabelled where there is no ground truth: the
    segment takes part in the scene (as context, in the classifier's
    ``fit``) but is left out of every score and adds no loss.

    Parameters
    ----------
    y : array-like
        Labels, ints or strings.
    truth : bool, default=False
        Whether ``y`` holds true labels rather than predictions.
    marker : "auto", int, str or None, default="auto"
        With ``truth=True``, the true label that means "no ground truth":
        ``"auto"`` is ``-1`` for numeric labels and ``""`` or
        ``"unlabelled"`` for strings; an int or a str marks the labels equal
        to it (of the same kind: a str never matches a number); None marks
        none.  The classifier's ``unlabelled`` parameter is this marker.

    Returns
    -------
    mask : ndarray of bool
        True where ``y`` is unlabelled.

    Raises
    ------
    ValueError
        If ``marker`` is given with ``truth=False``: predictions always use
        :data:`UNLABELLED`.
    TypeError
        If ``marker`` is none of the above (a float, a bool, a list).

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import is_unlabelled
    >>> is_unlabelled(["wall", "unlabelled"]).tolist(), is_unlabelled([3, -1]).tolist()
    ([False, True], [False, True])
    >>> is_unlabelled(["wall", "", "unlabelled"], truth=True).tolist()
    [False, True, True]
    >>> is_unlabelled([0, 3, -1], truth=True, marker=0).tolist()
    [True, False, False]
    """
    y = np.asarray(y)
    if not truth:
        if not (isinstance(marker, str) and marker == "auto"):
            raise ValueError(f"marker={marker!r} is for true labels (truth=True); "
                             "predictions are unlabelled where they are -1 or "
                             "'unlabelled'")
        if y.dtype.kind in "iuf":
            return y == UNLABELLED["int"]
        return y.astype(str) == UNLABELLED["str"]
    if marker is None:
        return np.zeros(y.shape, dtype=bool)
    if isinstance(marker, str) and marker == "auto":
        markers = _NO_TRUTH
    elif isinstance(marker, (str, np.str_)):
        markers = {"number": (), "string": (str(marker),)}
    elif isinstance(marker, (Integral, np.integer)) and not isinstance(marker, (bool, np.bool_)):
        markers = {"number": (int(marker),), "string": ()}
    else:
        raise TypeError(f"marker must be 'auto', an int, a str or None, got {marker!r}")
    if y.dtype.kind == "b":  # True/False are classes, never -1
        return np.zeros(y.shape, dtype=bool)
    if y.dtype.kind in "iuf":
        return np.isin(y, markers["number"])
    if y.dtype.kind in "US":
        return np.isin(y.astype(str), markers["string"])
    # an object array: each entry by its own kind
    flat = [(isinstance(v, (str, np.str_)) and str(v) in markers["string"])
            or (isinstance(v, (Integral, Real, np.number)) and not isinstance(v, (bool, np.bool_))
                and v in markers["number"]) for v in y.ravel().tolist()]
    return np.asarray(flat, dtype=bool).reshape(y.shape)


def _flatten(y_true, y_pred):
    if isinstance(y_true, np.ndarray) and y_true.ndim == 1 and np.ndim(y_pred) == 1:
        yt, yp = y_true, np.asarray(y_pred)
    else:
        y_true, y_pred = list(y_true), list(y_pred)
        if len(y_true) != len(y_pred):
            raise ValueError(
                f"y_true has {len(y_true)} scenes but y_pred has {len(y_pred)}")
        for i, (a, b) in enumerate(zip(y_true, y_pred)):
            if np.shape(a) != np.shape(b):
                raise ValueError(
                    f"scene {i}: y_true has shape {np.shape(a)}, y_pred {np.shape(b)}")
        if not y_true:
            raise ValueError("no scenes to score")
        yt, yp = np.concatenate(y_true), np.concatenate(y_pred)
    if yt.shape != yp.shape:
        raise ValueError(f"y_true has shape {yt.shape}, y_pred {yp.shape}")
    if yt.ndim != 1:
        raise ValueError(f"y_true and y_pred must hold one label per segment, got shape "
                         f"{yt.shape}; use attribute_scores for attribute matrices")
    if yt.size == 0:
        raise ValueError("no segments to score")
    for name, v in (("y_true", yt), ("y_pred", yp)):
        if v.dtype.kind == "f" and np.isnan(v).any():
            raise ValueError(f"{name} holds NaN labels")
        if v.dtype.kind not in "biufOUS":
            raise TypeError(f"{name} must hold ints or strings, got dtype {v.dtype}")
    kt, kp = _kind(yt), _kind(yp)
    if kt != kp and "mixed" not in (kt, kp):
        # "1" == 1 after a cast to str, but "wall" never equals 3: every segment
        # would count as wrong without a word
        raise TypeError(f"y_true holds {kt} labels but y_pred holds {kp} labels")
    if yt.dtype.kind in "OUS" or yp.dtype.kind in "OUS":
        yt, yp = yt.astype(str), yp.astype(str)
    return yt, yp


def _kind(y):
    """``"number"``, ``"string"`` or ``"mixed"`` (an object array of both)."""
    if y.dtype.kind in "biuf":
        return "number"
    if y.dtype.kind in "US":
        return "string"
    kinds = {isinstance(v, (str, np.str_)) for v in y.tolist()}
    return "mixed" if len(kinds) > 1 else ("string" if kinds == {True} else "number")


def labelling_scores(y_true, y_pred, labels=None, *, unlabelled="auto"):
    """Micro precision and recall, macro precision and recall (fractions).

    Only segments with a true label are scored: those whose true label is
    ``unlabelled`` (by default ``-1``, ``""`` or ``"unlabelled"``; see
    :func:`is_unlabelled`) are left out, whatever was predicted for them.  A
    segment the prediction left unlabelled (``-1`` or ``"unlabelled"`` in
    ``y_pred``, :data:`UNLABELLED`) counts as wrong: it lowers recall and
    coverage, not precision.

    Parameters
    ----------
    y_true, y_pred : list of array-like, or 1-D arrays
        Per-scene label arrays (or flat arrays of segments).  Unlabelled
        predictions are ``-1`` or ``"unlabelled"``
        (:data:`UNLABELLED`).
    labels : array-like, default=None
        Classes to average over for the macro figures; default the classes
        present in ``y_true``.  Each must occur in ``y_true``.
    unlabelled : "auto", int, str or None, default="auto"
        The true label of segments without ground truth (``marker`` of
        :func:`is_unlabelled`); None scores every segment.

    Raises
    ------
    ValueError
        If the scene counts or shapes differ, there is nothing to score
        (no segment, or none with a true label), labels are NaN, or
        ``labels`` names a class absent from ``y_true``.
    TypeError
        If one side holds strings and the other numbers (they can never
        match).

    Returns
    -------
    scores : dict of str to float
        ``micro_precision`` (share of the labelled segments that are right),
        ``micro_recall`` (share of all segments that are right),
        ``macro_precision``, ``macro_recall`` (per-class values averaged over
        the classes) and ``coverage`` (share of segments labelled).

    See Also
    --------
    fold_average : Average the scores of several folds.

    Examples
    --------
    Two scenes; one segment of the second is left unlabelled:

    >>> from sklearn_scenecrf import labelling_scores
    >>> y_true = [["wall", "floor", "wall"], ["wall", "tableTop"]]
    >>> y_pred = [["wall", "floor", "floor"], ["wall", "unlabelled"]]
    >>> s = labelling_scores(y_true, y_pred)
    >>> s["micro_precision"], s["micro_recall"], s["coverage"]
    (0.75, 0.6, 0.8)
    >>> round(s["macro_precision"], 3), round(s["macro_recall"], 3)
    (0.5, 0.556)

    A segment without ground truth (``""``) is not scored:

    >>> labelling_scores([["wall", ""]], [["wall", "floor"]])["micro_recall"]
    1.0
    """
    yt, yp = _flatten(y_true, y_pred)
    truth = ~is_unlabelled(yt, truth=True, marker=unlabelled)
    if not truth.all():
        if not truth.any():
            raise ValueError(f"none of the {len(yt)} segments has a true label (all are "
                             f"unlabelled={unlabelled!r}: -1, '' or 'unlabelled' by "
                             "default): there is nothing to score")
        yt, yp = yt[truth], yp[truth]
    labelled = ~is_unlabelled(yp)
    correct = (yt == yp) & labelled
    n_lab = labelled.sum()
    out = {
        "micro_precision": correct.sum() / n_lab if n_lab else 0.0,
        "micro_recall": correct.sum() / len(yt),
        "coverage": n_lab / len(yt),
    }
    if labels is None:
        classes = np.unique(yt)
    else:
        classes = np.asarray(labels)
        if classes.ndim != 1 or classes.size == 0:
            raise ValueError(f"labels must be a non-empty 1-D list of classes, got shape "
                             f"{classes.shape}")
        if yt.dtype.kind in "US" or classes.dtype.kind in "OUS":
            classes = classes.astype(str)
        if len(np.unique(classes)) != len(classes):
            raise ValueError("labels holds repeated classes (they would count twice)")
        absent = classes[~np.isin(classes, yt)]
        if absent.size:
            raise ValueError(f"labels names classes that are not in y_true: "
                             f"{absent[:5].tolist()}; their recall is undefined (leave "
                             "labels=None to average over the classes present)")
    prec, rec = [], []
    for c in classes:
        tp = np.sum(correct & (yt == c))
        pred = np.sum(labelled & (yp == c))
        true = np.sum(yt == c)
        prec.append(tp / pred if pred else 0.0)
        rec.append(tp / true if true else 0.0)
    out["macro_precision"] = float(np.mean(prec))
    out["macro_recall"] = float(np.mean(rec))
    return {k: float(v) for k, v in out.items()}


def micro_precision(y_true, y_pred):
    """Share of labelled segments whose label is right.

    See :func:`labelling_scores` for the parameters.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import micro_precision
    >>> micro_precision([[1, 2, 2]], [[1, 2, -1]])
    1.0
    """
    return labelling_scores(y_true, y_pred)["micro_precision"]


def micro_recall(y_true, y_pred):
    """Share of all segments whose label is right.

    See :func:`labelling_scores` for the parameters.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import micro_recall
    >>> round(micro_recall([[1, 2, 2]], [[1, 2, -1]]), 3)
    0.667
    """
    return labelling_scores(y_true, y_pred)["micro_recall"]


def macro_precision(y_true, y_pred, labels=None):
    """Precision averaged over the classes present in ``y_true``.

    See :func:`labelling_scores` for the parameters.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import macro_precision
    >>> macro_precision([[1, 2, 2]], [[1, 1, 2]])
    0.75
    """
    return labelling_scores(y_true, y_pred, labels)["macro_precision"]


def macro_recall(y_true, y_pred, labels=None):
    """Recall averaged over the classes present in ``y_true``.

    See :func:`labelling_scores` for the parameters.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import macro_recall
    >>> macro_recall([[1, 2, 2]], [[1, 1, 2]])
    0.75
    """
    return labelling_scores(y_true, y_pred, labels)["macro_recall"]


def attribute_scores(Y_true, Y_pred):
    """Precision and recall of multi-label attribute predictions.

    Counts attributes, as the paper does: precision is the share of predicted
    attributes that are right, recall the share of true ones predicted.

    Parameters
    ----------
    Y_true, Y_pred : list of array-like of shape (n_segments, n_attributes)
        0/1 attribute matrices, one per scene (or one stacked matrix).

    Returns
    -------
    scores : dict
        ``precision`` and ``recall`` over all attributes (floats), and
        ``per_attribute_precision`` and ``per_attribute_recall`` (arrays of
        shape ``(n_attributes,)``; 0 for an attribute never predicted or
        never true).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import attribute_scores
    >>> Y_true = [np.array([[1, 1], [0, 1]])]
    >>> Y_pred = [np.array([[1, 0], [1, 1]])]
    >>> s = attribute_scores(Y_true, Y_pred)
    >>> round(s["precision"], 3), round(s["recall"], 3)
    (0.667, 0.667)
    >>> s["per_attribute_recall"].tolist()
    [1.0, 0.5]
    """
    Yt, Yp = _indicator_stack("Y_true", Y_true), _indicator_stack("Y_pred", Y_pred)
    if Yt.shape != Yp.shape:
        raise ValueError(f"Y_true has shape {Yt.shape}, Y_pred {Yp.shape}")
    tp = (Yt & Yp).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        pa = np.where(Yp.sum(0) > 0, tp / np.maximum(Yp.sum(0), 1), 0.0)
        ra = np.where(Yt.sum(0) > 0, tp / np.maximum(Yt.sum(0), 1), 0.0)
    return {
        "precision": float(tp.sum() / max(Yp.sum(), 1)),
        "recall": float(tp.sum() / max(Yt.sum(), 1)),
        "per_attribute_precision": pa,
        "per_attribute_recall": ra,
    }


def _indicator_stack(name, Y):
    """Scenes' 0/1 matrices stacked as one bool matrix (checked, not cast)."""
    try:
        stacked = np.asarray(Y)
    except ValueError:  # scenes of different sizes
        stacked = None
    if stacked is not None and stacked.ndim == 2:
        Y = [stacked]  # one stacked matrix
    mats = [np.asarray(a) for a in Y]
    if not mats:
        raise ValueError(f"{name} is empty: no scenes to score")
    for i, a in enumerate(mats):
        if a.ndim != 2:
            raise ValueError(f"{name}[{i}] must be a (n_segments, n_attributes) matrix, got "
                             f"shape {a.shape}")
        if a.dtype.kind not in "biuf" or not np.all((a == 0) | (a == 1)):
            raise ValueError(f"{name}[{i}] must be a 0/1 matrix")
    if len({a.shape[1] for a in mats}) > 1:
        raise ValueError(f"{name}: scenes have different attribute counts "
                         f"{sorted({a.shape[1] for a in mats})}")
    return np.vstack(mats).astype(bool)


def fold_average(per_fold):
    """Average a list of score dicts (one per fold) key by key.

    The paper reports every figure as the mean over its four folds.  Keys
    whose values are not scalars (per-attribute arrays) are left out.

    Parameters
    ----------
    per_fold : list of dict
        For instance the outputs of :func:`labelling_scores`.

    Returns
    -------
    mean : dict of str to float

    Examples
    --------
    >>> from sklearn_scenecrf import fold_average
    >>> fold_average([{"micro_recall": 0.5}, {"micro_recall": 0.7}])
    {'micro_recall': 0.6}
    """
    per_fold = list(per_fold)
    if not per_fold:
        raise ValueError("per_fold is empty: no folds to average")
    keys = per_fold[0].keys()
    for i, f in enumerate(per_fold):
        if f.keys() != keys:
            raise ValueError(f"per_fold[{i}] has keys {sorted(f)}, per_fold[0] {sorted(keys)}")
    return {k: float(np.mean([f[k] for f in per_fold])) for k in keys
            if np.ndim(per_fold[0][k]) == 0}


def bootstrap_intervals(y_true, y_pred, *, n_resamples=1000, confidence=0.95,
                        random_state=None):
    """Scene-bootstrap intervals of the fold-averaged :func:`labelling_scores`.

    With a few dozen test scenes a figure such as micro recall moves by points
    with the choice of scenes.  Every resample draws, within each fold, as
    many scenes as the fold has, with replacement, and scores it as the
    paper does (per fold, then the mean over folds); the interval holds the
    central ``confidence`` share of the resampled figures (percentiles).
    Scenes, not segments, are drawn: segments of one scene are not
    independent.  The macro figures average over the classes present in
    each resample, and a resample often lacks a rare class, so their
    intervals lean towards the scores of the common classes and need not
    hold the figure itself (chance on the Cornell home scenes: macro recall
    6.16, its interval from 6.26 up, since majority-class recall is one over
    the classes present).

    Parameters
    ----------
    y_true, y_pred : list of list of array-like
        One list per fold of the per-scene label arrays (true and
        predicted), as :func:`labelling_scores` takes them.
    n_resamples : int, default=1000
    confidence : float, default=0.95
        In (0, 1).
    random_state : int, RandomState instance or None, default=None
        Seed of the resampling.

    Returns
    -------
    intervals : dict of str to tuple of float
        ``(low, high)`` (fractions) for every key of :func:`labelling_scores`.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.metrics import bootstrap_intervals
    >>> truth = [[np.array([0, 1]), np.array([1, 1])], [np.array([0, 0, 1])]]
    >>> pred = [[np.array([0, 1]), np.array([1, 0])], [np.array([0, 1, 1])]]
    >>> low, high = bootstrap_intervals(truth, pred, n_resamples=200,
    ...                                 random_state=0)["micro_recall"]
    >>> bool(0.0 <= low <= high <= 1.0)
    True
    """
    n_resamples = check_int("n_resamples", n_resamples, 1)
    if not isinstance(confidence, Real) or not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    y_true, y_pred = list(y_true), list(y_pred)
    if len(y_true) != len(y_pred) or not y_true:
        raise ValueError(f"y_true and y_pred must hold the same number (>= 1) of folds, got "
                         f"{len(y_true)} and {len(y_pred)}")
    folds = []
    for f, (t, p) in enumerate(zip(y_true, y_pred)):
        t, p = list(t), list(p)
        if len(t) != len(p) or not t:
            raise ValueError(f"fold {f} has {len(t)} true and {len(p)} predicted scenes "
                             "(the same number, at least one, is needed)")
        labelling_scores(t, p)  # every scene checked once, with its own error
        folds.append((t, p))
    rng = check_random_state(random_state)
    draws = []
    for _ in range(n_resamples):
        per = []
        for t, p in folds:
            idx = rng.randint(0, len(t), len(t))
            per.append(labelling_scores([t[i] for i in idx], [p[i] for i in idx]))
        draws.append(fold_average(per))
    tail = 100 * (1 - confidence) / 2
    return {k: tuple(float(v) for v in np.percentile([d[k] for d in draws], [tail, 100 - tail]))
            for k in draws[0]}


def _true_labels(X, y):
    if y is not None:
        return y
    return [g.labels for g in X]


def _make_scorer(key):
    def scorer(estimator, X, y=None):
        # the classifier's own marker of segments without ground truth
        marker = getattr(estimator, "unlabelled", "auto")
        if not (marker is None or isinstance(marker, (str, Integral))):
            marker = "auto"
        return labelling_scores(_true_labels(X, y), estimator.predict(X),
                                unlabelled=marker)[key]

    scorer.__name__ = f"{key}_scorer"
    scorer.__doc__ = f"``scoring=`` callable: {key.replace('_', ' ')} of ``estimator`` on X."
    return scorer


#: Scorer callables ``f(estimator, X, y=None)`` for ``GridSearchCV(scoring=...)``.
SCORERS = {k: _make_scorer(k) for k in
           ("micro_precision", "micro_recall", "macro_precision", "macro_recall")}


def get_scorer(name):
    """A scorer from :data:`SCORERS` by name.

    Parameters
    ----------
    name : {"micro_precision", "micro_recall", "macro_precision", "macro_recall"}

    Returns
    -------
    scorer : callable
        ``scorer(estimator, X, y=None)``, for ``GridSearchCV(scoring=...)``.

    Examples
    --------
    >>> from sklearn_scenecrf import ParsimoniousMRFClassifier, make_scene_graphs
    >>> from sklearn_scenecrf.metrics import get_scorer
    >>> graphs = make_scene_graphs(n_scenes=4, random_state=0)
    >>> clf = ParsimoniousMRFClassifier(potentials="node_only").fit(graphs)
    >>> 0.0 <= get_scorer("macro_recall")(clf, graphs) <= 1.0
    True
    """
    try:
        return SCORERS[name]
    except KeyError:
        raise ValueError(f"unknown scorer {name!r}; expected one of {sorted(SCORERS)}") from None
