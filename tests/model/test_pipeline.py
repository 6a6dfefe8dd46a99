"""The whole product: simulated scans -> segments -> features -> edges -> bins -> MRF."""

import numpy as np
import pytest
from sklearn.model_selection import GridSearchCV, GroupKFold

from sklearn_scenecrf import (
    make_indoor_scenes,
    make_scene_pipeline,
)
from sklearn_scenecrf.plotting import plot_labelled_scene, point_labels
from sklearn_scenecrf.pointcloud import OFFICE_CLASSES, OFFICE_OBJECT_PARTS


def pipeline(memory=None, **mrf):
    params = dict(C=1.0, object_parts=OFFICE_OBJECT_PARTS, train_inference="qpbo_complete",
                  inference="qpbo_complete", tol=0.05, max_iter=100)
    params.update(mrf)
    # the small test views have few points: smaller segments than the recipe's
    return make_scene_pipeline(memory=memory, segment__min_size=50, edges__context_range=0.3,
                               bins__n_bins=5, **{f"mrf__{k}": v for k, v in params.items()})


@pytest.fixture(scope="module")
def scenes():
    return make_indoor_scenes(8, kind="office", image_size=(80, 60), n_views=4,
                              random_state=0)


def test_end_to_end_fit_predict(scenes):
    pipe = pipeline().fit(scenes[:6])
    pred = pipe.predict(scenes[6:])
    graphs = pipe[:-2].transform(scenes[6:])
    assert [len(p) for p in pred] == [g.n_nodes for g in graphs]
    assert set(np.concatenate(pred)) <= set(OFFICE_CLASSES)
    acc = pipe.score(scenes[6:])
    assert 0.3 < acc <= 1.0  # well above the chance of 17 classes
    # per-point labels for writing and drawing
    segmented = pipe[0].transform(scenes[6:7])[0]
    lab = point_labels(segmented, graphs[0], pred[0])
    assert lab.shape == (scenes[6].n_points,)
    assert np.mean(lab != "") > 0.5  # points in no segment stay unlabelled


def test_colourless_scan_runs_end_to_end(scenes):
    grey = [s.replace(colors=None, images=None, pixels=None) for s in scenes]
    pipe = pipeline().fit(grey[:6])
    [graph] = pipe[:-1].transform(grey[6:7])
    [pred] = pipe.predict(grey[6:7])
    assert len(pred) == graph.n_nodes > 0  # a label for every segment
    assert set(pred) <= set(OFFICE_CLASSES)
    # without colours the colour features carry nothing: constant over the segments
    names = list(pipe.named_steps["nodes"].get_feature_names_out())
    colour = [k for k, n in enumerate(names) if n[:2] in ("h_", "s_", "v_")]  # N1, N2
    assert colour and np.ptp(graph.node_features[:, colour], axis=0).max() == 0
    assert pipe.score(grey[6:]) > 0.3  # geometry alone still labels most segments


@pytest.mark.slow
def test_grid_search_over_context_range_and_C_with_cached_front_end(scenes, tmp_path):
    search = GridSearchCV(
        pipeline(memory=str(tmp_path)),
        {"edges__context_range": [0.2, 0.4], "mrf__C": [0.1, 10.0]},
        cv=GroupKFold(2), error_score="raise")
    search.fit(scenes, groups=np.arange(len(scenes)))
    assert set(search.cv_results_["param_mrf__C"]) == {0.1, 10.0}
    assert np.all(np.isfinite(search.cv_results_["mean_test_score"]))
    assert any(tmp_path.iterdir())  # the front end was cached


def test_picture_is_written(scenes, tmp_path):
    pipe = pipeline().fit(scenes[:6])
    g = pipe[:-2].transform(scenes[6:7])[0]
    segmented = pipe[0].transform(scenes[6:7])[0]
    pred = point_labels(segmented, g, pipe.predict(scenes[6:7])[0])
    fig = plot_labelled_scene(segmented, pred, path=tmp_path / "x.png")
    assert (tmp_path / "x.png").stat().st_size > 10_000
    assert len(fig.axes) == 2


def test_pandas_output_config_leaves_the_pipeline_working(scenes):
    pytest.importorskip("pandas")
    from sklearn import config_context

    plain = pipeline().fit(scenes[:6]).predict(scenes[6:])
    with config_context(transform_output="pandas"):
        pipe = pipeline().fit(scenes[:6])
        pred = pipe.predict(scenes[6:])
    assert all(np.array_equal(a, b) for a, b in zip(pred, plain))
    # asking the scene steps for tables is refused with scikit-learn's clear message
    with pytest.raises(ValueError, match="set_output"):
        pipeline().set_output(transform="pandas")
