"""Pictures: ground truth beside prediction, found objects, confusion matrices.
"""
from ._plots import plot_confusion_matrix, plot_labelled_scene, plot_objects, point_labels

__all__ = [
    "point_labels",
    "plot_labelled_scene",
    "plot_objects",
    "plot_confusion_matrix",
]
