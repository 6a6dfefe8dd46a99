"""Micro and macro precision and recall as the paper defines them, attribute scores,
fold averages, bootstrap intervals and the scikit-learn scorers; point accuracy,
per-class IoU and mIoU over labelled points.
"""
from ._points import mean_iou, per_class_iou, point_accuracy, point_scores
from ._scores import (
                      SCORERS,
                      UNLABELLED,
                      attribute_scores,
                      bootstrap_intervals,
                      fold_average,
                      get_scorer,
                      is_unlabelled,
                      labelling_scores,
                      macro_precision,
                      macro_recall,
                      micro_precision,
                      micro_recall,
)

__all__ = [
    "UNLABELLED",
    "is_unlabelled",
    "labelling_scores",
    "micro_precision",
    "micro_recall",
    "macro_precision",
    "macro_recall",
    "attribute_scores",
    "fold_average",
    "bootstrap_intervals",
    "SCORERS",
    "get_scorer",
    "point_scores",
    "point_accuracy",
    "per_class_iou",
    "mean_iou",
]
