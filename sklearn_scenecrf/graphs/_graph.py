"""`SceneGraph`: the classifier's input, one over-segmented scene."""

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..utils._checks import check_metadata, check_name, numeric_float_array

__all__ = ["SceneGraph", "check_graphs", "check_targets"]


def _as_float_matrix(name, value, n_rows=None):
    arr = numeric_float_array(name, value)
    if arr.ndim == 1 and n_rows is not None and arr.size == 0 and n_rows == 0:
        arr = arr.reshape(0, 0)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D, got shape {arr.shape}")
    if n_rows is not None and arr.shape[0] != n_rows:
        raise ValueError(f"{name} has {arr.shape[0]} rows, expected {n_rows} (one per "
                         f"{'edge' if name.startswith('edge') else 'node'})")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"{name} contains NaN or infinite values (first at row {bad[0]}, "
            f"column {bad[1]})"
        )
    return arr


@dataclass(eq=False)
class SceneGraph:
    """A segmented scene as a graph: segments are nodes, context edges join them.

    Plain numpy arrays only, so it pickles and can be used as one sample of
    ``X`` in scikit-learn model selection.

    Parameters
    ----------
    node_features : array-like of shape (n_nodes, n_node_features)
        One row per segment (the paper's N1-N9, binned or raw), finite.

    Every field is checked: a wrong type raises a TypeError, a wrong shape,
    an edge outside the nodes, a self loop or a NaN/inf feature a
    ValueError, each naming the field.
    edges : array-like of shape (n_edges, 2), int, default=empty
        Directed node pairs ``(i, j)``, ``i != j`` (self loops are refused).
        Features of ``(i, j)`` and ``(j, i)`` may differ ("on top of" is not
        symmetric).  Both directions, and repeated pairs, are allowed: each
        edge adds its own pairwise score, so the model sees ``(i, j)`` and
        ``(j, i)`` as two pieces of context for the same pair of segments.
    edge_features : dict of str to array-like of shape (n_edges, d_t)
        Finite edge features grouped by *type*, e.g. ``"associative"`` and
        ``"non_associative"``.  The classifier decides which class pairs each
        type is used on.
    labels : array-like of shape (n_nodes,), default=None
        Class of each segment (ints or strings).
    attributes : array-like of shape (n_nodes, n_attributes), default=None
        0/1 attribute indicators for multi-label mode.
    scene_id : str, default=None
        Name of the scene (used as the group in cross-validation).
    segment_ids : array-like of shape (n_nodes,), default=None
        Segment identifiers in the source data.
    metadata : dict, default={}
        Free-form extras.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf import SceneGraph
    >>> g = SceneGraph(np.eye(3), edges=[[0, 1], [1, 0]],
    ...                edge_features={"associative": np.ones((2, 1))},
    ...                labels=["wall", "floor", "wall"])
    >>> g.n_nodes, g.n_edges
    (3, 2)
    """

    node_features: np.ndarray
    edges: np.ndarray = None
    edge_features: dict = field(default_factory=dict)
    labels: np.ndarray = None
    attributes: np.ndarray = None
    scene_id: str = None
    segment_ids: np.ndarray = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.node_features = _as_float_matrix("node_features", self.node_features)
        n = self.node_features.shape[0]
        if n == 0:
            raise ValueError("SceneGraph has no nodes (empty graph)")
        self.edges = self._check_edges(self.edges, n)
        if not isinstance(self.edge_features, dict):
            raise TypeError(
                "edge_features must be a dict mapping a type name to an "
                f"(n_edges, d) array, got {type(self.edge_features).__name__}"
            )
        bad_keys = [t for t in self.edge_features if not isinstance(t, str)]
        if bad_keys:
            raise TypeError(f"edge_features keys must be str type names, got {bad_keys[:3]!r}")
        self.edge_features = {
            t: _as_float_matrix(f"edge_features[{t!r}]", f, len(self.edges))
            for t, f in self.edge_features.items()
        }
        if self.labels is not None:
            labels = np.asarray(self.labels)
            if labels.shape != (n,):
                raise ValueError(
                    f"labels has shape {labels.shape}, expected ({n},) "
                    "(one label per node)"
                )
            self.labels = labels
        if self.attributes is not None:
            att = _as_float_matrix("attributes", self.attributes, n)
            if not np.all((att == 0) | (att == 1)):
                raise ValueError("attributes must be a 0/1 indicator matrix")
            self.attributes = att.astype(np.int8)
        if self.segment_ids is not None:
            seg = np.asarray(self.segment_ids)
            if seg.shape != (n,):
                raise ValueError(
                    f"segment_ids has shape {seg.shape}, expected ({n},)"
                )
            self.segment_ids = seg
        self.scene_id = check_name("scene_id", self.scene_id)
        self.metadata = check_metadata(self.metadata)

    @staticmethod
    def _check_edges(edges, n):
        if edges is None:
            return np.empty((0, 2), dtype=np.intp)
        try:
            edges = np.asarray(edges)
        except (TypeError, ValueError) as exc:  # ragged lists
            raise TypeError(f"edges must be an (n_edges, 2) integer array: {exc}") from None
        if edges.size == 0:
            return np.empty((0, 2), dtype=np.intp)
        if edges.ndim != 2 or edges.shape[1] != 2:
            raise ValueError(f"edges must have shape (n_edges, 2), got {edges.shape}")
        if edges.dtype.kind == "f":
            if not np.all(np.isfinite(edges)) or not np.all(np.mod(edges, 1) == 0):
                raise TypeError("edges must hold integer node indices (got NaN, inf or "
                                "fractions)")
        elif edges.dtype.kind not in "iu":
            raise TypeError(f"edges must hold integer node indices, got dtype {edges.dtype}")
        if edges.min() < 0 or edges.max() >= n:
            bad = edges.max() if edges.max() >= n else edges.min()
            raise ValueError(f"edges refer to node {bad}, outside 0..{n - 1}")
        edges = edges.astype(np.intp)
        loops = np.flatnonzero(edges[:, 0] == edges[:, 1])
        if len(loops):
            raise ValueError(f"edges hold {len(loops)} self loops (first: edge {loops[0]} = "
                             f"({edges[loops[0], 0]}, {edges[loops[0], 1]})); a segment is "
                             "not its own context")
        return edges

    def validate(self):
        """Check every field again, e.g. after changing an array in place.

        :func:`check_graphs` (so the binner and the classifier) calls this.

        Returns
        -------
        self : SceneGraph

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import SceneGraph
        >>> g = SceneGraph(np.eye(2), edges=[[0, 1]])
        >>> g.edges[0, 1] = 0
        >>> g.validate()
        Traceback (most recent call last):
        ...
        ValueError: edges hold 1 self loops (first: edge 0 = (0, 0)); ...
        """
        self.__post_init__()
        return self

    @property
    def n_nodes(self):
        return self.node_features.shape[0]

    @property
    def n_edges(self):
        return self.edges.shape[0]

    def with_labels(self, labels):
        """A copy of this graph with other node labels."""
        return SceneGraph(
            self.node_features, self.edges, dict(self.edge_features), labels,
            self.attributes, self.scene_id, self.segment_ids, dict(self.metadata),
        )

    def subgraph(self, nodes):
        """The graph of some of the segments: those nodes and the edges between them.

        Node rows (features, labels, attributes, segment ids) keep their
        order; an edge is kept when both its ends are, with its features,
        and renumbered.  ``scene_id`` and a copy of ``metadata`` are kept.

        Parameters
        ----------
        nodes : array-like of bool of shape (n_nodes,) or of int
            A mask of the nodes to keep, or their indices (each at most once,
            in increasing order, so that the order stays the graph's).

        Returns
        -------
        graph : SceneGraph

        Raises
        ------
        ValueError
            If ``nodes`` keeps no node, is a mask of another length, or holds
            indices out of range, repeated or out of order.
        TypeError
            If ``nodes`` is neither a boolean mask nor integer indices.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_scenecrf import SceneGraph
        >>> g = SceneGraph(np.eye(3), edges=[[0, 1], [1, 2], [2, 0]],
        ...                edge_features={"associative": np.arange(3.0)[:, None]},
        ...                labels=["wall", "", "floor"])
        >>> h = g.subgraph(g.labels != "")
        >>> h.labels.tolist(), h.edges.tolist(), h.edge_features["associative"].ravel().tolist()
        (['wall', 'floor'], [[1, 0]], [2.0])
        """
        n = self.n_nodes
        nodes = np.asarray(nodes)
        if nodes.dtype.kind == "b":
            if nodes.shape != (n,):
                raise ValueError(f"nodes is a mask of shape {nodes.shape}, expected ({n},)")
            keep = nodes
        elif nodes.dtype.kind in "iu" or nodes.size == 0:
            idx = nodes.astype(np.intp).ravel()
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise ValueError(f"nodes holds indices outside 0..{n - 1}")
            if np.any(np.diff(idx) <= 0):
                raise ValueError("nodes must hold increasing indices, each at most once")
            keep = np.zeros(n, dtype=bool)
            keep[idx] = True
        else:
            raise TypeError(f"nodes must be a boolean mask or integer indices, got dtype "
                            f"{nodes.dtype}")
        if not keep.any():
            raise ValueError("nodes keeps no node (a SceneGraph needs at least one)")
        new = np.cumsum(keep) - 1
        on = keep[self.edges[:, 0]] & keep[self.edges[:, 1]]
        return SceneGraph(
            self.node_features[keep], new[self.edges[on]],
            {t: f[on] for t, f in self.edge_features.items()},
            None if self.labels is None else self.labels[keep],
            None if self.attributes is None else self.attributes[keep],
            self.scene_id,
            None if self.segment_ids is None else self.segment_ids[keep],
            dict(self.metadata),
        )

    def __repr__(self):
        types = ", ".join(f"{t}: {f.shape[1]}" for t, f in self.edge_features.items())
        return (
            f"SceneGraph(scene_id={self.scene_id!r}, n_nodes={self.n_nodes}, "
            f"n_node_features={self.node_features.shape[1]}, n_edges={self.n_edges}, "
            f"edge_features={{{types}}}, labelled={self.labels is not None})"
        )


def check_graphs(X, name="X"):
    """Validate a list of SceneGraph and return it as a list.

    Parameters
    ----------
    X : iterable of SceneGraph
        All with the same number of node features.
    name : str, default="X"
        Name of the argument in error messages.

    Returns
    -------
    graphs : list of SceneGraph

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.graphs import SceneGraph, check_graphs
    >>> len(check_graphs([SceneGraph(np.ones((2, 3)))]))
    1
    """
    if isinstance(X, SceneGraph):
        raise TypeError(f"{name} must be a list of SceneGraph, got a single SceneGraph")
    if sp.issparse(X):  # before dict: a dok matrix is one
        raise TypeError(f"{name} must be a list of SceneGraph, got a sparse "
                        f"{type(X).__name__}: sparse input is not supported")
    if isinstance(X, (str, bytes, dict)):  # iterable, but of keys or characters
        raise TypeError(f"{name} must be a list of SceneGraph, got {type(X).__name__}")
    if isinstance(X, np.ndarray) and X.dtype != object:  # rows of numbers, not graphs
        raise TypeError(f"{name} must be a list of SceneGraph, got a {X.ndim}-D numeric "
                        f"array of shape {X.shape}; one SceneGraph per scene holds its "
                        "node features")
    try:
        graphs = list(X)
    except TypeError:
        raise TypeError(
            f"{name} must be a list of SceneGraph, got {type(X).__name__}"
        ) from None
    if not graphs:
        raise ValueError(f"{name} is empty: need at least one SceneGraph")
    for i, g in enumerate(graphs):
        if not isinstance(g, SceneGraph):
            raise TypeError(
                f"{name}[{i}] is a {type(g).__name__}, expected SceneGraph"
            )
    for i, g in enumerate(graphs):
        try:
            g.validate()  # catches arrays changed in place since the graph was made
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{name}[{i}] (scene {g.scene_id!r}): {exc}") from None
    d = {g.node_features.shape[1] for g in graphs}
    if len(d) > 1:
        raise ValueError(f"{name}: graphs have different node feature sizes {sorted(d)}")
    return graphs


def check_targets(graphs, y, multilabel=False):
    """One target array per graph: ``y``, or the graphs' own labels when ``y`` is None.

    Parameters
    ----------
    graphs : list of SceneGraph
        Already checked by :func:`check_graphs`.
    y : list of array-like or None
        One ``(n_nodes,)`` label array per graph, or in multi-label mode one
        ``(n_nodes, n_attributes)`` indicator matrix; None takes the graphs'
        ``labels`` (``attributes``).
    multilabel : bool, default=False

    Returns
    -------
    targets : list of ndarray

    Raises
    ------
    ValueError
        If a graph carries no targets while ``y`` is None, ``y`` is a flat
        array or has another length than ``graphs``, or a target has the
        wrong shape.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_scenecrf.graphs import SceneGraph, check_targets
    >>> check_targets([SceneGraph(np.ones((2, 3)), labels=[0, 1])], None)[0].tolist()
    [0, 1]
    """
    if y is None:
        attr = "attributes" if multilabel else "labels"
        y = [getattr(g, attr) for g in graphs]
        missing = [i for i, v in enumerate(y) if v is None]
        if missing:
            raise ValueError(
                f"y is None and graphs {missing[:5]} carry no {attr}; pass y "
                f"or build the graphs with {attr}")
    else:
        if isinstance(y, np.ndarray) and y.ndim == 1 and y.dtype != object \
                and len(graphs) != len(y):
            raise ValueError(
                "y must be a list with one label array per graph, got a flat array")
        y = list(y)
        if len(y) != len(graphs):
            raise ValueError(f"X has {len(graphs)} graphs but y has {len(y)} label arrays")
    out = []
    for i, (g, v) in enumerate(zip(graphs, y)):
        v = np.asarray(v)
        want = (g.n_nodes,) if not multilabel else (g.n_nodes, None)
        if v.ndim != len(want) or v.shape[0] != g.n_nodes:
            kind = "(n_nodes, n_attributes) indicator matrix" if multilabel \
                else "(n_nodes,) label array"
            raise ValueError(
                f"y[{i}] has shape {v.shape}, expected a {kind} with n_nodes={g.n_nodes}")
        out.append(v)
    return out
