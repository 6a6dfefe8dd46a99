"""find_objects: segments grouped into objects by the object-part map and by touching."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from sklearn_scenecrf import (
    Energy,
    NodeFeaturizer,
    Scene,
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.pointcloud import OFFICE_OBJECT_PARTS
from sklearn_scenecrf.search import (
    LocatedObject,
    SegmentPrediction,
    find_objects,
    local_margins,
    predict_segments,
)

PARTS = [["tableTop", "tableLeg", "tableDrawer"], ["chairBase", "chairBackRest"]]
CLASSES = np.array(sorted(["tableTop", "tableLeg", "tableDrawer", "chairBase",
                           "chairBackRest", "wall"]))


def _plate(rng, lo, hi, n):
    return lo + rng.random((n, 3)) * (np.asarray(hi) - np.asarray(lo))


@pytest.fixture(scope="module")
def toy():
    """Hand-made geometry: two tables 3 m apart, a leg 4 cm under table 1, a chair touching it.

    segment: 0 top of table 1, 1 leg of table 1 (4 cm gap), 2 top of table 2,
    3 chair seat touching table 1, 4 a wall, 5 a drawer touching only the leg.
    """
    rng = np.random.default_rng(0)
    blocks = [
        _plate(rng, [0, 0, 0.70], [1, 1, 0.72], 400),        # 0 tableTop
        _plate(rng, [0, 0, 0.00], [0.05, 0.05, 0.66], 200),  # 1 tableLeg, 4 cm below the top
        _plate(rng, [3, 0, 0.70], [4, 1, 0.72], 400),        # 2 tableTop of table 2
        _plate(rng, [1, 0, 0.66], [1.4, 0.4, 0.69], 150),    # 3 chairBase touching table 1
        _plate(rng, [0, 3, 0.00], [4, 3.02, 2.0], 300),      # 4 wall
        _plate(rng, [0.05, 0, 0.3], [0.3, 0.02, 0.5], 100),  # 5 tableDrawer touching the leg
    ]
    points = np.vstack(blocks)
    segments = np.repeat(np.arange(len(blocks)), [len(b) for b in blocks])
    segments[:5] = -1  # a few points in no segment
    scene = Scene(points, segments=segments)
    graph = NodeFeaturizer().fit_transform([scene])[0]
    labels = np.array(["tableTop", "tableLeg", "tableTop", "chairBase", "wall", "tableDrawer"])
    scores = np.array([0.5, 0.1, 0.9, 0.3, 0.2, 0.4])
    return SegmentPrediction(scene, graph, labels, scores, CLASSES, PARTS)


def _segs(obj):
    return sorted(int(s) for s in obj.segment_ids)


def test_parts_of_one_object_are_joined_and_other_objects_are_not(toy):
    objs = find_objects(None, toy, "tableLeg")
    assert len(objs) == 1
    obj = objs[0]
    # the chair touches table 1 but is another object; table 2 is far away
    assert _segs(obj) == [0, 1, 5]
    assert obj.label == "tableLeg"
    assert obj.parts == ("tableDrawer", "tableLeg", "tableTop")
    P = toy.scene.points[np.isin(toy.scene.segments, [0, 1, 5])]
    assert obj.n_points == len(P) == len(obj.point_indices)
    np.testing.assert_allclose(obj.centroid, P.mean(axis=0))
    np.testing.assert_allclose(obj.bbox_min, P.min(axis=0))
    np.testing.assert_allclose(obj.extent, np.ptp(P, axis=0))
    # point-weighted mean of the segments' scores
    n = np.array([400 - 5, 200, 100])
    assert obj.score == pytest.approx(np.dot(n, [0.5, 0.1, 0.4]) / n.sum())


def test_every_object_holding_the_class_is_returned_best_score_first(toy):
    objs = find_objects(None, toy, "tableTop")
    assert [_segs(o) for o in objs] == [[2], [0, 1, 5]]  # table 2 scores 0.9
    assert objs[0].score > objs[1].score
    assert all(isinstance(o, LocatedObject) for o in objs)


def test_max_gap_decides_what_touches(toy):
    # the leg is 4 cm under the top: a 2 cm gap separates them; the drawer
    # still touches the leg
    objs = find_objects(None, toy, "tableLeg", max_gap=0.02)
    assert [_segs(o) for o in objs] == [[1, 5]]
    # a huge gap joins both tables into one "object"
    objs = find_objects(None, toy, "tableLeg", max_gap=10.0)
    assert [_segs(o) for o in objs] == [[0, 1, 2, 5]]


def test_parts_only_and_object_parts_override(toy):
    objs = find_objects(None, toy, "tableLeg", whole_object=False)
    assert [_segs(o) for o in objs] == [[1]]
    assert objs[0].parts == ("tableLeg",)
    # without a part map a class is an object of its own segments
    assert [_segs(o) for o in find_objects(None, toy, "tableLeg", object_parts=[])] == [[1]]
    # a map that makes the chair part of the table joins it too
    joined = find_objects(None, toy, "tableLeg",
                          object_parts=[["tableTop", "tableLeg", "tableDrawer", "chairBase"]])
    assert [_segs(o) for o in joined] == [[0, 1, 3, 5]]


def test_class_not_predicted_gives_nothing(toy):
    assert find_objects(None, toy, "chairBackRest") == []


def test_unknown_class_names_it_and_the_known_classes(toy):
    with pytest.raises(ValueError, match=r"unknown class 'sofa'.*chairBase.*wall"):
        find_objects(None, toy, "sofa")


@pytest.mark.parametrize("gap", [0, -1, "0.1", np.nan, True])
def test_bad_max_gap(toy, gap):
    with pytest.raises(ValueError, match="max_gap"):
        find_objects(None, toy, "wall", max_gap=gap)


def test_bad_object_parts(toy):
    with pytest.raises(TypeError, match="object_parts"):
        find_objects(None, toy, "wall", object_parts="tableTop tableLeg")


def test_to_dict_is_json_ready(toy):
    import json

    d = find_objects(None, toy, "tableLeg")[0].to_dict()
    assert json.loads(json.dumps(d))["segment_ids"] == [0, 1, 5]
    assert set(d) >= {"label", "parts", "centroid", "extent", "n_points", "score"}


# -- local margins ---------------------------------------------------------------------
def test_local_margins_match_brute_force_single_changes():
    rng = np.random.default_rng(1)
    n, K = 7, 4
    # repeated, reversed and self-loop edges: margins must see the energy as score() does
    edges = np.array([[0, 1], [1, 0], [1, 2], [2, 3], [3, 3], [4, 5], [5, 6], [6, 0], [1, 2]])
    e = Energy(rng.normal(size=(n, K)), edges, rng.normal(size=(len(edges), K, K)))
    y = rng.integers(0, K, n)
    y[4] = -1  # unlabelled
    got = local_margins(e, y)
    for i in range(n):
        if y[i] < 0:
            assert np.isnan(got[i])
            continue
        others = []
        for k in range(K):
            if k != y[i]:
                z = y.copy()
                z[i] = k
                others.append(e.score(z))
        assert got[i] == pytest.approx(e.score(y) - max(others))


def test_local_margins_validate_labels():
    e = Energy(np.zeros((2, 2)), np.empty((0, 2), int), np.zeros((0, 2, 2)))
    with pytest.raises(ValueError, match="shape"):
        local_margins(e, [0])
    with pytest.raises(ValueError, match="-1..1"):
        local_margins(e, [0, 2])
    with pytest.raises(TypeError, match="ints"):
        local_margins(e, [0.0, 1.0])


# -- with a trained pipeline --------------------------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    scenes = make_indoor_scenes(5, kind="office", image_size=(80, 60), n_views=4,
                                random_state=0)
    pipe = make_scene_pipeline(
        segment__min_size=100, edges__context_range=0.3, bins__n_bins=5,
        mrf__object_parts=OFFICE_OBJECT_PARTS, mrf__train_inference="qpbo_complete",
        mrf__inference="mip", mrf__tol=0.05, mrf__max_iter=50)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # absent parts, max_iter
        pipe.fit(scenes[:4])
    return pipe, scenes[4]


def test_predict_segments_gives_nonnegative_margins_at_the_exact_optimum(fitted):
    pipe, scene = fitted
    pred = predict_segments(pipe, scene)
    assert len(pred.labels) == len(pred.scores) == len(pred.segment_ids) == len(pred.n_points)
    # MIP inference: no single change of a label improves the score
    assert np.all(np.isfinite(pred.scores)) and pred.scores.min() >= -1e-7
    np.testing.assert_array_equal(pred.labels, pipe.predict([scene])[0])
    assert pred.object_parts == [list(p) for p in OFFICE_OBJECT_PARTS]
    lab = pred.point_labels()
    assert lab.shape == (scene.n_points,) and set(lab[pred.scene.segments < 0]) <= {""}


def test_found_objects_cover_the_predicted_segments_once(fitted):
    pipe, scene = fitted
    pred = predict_segments(pipe, scene)
    seg = pred.scene.segments
    for label in np.unique(pred.labels):
        objs = find_objects(None, pred, label)
        assert objs, label
        ids = np.concatenate([o.segment_ids for o in objs])
        assert len(ids) == len(np.unique(ids))  # disjoint
        assert set(pred.segment_ids[pred.labels == label]) <= set(ids.tolist())
        scores = [o.score for o in objs]
        assert scores == sorted(scores, reverse=True)
        for o in objs:
            assert label in o.parts
            # point indices refer to the input scan, in its order
            np.testing.assert_array_equal(o.point_indices,
                                          np.flatnonzero(np.isin(seg, o.segment_ids)))
            P = scene.points[o.point_indices]
            assert np.all(P >= o.bbox_min) and np.all(P <= o.bbox_max)
            assert o.n_points == len(P)
        # a larger gap can only merge objects
        assert len(find_objects(None, pred, label, max_gap=1.0)) <= len(objs)


def test_find_objects_runs_the_pipeline_itself(fitted):
    pipe, scene = fitted
    direct = find_objects(pipe, scene, "wall")
    via = find_objects(None, predict_segments(pipe, scene), "wall")
    assert [_segs(o) for o in direct] == [_segs(o) for o in via]


def test_errors_with_a_pipeline(fitted):
    pipe, scene = fitted
    with pytest.raises(ValueError, match="unknown class 'keyboardd'"):
        find_objects(pipe, scene, "keyboardd")
    with pytest.raises(TypeError, match="Scene"):
        find_objects(pipe, scene.points, "wall")
    with pytest.raises(TypeError, match="Pipeline"):
        find_objects(pipe[-1], scene, "wall")
    with pytest.raises(TypeError, match="model is None"):
        find_objects(None, scene, "wall")
    with pytest.raises(NotFittedError):
        predict_segments(make_scene_pipeline(), scene)
