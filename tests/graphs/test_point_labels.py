"""Segment labels spread back to the points."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from sklearn_scenecrf import Scene, SceneGraph
from sklearn_scenecrf.graphs import point_labels


def _scene(rng, n=300):
    seg = rng.integers(-1, 5, n)
    return Scene(rng.random((n, 3)), segments=seg)


@pytest.mark.parametrize("labels", [["a", "b", "c", "d"], [3, 1, 0, 2]])
def test_points_take_their_segments_label(labels):
    rng = np.random.default_rng(0)
    s = _scene(rng)
    g = SceneGraph(np.zeros((4, 1)), segment_ids=[3, 0, 4, 1])  # segment 2 not in the graph
    out = point_labels(s, g, labels, missing="?" if isinstance(labels[0], str) else -7)
    by_id = dict(zip([3, 0, 4, 1], labels))
    for i in range(s.n_points):
        want = by_id.get(int(s.segments[i]), "?" if isinstance(labels[0], str) else -7)
        assert out[i] == want


def test_nearest_gives_every_unsegmented_point_its_nearest_labelled_neighbours_label():
    rng = np.random.default_rng(1)
    s = _scene(rng)
    g = SceneGraph(np.zeros((5, 1)), segment_ids=[0, 1, 2, 3, 4])
    labels = np.array(["a", "b", "c", "d", "e"])
    marked = point_labels(s, g, labels)
    near = point_labels(s, g, labels, unsegmented="nearest")
    free = s.segments < 0
    assert free.any() and (marked[free] == "").all() and (near[free] != "").all()
    np.testing.assert_array_equal(near[~free], marked[~free])
    _, k = cKDTree(s.points[~free]).query(s.points[free])
    np.testing.assert_array_equal(near[free], marked[~free][k])


def test_bad_arguments():
    s = Scene(np.zeros((2, 3)), segments=[0, -1])
    g = SceneGraph(np.zeros((1, 1)), segment_ids=[0])
    with pytest.raises(ValueError, match="unsegmented"):
        point_labels(s, g, ["a"], unsegmented="drop")
    with pytest.raises(ValueError, match="1 nodes"):
        point_labels(s, g, ["a", "b"])
    with pytest.raises(ValueError, match="no segments"):
        point_labels(Scene(np.zeros((2, 3))), g, ["a"])
    with pytest.raises(TypeError, match="Scene"):
        point_labels(g, g, ["a"])
    lonely = SceneGraph(np.zeros((1, 1)), segment_ids=[5])
    with pytest.raises(ValueError, match="nothing to spread"):
        point_labels(s, lonely, ["a"], unsegmented="nearest")
