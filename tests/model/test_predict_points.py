"""Per-point predictions of a fitted pipeline."""
import numpy as np
import pytest

from sklearn_scenecrf import make_indoor_scenes, make_scene_pipeline, predict_points
from sklearn_scenecrf.metrics import point_scores


@pytest.fixture(scope="module")
def fitted():
    scenes = make_indoor_scenes(4, n_views=3, image_size=(100, 75), random_state=2)
    pipe = make_scene_pipeline(mrf__potentials="node_only").fit(scenes[:3])
    return pipe, scenes[3:]


def test_every_point_gets_its_segments_prediction(fitted):
    pipe, test = fitted
    (near,) = predict_points(pipe, test)
    (marked,) = predict_points(pipe, test, unsegmented="mark")
    segmented = pipe[:1].transform(test)[0]
    graph = pipe[1:-1].transform([segmented])[0]
    (seg_pred,) = pipe[-1].predict([graph])
    lookup = dict(zip(graph.segment_ids.tolist(), seg_pred.tolist()))
    inside = segmented.segments >= 0
    assert near.shape == marked.shape == (test[0].n_points,)
    np.testing.assert_array_equal(marked[inside],
                                  [lookup[i] for i in segmented.segments[inside]])
    assert (marked[~inside] == "").all() and "" not in set(near)
    np.testing.assert_array_equal(near[inside], marked[inside])
    # scored per point over the labelled points
    s = point_scores(test[0].labels, near)
    assert 0.3 < s["accuracy"] <= 1.0 and s["n_points"] == test[0].labelled.sum()


def test_refuses_what_it_cannot_spread(fitted):
    pipe, test = fitted
    with pytest.raises(TypeError, match="Pipeline"):
        predict_points(pipe[-1], test)
    multi = make_scene_pipeline(mrf__multilabel=True)
    multi.steps[-1][1].multilabel = True
    with pytest.raises(Exception, match="fitted|multilabel"):
        predict_points(multi, test)
