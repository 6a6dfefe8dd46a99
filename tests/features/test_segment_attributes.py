"""Attributes (multi-label) from scenes through the pipeline to predictions."""
import numpy as np
import pytest

from sklearn_scenecrf import Scene, make_scene_pipeline
from sklearn_scenecrf.crf import ATTRIBUTES, attribute_matrix
from sklearn_scenecrf.features import NodeFeaturizer, segment_attributes
from sklearn_scenecrf.pointcloud import make_indoor_scenes


def test_segment_attributes_is_the_majority_of_each_segments_points():
    rng = np.random.default_rng(0)
    seg = rng.integers(-1, 6, 500)
    A = rng.integers(0, 2, (500, 3))
    s = Scene(rng.random((500, 3)), segments=seg, attributes=A, attribute_names=["a", "b", "c"])
    ids = np.array([4, 0, 2, 5, 1, 3])  # any order
    got = segment_attributes(s, ids)
    for r, i in enumerate(ids):
        share = A[seg == i].mean(axis=0)
        np.testing.assert_array_equal(got[r], (share >= 0.5).astype(int))


def _with_attributes(scene):
    A = np.zeros((scene.n_points, len(ATTRIBUTES)), np.int8)
    known = scene.labels != ""
    A[known] = attribute_matrix(scene.labels[known], kind="office")
    return scene.replace(attributes=A, attribute_names=ATTRIBUTES)


@pytest.fixture(scope="module")
def scenes():
    return [_with_attributes(s) for s in
            make_indoor_scenes(8, n_views=4, image_size=(120, 90), random_state=0)]


def test_graphs_carry_the_segments_attributes(scenes):
    pipe = make_scene_pipeline()
    segmented = pipe[:1].fit_transform(scenes[:2])
    graphs = NodeFeaturizer().fit_transform(segmented)
    for s, g in zip(segmented, graphs):
        np.testing.assert_array_equal(g.attributes, segment_attributes(s, g.segment_ids))
        assert g.metadata["attribute_names"] == list(ATTRIBUTES)
        # a pure segment has its class's attributes
        pure = g.metadata["label_purity"] == 1.0
        np.testing.assert_array_equal(g.attributes[pure],
                                      attribute_matrix(g.labels[pure], kind="office"))
    graphs = pipe[1:3].fit_transform(segmented)  # the edges and bins keep them
    assert all(g.attributes is not None for g in graphs)


def test_the_pipeline_learns_and_predicts_attributes(scenes):
    train, test = scenes[:6], scenes[6:]
    pipe = make_scene_pipeline(mrf__multilabel=True, mrf__tol=0.1).fit(train)
    pred = pipe.predict(test)
    graphs = pipe[:-1].transform(test)
    for p, g in zip(pred, graphs):
        assert p.shape == g.attributes.shape == (g.n_nodes, len(ATTRIBUTES))
        assert set(np.unique(p)) <= {0, 1}
    truth = np.concatenate([g.attributes for g in graphs])
    got = np.concatenate(pred)
    # better than the best constant answer for every attribute
    constant = np.maximum(truth.mean(axis=0), 1 - truth.mean(axis=0)).mean()
    assert np.mean(got == truth) > constant
    assert pipe.score(test) == pytest.approx(np.mean(got == truth))
