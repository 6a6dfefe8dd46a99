import pickle

import numpy as np
import pytest

from sklearn_scenecrf import SceneGraph
from sklearn_scenecrf.graphs import check_graphs


def small_graph(**kw):
    args = dict(node_features=np.eye(3), edges=[[0, 1], [1, 2]],
                edge_features={"associative": np.ones((2, 2))}, labels=["a", "b", "a"])
    args.update(kw)
    return SceneGraph(**args)


def test_valid_graph_round_trips_through_pickle():
    g = small_graph(scene_id="s1")
    h = pickle.loads(pickle.dumps(g))
    assert h.n_nodes == 3 and h.n_edges == 2
    np.testing.assert_array_equal(h.node_features, g.node_features)
    assert "s1" in repr(h)


def test_graph_without_edges_is_valid():
    g = SceneGraph(np.ones((4, 2)))
    assert g.n_edges == 0 and g.edges.shape == (0, 2)


@pytest.mark.parametrize("kw, match", [
    (dict(node_features=np.empty((0, 3))), "no nodes"),
    (dict(node_features=np.array([[np.nan, 0, 0], [0, 0, 0], [0, 0, 0]])), "NaN"),
    (dict(node_features=np.ones(3)), "2-D"),
    (dict(edges=[[0, 5], [1, 2]]), "outside"),
    (dict(edges=[[0, 1, 2]]), "shape"),
    (dict(edge_features={"associative": np.ones((3, 2))}), "rows"),
    (dict(edge_features={"associative": np.array([[np.inf, 0], [0, 0]])}), "NaN or infinite"),
    (dict(labels=["a", "b"]), "one label per node"),
    (dict(attributes=np.full((3, 2), 2)), "0/1"),
])
def test_bad_graphs_raise_clear_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        small_graph(**kw)


def test_type_errors():
    with pytest.raises(TypeError, match="edge_features must be a dict"):
        small_graph(edge_features=[np.ones((2, 2))])
    with pytest.raises(TypeError, match="numeric"):
        small_graph(node_features=[["a", "b"], ["c", "d"]])
    with pytest.raises(TypeError, match="integer"):
        small_graph(edges=[[0.5, 1], [1, 2]])


def test_check_graphs():
    with pytest.raises(TypeError, match="single SceneGraph"):
        check_graphs(small_graph())
    with pytest.raises(ValueError, match="empty"):
        check_graphs([])
    with pytest.raises(TypeError, match="expected SceneGraph"):
        check_graphs([small_graph(), np.eye(3)])
    with pytest.raises(ValueError, match="node feature sizes"):
        check_graphs([small_graph(), SceneGraph(np.ones((2, 5)))])
