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


def test_subgraph_keeps_the_nodes_and_the_edges_between_them():
    rng = np.random.default_rng(0)
    edges = np.array([[0, 1], [1, 0], [1, 2], [2, 3], [3, 0], [3, 1]])
    g = SceneGraph(rng.normal(size=(4, 3)), edges,
                   {"a": rng.normal(size=(6, 2)), "b": rng.normal(size=(6, 1))},
                   labels=["x", "", "y", "z"], attributes=np.eye(4)[:, :2],
                   scene_id="s", segment_ids=[10, 11, 12, 13], metadata={"k": 1})
    for nodes in ([True, False, True, True], [0, 2, 3]):
        h = g.subgraph(nodes)
        np.testing.assert_array_equal(h.node_features, g.node_features[[0, 2, 3]])
        assert h.labels.tolist() == ["x", "y", "z"]
        assert h.segment_ids.tolist() == [10, 12, 13]
        np.testing.assert_array_equal(h.attributes, g.attributes[[0, 2, 3]])
        # edges (2, 3) and (3, 0) survive, renumbered, with their features
        assert h.edges.tolist() == [[1, 2], [2, 0]]
        for t in ("a", "b"):
            np.testing.assert_array_equal(h.edge_features[t], g.edge_features[t][[3, 4]])
        assert h.scene_id == "s" and h.metadata == {"k": 1}
        assert h.metadata is not g.metadata
    # a node without its edges: no edge left, the types stay
    lone = g.subgraph([1])
    assert lone.n_edges == 0 and lone.edge_features["a"].shape == (0, 2)
    with pytest.raises(ValueError, match="keeps no node"):
        g.subgraph(np.zeros(4, bool))
    with pytest.raises(ValueError, match="shape"):
        g.subgraph([True, False])
    with pytest.raises(ValueError, match="outside"):
        g.subgraph([0, 4])
    with pytest.raises(ValueError, match="increasing"):
        g.subgraph([2, 0])
    with pytest.raises(TypeError, match="mask or integer"):
        g.subgraph([0.5])
