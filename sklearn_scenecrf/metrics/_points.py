"""Point-level scores: accuracy, per-class IoU and mIoU, as ScanNet and S3DIS report them.

Segment scores (:mod:`._scores`) weigh a ten-point segment like a ten-thousand-
point wall; point scores weigh every point alike.  Only points with a true
label count.  A point without a prediction (in no segment, or a segment left
unlabelled) counts as wrong: it is a miss of its true class and a false
positive of none.
"""

import numpy as np
from sklearn.metrics import confusion_matrix

from ._scores import is_unlabelled

__all__ = ["point_scores", "point_accuracy", "per_class_iou", "mean_iou"]

def _is_scene_list(y):
    return isinstance(y, (list, tuple)) and len(y) > 0 and all(np.ndim(v) == 1 for v in y)


def _stack(name, y):
    """One 1-D array from an array or a list of per-scene arrays."""
    if isinstance(y, np.ndarray) and y.ndim == 1:
        return y
    if _is_scene_list(y):
        return np.concatenate([np.asarray(v) for v in y])
    arr = np.asarray(y)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one label per point (an array or a list of per-scene "
                         f"arrays), got shape {arr.shape}")
    return arr


def _no_label(v):
    # one rule with the segment scores: -1, "" or "unlabelled" (a point in no
    # segment, or in a segment left unlabelled, gets one of them)
    return is_unlabelled(v, truth=True)


def _check(y_true, y_pred):
    if _is_scene_list(y_true) and _is_scene_list(y_pred):
        if len(y_true) != len(y_pred):
            raise ValueError(f"y_true has {len(y_true)} scenes but y_pred has {len(y_pred)}")
        for i, (a, b) in enumerate(zip(y_true, y_pred)):
            if np.shape(a) != np.shape(b):
                raise ValueError(f"scene {i}: y_true has {np.shape(a)} points' labels, "
                                 f"y_pred {np.shape(b)}")
    yt, yp = _stack("y_true", y_true), _stack("y_pred", y_pred)
    if yt.shape != yp.shape:
        raise ValueError(f"y_true has shape {yt.shape}, y_pred {yp.shape}")
    for name, v in (("y_true", yt), ("y_pred", yp)):
        if v.dtype.kind not in "biufOUS":
            raise TypeError(f"{name} must hold ints or strings, got dtype {v.dtype}")
    t_str, p_str = yt.dtype.kind in "OUS", yp.dtype.kind in "OUS"
    if t_str != p_str:
        raise TypeError(f"y_true holds {'string' if t_str else 'integer'} labels but y_pred "
                        f"holds {'string' if p_str else 'integer'} labels")
    known = ~_no_label(yt)
    if not known.any():
        raise ValueError("no point has a true label: nothing to score")
    yt, yp = yt[known], yp[known]
    if t_str:
        yt, yp = yt.astype(str), yp.astype(str)
    return yt, yp


def _counts(v, labels):
    """How often each of ``labels`` occurs in ``v`` (values outside labels ignored)."""
    order = np.argsort(labels, kind="stable")
    ordered = labels[order]
    pos = np.clip(np.searchsorted(ordered, v), 0, labels.size - 1)
    hit = ordered[pos] == v
    out = np.empty(labels.size)
    out[order] = np.bincount(pos[hit], minlength=labels.size)
    return out


def point_scores(y_true, y_pred, *, labels=None):
    """Point accuracy, per-class IoU and mean IoU over the points with a true label.

    ``IoU_k = TP_k / (TP_k + FP_k + FN_k)`` from the confusion matrix of the
    labelled points (:func:`sklearn.metrics.confusion_matrix`); ``mIoU`` is its
    mean over ``labels``.  Points whose true label is ``-1``, ``""`` or
    ``"unlabelled"`` are left out; a predicted ``-1``/``""``/``"unlabelled"``
    (no prediction) is a miss of the true class and no class's false positive.

    Parameters
    ----------
    y_true, y_pred : array-like of shape (n_points,) or list of such arrays
        One label per point (ints or strings), or one array per scene.
    labels : array-like, default=None
        Classes to report, in order.  By default the classes of the labelled
        points' true and predicted labels, sorted; a class absent from both
        has no IoU (NaN) and is left out of ``mIoU``.

    Returns
    -------
    scores : dict
        ``accuracy`` (float), ``iou`` (ndarray, one per label), ``mIoU``
        (float, the nan-mean of ``iou``), ``labels`` (ndarray), ``confusion``
        (ndarray, rows true, columns predicted, over ``labels``), and
        ``n_points`` (the number scored).

    Raises
    ------
    ValueError
        If the lengths differ or no point has a true label.
    TypeError
        If one side holds strings and the other integers.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import point_scores
    >>> s = point_scores(["table", "table", "cup", ""], ["table", "cup", "cup", "cup"])
    >>> s["accuracy"], s["iou"].round(3).tolist(), round(s["mIoU"], 3)
    (0.6666666666666666, [0.5, 0.5], 0.5)
    """
    yt, yp = _check(y_true, y_pred)
    predicted = ~_no_label(yp)
    if labels is None:
        labels = np.unique(np.concatenate([yt, yp[predicted]]))
    else:
        labels = np.asarray(labels)
        if labels.ndim != 1 or labels.size == 0:
            raise ValueError("labels must be a non-empty 1-D list of classes")
        if (labels.dtype.kind in "OUS") != (yt.dtype.kind in "OUS"):
            raise TypeError("labels must be of the same kind (int or str) as y_true")
        if labels.dtype.kind in "OUS":
            labels = labels.astype(str)
        if np.unique(labels).size != labels.size:
            raise ValueError("labels holds a class twice")
    cm = confusion_matrix(yt, yp, labels=labels)
    tp = np.diag(cm).astype(float)
    # FP and FN from every scored point's counts, not the matrix's margins, so a
    # point predicted "no label" (or a class outside labels) is still a miss
    true_count, pred_count = _counts(yt, labels), _counts(yp, labels)
    fp = pred_count - tp
    fn = true_count - tp
    union = tp + fp + fn
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / union, np.nan)
    return {
        "accuracy": float(np.mean(yt == yp)),
        "iou": iou,
        "mIoU": float(np.nanmean(iou)) if np.isfinite(iou).any() else float("nan"),
        "labels": labels,
        "confusion": cm,
        "n_points": int(yt.size),
    }


def point_accuracy(y_true, y_pred):
    """Share of the points with a true label that are predicted right.

    See :func:`point_scores` for the conventions.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import point_accuracy
    >>> point_accuracy([0, 0, 1, -1], [0, 1, 1, 1])
    0.6666666666666666
    """
    yt, yp = _check(y_true, y_pred)
    return float(np.mean(yt == yp))


def per_class_iou(y_true, y_pred, *, labels=None):
    """Intersection over union of every class over the labelled points.

    Returns ``(iou, labels)``; see :func:`point_scores`.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import per_class_iou
    >>> iou, labels = per_class_iou([0, 0, 1], [0, 1, 1])
    >>> iou.tolist(), labels.tolist()
    ([0.5, 0.5], [0, 1])
    """
    s = point_scores(y_true, y_pred, labels=labels)
    return s["iou"], s["labels"]


def mean_iou(y_true, y_pred, *, labels=None):
    """Mean of the per-class IoU over the classes that occur (mIoU).

    See :func:`point_scores`.

    Examples
    --------
    >>> from sklearn_scenecrf.metrics import mean_iou
    >>> mean_iou([0, 0, 1], [0, 1, 1])
    0.5
    """
    return point_scores(y_true, y_pred, labels=labels)["mIoU"]
