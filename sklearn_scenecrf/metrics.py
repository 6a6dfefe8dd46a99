"""Segment-labelling metrics as the paper defines them, and scorers for model selection.

Micro precision is the share of *labelled* segments that are right, micro
recall the share of *all* segments that are right: they are equal when every
segment gets one label, and a segment left unlabelled (as QPBO may leave it)
lowers recall but not precision.  Macro precision and recall average the
per-class values over the classes present in the ground truth (a class that
is never predicted has precision 0).  The paper averages every figure over
the cross-validation folds: :func:`fold_average` does that.
"""

import numpy as np

__all__ = [
    "UNLABELLED", "is_unlabelled", "labelling_scores", "micro_precision",
    "micro_recall", "macro_precision", "macro_recall", "attribute_scores",
    "fold_average", "SCORERS", "get_scorer",
]

#: Marker of a segment left without a label, for integer and for string classes.
UNLABELLED = {"int": -1, "str": "unlabelled"}


def is_unlabelled(y):
    """Boolean mask of unlabelled entries (``-1`` or ``"unlabelled"``)."""
    y = np.asarray(y)
    if y.dtype.kind in "iu":
        return y == UNLABELLED["int"]
    if y.dtype.kind == "f":
        return y == UNLABELLED["int"]
    return y.astype(str) == UNLABELLED["str"]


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
    if yt.size == 0:
        raise ValueError("no segments to score")
    if yt.dtype.kind in "OUS" or yp.dtype.kind in "OUS":
        yt, yp = yt.astype(str), yp.astype(str)
    return yt, yp


def labelling_scores(y_true, y_pred, labels=None):
    """Micro precision and recall, macro precision and recall (fractions).

    Parameters
    ----------
    y_true, y_pred : list of array-like, or 1-D arrays
        Per-scene label arrays (or flat arrays of segments).
    labels : array-like, default=None
        Classes to average over for the macro figures; default the classes
        present in ``y_true``.

    Returns
    -------
    dict with ``micro_precision``, ``micro_recall``, ``macro_precision``,
    ``macro_recall``, ``coverage`` (share of segments labelled).
    """
    yt, yp = _flatten(y_true, y_pred)
    labelled = ~is_unlabelled(yp)
    correct = (yt == yp) & labelled
    n_lab = labelled.sum()
    out = {
        "micro_precision": correct.sum() / n_lab if n_lab else 0.0,
        "micro_recall": correct.sum() / len(yt),
        "coverage": n_lab / len(yt),
    }
    classes = np.unique(yt) if labels is None else np.asarray(labels)
    if classes.dtype.kind in "OUS":
        classes = classes.astype(str)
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
    """Share of labelled segments whose label is right."""
    return labelling_scores(y_true, y_pred)["micro_precision"]


def micro_recall(y_true, y_pred):
    """Share of all segments whose label is right."""
    return labelling_scores(y_true, y_pred)["micro_recall"]


def macro_precision(y_true, y_pred, labels=None):
    """Precision averaged over the classes present in ``y_true``."""
    return labelling_scores(y_true, y_pred, labels)["macro_precision"]


def macro_recall(y_true, y_pred, labels=None):
    """Recall averaged over the classes present in ``y_true``."""
    return labelling_scores(y_true, y_pred, labels)["macro_recall"]


def attribute_scores(Y_true, Y_pred):
    """Precision and recall of multi-label attribute predictions.

    Counts attributes, as the paper does: precision is the share of predicted
    attributes that are right, recall the share of true ones predicted.
    Also per-attribute values (``per_attribute_precision``/``_recall``).
    """
    Yt = np.vstack([np.asarray(a) for a in Y_true]).astype(bool)
    Yp = np.vstack([np.asarray(a) for a in Y_pred]).astype(bool)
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


def fold_average(per_fold):
    """Average a list of score dicts (one per fold) key by key."""
    keys = per_fold[0].keys()
    return {k: float(np.mean([f[k] for f in per_fold])) for k in keys
            if np.ndim(per_fold[0][k]) == 0}


def _true_labels(X, y):
    if y is not None:
        return y
    return [g.labels for g in X]


def _make_scorer(key):
    def scorer(estimator, X, y=None):
        return labelling_scores(_true_labels(X, y), estimator.predict(X))[key]

    scorer.__name__ = f"{key}_scorer"
    scorer.__doc__ = f"``scoring=`` callable: {key.replace('_', ' ')} of ``estimator`` on X."
    return scorer


#: Scorer callables ``f(estimator, X, y=None)`` for ``GridSearchCV(scoring=...)``.
SCORERS = {k: _make_scorer(k) for k in
           ("micro_precision", "micro_recall", "macro_precision", "macro_recall")}


def get_scorer(name):
    """A scorer from :data:`SCORERS` by name."""
    try:
        return SCORERS[name]
    except KeyError:
        raise ValueError(f"unknown scorer {name!r}; expected one of {sorted(SCORERS)}") from None
