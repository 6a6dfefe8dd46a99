"""The scene graph every later stage speaks: segments as nodes, context edges, their
features and labels.
"""
from ._graph import SceneGraph, check_graphs, check_targets

__all__ = [
    "SceneGraph",
    "check_graphs",
    "check_targets",
]
