"""From segments back to points: every point's label from its segment's."""

import numpy as np

from ..pointcloud import Scene
from ._graph import SceneGraph

__all__ = ["point_labels"]

_UNSEGMENTED = ("mark", "nearest")


def point_labels(scene, graph, segment_labels, missing="", *, unsegmented="mark"):
    """Spread per-segment labels (aligned with ``graph.segment_ids``) to the points.

    Parameters
    ----------
    scene : Scene
        The segmented scene the graph was built from (``scene.segments``
        set).
    graph : SceneGraph
        Its graph; ``graph.segment_ids[k]`` is the segment of node ``k``.
    segment_labels : array-like of shape (n_nodes,)
        One label per node, e.g. one scene's output of ``predict``.
    missing : str or int, default=""
        Label of points that get none: in no segment (``segments == -1``)
        with ``unsegmented="mark"``, or in a segment the graph does not have.
    unsegmented : {"mark", "nearest"}, default="mark"
        Points in no segment get ``missing`` ("mark"), or the label of the
        nearest point (Euclidean, in the scene's coordinates) that has one
        ("nearest"), so that every point has a prediction.

    Returns
    -------
    labels : ndarray of shape (n_points,)
        Strings when the segment labels are strings.

    Raises
    ------
    ValueError
        If the scene has no segments, the labels do not match the graph's
        nodes, or no point gets a label to spread with ``"nearest"``.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import Scene, SceneGraph
    >>> from sklearn_scenecrf.graphs import point_labels
    >>> scene = Scene(np.array([[0.0, 0, 0], [0, 0, 1], [5, 0, 0], [4, 0, 0]]),
    ...               segments=[0, 0, 5, -1])
    >>> graph = SceneGraph(np.zeros((2, 1)), segment_ids=[0, 5])
    >>> point_labels(scene, graph, ["wall", "floor"]).tolist()
    ['wall', 'wall', 'floor', '']
    >>> point_labels(scene, graph, ["wall", "floor"], unsegmented="nearest").tolist()
    ['wall', 'wall', 'floor', 'floor']
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    if not isinstance(graph, SceneGraph):
        raise TypeError(f"graph must be a SceneGraph, got {type(graph).__name__}")
    if unsegmented not in _UNSEGMENTED:
        raise ValueError(f"unsegmented must be one of {_UNSEGMENTED}, got {unsegmented!r}")
    if scene.segments is None:
        raise ValueError("the scene has no segments")
    seg_labels = np.asarray(segment_labels)
    ids = np.asarray(graph.segment_ids)
    if seg_labels.shape[:1] != ids.shape:
        raise ValueError(f"segment_labels has {seg_labels.shape[:1]} labels for a graph of "
                         f"{len(ids)} nodes")
    out = np.full(scene.n_points, missing, dtype=object)
    got = np.zeros(scene.n_points, bool)
    if len(ids):
        order = np.argsort(ids)
        pos = np.clip(np.searchsorted(ids[order], scene.segments), 0, len(ids) - 1)
        got = (scene.segments >= 0) & (ids[order][pos] == scene.segments)
        out[got] = seg_labels[order][pos[got]]
    if unsegmented == "nearest":
        free = scene.segments < 0
        if free.any():
            if not got.any():
                raise ValueError("no point is in a segment of the graph: nothing to spread")
            from scipy.spatial import cKDTree

            _, nearest = cKDTree(scene.points[got]).query(scene.points[free])
            out[free] = out[got][nearest]
    return out.astype(str) if seg_labels.dtype.kind in "OUS" else out
