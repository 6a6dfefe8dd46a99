"""Pictures and pages: ground truth beside prediction, found objects, confusion matrices,
and the interactive HTML viewer, all in the colours of one class palette.
"""
# spread segment labels to points: it lives with the scene graph now, and stays here
from ..graphs import point_labels
from ._plots import (
    class_palette,
    plot_confusion_matrix,
    plot_labelled_scene,
    plot_objects,
)
from ._viewer import view_scene

__all__ = [
    "class_palette",
    "point_labels",
    "plot_labelled_scene",
    "plot_objects",
    "plot_confusion_matrix",
    "view_scene",
]
