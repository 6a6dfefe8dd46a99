"""The scene graph every later stage speaks: segments as nodes, context edges, their
features and labels, and labels spread back from segments to points.
"""
from ._graph import SceneGraph, check_graphs, check_targets
from ._points import point_labels

__all__ = [
    "SceneGraph",
    "check_graphs",
    "check_targets",
    "point_labels",
]
